"""The benchmark's figures (PNG): the paper's Figs. 4–7 from a benchmark folder and a rollout.

    data = load_benchmark("runs/benchmark-quick")
    make_all_figures(data, "runs/benchmark-quick/figures", phases_rollout=load_run(folder).rollout())

- :func:`convergence_figure` (Fig. 6): evaluation metric against frames, one panel per scenario,
  every group of a study as mean line + 95 % percentile-bootstrap CI band over seeds, the scripted
  expert and random policy as dashed lines.
- :func:`diffusion_steps_figure` (Fig. 4): the metrics against frames per diffusion step count T, and
  the wall time per frame per T.
- :func:`ablation_figure` (Fig. 5): curves of the full model and each ablation, and the final score
  (mean of the last 3 evaluations) per group as bars with SD error bars.
- :func:`phases_figure` (Fig. 7): one episode in 3-D split into approach, encircle and track
  phases (:func:`phase_boundaries`). The episode travels as :func:`episode_record` (rounded plain
  numbers, the ``phases.json`` of a cell: :func:`phases_episode`), so that a report from the
  results ledger, which keeps no checkpoint, draws the same figure as one from the run folder.

Only finished cells are drawn (an interrupted run's shorter curve is left out); the seeds of a group
are aligned on the evaluation frames they all share.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from sdamarl.benchmark.claims import C4_EXPERT_FRACTION, C5_RETURN_FRACTION, c4_threshold, c5_threshold
from sdamarl.benchmark.records import BenchmarkData, CellRecord
from sdamarl.evaluation import TRACKING_THRESHOLD
from sdamarl.plotting import draw_trajectories_3d, episode_arrays

__all__ = [
    "ablation_figure",
    "convergence_figure",
    "diffusion_steps_figure",
    "episode_record",
    "group_curves",
    "make_all_figures",
    "mean_and_band",
    "ms_per_frame",
    "phase_boundaries",
    "phases_episode",
    "phases_figure",
    "record_rollout",
    "threshold_lines",
    "tracking_world",
]

#: metrics that are fractions 0-1, drawn in %
PERCENT_METRICS = frozenset({"tracking_accuracy", "capture_rate", "obstacle_violation_rate"})
_METRIC_NAMES = {
    "tracking_accuracy": "tracking accuracy",
    "episode_reward": "average return",
    "capture_rate": "capture rate",
    "velocity_difference_tracking_mean": "velocity difference, tracking phase (m/s)",
    "velocity_difference_tracking_std": "velocity difference SD, tracking phase (m/s)",
    "team_path_length_radii": "team path length (ring radii)",
}
#: the ring (normalised distance) inside which an AUV is encircling its target in :func:`phase_boundaries`
ENCIRCLE_RADIUS = 0.25
PHASES = ("initial phase: approach", "mid-phase: encircle", "final phase: track")
_REFERENCES = (("expert", "scripted expert", "k"), ("random", "random policy", "0.5"))
_DPI = 120
#: a cell's Fig. 7 episode (:func:`phases_episode`)
PHASES_FILE = "phases.json"


def mean_and_band(
    curves: np.ndarray | Sequence[Sequence[float]], reps: int = 2000, seed: int = 0, confidence: float = 0.95
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds of ``curves [seeds, points]`` and its percentile-bootstrap CI at each point.

    Seeds are resampled with replacement ``reps`` times (one resample of seeds for all points);
    the band is the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles of the resampled
    means. NaN entries (e.g. no capture) are left out of their point's means. With one seed there
    is nothing to resample: the band is NaN (not drawn), as in :mod:`sdamarl.benchmark.stats`.

        >>> mean, low, high = mean_and_band([[0.0, 1.0], [1.0, 1.0]], reps=4000)
        >>> mean.tolist(), low.tolist(), high.tolist()
        ([0.5, 1.0], [0.0, 1.0], [1.0, 1.0])
    """
    values = np.asarray(curves, dtype=float)
    if values.ndim != 2 or values.shape[0] == 0:
        raise ValueError(f"curves must be a 2-D [seeds, points] array with a seed, got shape {values.shape}")
    if not isinstance(reps, int) or reps < 1:
        raise ValueError(f"reps must be a positive int, got {reps!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    idx = np.random.default_rng(seed).integers(0, values.shape[0], size=(reps, values.shape[0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN points stay NaN
        mean = np.nanmean(values, 0)
        boot = np.nanmean(values[idx], 1)  # [reps, points]
        low, high = np.nanquantile(boot, [(1 - confidence) / 2, (1 + confidence) / 2], axis=0)
    if values.shape[0] == 1:
        low, high = np.full_like(mean, np.nan), np.full_like(mean, np.nan)
    return mean, low, high


def group_curves(
    data: BenchmarkData, group: str, scenario: str, metric: str
) -> tuple[np.ndarray, np.ndarray]:
    """``(frames [P], values [seeds, P])`` of ``group``'s finished cells on ``scenario``, aligned on
    the evaluation frames every one of them has (empty arrays when none has a curve).

        frames, values = group_curves(data, "sdamarl", "2v1", "tracking_accuracy")
    """
    curves = [r.curve for r in data.cells(group, scenario) if r.curve]
    if not curves:
        return np.zeros(0), np.zeros((0, 0))
    for c in curves:
        missing = [e for e in c if metric not in e]
        if missing:
            allowed = sorted(k for k in missing[0] if k not in ("frames", "wall_s"))
            raise ValueError(f"unknown metric {metric!r} in {group}/{scenario} curves; allowed: {allowed}")
    common = sorted(set.intersection(*({int(e["frames"]) for e in c} for c in curves)))
    by_frames = [{int(e["frames"]): float(e[metric]) for e in c} for c in curves]
    values = np.array([[m[f] for f in common] for m in by_frames], dtype=float).reshape(len(curves), -1)
    return np.array(common, dtype=float), values


def ms_per_frame(record: CellRecord, total_frames: int | None = None) -> float | None:
    """Wall time per frame (ms) of a cell: ``1000 · wall_s / frames`` at its last evaluation with a
    ``wall_s``, else the cell's process time ``record.wall_s`` over its last frames (or
    ``total_frames``); None when neither is known.

        ms_per_frame(record)  # curve [..., {"frames": 1000, "wall_s": 2.0}] -> 2.0
    """
    seconds = record.seconds_per_frame(total_frames)
    return None if seconds is None else 1000.0 * seconds


def threshold_lines(data: BenchmarkData, scenario: str, metric: str) -> list[tuple[float, str]]:
    """The claims' thresholds on ``metric`` curves, as (value in the metric's units, label): C4's
    accuracy threshold on tracking accuracy, C5's return threshold on the return; [] otherwise."""
    if metric == "tracking_accuracy" and (thr := c4_threshold(data, scenario)) is not None:
        return [(thr, f"C4 threshold ({C4_EXPERT_FRACTION:g} × expert)")]
    if metric == "episode_reward" and (thr := c5_threshold(data, scenario)) is not None:
        return [(thr, f"C5 threshold ({C5_RETURN_FRACTION:g} of random → expert)")]
    return []


def _draw_thresholds(ax: plt.Axes, lines: Sequence[tuple[float, str]], metric: str) -> None:
    for value, label in lines:
        ax.axhline(_metric_scale(metric) * value, color="0.45", ls=":", lw=1.2, label=label)


def convergence_figure(
    data: BenchmarkData,
    path: str | Path,
    study: str = "main",
    metric: str = "tracking_accuracy",
    scenarios: Sequence[str] | None = None,
    reps: int = 2000,
) -> Path:
    """Fig. 6: ``metric`` against frames, one panel per scenario, each group of ``study`` as its
    mean over seeds with a 95 % bootstrap CI band; the scripted expert and the random policy
    (``data.references``) as dashed lines, C4's threshold (main study, accuracy) dotted.

        convergence_figure(data, "figures/convergence.png", scenarios=["2v1", "4v2"])
    """
    groups = _study_groups(data, study)
    scenarios = _scenarios(data, study, groups, scenarios)
    ncols = min(2, len(scenarios))
    nrows = math.ceil(len(scenarios) / ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(6.2 * ncols, 4.0 * nrows), squeeze=False, layout="constrained"
    )
    scale, unit = _frames_unit(data, scenarios)
    counts = []
    for ax, scenario in zip(axes.flat, scenarios):
        counts += _draw_groups(ax, data, groups, scenario, metric, scale, reps)
        for key, label, colour in _REFERENCES:
            if (value := data.reference(scenario, key, metric)) is not None:
                ax.axhline(_metric_scale(metric) * value, color=colour, ls="--", lw=1.2, label=label)
        if study == "main" and metric == "tracking_accuracy":  # C4 is read here
            _draw_thresholds(ax, threshold_lines(data, scenario, metric), metric)
        _style(ax, _scenario_title(scenario), unit, metric)
    for ax in axes.flat[len(scenarios) :]:
        ax.set_visible(False)
    _legend(fig, axes.flat)
    fig.suptitle(f"Convergence: {_metric_name(metric)} ({study} study)")
    return _save(fig, path, _caption(data, scenarios, counts))


def diffusion_steps_figure(
    data: BenchmarkData,
    path: str | Path,
    study: str = "diffusion_steps",
    metrics: str | Sequence[str] = ("tracking_accuracy", "episode_reward"),
    scenarios: Sequence[str] | None = None,
    reps: int = 2000,
) -> Path:
    """Fig. 4: per scenario (a row), each of ``metrics`` against frames per diffusion step count T
    (a panel each, mean + 95 % bootstrap CI band: tracking accuracy, and the paper's "average
    return"), and the wall time per frame per T (mean ± SD over seeds, :func:`ms_per_frame`). T is
    ``GroupSpec.params["diffusion_steps"]`` (5 when absent).

        diffusion_steps_figure(data, "figures/diffusion_steps.png")
    """
    metrics = [metrics] if isinstance(metrics, str) else list(metrics)
    if not metrics:
        raise ValueError("metrics is empty; give at least one curve metric, e.g. 'tracking_accuracy'")
    groups = _study_groups(data, study)
    scenarios = _scenarios(data, study, groups, scenarios)
    steps = {g: int(data.groups[g].params.get("diffusion_steps", 5)) for g in groups}
    labels = {g: f"T = {steps[g]}" for g in groups}
    fig, axes = plt.subplots(
        len(scenarios),
        len(metrics) + 1,
        figsize=(5.5 * len(metrics) + 3.5, 3.8 * len(scenarios)),
        squeeze=False,
        width_ratios=(2,) * len(metrics) + (1,),
        layout="constrained",
    )
    scale, unit = _frames_unit(data, scenarios)
    counts = []
    for row, scenario in zip(axes, scenarios):
        for left, metric in zip(row[:-1], metrics):
            drawn = _draw_groups(left, data, groups, scenario, metric, scale, reps, labels)
            counts += drawn if metric == metrics[0] else []
            if metric == "episode_reward":  # C5 part b is read on the return
                _draw_thresholds(left, threshold_lines(data, scenario, metric), metric)
            _style(left, f"{scenario}: {_metric_name(metric)}", unit, metric)
        right = row[-1]
        for i, g in enumerate(groups):
            times = [ms_per_frame(r, data.frames(scenario)) for r in data.cells(g, scenario)]
            times = np.array([t for t in times if t is not None])
            if times.size:
                sd = times.std(ddof=1) if times.size > 1 else 0.0
                right.bar(i, times.mean(), yerr=sd, color=f"C{i}", capsize=4, alpha=0.8)
                right.annotate(f"n={times.size}", (i, 0), ha="center", va="bottom", fontsize=7)
        right.set_xticks(range(len(groups)), [labels[g] for g in groups])
        right.set_ylabel("wall time per frame (ms)")
        right.set_title(f"{scenario}: training cost (mean ± SD)", fontsize=10)
        right.grid(alpha=0.3, axis="y")
    _legend(fig, axes[:, 0])
    fig.suptitle(f"Number of diffusion time steps T ({study} study)")
    note = "cells run two at a time, so wall times carry contention noise"
    return _save(fig, path, _caption(data, scenarios, counts, note))


def ablation_figure(
    data: BenchmarkData,
    path: str | Path,
    study: str = "ablation",
    metric: str = "episode_reward",
    scenarios: Sequence[str] | None = None,
    reps: int = 2000,
) -> Path:
    """Fig. 5: per scenario (a column), the curves of the full model and each ablation (mean +
    95 % bootstrap CI band) and, below, each group's final score (mean of the last 3 evaluations
    per seed) as a bar: mean ± SD over seeds.

        ablation_figure(data, "figures/ablation.png", scenarios=["4v2", "8v3"])
    """
    groups = _study_groups(data, study)
    scenarios = _scenarios(data, study, groups, scenarios)
    fig, axes = plt.subplots(
        2,
        len(scenarios),
        figsize=(6.0 * len(scenarios), 7.2),
        squeeze=False,
        height_ratios=(3, 2),
        layout="constrained",
    )
    scale, unit = _frames_unit(data, scenarios)
    factor = _metric_scale(metric)
    counts = []
    for (top, bottom), scenario in zip(axes.T, scenarios):
        counts += _draw_groups(top, data, groups, scenario, metric, scale, reps)
        _style(top, f"{scenario}: ablation", unit, metric)
        for i, g in enumerate(groups):
            scores = factor * np.array(data.scores(g, scenario, metric), dtype=float)
            scores = scores[np.isfinite(scores)]
            if scores.size:
                sd = scores.std(ddof=1) if scores.size > 1 else 0.0
                bottom.bar(i, scores.mean(), yerr=sd, color=f"C{i}", capsize=4, alpha=0.8)
        bottom.set_xticks(range(len(groups)), [data.label(g) for g in groups], rotation=15, fontsize=8)
        bottom.set_ylabel(f"final {_axis_label(metric)}")
        bottom.set_title(f"{scenario}: final score (mean of last 3 evaluations, ± SD)", fontsize=9)
        bottom.grid(alpha=0.3, axis="y")
    _legend(fig, axes[0])
    fig.suptitle(f"Ablation: {_metric_name(metric)} ({study} study)")
    return _save(fig, path, _caption(data, scenarios, counts))


def phase_boundaries(
    rollout: TensorDictBase,
    world: int = 0,
    threshold: float = TRACKING_THRESHOLD,
    encircle_radius: float = ENCIRCLE_RADIUS,
) -> torch.Tensor:
    """Per AUV ``[agents, 2]`` (long): the decision at which it enters the encircle phase (its
    first normalised distance to its assigned target ``< encircle_radius``) and the track phase
    (first ``< threshold``, the capture of :mod:`sdamarl.evaluation`); ``T`` (the first episode's
    length) when it never does. Phases: approach = decisions ``[0, b0)``, encircle ``[b0, b1)``,
    track ``[b1, T)``; distances are the post-decision ``("next", ..., "normalized_distance")``.

        phase_boundaries(rollout, world=0)  # one AUV at distances 0.5, 0.2, 0.1, 0.05, 0.04
        # -> tensor([[1, 3]]): approach decision 0, encircle 1-2, track 3-4
    """
    _check_world(rollout, world)
    if not 0 < threshold < encircle_radius:
        raise ValueError(
            f"need 0 < threshold < encircle_radius, got threshold={threshold!r}, "
            f"encircle_radius={encircle_radius!r}"
        )
    dist = rollout[world]["next", "agents", "info", "normalized_distance"][..., 0]  # [T, N]
    n_t = _episode_length(rollout, world)
    dist = dist[:n_t]
    t_idx = torch.arange(n_t, device=dist.device).unsqueeze(-1)
    out = [torch.where(dist < r, t_idx, n_t).amin(0) for r in (encircle_radius, threshold)]
    return torch.stack(out, -1).long()


def tracking_world(
    rollout: TensorDictBase, threshold: float = TRACKING_THRESHOLD, encircle_radius: float = ENCIRCLE_RADIUS
) -> int | None:
    """The first world of ``rollout`` in which every AUV reaches the track phase (None if none):
    Fig. 7 shows an episode that gets through all three phases."""
    for world in range(rollout.batch_size[0]):
        n_t = _episode_length(rollout, world)
        if bool((phase_boundaries(rollout, world, threshold, encircle_radius)[:, 1] < n_t).all()):
            return world
    return None


def phases_figure(
    rollout: TensorDictBase,
    path: str | Path,
    world: int = 0,
    threshold: float = TRACKING_THRESHOLD,
    encircle_radius: float = ENCIRCLE_RADIUS,
    note: str = "",
    world_label: int | None = None,
) -> Path:
    """Fig. 7: one episode of ``world`` in three 3-D panels, one per phase (:func:`phase_boundaries`).

    A team phase ends when its last AUV leaves it (approach: the last AUV inside ``encircle_radius``;
    encircle: the last AUV captured; track: the episode's end). Each panel draws every path up to
    that end, thin, and each AUV's own segment of the phase bold; AUVs coloured by assigned target,
    targets dashed, obstacles as wireframe spheres. ``note`` (e.g. the run, seed and frames) is
    added to the caption; the title names ``world_label`` (default ``world``).

        phases_figure(load_run(folder).rollout(), "figures/phases_4v2.png", note="SDA-MARL seed 0")
    """
    bounds = phase_boundaries(rollout, world, threshold, encircle_radius).detach().cpu().numpy()  # [N, 2]
    n_t = _episode_length(rollout, world)
    auv, tgt, assigned, obstacles = episode_arrays(rollout[world], n_t)  # point t+1 after decision t
    starts = np.concatenate([np.zeros((len(bounds), 1), int), bounds], 1)  # phase p: [starts[p], ends[p])
    ends = np.concatenate([bounds, np.full((len(bounds), 1), n_t)], 1)
    team_end = [int(ends[:, p].max()) for p in range(3)]
    colours = plt.get_cmap("tab10")
    fig = plt.figure(figsize=(16, 5.8))
    for p, name in enumerate(PHASES):
        ax = fig.add_subplot(1, 3, p + 1, projection="3d")
        last = team_end[p]  # points 0..last
        first = 0 if p == 0 else int(starts[:, p].min())
        segments = np.stack([starts[:, p], ends[:, p]], 1)
        box = [tgt[first : last + 1].reshape(-1, 3)]
        box += draw_trajectories_3d(ax, auv, tgt, assigned, obstacles, last, segments)
        for k in sorted(set(assigned.tolist())):
            ax.plot([], [], color=colours(k), lw=2.2, label=f"AUVs of target {k}")
        whole = p == 0 or len(box) == 1  # the approach, or a phase no AUV reached: the whole view
        _zoom(ax, np.concatenate([auv[: last + 1].reshape(-1, 3), *box] if whole else box))
        ax.set_title(f"({'abc'[p]}) {name}\ndecisions 0–{last} of {n_t}", fontsize=10)
        if p == 0:
            ax.legend(loc="upper left", fontsize=7)
    n_agents, n_targets = auv.shape[1], tgt.shape[1]
    shown = world if world_label is None else world_label
    fig.suptitle(f"Availability: {n_agents} AUVs tracking {n_targets} target(s), world {shown}")
    caption = (
        f"approach while normalised distance to the assigned target ≥ {encircle_radius:g}, encircle until "
        f"< {threshold:g} (capture), track afterwards; bold: the AUV's own phase segment, "
        "o start, ^ panel end, dashed: targets, grey: obstacles"
    )
    fig.tight_layout(rect=(0, 0.02, 1, 0.94))
    return _save(fig, path, f"{note} · {caption}" if note else caption)


def episode_record(
    rollout: TensorDictBase, threshold: float = TRACKING_THRESHOLD, encircle_radius: float = ENCIRCLE_RADIUS
) -> dict[str, Any]:
    """The episode Fig. 7 draws from ``rollout`` (``[worlds, time]``), as plain JSON numbers: the
    first world where every AUV reaches the track phase (:func:`tracking_world`; else world 0, with
    ``"tracks": False``) up to the end of its first episode. Positions are rounded to 1 cm and
    normalised distances to 1e-5: a few tens of kilobytes. :func:`record_rollout` reads it back."""
    found = tracking_world(rollout, threshold, encircle_radius)
    world = 0 if found is None else found
    n_t = _episode_length(rollout, world)
    ro = rollout[world]
    auv, tgt, assigned, obstacles = episode_arrays(ro, n_t)
    dist = ro["next", "agents", "info", "normalized_distance"][:n_t, :, 0]
    return {
        "scenario": _scenario_of(rollout),
        "world": world,
        "tracks": found is not None,
        "auv": _rounded(auv, 2),
        "targets": _rounded(tgt, 2),
        "distance": _rounded(dist.detach().cpu().numpy(), 5),
        "assigned": [int(a) for a in assigned.tolist()],
        "obstacles": [[_rounded(c, 2), round(float(r), 2)] for c, r in obstacles],
    }


def _rounded(values: np.ndarray, decimals: int) -> list:
    """Nested lists of ``values`` rounded in double precision (short JSON numbers: 5.49, not the
    float32 5.489999771118164)."""
    return np.round(np.asarray(values, dtype=np.float64), decimals).tolist()


def record_rollout(record: Mapping[str, Any]) -> TensorDictBase:
    """The ``[1, T]`` rollout of an :func:`episode_record` (the keys :func:`phases_figure` reads)."""
    auv = torch.tensor(record["auv"], dtype=torch.float32)  # [T + 1, N, 3]: the start, then each decision
    targets = torch.tensor(record["targets"], dtype=torch.float32)
    dist = torch.tensor(record["distance"], dtype=torch.float32).unsqueeze(-1)  # [T, N, 1]
    n_t = dist.shape[0]
    done = torch.zeros(n_t, 1, dtype=torch.bool)
    done[-1] = True  # the record ends where its episode does
    assigned = torch.tensor(record["assigned"]).expand(n_t, -1)
    td = TensorDict(
        {
            "agents": {"info": {"position": auv[:-1], "assigned_target": assigned}},
            "targets": {"position": targets[:-1]},
            "next": {
                "agents": {"info": {"position": auv[1:], "normalized_distance": dist}},
                "targets": {"position": targets[1:]},
                "done": done,
            },
        },
        batch_size=[n_t],
    )
    if record["obstacles"]:
        centres = torch.tensor([c for c, _ in record["obstacles"]], dtype=torch.float32)
        radii = torch.tensor([r for _, r in record["obstacles"]], dtype=torch.float32)
        td["obstacles"] = TensorDict(
            {"position": centres.expand(n_t, -1, -1), "radius": radii.expand(n_t, -1)}, [n_t]
        )
    return td.unsqueeze(0)


def phases_episode(folder: str | Path, episodes: int = 8) -> dict[str, Any] | None:
    """The Fig. 7 episode of the run in ``folder``: its ``phases.json``, else an
    :func:`episode_record` of one evaluation episode in each of ``episodes`` worlds of its
    checkpointed policy (with the run's ``"frames"``), written there; None with neither."""
    folder = Path(folder)
    path = folder / PHASES_FILE
    if path.exists():
        return json.loads(path.read_text())
    if not (folder / "checkpoint.pt").exists():
        return None
    from sdamarl.runs import load_run

    run = load_run(folder, episodes=episodes)
    record = {**episode_record(run.rollout()), "frames": int(run.frames)}
    path.write_text(json.dumps(record, separators=(",", ":")) + "\n")
    return record


def make_all_figures(
    data: BenchmarkData,
    out_dir: str | Path,
    phases_rollout: TensorDictBase | Mapping[str, TensorDictBase] | None = None,
    reps: int = 2000,
    phases_note: str = "",
    phases_episodes: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Path]:
    """Write ``convergence.png``, ``diffusion_steps.png``, ``ablation.png`` (each skipped, with a
    printed note, when its study is absent or has no finished cell) and ``phases_<scenario>.png``
    for a rollout (or ``{scenario: rollout}``; the scenario of a bare rollout is read from its
    agent and target counts, ``4v2``) or ``phases_episodes`` (``{scenario: episode_record}``);
    ``phases_note``, e.g. the run, goes into its caption. Either way the figure is drawn from the
    episode's record (:func:`episode_record`). Returns ``{figure name: path}`` of those written.

        paths = make_all_figures(load_benchmark("runs/benchmark-quick"), "runs/benchmark-quick/figures")
    """
    out_dir = Path(out_dir)
    out: dict[str, Path] = {}
    plans = (
        ("convergence", "main", convergence_figure),
        ("diffusion_steps", "diffusion_steps", diffusion_steps_figure),
        ("ablation", "ablation", ablation_figure),
    )
    for name, study, draw in plans:
        if study not in data.studies:
            print(f"figures: skipped {name}.png: no {study!r} study in this benchmark")
        elif not _finished(data, data.studies[study]):
            print(f"figures: skipped {name}.png: no finished cell in the {study!r} study")
        else:
            out[name] = draw(data, out_dir / f"{name}.png", study=study, reps=reps)
    episodes = dict(phases_episodes or {})
    if phases_rollout is not None:
        if isinstance(phases_rollout, TensorDictBase):
            phases_rollout = {_scenario_of(phases_rollout): phases_rollout}
        episodes.update({scenario: episode_record(ro) for scenario, ro in phases_rollout.items()})
    for scenario, episode in episodes.items():
        world = episode["world"]
        how = f"world {world}: the first evaluation world where every AUV reaches the track phase"
        if not episode["tracks"]:
            how = f"world {world} (no evaluation world has every AUV in the track phase)"
        note = "; ".join(x for x in (phases_note, how) if x)
        out[f"phases_{scenario}"] = phases_figure(
            record_rollout(episode), out_dir / f"phases_{scenario}.png", note=note, world_label=world
        )
    return out


# ---------------------------------------------------------------------------------------------- helpers


def _study_groups(data: BenchmarkData, study: str) -> list[str]:
    if study not in data.studies:
        raise ValueError(f"unknown study {study!r}; allowed: {sorted(data.studies)}")
    groups = data.studies[study]
    if not _finished(data, groups):
        raise ValueError(f"study {study!r} has no finished cell to draw")
    return groups


def _finished(data: BenchmarkData, groups: Sequence[str]) -> bool:
    return any(r.done for r in data.records if r.group in groups)


def _scenarios(
    data: BenchmarkData, study: str, groups: list[str], scenarios: Sequence[str] | None
) -> list[str]:
    """``scenarios``, checked; by default the study's own scenarios with a finished cell (a group
    shared with another study, the main model, also has cells on that study's scenarios)."""
    known = list(dict.fromkeys([*data.scenarios, *(r.scenario for r in data.records)]))
    if scenarios is None:
        return [s for s in data.study_scenarios(study) if any(data.cells(g, s) for g in groups)]
    bad = [s for s in scenarios if s not in known]
    if bad or not scenarios:
        raise ValueError(f"bad scenarios {list(scenarios)!r}; allowed: a non-empty subset of {known}")
    return list(scenarios)


def _scenario_title(scenario: str) -> str:
    counts = re.fullmatch(r"(\d+)v(\d+)", scenario)
    if counts is None:
        return scenario
    return f"{scenario}: {counts[1]} AUVs tracking {counts[2]} target{'s' * (counts[2] != '1')}"


def _draw_groups(
    ax: plt.Axes,
    data: BenchmarkData,
    groups: list[str],
    scenario: str,
    metric: str,
    scale: float,
    reps: int,
    labels: Mapping[str, str] | None = None,
) -> list[int]:
    """Mean line + CI band per group; returns the seed count of each curve drawn."""
    counts = []
    for i, g in enumerate(groups):
        frames, values = group_curves(data, g, scenario, metric)
        if not frames.size:
            continue
        mean, low, high = (_metric_scale(metric) * v for v in mean_and_band(values, reps, seed=i))
        label = (labels or {}).get(g, data.label(g))
        ax.plot(frames / scale, mean, color=f"C{i}", lw=1.8, label=label)
        ax.fill_between(frames / scale, low, high, color=f"C{i}", alpha=0.18, lw=0)
        counts.append(values.shape[0])
    if not counts:
        ax.text(0.5, 0.5, "no finished cells", ha="center", va="center", transform=ax.transAxes)
    return counts


def _style(ax: plt.Axes, title: str, unit: str, metric: str) -> None:
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(f"frames ({unit})")
    ax.set_ylabel(_axis_label(metric))
    ax.grid(alpha=0.3)


def _legend(fig: plt.Figure, axes: Sequence[plt.Axes]) -> None:
    handles: dict[str, object] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    if handles:
        fig.legend(handles.values(), handles.keys(), loc="outside right center", fontsize=9)


def _caption(data: BenchmarkData, scenarios: Sequence[str], counts: list[int], note: str = "") -> str:
    low, high = min(counts, default=0), max(counts, default=0)
    n = f"{low}–{high}" if low != high else str(high)
    planned = max((len(data.scenario_seeds(sc)) for sc in scenarios), default=len(data.seeds))
    text = (
        f"budget {data.budget_text(scenarios)} · {n} finished seed(s) per curve "
        f"(of {planned}) · mean and 95 % percentile-bootstrap CI over seeds"
    )
    return f"{text} · {note}" if note else text


def _save(fig: plt.Figure, path: str | Path, caption: str) -> Path:
    """Save ``fig`` as a PNG without the matplotlib version in its metadata: the same figure is the
    same bytes on any machine with the same fonts (a report rebuilds byte for byte)."""
    fig.supxlabel(caption, fontsize=8, style="italic")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return path


def _frames_unit(data: BenchmarkData, scenarios: Sequence[str]) -> tuple[float, str]:
    most = max((data.frames(sc) for sc in scenarios), default=data.total_frames)
    return (1e6, "millions") if most >= 2_000_000 else (1e3, "thousands")


def _metric_scale(metric: str) -> float:
    return 100.0 if metric in PERCENT_METRICS else 1.0


def _metric_name(metric: str) -> str:
    return _METRIC_NAMES.get(metric, metric.replace("_", " "))


def _axis_label(metric: str) -> str:
    return f"{_metric_name(metric)} (%)" if metric in PERCENT_METRICS else _metric_name(metric)


def _check_world(rollout: TensorDictBase, world: int) -> None:
    if rollout.batch_dims != 2:
        raise ValueError(f"rollout must have batch [worlds, time], got {list(rollout.batch_size)}")
    if not isinstance(world, int) or not 0 <= world < rollout.batch_size[0]:
        raise ValueError(f"world must be an int in [0, {rollout.batch_size[0]}), got {world!r}")


def _episode_length(rollout: TensorDictBase, world: int) -> int:
    """Decisions in the first episode of ``world`` (up to and including its first done)."""
    n_t = rollout.batch_size[1]
    done = rollout[world].get(("next", "done"), None)
    if done is None:
        return n_t
    hits = done.reshape(n_t, -1).any(-1).nonzero()
    return int(hits[0, 0]) + 1 if len(hits) else n_t


def _zoom(ax: plt.Axes, points: np.ndarray, margin: float = 0.1, min_span: float = 40.0) -> None:
    """Axis limits around ``points [P, 3]``: x and y on one scale (equal spans), z its own."""
    low, high = points.min(0), points.max(0)
    centre, half = (low + high) / 2, np.maximum((high - low) / 2, min_span / 2) * (1 + margin)
    half[:2] = half[:2].max()
    ax.set(xlim=(centre[0] - half[0], centre[0] + half[0]), ylim=(centre[1] - half[1], centre[1] + half[1]))
    ax.set_zlim(centre[2] - half[2], centre[2] + half[2])


def _scenario_of(rollout: TensorDictBase) -> str:
    n_agents = rollout["agents", "info", "position"].shape[-2]
    n_targets = rollout["targets", "position"].shape[-2]
    return f"{n_agents}v{n_targets}"
