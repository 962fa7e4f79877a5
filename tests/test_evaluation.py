"""Tracking metrics against hand-made rollouts, and the expert-vs-random calibration."""

import math

import pytest
import torch
from tensordict import TensorDict

from envs import AUVTrackingEnv, PursuitExpert
from sdamarl.evaluation import METRIC_KEYS, tracking_metrics


def _hand_rollout():
    # one world, one agent, four steps moving +10 m along x each step
    b, t, n = 1, 4, 1
    before = torch.tensor([[0.0, 0, 0], [10.0, 0, 0], [20.0, 0, 0], [30.0, 0, 0]]).view(b, t, n, 3)
    after = before + torch.tensor([10.0, 0, 0])
    norm_d = torch.tensor([0.5, 0.1, 0.05, 0.02]).view(b, t, n, 1)
    vel = torch.tensor([[1.0, 0, 0], [1.0, 0, 0], [0.0, 0, 0], [0.5, 0, 0]]).view(b, t, n, 3)
    tgt_vel = torch.zeros(b, t, n, 3)
    info = {
        "normalized_distance": norm_d,
        "distance_to_target": norm_d * 2000,
        "position": after,
        "velocity": vel,
        "target_velocity": tgt_vel,
        "r_land": torch.tensor([0.0, -1.0, 0.0, 0.0]).view(b, t, n, 1),
    }
    return TensorDict(
        {
            "agents": {"info": {"position": before}},
            "next": {
                "agents": {"info": info, "reward": torch.full((b, t, n, 1), -0.5)},
                "done": torch.zeros(b, t, 1, dtype=torch.bool),
            },
        },
        batch_size=(b, t),
    )


def test_metrics_by_hand():
    m = tracking_metrics(_hand_rollout())
    assert set(m) == set(METRIC_KEYS)
    assert m["tracking_accuracy"] == pytest.approx(0.5)  # 0.05 and 0.02 are below 0.08
    assert m["mean_distance"] == pytest.approx(2000 * (0.5 + 0.1 + 0.05 + 0.02) / 4)
    assert m["final_distance"] == pytest.approx(40.0)
    assert m["velocity_difference_mean"] == pytest.approx(2.5 / 4)
    assert m["velocity_difference_std"] == pytest.approx(math.sqrt((0.375**2 * 2 + 0.625**2 + 0.125**2) / 4))
    assert m["path_length"] == pytest.approx(40.0)
    assert m["relative_path_length"] == pytest.approx(1.0)  # 30 m travelled, 30 m straight line
    assert m["capture_rate"] == 1.0
    assert m["episode_reward"] == pytest.approx(-2.0)
    assert m["obstacle_violation_rate"] == pytest.approx(0.25)
    assert tracking_metrics(_hand_rollout(), threshold=0.2)["tracking_accuracy"] == pytest.approx(0.75)


def test_steps_after_the_first_done_do_not_count_for_paths():
    ro = _hand_rollout()
    ro["next", "done"][0, 1] = True  # episode ends after step 1
    m = tracking_metrics(ro)
    assert m["path_length"] == pytest.approx(20.0)
    assert m["capture_rate"] == 0.0 and math.isnan(m["relative_path_length"])


def test_bad_threshold():
    with pytest.raises(ValueError, match="threshold must be a positive number"):
        tracking_metrics(_hand_rollout(), threshold=0)


@pytest.mark.parametrize(("scenario", "floor"), [("2v1", 0.70), ("8v3", 0.60)])
def test_expert_tracks_and_random_does_not(scenario, floor):
    env = AUVTrackingEnv(scenario=scenario, num_envs=8, seed=0)
    expert = tracking_metrics(env.rollout(400, PursuitExpert(env), break_when_any_done=False))
    assert expert["tracking_accuracy"] >= floor
    assert expert["capture_rate"] == 1.0
    assert expert["relative_path_length"] < 1.2
    env.set_seed(0)
    random = tracking_metrics(env.rollout(400, break_when_any_done=False))
    assert random["tracking_accuracy"] < 0.05
