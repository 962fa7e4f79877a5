"""Has a curve flattened by the end of its budget? The learning-curve measure of the budgets
(``docs/benchmark.md``, "Budgets from learning curves").

    data = load_ledger("results/standard", cfg)        # or records.benchmark_data of a benchmark folder
    print(budget_table(data, ["matd3", "maddpg"], ["2v1", "4v2"]))

    python -m sdamarl.benchmark.curves results/standard [metric]

The rule (issue 19): a budget is long enough when the seed-mean curve gains under ``tolerance``
(2 points of tracking accuracy) over the last fifth of the run. Each evaluation point is first the
mean of the :data:`WINDOW` evaluations ending at it, the window a seed's score uses
(``metrics.json``'s ``mean_last_3``), because a policy's score swings by several points between
evaluations (the evaluation worlds are fixed; ``docs/statistics.md``).
The gain at frames B is that smoothed curve at B minus at 0.8 B (linear between evaluations).

    >>> frames = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    >>> round(gain_over_last_fifth(frames, [0.1 * f for f in frames], window=1), 3)  # 1.0 - 0.8
    0.2
    >>> flat_from(frames, [0, 0.2, 0.4, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6], window=1)
    5

``flat_from`` is the first evaluation from which the gain stays under ``tolerance`` to the end: a
curve flat at zero before it rises is not flat, and a run whose last gain is above it is still
rising (``None``: its budget is too short). A truncated curve is not a run at the shorter budget
(schedules scale with ``total_frames``): ``flat_from`` says where the curve levels off, and the
budget chosen from it is confirmed by the cells run at that budget.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sdamarl.benchmark.records import BenchmarkData
from sdamarl.benchmark.stats import mean_sd

__all__ = ["TOLERANCE", "WINDOW", "budget_table", "flat_from", "gain_over_last_fifth", "seed_mean_curve"]

#: the gain over the last fifth under which a curve counts as flat (a fraction: 2 points of accuracy)
TOLERANCE = 0.02
#: evaluations averaged into each point (the window of a seed's score, ``mean_last_3``)
WINDOW = 3


def _smoothed(values: Sequence[float], window: int) -> np.ndarray:
    """Each point the mean of the ``window`` values ending at it (fewer at the start)."""
    if window < 1:
        raise ValueError(f"window must be a positive number of evaluations, got {window}")
    v = np.asarray(values, dtype=float)
    return np.array([v[max(0, i - window + 1) : i + 1].mean() for i in range(len(v))])


def gain_over_last_fifth(
    frames: Sequence[float], values: Sequence[float], upto: int | None = None, window: int = WINDOW
) -> float:
    """What the smoothed curve gains over the last fifth of ``[0, frames[upto]]`` (the last
    evaluation by default): its value there minus its value at 0.8 of those frames (linear between
    evaluations; before the first evaluation, the first value). NaN for fewer than two points."""
    if len(frames) != len(values):
        raise ValueError(f"frames and values differ in length: {len(frames)} and {len(values)}")
    upto = len(frames) - 1 if upto is None else upto
    if upto < 1:
        return math.nan
    f = np.asarray(frames[: upto + 1], dtype=float)
    s = _smoothed(values[: upto + 1], window)
    return float(s[-1] - np.interp(0.8 * f[-1], f, s))


def flat_from(
    frames: Sequence[float],
    values: Sequence[float],
    tolerance: float = TOLERANCE,
    window: int = WINDOW,
) -> float | None:
    """The frames of the first evaluation from which the gain over the last fifth stays under
    ``tolerance`` to the end of the curve; None when the curve's last gain is not under it."""
    gains = [gain_over_last_fifth(frames, values, k, window) for k in range(len(frames))]
    flat = None
    for k in range(len(frames) - 1, 0, -1):
        if not gains[k] < tolerance:
            break
        flat = frames[k]
    return flat


def seed_mean_curve(
    curves: Sequence[Sequence[Mapping[str, float]]], metric: str
) -> tuple[list[float], list[float]]:
    """The frames and the mean over ``curves`` (the ``curve.json`` of each seed of one group and
    scenario) of ``metric`` at each evaluation, over the evaluations every curve has."""
    curves = [c for c in curves if c]
    if not curves:
        raise ValueError("no finished cell with a curve")
    points = min(len(c) for c in curves)
    frames = [float(curves[0][i]["frames"]) for i in range(points)]
    values = [float(np.mean([c[i][metric] for c in curves])) for i in range(points)]
    return frames, values


def budget_table(
    data: BenchmarkData,
    groups: Sequence[str],
    scenarios: Sequence[str],
    metric: str = "tracking_accuracy",
    tolerance: float = TOLERANCE,
) -> str:
    """A Markdown table, one row per group and scenario with finished cells: the seeds, the budget,
    the seeds' scores (mean ± SD, in %), the seed-mean curve at each fifth of the budget, its gain
    over the last fifth (points) and the frames it is flat from (``still rising`` when it is not)."""
    pct = 100.0
    head = ["group", "scenario", "seeds", "budget", "score", "20 %", "40 %", "60 %", "80 %", "100 %"]
    head += ["gain, last fifth", "flat from"]
    rows = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for scenario in scenarios:
        for group in groups:
            done = [r for r in data.cells(group, scenario) if r.curve]
            if not done:
                continue
            frames, values = seed_mean_curve([r.curve for r in done], metric)
            m, sd = mean_sd([r.score(metric) for r in done])
            smooth = _smoothed(values, WINDOW)
            at = [float(np.interp(q * frames[-1], frames, smooth)) for q in (0.2, 0.4, 0.6, 0.8, 1.0)]
            flat = flat_from(frames, values, tolerance)
            row: list[Any] = [data.label(group), scenario, len(done), f"{data.frames(scenario) / 1000:.0f} k"]
            row += [f"{pct * m:.1f} ± {pct * sd:.1f}" if len(done) > 1 else f"{pct * m:.1f}"]
            row += [f"{pct * a:.1f}" for a in at]
            row += [f"{pct * gain_over_last_fifth(frames, values):+.1f}"]
            row += ["still rising" if flat is None else f"{flat / 1000:.0f} k"]
            rows.append("| " + " | ".join(str(x) for x in row) + " |")
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m sdamarl.benchmark.curves <results/<preset> | benchmark folder> [metric]``: the
    budget table of every group and scenario the folder's ``benchmark.yaml`` plans."""
    import sys
    from pathlib import Path

    from omegaconf import OmegaConf

    from sdamarl.benchmark.ledger import load_ledger, merged_data
    from sdamarl.benchmark.records import group_scenarios

    args = list(sys.argv[1:] if argv is None else argv)
    if not args:
        raise SystemExit("usage: python -m sdamarl.benchmark.curves <results/<preset> | folder> [metric]")
    root = Path(args[0])
    cfg: Any = OmegaConf.load(root / "benchmark.yaml")
    data = merged_data(root, None, cfg) if (root / "cells").is_dir() else load_ledger(root, cfg)
    per_group = group_scenarios(cfg)
    scenarios = list(dict.fromkeys(s for ss in per_group.values() for s in ss))
    print(budget_table(data, list(per_group), scenarios, *(args[1:2])))


if __name__ == "__main__":
    main()
