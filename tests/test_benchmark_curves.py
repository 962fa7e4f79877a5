"""The budget rule of sdamarl.benchmark.curves: the gain over the last fifth of a smoothed curve and
where it stays flat, by hand; the table on hand-made cells; the command on a ledger."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from sdamarl.benchmark.curves import budget_table, flat_from, gain_over_last_fifth, main, seed_mean_curve
from sdamarl.benchmark.records import BenchmarkData, CellRecord, GroupSpec

FRAMES = [100_000.0 * (i + 1) for i in range(10)]  # ten evaluations, 100 k frames apart


def test_gain_is_the_smoothed_curve_at_the_end_minus_at_four_fifths():
    values = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
    # window 3: the last point is (0.7 + 0.8 + 0.9) / 3 = 0.8; at 800 k (index 7) (0.5 + 0.6 + 0.7) / 3 = 0.6
    assert gain_over_last_fifth(FRAMES, values) == pytest.approx(0.2)
    # up to index 4 (500 k): smoothed 0.3 there, at 400 k 0.2
    assert gain_over_last_fifth(FRAMES, values, upto=4) == pytest.approx(0.1)
    # between evaluations: up to index 2 (300 k), 240 k lies between 200 k (0.05) and 300 k (0.1)
    assert gain_over_last_fifth(FRAMES, values, upto=2) == pytest.approx(0.1 - (0.05 + 0.4 * 0.05))
    assert math.isnan(gain_over_last_fifth(FRAMES[:1], values[:1]))
    with pytest.raises(ValueError, match="differ in length"):
        gain_over_last_fifth(FRAMES, values[:3])
    with pytest.raises(ValueError, match="window"):
        gain_over_last_fifth(FRAMES, values, window=0)


def test_flat_from_is_where_the_curve_stays_flat_not_the_flat_start():
    rising = [0.0, 0.0, 0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]
    assert flat_from(FRAMES, rising, window=1) is None  # still rising at the end: the budget is short
    plateau = [0.0, 0.0, 0.0, 0.2, 0.4, 0.6, 0.6, 0.6, 0.6, 0.6]
    # window 1, gain 0.6 - curve(0.8 f): at 700 k, 560 k lies between 0.4 and 0.6 (0.52): 0.08; at 800 k
    # and later 0. Flat from 800 k; the zeros at the start, flat too, do not count: the gain rises above
    # the tolerance after them
    assert flat_from(FRAMES, plateau, window=1) == 800_000.0
    assert flat_from(FRAMES, plateau, tolerance=0.1, window=1) == 700_000.0  # 0.08 < 0.1
    assert flat_from(FRAMES, [0.3] * 10) == 200_000.0  # flat everywhere: from the first gain


def _record(group: str, seed: int, values: list[float]) -> CellRecord:
    curve = [{"frames": f, "tracking_accuracy": v} for f, v in zip(FRAMES, values, strict=True)]
    last3 = sum(values[-3:]) / 3
    metrics = {"mean_last_3": {"tracking_accuracy": last3}}
    return CellRecord(group, "2v1", seed, Path("."), "done", metrics, curve)


def _data(records: list[CellRecord]) -> BenchmarkData:
    groups = {g: GroupSpec(g, g.upper(), g) for g in ("a", "b")}
    return BenchmarkData(Path("."), groups, {"main": ["a", "b"]}, ["2v1"], [0, 1], 1_000_000, records, {})


def test_the_table_gives_the_seed_mean_curve_its_gain_and_where_it_is_flat():
    a0 = [0.0, 0.0, 0.0, 0.2, 0.4, 0.6, 0.6, 0.6, 0.6, 0.6]
    a1 = [0.0, 0.0, 0.0, 0.2, 0.4, 0.6, 0.6, 0.6, 0.6, 0.8]
    b0 = [0.1 * i for i in range(10)]
    data = _data([_record("a", 0, a0), _record("a", 1, a1), _record("b", 0, b0)])
    frames, mean = seed_mean_curve([r.curve for r in data.cells("a", "2v1")], "tracking_accuracy")
    assert frames == FRAMES and mean[-1] == pytest.approx(0.7) and mean[4] == pytest.approx(0.4)
    rows = budget_table(data, ["a", "b", "nope"], ["2v1"]).splitlines()
    assert len(rows) == 4  # header, rule, a, b: a group without cells is left out
    a, b = (r.split(" | ") for r in rows[2:])
    assert a[0] == "| A" and a[2] == "2" and a[3] == "1000 k"
    assert a[4] == "63.3 ± 4.7"  # seeds' mean_last_3: 0.6 and 0.6667
    # a's last point smoothed: (0.6 + 0.6 + 0.7) / 3; at 800 k: (0.6 + 0.6 + 0.6) / 3
    assert a[10] == f"{100 * ((1.9 / 3) - 0.6):+.1f}"
    assert b[4] == "80.0" and b[10] == "+20.0" and b[11] == "still rising |"


def test_the_command_reads_a_ledger(tmp_path, capsys):
    (tmp_path / "benchmark.yaml").write_text(
        "preset: x\nscenarios: [2v1]\nseeds: [0]\ntotal_frames: 1000000\n"
        "studies: {main: [a]}\ngroups: {a: {label: Alpha, algorithm: a}}\n"
    )
    cell = tmp_path / "a" / "2v1" / "seed0"
    cell.mkdir(parents=True)
    values = [0.0, 0.2, 0.4, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
    rec = _record("a", 0, values)
    (cell / "curve.json").write_text(json.dumps(rec.curve))
    (cell / "metrics.json").write_text(json.dumps(rec.metrics))
    (cell / "cell.json").write_text(json.dumps({"status": "done"}))
    main([str(tmp_path)])
    row = capsys.readouterr().out.splitlines()[2]
    # smoothed (window 3): 0, 0.1, 0.2, 0.367, 0.467, 0.5, ...; the gain at 700 k is 0.5 - curve(560 k)
    # = 0.5 - (0.467 + 0.6 * 0.033) = 0.013 < 0.02, at 600 k 0.5 - (0.367 + 0.8 * 0.1) = 0.053
    assert row == "| Alpha | 2v1 | 1 | 1000 k | 50.0 | 10.0 | 36.7 | 50.0 | 50.0 | 50.0 | +0.0 | 700 k |"
