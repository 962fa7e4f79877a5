"""sdamarl.diagnostics against hand computations on tiny networks and hand-made tensors."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from test_diffusion import LinEps  # the hand-checkable ε-network
from test_losses import LinQ, lin_critic
from torch import nn

from sdamarl.diagnostics import (
    bc_q_gradient_stats,
    ema_decay_for_horizon,
    ema_horizon,
    ema_online_distance,
    ema_snapshot_weight,
    q_prefers_share,
    source_share,
)
from sdamarl.diffusion import DiffusionActor, DiffusionPolicy, ema_copy, ema_update, sync
from sdamarl.losses import BCRegularisedActorLoss

B, N, OD, A = 4, 2, 5, 3
OBS, ACT = ("agents", "observation"), ("agents", "action")


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


# ---------------------------------------------------------------- BC-vs-Q gradient
class LinActor(nn.Module):
    """π(s) = s M + c, shared by the agents (no squashing, so the gradients are linear)."""

    def __init__(self) -> None:
        super().__init__()
        g = _gen(3)
        self.m = nn.Parameter(torch.randn(OD, A, generator=g) * 0.3)
        self.c = nn.Parameter(torch.randn(A, generator=g) * 0.1)

    def forward(self, obs):
        return obs @ self.m + self.c


def _grad_setup(bc_coef: float = 0.4):
    net = LinActor()
    actor = TensorDictModule(net, in_keys=[OBS], out_keys=[ACT])
    g = _gen(5)
    obs = torch.randn(B, N, OD, generator=g)
    a_diff = torch.rand(B, N, A, generator=g) * 2 - 1
    loss = BCRegularisedActorLoss(actor, lin_critic(), lambda o: a_diff, bc_coef=bc_coef)
    return net, loss, TensorDict({OBS: obs}, [B]), obs, a_diff


def test_bc_q_gradient_stats_by_hand():
    net, loss, td, s, t = _grad_setup(bc_coef=0.4)
    out = loss(td)
    stats = bc_q_gradient_stats(out["loss_q"], out["loss_bc_reg"], [net.m, net.c])
    # loss_q = −(1/R) Σ_r (a_r·w1 + c1 Σ s_r), loss_bc = (λ/R) Σ_r ‖a_r − t_r‖², R = B·N rows
    r, lam, w1 = B * N, 0.4, LinQ().w1.detach()
    with torch.no_grad():
        a = s @ net.m + net.c
        gq_m = -torch.outer(s.sum((0, 1)), w1) / r
        gq_c = -w1
        gbc_m = 2 * lam * torch.einsum("bko,bka->oa", s, a - t) / r
        gbc_c = 2 * lam * (a - t).sum((0, 1)) / r
    gq = torch.cat([gq_m.flatten(), gq_c])
    gbc = torch.cat([gbc_m.flatten(), gbc_c])
    torch.testing.assert_close(stats["grad_norm_q"], gq.norm())
    torch.testing.assert_close(stats["grad_norm_bc"], gbc.norm())
    torch.testing.assert_close(stats["grad_cos_bc_q"], gq @ gbc / (gq.norm() * gbc.norm()))
    torch.testing.assert_close(stats["grad_ratio_bc_q"], gbc.norm() / gq.norm())
    assert -1 <= float(stats["grad_cos_bc_q"]) <= 1


def test_bc_q_gradient_stats_leave_training_untouched():
    net, loss, td, _, _ = _grad_setup()
    before = [p.detach().clone() for p in (net.m, net.c)]
    out = loss(td)
    total = out["loss_q"] + out["loss_bc_reg"]
    (ref,) = [torch.autograd.grad(total, [net.m, net.c], retain_graph=True)]
    rng = torch.get_rng_state()
    bc_q_gradient_stats(out["loss_q"], out["loss_bc_reg"], [net.m, net.c])
    assert torch.equal(torch.get_rng_state(), rng)
    assert net.m.grad is None and net.c.grad is None
    assert all(torch.equal(p, q) for p, q in zip(before, (net.m, net.c), strict=True))
    # the training step's own gradient, taken after the diagnostic on the same graph
    after = torch.autograd.grad(total, [net.m, net.c])
    assert all(torch.equal(x, y) for x, y in zip(ref, after, strict=True))


def test_bc_q_gradient_stats_without_bc():
    net, loss, td, _, _ = _grad_setup(bc_coef=0.0)
    out = loss(td)
    stats = bc_q_gradient_stats(out["loss_q"], out["loss_bc_reg"], [net.m, net.c])
    assert stats["grad_norm_bc"] == 0 and stats["grad_ratio_bc_q"] == 0
    assert torch.isnan(stats["grad_cos_bc_q"]) and stats["grad_norm_q"] > 0
    with pytest.raises(ValueError, match="params is empty"):
        bc_q_gradient_stats(out["loss_q"], out["loss_bc_reg"], [])
    with pytest.raises(ValueError, match=r"a loss must be a scalar tensor, got Tensor \(2,\)"):
        bc_q_gradient_stats(torch.zeros(2), out["loss_bc_reg"], [net.m])


# ---------------------------------------------------------------- Q(s, a_tgt) > Q(s, π(s))
def test_q_prefers_share_by_hand():
    q_t = torch.tensor([[1.0, 2.0], [0.0, -1.0], [3.0, 3.0]])
    q_pi = torch.tensor([[0.5, 2.5], [-0.1, -2.0], [3.0, 1.0]])
    # prefers: [[T, F], [T, T], [F (tie), T]] -> 4 of 6
    torch.testing.assert_close(q_prefers_share(q_t, q_pi), torch.tensor(4 / 6))
    mask = torch.tensor([[True], [False], [True]])  # rows 0 and 2: T, F, F, T
    torch.testing.assert_close(q_prefers_share(q_t, q_pi, mask), torch.tensor(0.5))
    assert torch.isnan(q_prefers_share(q_t, q_pi, torch.zeros(3, 1, dtype=torch.bool)))
    with pytest.raises(ValueError, match=r"q_target \(3, 2\) and q_policy \(3, 1\) differ"):
        q_prefers_share(q_t, q_pi[:, :1])


# ---------------------------------------------------------------- EMA vs online
def _policies():
    online = DiffusionPolicy(LinEps(), "vp", T=3)
    ema = ema_copy(online)
    sync(ema, online)
    return ema, online


def test_ema_online_distance_is_zero_for_equal_policies_and_by_hand():
    ema, online = _policies()
    obs = torch.randn(B, N, OD, generator=_gen(0))
    rng = torch.get_rng_state()
    out = ema_online_distance(ema, DiffusionActor(online), obs, seed=7)
    assert torch.equal(torch.get_rng_state(), rng)  # the global RNG is never used
    assert out["ema_online_distance"] == 0  # shared noise: the networks are equal
    g = _gen(7)  # by hand: online on z, online on z', the same as the function draws
    a_on, a_on2 = online.sample(obs, generator=g), online.sample(obs, generator=g)
    ref = torch.linalg.vector_norm(a_on - a_on2, dim=-1).mean()
    torch.testing.assert_close(out["online_resample_distance"], ref)
    assert ref > 0.05
    with torch.no_grad():
        ema.eps_net.w.add_(torch.tensor([0.2, 0.0, -0.1]))  # now the EMA differs
    out = ema_online_distance(ema, online, obs, seed=7)
    a_ema = ema.sample(obs, generator=_gen(7))  # z again
    torch.testing.assert_close(
        out["ema_online_distance"], torch.linalg.vector_norm(a_ema - a_on, dim=-1).mean()
    )
    assert out["ema_online_distance"] > 0


def test_ema_online_distance_generator_and_ddim():
    ema, online = _policies()
    obs = torch.randn(B, N, OD, generator=_gen(1))
    g, ref = _gen(3), _gen(3)
    out = ema_online_distance(ema, online, obs, sampler="ddim", steps=2, generator=g)
    assert out["ema_online_distance"] == 0 and out["online_resample_distance"] > 0
    online.ddim_sample(obs, 2, generator=ref)
    online.ddim_sample(obs, 2, generator=ref)
    assert torch.equal(g.get_state(), ref.get_state())  # the caller's generator: two chains on
    with pytest.raises(ValueError, match="unknown sampler 'ode'"):
        ema_online_distance(ema, online, obs, sampler="ode")
    with pytest.raises(
        ValueError, match="ema_policy must be a DiffusionPolicy or DiffusionActor, got Linear"
    ):
        ema_online_distance(nn.Linear(2, 2), online, obs)


# ---------------------------------------------------------------- source share
def test_source_share_by_hand():
    td = TensorDict({"source": torch.tensor([0, 1, 1, 0, 1])}, [5])
    torch.testing.assert_close(source_share(td), torch.tensor(0.6))
    torch.testing.assert_close(source_share(td, source=0), torch.tensor(0.4))
    td = TensorDict({"source": torch.tensor([[1], [0], [0], [0]])}, [4])
    torch.testing.assert_close(source_share(td), torch.tensor(0.25))
    with pytest.raises(KeyError, match="no 'source' entry"):
        source_share(TensorDict({}, [3]))
    with pytest.raises(ValueError, match=r"source must be 0 .* or 1 .*, got 2"):
        source_share(td, source=2)


# ---------------------------------------------------------------- EMA schedule
def test_ema_snapshot_weight_matches_ema_update():
    # online parameters at 0 after the snapshot: θ_ema = d^k θ_0 exactly what the snapshot keeps
    ema, online = nn.Linear(3, 2), nn.Linear(3, 2)
    snap = [p.detach().clone() for p in ema.parameters()]
    with torch.no_grad():
        for p in online.parameters():
            p.zero_()
    d, k = 0.9, 7
    for _ in range(k):
        ema_update(ema, online, d)
    assert ema_snapshot_weight(d, k) == pytest.approx(0.9**7)
    for p, p0 in zip(ema.parameters(), snap, strict=True):
        torch.testing.assert_close(p, ema_snapshot_weight(d, k) * p0)
    # the numbers: 0.995 per step, 155 steps after ema_start -> 46 % still the snapshot
    assert ema_snapshot_weight(0.995, 155) == pytest.approx(0.4598, abs=1e-4)  # exp(155 ln 0.995)
    assert ema_snapshot_weight(0.5, 0) == 1.0
    with pytest.raises(ValueError, match="steps must be an int >= 0"):
        ema_snapshot_weight(0.9, -1)
    with pytest.raises(ValueError, match=r"decay must be a number in \[0, 1\], got 1\.5"):
        ema_snapshot_weight(1.5, 3)


@pytest.mark.parametrize(("horizon", "interval"), [(1000.0, 5), (200.0, 1), (3.0, 5)])
def test_ema_decay_for_horizon(horizon, interval):
    d = ema_decay_for_horizon(horizon, interval)
    assert d == pytest.approx(math.exp(-interval / horizon)) and 0 < d < 1
    # after `horizon` updates (horizon / interval EMA steps) the snapshot keeps 1/e
    assert d ** (horizon / interval) == pytest.approx(math.exp(-1))
    assert ema_horizon(d, interval) == pytest.approx(horizon)


def test_ema_horizon_of_the_default_schedule():
    assert ema_horizon(0.995, 5) == pytest.approx(997.5, abs=0.1)  # 0.995 every 5 updates
    assert ema_decay_for_horizon(997.5, 5) == pytest.approx(0.995, abs=1e-6)
    assert ema_horizon(0.0, 5) == 0.0 and ema_horizon(1.0, 5) == math.inf
    for bad in (0.0, -5.0, math.inf, True):
        with pytest.raises(ValueError, match="horizon must be a finite number > 0"):
            ema_decay_for_horizon(bad, 5)
    with pytest.raises(ValueError, match=r"interval must be an int >= 1, got 2\.5"):
        ema_decay_for_horizon(100.0, 2.5)
