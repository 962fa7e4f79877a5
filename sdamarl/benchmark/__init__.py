"""The benchmark of ``recipes/benchmark.py``: cells, runners, robustness, statistics, tables, figures."""
