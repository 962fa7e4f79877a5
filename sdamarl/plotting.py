"""Figures: 3-D trajectories of one world of a rollout (the one drawing of them:
:func:`draw_trajectories_3d`, also behind Fig. 7's panels in ``sdamarl.benchmark.figures``) and
evaluation curves."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tensordict import TensorDictBase


def episode_arrays(
    ro: TensorDictBase, n_t: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[np.ndarray, float]]]:
    """One world's episode (a rollout indexed at the world, ``[time]``) as arrays: AUV and target
    positions ``[T + 1, N | K, 3]`` (the start, then after each of the first ``n_t`` decisions),
    the assigned target of each AUV ``[N]`` and the obstacles ``[(centre, radius), ...]``."""
    n_t = ro.shape[0] if n_t is None else n_t

    def with_start(key: tuple[str, ...]) -> np.ndarray:
        start = ro[key][0].detach().cpu().numpy()
        return np.concatenate([start[None], ro[("next", *key)][:n_t].detach().cpu().numpy()], 0)

    assigned = ro["agents", "info", "assigned_target"][0].detach().cpu().numpy().reshape(-1).astype(int)
    obstacles = []
    if ("obstacles", "position") in ro.keys(include_nested=True):
        centres = ro[0]["obstacles", "position"].detach().cpu().numpy().reshape(-1, 3)
        radii = ro[0]["obstacles", "radius"].detach().cpu().numpy().reshape(-1)
        obstacles = list(zip(centres, radii.tolist()))
    return (
        with_start(("agents", "info", "position")),
        with_start(("targets", "position")),
        assigned,
        obstacles,
    )


def wire_sphere(ax: plt.Axes, centre: np.ndarray, radius: float) -> None:
    u, v = np.mgrid[0 : 2 * np.pi : 12j, 0 : np.pi : 7j]
    x, y, z = (np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v))
    sphere = (c + radius * w for c, w in zip(centre, (x, y, z)))
    ax.plot_wireframe(*sphere, color="grey", lw=0.4, axlim_clip=True)


def draw_trajectories_3d(
    ax: plt.Axes,
    auv: np.ndarray,
    tgt: np.ndarray,
    assigned: np.ndarray,
    obstacles: list[tuple[np.ndarray, float]],
    last: int | None = None,
    segments: np.ndarray | None = None,
) -> list[np.ndarray]:
    """The one drawing of 3-D trajectories (``plot_trajectories_3d``, Fig. 7's panels): points
    ``0..last`` of every path; targets dashed with a star at ``last``, AUVs coloured by assigned
    target (o start, ^ at ``last``), obstacles as wireframe spheres. With ``segments [N, 2]``
    (``[lo, hi)`` per AUV) the paths are thin and each AUV's segment bold. Returns the points drawn
    bold (the targets' and the segments'), for zooming."""
    last = auv.shape[0] - 1 if last is None else last
    colours = plt.get_cmap("tab10")
    bold = []
    for k in range(tgt.shape[1]):
        ax.plot(*tgt[: last + 1, k].T, "--", color=colours(k), lw=1.8, label=f"target {k}", axlim_clip=True)
        ax.scatter(*tgt[last, k], color=colours(k), marker="*", s=110, axlim_clip=True)
    for i in range(auv.shape[1]):
        c = colours(int(assigned[i]))
        if segments is None:
            ax.plot(*auv[: last + 1, i].T, color=c, lw=1, axlim_clip=True)
        else:
            ax.plot(*auv[: last + 1, i].T, color=c, lw=0.7, alpha=0.35, axlim_clip=True)
            lo, hi = int(segments[i, 0]), min(int(segments[i, 1]), last)
            if hi > lo:
                ax.plot(*auv[lo : hi + 1, i].T, color=c, lw=2.2, axlim_clip=True)
                bold.append(auv[lo : hi + 1, i])
        ax.scatter(*auv[0, i], color=c, marker="o", s=14, axlim_clip=True)
        ax.scatter(*auv[last, i], color=c, marker="^", s=30, axlim_clip=True)
    for centre, radius in obstacles:
        wire_sphere(ax, centre, radius)
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    return bold


def plot_trajectories_3d(
    rollout: TensorDictBase,
    path: str | Path,
    world: int = 0,
    title: str = "",
    obstacles: list[tuple[np.ndarray, float]] | None = None,
) -> Path:
    """Save AUV (solid, coloured by assigned target) and target (dashed) paths of ``world``
    (:func:`draw_trajectories_3d`); the obstacles are the rollout's own unless given."""
    auv, tgt, assigned, own = episode_arrays(rollout[world])
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    draw_trajectories_3d(ax, auv, tgt, assigned, own if obstacles is None else obstacles)
    ax.set_title(title or "AUV trajectories (o start, ^ end; dashed: targets)")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_curves(
    groups: dict[str, list[list[dict]]],
    path: str | Path,
    key: str = "tracking_accuracy",
    title: str = "",
    reference: dict[str, float] | None = None,
) -> Path:
    """Evaluation curves (``curve.json`` of each run) per group: every seed thin, the mean across
    seeds bold with a ±1 SD band (seeds evaluated at the same frames). ``reference`` draws
    horizontal lines (e.g. the scripted expert)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for i, (label, curves) in enumerate(groups.items()):
        colour = f"C{i}"
        n = min(len(c) for c in curves)
        frames = np.array([e["frames"] for e in curves[0][:n]]) / 1000
        values = np.array([[e[key] for e in c[:n]] for c in curves])
        for v in values:
            ax.plot(frames, v, color=colour, alpha=0.3, lw=0.8)
        mean, sd = values.mean(0), values.std(0)
        ax.plot(frames, mean, color=colour, lw=2, label=f"{label} (n={len(curves)})")
        ax.fill_between(frames, mean - sd, mean + sd, color=colour, alpha=0.15)
    for j, (label, value) in enumerate((reference or {}).items()):
        ax.axhline(value, color="k", ls="--" if j == 0 else ":", lw=1, label=label)
    ax.set_xlabel("frames (thousands)")
    ax.set_ylabel(key.replace("_", " "))
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
