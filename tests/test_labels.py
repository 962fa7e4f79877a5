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


def _reference(p_prev, p_curr, t_prev, t_curr, eps_min, theta):
    """Plain-Python Algorithm 1, one agent at a time."""
    out = torch.zeros(p_prev.shape[:-1], dtype=torch.bool)
    for idx in torch.cartesian_prod(*[torch.arange(s) for s in p_prev.shape[:-1]]):
        i = tuple(idx.tolist())
        dp = p_curr[i] - p_prev[i]
        if dp.norm() < eps_min:
            continue
        dt = t_prev[i] - p_prev[i]
        cos = float(dp @ dt) / float(dp.norm() * dt.norm())
        converge = (p_curr[i] - t_curr[i]).norm() < (p_prev[i] - t_prev[i]).norm()
        out[i] = bool(cos > math.cos(theta) and converge)
    return out


def test_batched_shapes_match_reference():
    gen = torch.Generator().manual_seed(0)
    w, t, n = 3, 5, 4
    p_prev = torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64) * 10
    target = torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64) * 10
    direction = target - p_prev + torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64) * 4
    scale = torch.rand(w, t, n, 1, generator=gen, dtype=torch.float64) * 0.6
    p_curr = p_prev + direction * scale
    t_curr = target + torch.randn(w, t, n, 3, generator=gen, dtype=torch.float64)
    out = quality_labels(p_prev, p_curr, target, t_curr, eps_min=1.0, theta_threshold=THETA)
    assert out.shape == (w, t, n) and out.dtype == torch.bool
    ref = _reference(p_prev, p_curr, target, t_curr, 1.0, THETA)
    assert torch.equal(out, ref)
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
def _td(p_prev, p_curr, targets, next_targets, assigned):
    b, n = assigned.shape
    return TensorDict(
        {
            "agents": TensorDict({"info": {"position": p_prev, "assigned_target": assigned}}, [b, n]),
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


def test_labels_from_tensordict_batched_worlds_time():
    gen = torch.Generator().manual_seed(1)
    w, t, n, nt = 2, 4, 3, 2
    targets = torch.randn(w, t, nt, 3, generator=gen) * 50
    p_prev = torch.randn(w, t, n, 3, generator=gen) * 50
    assigned = torch.randint(0, nt, (w, t, n), generator=gen)
    p_curr = p_prev + torch.randn(w, t, n, 3, generator=gen) * 5
    next_targets = targets + torch.randn(w, t, nt, 3, generator=gen)
    td = TensorDict(
        {
            ("agents", "info", "position"): p_prev,
            ("agents", "info", "assigned_target"): assigned,
            ("targets", "position"): targets,
            ("next", "agents", "info", "position"): p_curr,
            ("next", "targets", "position"): next_targets,
        },
        [w, t],
    )
    out = labels_from_tensordict(td, eps_min=1.0, theta_threshold=THETA)
    assert out.shape == (w, t, n)
    idx = assigned.unsqueeze(-1).expand(w, t, n, 3)
    ref = quality_labels(
        p_prev,
        p_curr,
        targets.gather(2, idx),
        next_targets.gather(2, idx),
        eps_min=1.0,
        theta_threshold=THETA,
    )
    assert torch.equal(out, ref)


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
