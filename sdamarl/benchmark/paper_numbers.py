"""The paper's Tables 2–5 (§6.2 of ``paper/sda-marl.tex``), transcribed for side-by-side tables.

    >>> PAPER_TABLES["tracking_accuracy"]["sdamarl"]["2v1"]
    (0.6644, 0.0006)
    >>> PAPER_TABLE_INFO["team_path_length_radii"]["label"]
    'tab:path_length'

``PAPER_TABLES[metric][group][scenario] = (mean, sd | None)``, keyed by our metric keys
(``docs/metrics.md``), group names (the paper's "DBSM" is our ``dsbm``) and scenarios. Tracking
accuracy is a fraction (the paper prints 66.44 % → 0.6644). Table 3 prints only means and Table 4
only SDs: a Table 4 cell is stored as ``(printed SD, None)`` under ``velocity_difference_tracking_std``,
the metric we compare it with (the paper does not say which SD it is, see ``docs/metrics.md``). The
paper gives no units, seeds or number of runs.
"""

from __future__ import annotations

__all__ = ["PAPER_GROUPS", "PAPER_SCENARIOS", "PAPER_TABLES", "PAPER_TABLE_INFO"]

#: rows of the paper's tables, in its order, as our group names
PAPER_GROUPS = ("sdamarl", "dsbm", "ma_a3c", "mappo", "masac", "maac", "matd3", "maddpg")
#: columns: 2 AUVs tracking 1 target, 4 → 2, 6 → 2, 8 → 3
PAPER_SCENARIOS = ("2v1", "4v2", "6v2", "8v3")

#: table number, caption and LaTeX label of each metric's table
PAPER_TABLE_INFO: dict[str, dict[str, object]] = {
    "tracking_accuracy": {
        "table": 2,
        "caption": "Tracking accuracy comparison",
        "label": "tab:tracking_accuracy",
    },
    "velocity_difference_tracking_mean": {
        "table": 3,
        "caption": "Velocity difference mean value comparison",
        "label": "tab:velocity_mean",
    },
    "velocity_difference_tracking_std": {
        "table": 4,
        "caption": "Velocity difference standard deviation comparison",
        "label": "tab:velocity_std",
    },
    "team_path_length_radii": {"table": 5, "caption": "Path length comparison", "label": "tab:path_length"},
}

# the printed cells, one row per group in PAPER_GROUPS order, one (mean, sd) per scenario
_ACCURACY_PERCENT = (  # Table 2, "66.44%±0.06%"
    ((66.44, 0.06), (68.56, 1.56), (61.38, 0.91), (61.67, 2.34)),
    ((45.70, 1.75), (47.12, 2.82), (14.93, 1.41), (12.69, 1.77)),
    ((41.04, 3.58), (21.74, 2.56), (12.53, 1.32), (10.30, 0.61)),
    ((12.37, 4.88), (8.17, 3.90), (10.50, 1.55), (28.20, 2.16)),
    ((9.81, 0.19), (5.44, 0.12), (14.50, 1.91), (9.04, 0.08)),
    ((34.37, 1.43), (31.12, 0.01), (16.92, 0.13), (14.52, 0.48)),
    ((45.10, 0.05), (25.38, 0.62), (19.24, 0.02), (14.68, 0.04)),
    ((20.31, 0.34), (15.06, 0.74), (9.89, 0.35), (12.45, 0.23)),
)
_VELOCITY_MEAN = (  # Table 3, means only
    (0.015477, 0.017505, 0.018757, 0.016895),
    (0.030882, 0.030721, 0.026736, 0.026041),
    (0.027531, 0.030716, 0.028926, 0.027545),
    (0.039937, 0.035275, 0.035289, 0.040667),
    (0.038340, 0.033087, 0.034900, 0.034166),
    (0.032703, 0.025876, 0.031128, 0.035962),
    (0.022570, 0.028931, 0.036616, 0.043496),
    (0.041735, 0.034485, 0.046056, 0.044488),
)
_VELOCITY_SD = (  # Table 4, SDs only
    (0.000271, 0.000165, 0.000062, 0.000085),
    (0.000231, 0.000183, 0.000157, 0.001350),
    (0.000441, 0.000385, 0.000145, 0.000200),
    (0.000593, 0.000367, 0.000565, 0.000223),
    (0.000201, 0.000075, 0.000065, 0.000143),
    (0.000039, 0.000047, 0.000007, 0.000170),
    (0.000133, 0.000010, 0.000006, 0.000015),
    (0.000080, 0.000025, 0.000067, 0.000093),
)
_PATH_LENGTH = (  # Table 5, "1.93 ± 0.0053"
    ((1.93, 0.0053), (3.48, 0.0044), (6.10, 0.0341), (6.80, 0.0257)),
    ((2.54, 0.0192), (4.91, 0.0424), (6.26, 0.0475), (6.98, 0.4590)),
    ((2.22, 0.0385), (4.87, 0.0641), (6.78, 0.0405), (8.36, 0.0686)),
    ((3.34, 0.0330), (5.68, 0.0459), (8.55, 0.1274), (13.09, 0.0997)),
    ((3.33, 0.0127), (4.39, 0.0311), (10.80, 0.0768), (11.60, 0.0528)),
    ((2.62, 0.0020), (4.48, 0.0054), (7.20, 0.0024), (11.20, 0.0496)),
    ((2.20, 0.0228), (4.66, 0.0019), (8.52, 0.0011), (14.33, 0.0069)),
    ((3.38, 0.0031), (5.56, 0.0020), (11.37, 0.0286), (14.74, 0.0252)),
)


def _table(cells) -> dict[str, dict[str, tuple[float, float | None]]]:
    return {g: dict(zip(PAPER_SCENARIOS, row)) for g, row in zip(PAPER_GROUPS, cells)}


PAPER_TABLES: dict[str, dict[str, dict[str, tuple[float, float | None]]]] = {
    "tracking_accuracy": _table(
        [[(round(m / 100, 6), round(s / 100, 6)) for m, s in row] for row in _ACCURACY_PERCENT]
    ),
    "velocity_difference_tracking_mean": _table([[(m, None) for m in row] for row in _VELOCITY_MEAN]),
    "velocity_difference_tracking_std": _table([[(s, None) for s in row] for row in _VELOCITY_SD]),
    "team_path_length_radii": _table(_PATH_LENGTH),
}
