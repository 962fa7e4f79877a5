"""Algorithm 1 labels (eq30–eq34b) and the Algorithm 2 harvest rule."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from sdamarl.labels import (
    QualityLabeller,
    harvest_mask,
    harvest_threshold,
    labels_from_tensordict,
    quality_labels,
)

THETA = math.radians(30)


def _one(p_prev, p_curr, t_prev, t_curr=None, eps_min=1.0, theta=THETA) -> bool:
    """Label of a single agent from plain 3-vectors."""
    t_curr = t_prev if t_curr is None else t_curr
    args = [torch.tensor([v], dtype=torch.float64) for v in (p_prev, p_curr, t_prev, t_curr)]
    out = quality_labels(*args, eps_min=eps_min, theta_threshold=theta)
    assert out.shape == (1,) and out.dtype == torch.bool
    return bool(out[0])


def _heading(deg: float, length: float) -> list[float]:
    a = math.radians(deg)
    return [length * math.cos(a), length * math.sin(a), 0.0]


TARGET = [100.0, 0.0, 0.0]
ORIGIN = [0.0, 0.0, 0.0]


def test_good_move_is_valid():
    assert _one(ORIGIN, [5.0, 0.0, 0.0], TARGET)


def test_too_small_move_is_invalid():
    assert not _one(ORIGIN, [0.5, 0.0, 0.0], TARGET, eps_min=1.0)  # eq31
    assert _one(ORIGIN, [1.5, 0.0, 0.0], TARGET, eps_min=1.0)


def test_move_exactly_eps_min_is_invalid():
    assert not _one(ORIGIN, [1.0, 0.0, 0.0], TARGET, eps_min=1.0)  # eq31 is strict


@pytest.mark.parametrize(
    ("deg", "expected"),
    [(10.0, True), (25.0, True), (35.0, False), (60.0, False), (-10.0, True), (-60.0, False)],
)
def test_angle_tolerance(deg, expected):
    assert _one(ORIGIN, _heading(deg, 5.0), TARGET, theta=THETA) is expected  # eq32, eq34a


def test_angle_in_3d():
    # 20 degrees off in the vertical plane: valid at 30 degrees, invalid at 15 degrees
    a = math.radians(20)
    step = [5 * math.cos(a), 0.0, 5 * math.sin(a)]
    assert _one(ORIGIN, step, TARGET, theta=math.radians(30))
    assert not _one(ORIGIN, step, TARGET, theta=math.radians(15))


def test_moving_away_is_invalid():
    assert not _one(ORIGIN, [-5.0, 0.0, 0.0], TARGET)


def test_moving_target_uses_target_at_each_time():
    # the agent heads straight at the target (aligned, 2 m) but the target escapes by 3 m:
    # distance 100 -> 101, so converge = 0 with the target taken at each time (eq33)
    assert not _one(ORIGIN, [2.0, 0.0, 0.0], TARGET, [103.0, 0.0, 0.0])
    # judged against a frozen target the same step would look good: the choice matters
    assert _one(ORIGIN, [2.0, 0.0, 0.0], TARGET, TARGET)
    # target coming towards the agent: converging
    assert _one(ORIGIN, [2.0, 0.0, 0.0], TARGET, [97.0, 0.0, 0.0])


def test_direction_uses_target_before_the_step():
    # the target jumped sideways during the step; the agent aimed where it was (eq30)
    assert _one(ORIGIN, [5.0, 0.0, 0.0], [50.0, 0.0, 0.0], [50.0, 20.0, 0.0])


def test_zero_vectors_give_no_nan_and_label_zero():
    p = torch.zeros(2, 3)
    target = torch.tensor([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    out = quality_labels(p, p.clone(), target, target, eps_min=1e-3, theta_threshold=THETA)
    assert out.tolist() == [False, False]
    # agent starts on its target and moves off: no direction to align with
    out = quality_labels(
        torch.zeros(1, 3),
        torch.tensor([[2.0, 0, 0]]),
        torch.zeros(1, 3),
        torch.zeros(1, 3),
        eps_min=1.0,
        theta_threshold=THETA,
    )
    assert out.tolist() == [False]


def _reference(p_prev, p_curr, t_prev, t_curr, eps_min, theta, drift=None):
    """Plain-Python Algorithm 1, one agent at a time (``drift``: water's displacement, m)."""
    out = torch.zeros(p_prev.shape[:-1], dtype=torch.bool)
    for idx in torch.cartesian_prod(*[torch.arange(s) for s in p_prev.shape[:-1]]):
        i = tuple(idx.tolist())
        dp = p_curr[i] - p_prev[i] - (0 if drift is None else drift[i])
        if dp.norm() < eps_min:
            continue
        dt = t_prev[i] - p_prev[i]
        cos = float(dp @ dt) / float(dp.norm() * dt.norm())
        converge = (p_curr[i] - t_curr[i]).norm() < (p_prev[i] - t_prev[i]).norm()
        out[i] = bool(cos > math.cos(theta) and converge)
    return out


@pytest.mark.parametrize("with_current", [False, True])
def test_batched_shapes_match_reference(with_current):
    gen = torch.Generator().manual_seed(0)
    w, t, n = 3, 5, 4
    p_prev = torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64) * 10
    target = torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64) * 10
    direction = target - p_prev + torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64) * 4
    scale = torch.rand(w, t, n, 1, generator=gen, dtype=torch.float64) * 0.6
    p_curr = p_prev + direction * scale
    t_curr = target + torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64)
    kw, drift = {}, None
    if with_current:  # 0.3 m/s currents over a 4 s step: drifts of about 1 m per axis
        current = torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64) * 0.3
        kw, drift = {"current": current, "decision_period": 4.0}, current * 4.0
    out = quality_labels(p_prev, p_curr, target, t_curr, eps_min=1.0, theta_threshold=THETA, **kw)
    assert out.shape == (w, t, n) and out.dtype == torch.bool
    ref = _reference(p_prev, p_curr, target, t_curr, 1.0, THETA, drift)
    assert torch.equal(out, ref)
    if with_current:  # the drift changes some labels
        assert not torch.equal(out, _reference(p_prev, p_curr, target, t_curr, 1.0, THETA))
    assert 0 < int(out.sum()) < out.numel()  # the case mix exercises both labels


@pytest.mark.parametrize("theta", [0.0, math.pi / 2, -0.1, 30.0, float("nan")])
def test_bad_theta_raises(theta):
    with pytest.raises(ValueError, match="theta_threshold"):
        quality_labels(
            torch.zeros(1, 3),
            torch.ones(1, 3),
            torch.ones(1, 3),
            torch.ones(1, 3),
            eps_min=0.1,
            theta_threshold=theta,
        )


@pytest.mark.parametrize("eps_min", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_eps_min_raises(eps_min):
    with pytest.raises(ValueError, match="eps_min"):
        quality_labels(
            torch.zeros(1, 3),
            torch.ones(1, 3),
            torch.ones(1, 3),
            torch.ones(1, 3),
            eps_min=eps_min,
            theta_threshold=THETA,
        )


def test_mismatched_shapes_raise():
    with pytest.raises(ValueError, match="broadcast"):
        quality_labels(
            torch.zeros(2, 3),
            torch.zeros(3, 3),
            torch.zeros(2, 3),
            torch.zeros(2, 3),
            eps_min=0.1,
            theta_threshold=THETA,
        )


# ---------------------------------------------------------------- harvest rule (Alg. 2)
@pytest.mark.parametrize(("n", "k"), [(1, 1), (2, 1), (3, 1), (5, 1), (6, 2), (8, 2), (9, 3)])
def test_harvest_threshold(n, k):
    assert harvest_threshold(n) == k


@pytest.mark.parametrize("n", [2, 3, 6, 8])
def test_harvest_mask_floor_and_min_one(n):
    k = max(1, n // 3)
    rows = torch.zeros(n + 1, n, dtype=torch.bool)
    for v in range(n + 1):  # row v has v valid agents
        rows[v, :v] = True
    mask = harvest_mask(rows)
    assert mask.tolist() == [v >= k for v in range(n + 1)]
    assert not mask[0]  # no valid agent is never harvested, also for N < 3


def test_harvest_mask_batched_and_ratio():
    labels = torch.zeros(2, 3, 6, dtype=torch.bool)
    labels[0, 0, :2] = True
    labels[1, 2, :3] = True
    assert harvest_mask(labels).shape == (2, 3)
    assert harvest_mask(labels).sum() == 2
    assert harvest_mask(labels, min_ratio=0.5).sum() == 1  # needs 3 of 6
    assert harvest_mask(labels, min_ratio=0.0).sum() == 2  # still at least one agent


@pytest.mark.parametrize("ratio", [-0.1, 1.5])
def test_bad_ratio_raises(ratio):
    with pytest.raises(ValueError, match="min_ratio"):
        harvest_mask(torch.ones(2, 3, dtype=torch.bool), min_ratio=ratio)


# ---------------------------------------------------------------- from a TensorDict
def _td(p_prev, p_curr, targets, next_targets, assigned, current=None):
    b, n = assigned.shape
    current = torch.zeros(b, n, 3) if current is None else current
    info = {"position": p_prev, "assigned_target": assigned, "current": current}
    return TensorDict(
        {
            "agents": TensorDict({"info": info}, [b, n]),
            "targets": TensorDict({"position": targets}, [b, targets.shape[1]]),
            "next": {
                "agents": TensorDict({"info": {"position": p_curr}}, [b, n]),
                "targets": TensorDict({"position": next_targets}, [b, next_targets.shape[1]]),
            },
        },
        [b],
    )


def _two_target_td():
    # target 0 on +x, target 1 on +y, both static; both agents step +x
    targets = torch.tensor([[[100.0, 0, 0], [0, 100.0, 0]]])
    p_prev = torch.zeros(1, 2, 3)
    p_curr = torch.tensor([[[5.0, 0, 0], [5.0, 0, 0]]])
    assigned = torch.tensor([[0, 1]])
    return _td(p_prev, p_curr, targets, targets.clone(), assigned)


def test_labels_from_tensordict_gathers_assigned_target():
    td = _two_target_td()
    out = labels_from_tensordict(td, eps_min=1.0, theta_threshold=THETA)
    assert out.tolist() == [[True, False]]  # agent 1 was aimed at +y
    td["agents", "info", "assigned_target"] = torch.tensor([[1, 0]])
    out = labels_from_tensordict(td, eps_min=1.0, theta_threshold=THETA)
    assert out.tolist() == [[False, True]]


def test_labels_from_tensordict_next_targets_used():
    td = _two_target_td()
    td["next", "targets", "position"] = torch.tensor([[[110.0, 0, 0], [0, 100.0, 0]]])
    out = labels_from_tensordict(td, eps_min=1.0, theta_threshold=THETA)
    assert out.tolist() == [[False, False]]  # target 0 escaped by 10 m


@pytest.mark.parametrize("drift_correction", [False, True])
def test_labels_from_tensordict_batched_worlds_time(drift_correction):
    gen = torch.Generator().manual_seed(1)
    w, t, n, nt = 2, 4, 3, 2
    targets = torch.randn(w, t, nt, 3, generator=gen, dtype=torch.float64) * 50
    p_prev = torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64) * 50
    assigned = torch.randint(0, nt, (w, t, n), generator=gen)
    p_curr = p_prev + torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64) * 5
    next_targets = targets + torch.randn(w, t, nt, 3, generator=gen, dtype=torch.float64)
    current = torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64) * 0.4
    td = TensorDict(
        {
            ("agents", "info", "position"): p_prev,
            ("agents", "info", "assigned_target"): assigned,
            ("agents", "info", "current"): current,
            ("targets", "position"): targets,
            ("next", "agents", "info", "position"): p_curr,
            ("next", "targets", "position"): next_targets,
        },
        [w, t],
    )
    out = labels_from_tensordict(
        td, eps_min=1.0, theta_threshold=THETA, drift_correction=drift_correction, decision_period=5.0
    )
    assert out.shape == (w, t, n)
    # each agent's own target by a plain loop, then the one-agent-at-a-time reference
    t_prev, t_next = torch.empty_like(p_prev), torch.empty_like(p_prev)
    for i, j, k in torch.cartesian_prod(torch.arange(w), torch.arange(t), torch.arange(n)).tolist():
        t_prev[i, j, k] = targets[i, j, assigned[i, j, k]]
        t_next[i, j, k] = next_targets[i, j, assigned[i, j, k]]
    drift = current * 5.0 if drift_correction else None
    assert torch.equal(out, _reference(p_prev, p_curr, t_prev, t_next, 1.0, THETA, drift))
    assert 0 < int(out.sum()) < out.numel()
    if drift_correction:  # the 2 m drifts change some labels
        assert not torch.equal(out, _reference(p_prev, p_curr, t_prev, t_next, 1.0, THETA))


def test_labels_from_tensordict_errors():
    td = _two_target_td()
    td["agents", "info", "assigned_target"] = torch.tensor([[0, 2]])
    with pytest.raises(ValueError, match="assigned_target"):
        labels_from_tensordict(td, eps_min=1.0, theta_threshold=THETA)
    td = _two_target_td().exclude(("next", "targets", "position"))
    with pytest.raises(KeyError, match="missing"):
        labels_from_tensordict(td, eps_min=1.0, theta_threshold=THETA)


def test_quality_labeller_writes_keys():
    td = _two_target_td()
    labeller = QualityLabeller(eps_min=1.0, theta_threshold=THETA)
    labels, harvest = labeller(td)
    assert labels.tolist() == [[True, False]]
    assert harvest.tolist() == [True]  # N = 2: one valid agent is enough
    assert torch.equal(td["agents", "quality_label"], labels)
    assert torch.equal(td["harvest"], harvest)
    with pytest.raises(ValueError, match="theta_threshold"):
        QualityLabeller(theta_threshold=30.0)
    with pytest.raises(ValueError, match="min_ratio"):
        QualityLabeller(min_ratio=2.0)


# ---------------------------------------------------------------- drift correction (our reading)
def _drift(p_curr, current, target=TARGET, t_curr=None, period=8.0, eps_min=2.0) -> tuple[bool, bool]:
    """(corrected, raw) label of one agent at the origin; ``current`` in m/s over ``period`` s."""
    t_curr = target if t_curr is None else t_curr
    args = [torch.tensor([v], dtype=torch.float64) for v in (ORIGIN, p_curr, target, t_curr)]
    c = torch.tensor([current], dtype=torch.float64)
    kw = {"eps_min": eps_min, "theta_threshold": THETA}
    cor = quality_labels(*args, current=c, decision_period=period, **kw)
    return bool(cor[0]), bool(quality_labels(*args, **kw)[0])


def test_drift_by_hand():
    # 0.5 m/s along +x for 8 s drifts 4 m; the target is 100 m along +x; eps_min = 2 m
    assert _drift([5.0, 0, 0], [0.5, 0, 0]) == (False, True)  # 1 m through the water < 2 m (eq31)
    assert _drift([7.0, 0, 0], [0.5, 0, 0]) == (True, True)  # 3 m through the water
    assert _drift([7.0, 0, 0], [0.5, 0, 0], period=4.0) == (True, True)  # 5 m through the water
    assert _drift([7.0, 0, 0], [0.5, 0, 0], period=12.0) == (False, True)  # 6 m of drift: 1 m left
    # cross current +y drifts 4 m: ground move (4, 4) is 45 deg off (raw invalid at 30 deg), the move
    # through the water (4, 0) is dead on; true distance sqrt(96^2 + 4^2) = 96.08 < 100 (eq33)
    assert _drift([4.0, 4.0, 0], [0.0, 0.5, 0]) == (True, False)
    # pushing against a -x current: 1 m over ground (raw: < eps_min), 5 m through the water
    assert _drift([1.0, 0, 0], [-0.5, 0, 0]) == (True, False)
    # swept back by a -1 m/s current: 5 m through the water towards the target, but the true
    # distance grows 100 -> 103, so eq33 (true positions) fails
    assert _drift([-3.0, 0, 0], [-1.0, 0, 0]) == (False, False)
    # drifting with a 0.3 m/s current and zero thrust: 2.4 m over ground, nothing through the water
    assert _drift([2.4, 0, 0], [0.3, 0, 0]) == (False, True)


def test_drift_arguments_checked():
    z = torch.zeros(1, 3)
    kw = {"eps_min": 1.0, "theta_threshold": THETA}
    with pytest.raises(ValueError, match="both current and decision_period"):
        quality_labels(z, z, z, z, current=z, **kw)
    with pytest.raises(ValueError, match="both current and decision_period"):
        quality_labels(z, z, z, z, decision_period=8.0, **kw)
    for bad in (0.0, -8.0, float("nan"), float("inf"), True, "8"):
        with pytest.raises(ValueError, match="decision_period"):
            quality_labels(z, z, z, z, current=z, decision_period=bad, **kw)
    with pytest.raises(ValueError, match=r"current \(1, 2\)"):
        quality_labels(z, z, z, z, current=torch.zeros(1, 2), decision_period=8.0, **kw)
    with pytest.raises(ValueError, match="decision_period"):
        QualityLabeller(decision_period=0.0)
    with pytest.raises(ValueError, match="drift_correction"):
        QualityLabeller(drift_correction="yes")
    td = _two_target_td().exclude(("agents", "info", "current"))
    with pytest.raises(KeyError, match="drift_correction=False"):
        labels_from_tensordict(td, eps_min=1.0, theta_threshold=THETA)
    raw = labels_from_tensordict(td, eps_min=1.0, theta_threshold=THETA, drift_correction=False)
    assert raw.tolist() == [[True, False]]


def test_labeller_drift_correction_on_a_tensordict():
    # both agents step 5 m along +x with a 0.5 m/s +x current over 8 s (4 m of drift)
    td = _two_target_td()
    td["agents", "info", "current"] = torch.tensor([[[0.5, 0, 0], [0.0, 0, 0]]])
    labels, harvest = QualityLabeller(eps_min=2.0, theta_threshold=THETA)(td)
    assert labels.tolist() == [[False, False]] and harvest.tolist() == [False]  # 1 m through water
    labels, _ = QualityLabeller(eps_min=2.0, theta_threshold=THETA, decision_period=2.0)(td)
    assert labels.tolist() == [[True, False]]  # 2 s: 1 m of drift, 4 m through the water
    labels, _ = QualityLabeller(eps_min=2.0, theta_threshold=THETA, drift_correction=False)(td)
    assert labels.tolist() == [[True, False]]  # the paper's raw eq31


def _env_rollout(policy_kind: str, steps: int = 40):
    from envs import AUVTrackingEnv

    env = AUVTrackingEnv(scenario="2v1", num_envs=16, seed=0, current_strength=3.0, n_obstacles=0)

    def policy(td):
        if policy_kind == "zero":
            action = torch.zeros(env.num_envs, env.n_agents, 3)
        else:  # full thrust at the assigned target's true position
            assigned = td["agents", "info", "assigned_target"].long().unsqueeze(-1).expand(-1, -1, 3)
            rel = td["targets", "position"].gather(1, assigned) - td["agents", "info", "position"]
            action = rel / torch.linalg.vector_norm(rel, dim=-1, keepdim=True)
        td["agents", "action"] = action
        return td

    return env, env.rollout(steps, policy, break_when_any_done=False)


def test_zero_thrust_in_a_strong_current_is_not_harvested():
    env, ro = _env_rollout("zero")
    speed = torch.linalg.vector_norm(ro["agents", "info", "current"], dim=-1)
    assert speed.max() > 1.0  # up to ~1.4 m/s: 8-11 m of drift per decision
    cor = QualityLabeller(decision_period=env.cfg.decision_period)(ro.clone())[0]
    raw = QualityLabeller(drift_correction=False)(ro.clone())[0]
    # AUVs start at rest: in the first two decisions they lag the water (spin-up, see
    # docs/replay_and_labels.md); from then on they move with it and zero thrust never counts
    assert not cor[:, 2:].any()
    assert raw[:, 2:].float().mean() > 0.05  # the paper's raw eq31 labels drifting AUVs valid
    assert cor.float().mean() < 0.01


def test_full_thrust_at_the_target_in_a_strong_current_is_valid():
    env, ro = _env_rollout("full")
    labels, harvest = QualityLabeller(decision_period=env.cfg.decision_period)(ro)
    assert labels.all() and harvest.all()


# ---------------------------------------------------------------- holding (beyond the paper)
def _hold(p_prev, p_curr, t_prev=ORIGIN, t_curr=None, hold_radius=160.0) -> tuple[bool, bool]:
    """(Algorithm 1, with holding) labels of one agent; the margin 160 m = 0.08 x 2000 m."""
    t_curr = t_prev if t_curr is None else t_curr
    args = [torch.tensor([v], dtype=torch.float64) for v in (p_prev, p_curr, t_prev, t_curr)]
    kw = {"eps_min": 1.0, "theta_threshold": THETA}
    return bool(quality_labels(*args, **kw)[0]), bool(quality_labels(*args, hold_radius=hold_radius, **kw)[0])


def test_hold_by_hand():
    # target at the origin; the margin is 160 m
    assert _hold([100.0, 0, 0], [100.0, 0, 0]) == (False, True)  # sits inside: no move, still valid
    assert _hold([100.0, 0, 0], [0, 150.0, 0]) == (False, True)  # drifts away but stays inside
    assert _hold([100.0, 0, 0], [90.0, 0, 0]) == (True, True)  # approaches inside: valid either way
    assert _hold([150.0, 0, 0], [170.0, 0, 0]) == (False, False)  # leaves the margin
    assert _hold([160.0, 0, 0], [160.0, 0, 0]) == (False, False)  # on the margin is not inside
    # enters the margin only because the target came to it (200 -> 150 m): was not holding
    assert _hold([200.0, 0, 0], [200.0, 0, 0], t_curr=[50.0, 0, 0]) == (False, False)
    assert _hold([100.0, 0, 0], [100.0, 0, 0], hold_radius=80.0) == (False, False)
    z = torch.zeros(1, 3)
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ValueError, match="hold_radius must be a finite number > 0"):
            quality_labels(z, z, z, z, eps_min=1.0, theta_threshold=THETA, hold_radius=bad)


def test_hold_on_a_tensordict():
    # target 0 at +100 m x, target 1 at +300 m y; agent 0 sits 60 m from target 0 (302.7 m from
    # target 1), agent 1 200 m from target 0; both assigned to target 0; neither moves
    targets = torch.tensor([[[100.0, 0, 0], [0, 300.0, 0]]])
    p = torch.tensor([[[40.0, 0, 0], [-100.0, 0, 0]]])
    td = _td(p, p.clone(), targets, targets.clone(), torch.tensor([[0, 0]]))
    kw = {"eps_min": 1.0, "theta_threshold": THETA}
    assert labels_from_tensordict(td, **kw).tolist() == [[False, False]]  # Algorithm 1
    assert labels_from_tensordict(td, **kw, hold=True).tolist() == [[True, False]]  # 60 < 160 m
    assert labels_from_tensordict(td, **kw, hold=True, ring_radius=500.0).tolist() == [[False, False]]
    assert labels_from_tensordict(td, **kw, hold=True, hold_threshold=0.11).tolist() == [[True, True]]
    switched = td.clone()
    switched["agents", "info", "assigned_target"] = torch.tensor([[1, 0]])  # agent 0 judged vs target 1
    assert labels_from_tensordict(switched, **kw, hold=True).tolist() == [[False, False]]
    labels, harvest = QualityLabeller(eps_min=1.0, hold=True, hold_threshold=0.11)(td)  # 220 m
    assert labels.tolist() == [[True, True]] and harvest.tolist() == [True]
    labels, harvest = QualityLabeller(eps_min=1.0, hold=True, ring_radius=500.0)(td)  # 40 m
    assert labels.tolist() == [[False, False]] and harvest.tolist() == [False]
    assert not QualityLabeller(eps_min=1.0)(td)[0].any()  # the default: Algorithm 1 exactly
    for kwargs, name in [
        ({"hold": 1}, "hold"),
        ({"hold_threshold": 0.0}, "hold_threshold"),
        ({"ring_radius": float("inf")}, "ring_radius"),
    ]:
        with pytest.raises(ValueError, match=f"{name} must be"):
            QualityLabeller(**kwargs)
    with pytest.raises(ValueError, match="hold_threshold must be a finite number > 0"):
        labels_from_tensordict(td, **kw, hold=True, hold_threshold=-0.08)


def test_hold_is_the_worlds_normalized_distance():
    """``hold`` reads positions; on the world it is ``normalized_distance < threshold`` before and
    after the step (2v1: one target, so the assignment never changes)."""
    from envs import AUVTrackingEnv

    env = AUVTrackingEnv(scenario="2v1", num_envs=8, seed=0, n_obstacles=0)
    torch.manual_seed(0)
    ro = env.rollout(10, break_when_any_done=False)
    nd_prev = ro["agents", "info", "normalized_distance"][..., 0]
    nd_next = ro["next", "agents", "info", "normalized_distance"][..., 0]
    thr = 1.0  # the agents start on the ring (±jitter): some inside, some outside
    world_hold = (nd_prev < thr) & (nd_next < thr)
    assert 0 < int(world_hold.sum()) < world_hold.numel()
    kw = {"decision_period": env.cfg.decision_period}
    alg1 = QualityLabeller(**kw)(ro.clone())[0]
    held = QualityLabeller(**kw, hold=True, hold_threshold=thr, ring_radius=env.cfg.ring_radius)(ro.clone())[
        0
    ]
    assert torch.equal(held, alg1 | world_hold)
