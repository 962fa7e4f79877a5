"""sdamarl.plotting: the one drawing of 3-D trajectories (also behind Fig. 7's panels)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import torch

from envs import AUVTrackingEnv, PursuitExpert
from sdamarl.plotting import draw_trajectories_3d, episode_arrays, plot_trajectories_3d


def _rollout(steps: int = 6):
    env = AUVTrackingEnv(scenario="2v1", num_envs=2, seed=0, max_steps=steps, compile_physics=False)
    with torch.no_grad():
        return env.rollout(steps, PursuitExpert(env), break_when_any_done=False)


def test_episode_arrays_are_the_start_then_each_decision():
    ro = _rollout()
    auv, tgt, assigned, obstacles = episode_arrays(ro[1], 4)
    assert auv.shape == (5, 2, 3) and tgt.shape == (5, 1, 3)
    np.testing.assert_array_equal(auv[0], ro[1]["agents", "info", "position"][0].numpy())
    np.testing.assert_array_equal(auv[4], ro[1]["next", "agents", "info", "position"][3].numpy())
    assert assigned.tolist() == [0, 0] and all(r > 0 for _, r in obstacles)


def test_draw_marks_the_bold_segments_and_plot_writes_a_png(tmp_path):
    ro = _rollout()
    auv, tgt, assigned, obstacles = episode_arrays(ro[0])
    ax = plt.figure().add_subplot(projection="3d")
    bold = draw_trajectories_3d(
        ax, auv, tgt, assigned, obstacles, last=4, segments=np.array([[1, 3], [2, 2]])
    )
    assert len(bold) == 1 and np.array_equal(bold[0], auv[1:4, 0])  # AUV 1's empty segment is not drawn
    assert len(ax.lines) == tgt.shape[1] + 2 + 1  # targets, two thin paths, one bold segment
    plt.close("all")
    path = plot_trajectories_3d(ro, tmp_path / "t.png", world=1)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
