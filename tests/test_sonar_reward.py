"""Sonar equation (eq1) and reward terms (eq_pos, eq_col, eq_land, eq_total) by hand."""

import math

import pytest
import torch

from envs import AUVTrackingEnv, SonarModel
from envs.config import RewardParams, SonarParams
from envs.reward import collision_reward, land_reward, position_reward, total_reward
from envs.sonar import ambient_noise_db, thorp_absorption_db_per_km


def test_thorp_absorption_reference_values():
    # f = 20 kHz: 0.11*400/401 + 44*400/4500 + 2.75e-4*400 + 0.003 = 4.1338 dB/kyd = 4.5208 dB/km
    assert thorp_absorption_db_per_km(20.0) == pytest.approx(4.1338 / 0.9144, rel=1e-4)
    assert thorp_absorption_db_per_km(10.0) == pytest.approx(1.3, abs=0.1)
    assert thorp_absorption_db_per_km(30.0) == pytest.approx(9.0, abs=0.5)


def test_noise_level_wenz_fit():
    f, lf = 20.0, math.log10(20.0)
    parts = [
        17 - 30 * lf,
        40 + 26 * lf - 60 * math.log10(20.03),
        50 + 7.5 * math.sqrt(5) + 20 * lf - 40 * math.log10(20.4),
        -15 + 20 * lf,
    ]
    spectral = 10 * math.log10(sum(10 ** (p / 10) for p in parts))
    assert 40 <= spectral <= 46  # dB/Hz at 20 kHz, 5 m/s wind
    assert ambient_noise_db(f, 0.5, 5.0, 1000.0) == pytest.approx(spectral + 30.0)


def test_excess_margin_by_hand():
    params = SonarParams(fluctuation_db=0.0)
    sonar = SonarModel(params)
    r = 2000.0
    tl = 20 * math.log10(r) + thorp_absorption_db_per_km(20.0) * r / 1000
    nl = ambient_noise_db(20.0, 0.5, 5.0, 1000.0)
    em = 210 - 2 * tl + (-15) - (nl - 15) - 10  # eq1
    assert sonar.excess_margin(torch.tensor([r])).item() == pytest.approx(em, abs=1e-3)
    assert em < -15  # 2 km: not detected
    assert sonar.excess_margin(torch.tensor([300.0])).item() > 10  # a few hundred metres: detected
    rng = sonar.detection_range()
    assert 800 < rng < 1300
    assert abs(sonar.excess_margin(torch.tensor([rng])).item()) < 1e-3


def test_detection_is_a_real_constraint_at_the_start():
    env = AUVTrackingEnv(scenario="8v3", num_envs=32, seed=1)
    td = env.reset()
    det = td["agents", "info", "detected"]
    assigned = td["agents", "info", "assigned_target"]
    det_assigned = det.gather(-1, assigned.unsqueeze(-1))
    assert det_assigned.float().mean() < 0.05
    obs = td["agents", "observation"]
    # undetected: the belief comes from the coordinator, flagged (sonar flag 0) with a position error
    assert (obs[..., 15] == 0).float().mean() > 0.95
    err = (td["agents", "info", "target_rel_position"] - (_assigned_pos(td) - _pos(td))).norm(dim=-1)
    assert 1.0 < err.mean() < 200.0
    # non-assigned target slots are masked (all zeros) when not detected
    undetected = ~det.gather(-1, _others(td))
    assert undetected.any()
    rel = obs[..., 18:24].reshape(32, 8, 2, 3)  # other targets' relative positions
    assert (rel[undetected] == 0).all()


def _pos(td):
    return td["agents", "info", "position"]


def _assigned_pos(td):
    idx = td["agents", "info", "assigned_target"].unsqueeze(-1).expand(-1, -1, 3)
    return td["targets", "position"].gather(1, idx)


def _others(td):
    assigned = td["agents", "info", "assigned_target"]
    t = td["targets", "position"].shape[1]
    ar = torch.arange(t).expand(*assigned.shape, t)
    keep = ar != assigned.unsqueeze(-1)
    return ar[keep].reshape(*assigned.shape, t - 1)


def test_detected_target_is_seen_exactly():
    env = AUVTrackingEnv(scenario="2v1", num_envs=2, seed=0, sonar={"fluctuation_db": 0.0})
    env.reset()
    st = env._state
    st["pos"][:, 0] = st["tgt_pos"][:, 0] + torch.tensor([200.0, 0.0, 0.0])
    td = env._observe(False)
    assert td["agents", "info", "detected"][:, 0, 0].all()
    rel = td["agents", "info", "target_rel_position"][:, 0]
    assert torch.allclose(rel, torch.tensor([-200.0, 0.0, 0.0]).expand(2, 3), atol=1e-3)
    assert (td["agents", "observation"][:, 0, 15] == 1).all()


@pytest.mark.parametrize(
    ("d", "expected"),
    [(0.0, -(2 + 1) * 80.0), (40.0, 2 * 40 - 3 * 80.0), (80.0, -80.0), (200.0, -200.0)],
)
def test_position_reward(d, expected):
    assert position_reward(torch.tensor(d), 80.0, 2.0).item() == pytest.approx(expected)


@pytest.mark.parametrize(("d", "expected"), [(10.0, -70.0), (79.0, -1.0), (80.0, -80.0), (500.0, -500.0)])
def test_collision_reward_as_printed(d, expected):
    assert collision_reward(torch.tensor(d), 80.0).item() == pytest.approx(expected)


def test_land_reward():
    d = torch.tensor([10.0, 79.9, 80.0, 1000.0])
    assert land_reward(d, 80.0, 1.0).tolist() == [-1.0, -1.0, 0.0, 0.0]


def test_total_reward_weights_and_normalisation():
    p = RewardParams(alpha=1.0, beta=0.1, gamma=2.0)
    d_t, d_a, d_l = torch.tensor([400.0]), torch.tensor([50.0]), torch.tensor([30.0])
    r, terms = total_reward(d_t, d_a, d_l, p, 2000.0)
    expected = -400 / 2000 + 0.1 * (50 - 80) / 2000 + 2.0 * -1.0
    assert r.item() == pytest.approx(expected)
    assert terms["r_pos"].item() == pytest.approx(-0.2)
    # a lone AUV has no neighbour term, a world without obstacles no land term
    r1, t1 = total_reward(d_t, torch.tensor([math.inf]), torch.tensor([math.inf]), p, 2000.0)
    assert t1["r_col"].item() == 0 and t1["r_land"].item() == 0
    assert r1.item() == pytest.approx(-0.2)


def test_env_reward_is_eq_total_of_info_terms():
    env = AUVTrackingEnv(scenario="4v2", num_envs=4, seed=0)
    ro = env.rollout(3)
    info = ro["next", "agents", "info"]
    p = env.cfg.reward
    expected = p.alpha * info["r_pos"] + p.beta * info["r_col"] + p.gamma * info["r_land"]
    assert torch.allclose(ro["next", "agents", "reward"], expected)
    d = info["distance_to_target"]
    assert torch.allclose(info["r_pos"], position_reward(d / 2000, 80 / 2000, 2.0))
    assert ro["next", "agents", "reward"].abs().max() < 5  # O(1) per step
