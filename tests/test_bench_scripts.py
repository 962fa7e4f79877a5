"""The benchmark scripts run and print their tables (their figures are measured on an idle machine,
never asserted here)."""

from __future__ import annotations

import pytest
from recipe_runs import TINY, load_recipe


def _rows(out: str) -> dict[str, list[str]]:
    rows = {}
    for line in out.splitlines():
        cells = [c.strip() for c in line.split("|")]
        if len(cells) > 2:
            rows[cells[0]] = cells[1:]
    return rows


def test_bench_train_times_each_algorithm_against_maddpg(capsys):
    bench = load_recipe("bench_train")
    tiny = [t for t in TINY if not t.startswith(("eval.", "checkpoint.", "collector.total_frames"))]
    args = [
        "--algorithms",
        "mappo",
        "maddpg",
        "--steps",
        "--frames",
        "80",
        "--repeats",
        "1",
        "--compile",
        "eager",
    ]
    bench.main([*args, *tiny])
    rows = _rows(capsys.readouterr().out)
    assert list(rows) == ["variant", "maddpg", "mappo"]  # the peer first
    assert rows["maddpg"][-2] == "1.00" and float(rows["mappo"][0]) > 0
    assert rows["mappo"][2] == "nan"  # no single-update timing for on-policy sources
    assert rows["maddpg"][-1] == "–"  # no compiled row to compare


@pytest.mark.slow  # torch.compile of MADDPG's losses
def test_bench_train_prints_eager_and_compiled_rows(capsys):
    bench = load_recipe("bench_train")
    tiny = [t for t in TINY if not t.startswith(("eval.", "checkpoint.", "collector.total_frames"))]
    bench.main(["--algorithms", "maddpg", "--steps", "--frames", "80", "--repeats", "1", *tiny])
    rows = _rows(capsys.readouterr().out)
    assert list(rows) == ["variant", "maddpg", "maddpg compiled"]
    assert float(rows["maddpg compiled"][-1]) > 0  # updates/s compiled over eager


def test_bench_env_prints_the_default_env_against_itself(capsys):
    bench = load_recipe("bench_env")
    bench.main(
        ["--scenarios", "2v1", "--sizes", "2", "--steps", "2", "--repeats", "1", "--no-vmas", "--no-compile"]
    )
    rows = _rows(capsys.readouterr().out)
    assert rows["scenario"][:4] == ["worlds", "agents", "step eager", "rollout eager"]
    assert rows["2v1"][:2] == ["2", "2"] and float(rows["2v1"][2]) > 0


def test_bench_render_prints_the_cost_of_filming(capsys):
    bench = load_recipe("bench_render")
    bench.main(["--scenarios", "2v1", "--steps", "3", "--repeats", "1", "--eval-worlds", "2"])
    rows = _rows(capsys.readouterr().out)
    assert rows["scenario"][:3] == ["frames", "render s", "ms/frame"]
    assert rows["2v1"][0] == "3" and float(rows["2v1"][2]) > 0  # one frame per decision
    assert float(rows["2v1"][-1]) > 0  # the filming's share of an evaluation
