"""Figures: 3-D trajectories of one world of a rollout (Fig. 7-style availability views)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tensordict import TensorDictBase


def plot_trajectories_3d(
    rollout: TensorDictBase,
    path: str | Path,
    world: int = 0,
    title: str = "",
    obstacles: tuple[np.ndarray, np.ndarray] | None = None,
) -> Path:
    """Save AUV (solid, coloured by assigned target) and target (dashed) paths of ``world``.

    ``obstacles = (centres [M, 3], radii [M])`` draws the obstacles as wireframe spheres.
    """
    ro = rollout[world]
    auv = ro["next", "agents", "info", "position"].cpu().numpy()  # [T, N, 3]
    start = ro["agents", "info", "position"][0].cpu().numpy()
    auv = np.concatenate([start[None], auv], 0)
    tgt = ro["next", "targets", "position"].cpu().numpy()  # [T, K, 3]
    tgt = np.concatenate([ro["targets", "position"][0].cpu().numpy()[None], tgt], 0)
    assigned = ro["agents", "info", "assigned_target"][0].cpu().numpy()
    colours = plt.get_cmap("tab10")
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for k in range(tgt.shape[1]):
        ax.plot(*tgt[:, k].T, "--", color=colours(k), lw=2, label=f"target {k}")
        ax.scatter(*tgt[-1, k], color=colours(k), marker="*", s=120)
    for i in range(auv.shape[1]):
        c = colours(int(assigned[i]))
        ax.plot(*auv[:, i].T, color=c, lw=1)
        ax.scatter(*auv[0, i], color=c, marker="o", s=15)
        ax.scatter(*auv[-1, i], color=c, marker="^", s=30)
    if obstacles is not None:
        u, v = np.mgrid[0 : 2 * np.pi : 12j, 0 : np.pi : 7j]
        for centre, r in zip(*obstacles):
            ax.plot_wireframe(
                centre[0] + r * np.cos(u) * np.sin(v),
                centre[1] + r * np.sin(u) * np.sin(v),
                centre[2] + r * np.cos(v),
                color="grey",
                lw=0.4,
            )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(title or "AUV trajectories (o start, ^ end; dashed: targets)")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
