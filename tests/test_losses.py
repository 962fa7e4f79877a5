"""Tests for sdamarl.losses against hand-computed values on tiny tensors."""

from __future__ import annotations

import re

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from test_diffusion import LinEps  # the same hand-checkable ε-network
from torch import nn
from torchrl.objectives import SoftUpdate

from sdamarl.diffusion import DiffusionPolicy, make_diffusion_policy
from sdamarl.losses import (
    BCRegularisedActorLoss,
    DiffusionActorLoss,
    DiffusionCandidates,
    TwinQLoss,
)
from sdamarl.networks import make_ddpg_actor, make_twin_critic

B, N, OD, A = 4, 2, 5, 3
OBS, ACT = ("agents", "observation"), ("agents", "action")
NEXT_OBS = ("next", "agents", "observation")


class LinQ(nn.Module):
    """Q1 = a·w1 + c1·Σs,  Q2 = a·w2 + c2  (per agent)."""

    def __init__(self) -> None:
        super().__init__()
        self.w1 = nn.Parameter(torch.tensor([1.0, -2.0, 0.5]))
        self.w2 = nn.Parameter(torch.tensor([-0.5, 1.0, 2.0]))
        self.c1 = nn.Parameter(torch.tensor(0.3))
        self.c2 = nn.Parameter(torch.tensor(-0.2))

    def forward(self, obs, action):
        q1 = (action * self.w1).sum(-1, keepdim=True) + self.c1 * obs.sum(-1, keepdim=True)
        q2 = (action * self.w2).sum(-1, keepdim=True) + self.c2
        return torch.cat([q1, q2], -1)


def lin_critic() -> TensorDictModule:
    return TensorDictModule(LinQ(), in_keys=[OBS, ACT], out_keys=[("agents", "state_action_value")])


def _gen(seed):
    return torch.Generator().manual_seed(seed)


def _batch(seed=0, terminated=None, truncated=None):
    g = _gen(seed)
    term = torch.zeros(B, 1, dtype=torch.bool) if terminated is None else terminated
    trunc = torch.zeros(B, 1, dtype=torch.bool) if truncated is None else truncated
    return TensorDict(
        {
            OBS: torch.randn(B, N, OD, generator=g),
            ACT: torch.rand(B, N, A, generator=g) * 2 - 1,
            ("next", *OBS): torch.randn(B, N, OD, generator=g),
            ("next", "agents", "reward"): torch.randn(B, N, 1, generator=g),
            ("next", "terminated"): term,
            ("next", "truncated"): trunc,
            ("next", "done"): term | trunc,
        },
        batch_size=[B],
    )


# ---------------------------------------------------------------- DiffusionActorLoss
def _hand_sample_T2(net, pol, obs, seed):
    """Two-step DDPM chain by hand: x2 ~ N(0, I); x1 = μ̃_2 + σ_2 z; a = x̂0(x1)."""
    g = _gen(seed)
    x2, z = torch.randn(B, N, A, generator=g), torch.randn(B, N, A, generator=g)
    b = pol.schedule.betas.double()
    ab1, ab2 = 1 - b[0], (1 - b[0]) * (1 - b[1])
    e = net(x2, torch.full((B, N), 2), obs)
    x0 = ((x2 - (1 - ab2).sqrt() * e) / ab2.sqrt()).clamp(-1, 1)
    mean = ab1.sqrt() * b[1] / (1 - ab2) * x0 + (1 - b[1]).sqrt() * (1 - ab1) / (1 - ab2) * x2
    x1 = mean + (b[1] * (1 - ab1) / (1 - ab2)).sqrt() * z
    e = net(x1, torch.full((B, N), 1), obs)
    return ((x1 - (1 - ab1).sqrt() * e) / ab1.sqrt()).clamp(-1, 1).float()


def test_diffusion_actor_loss_by_hand():
    net = LinEps()
    pol = DiffusionPolicy(net, "vp", T=2)
    td = _batch()
    obs, act = td[OBS], td[ACT]
    t = torch.tensor([[1, 2], [2, 2], [1, 1], [2, 1]])
    noise = torch.randn(B, N, A, generator=_gen(9))
    loss = DiffusionActorLoss(pol, lin_critic(), eta=0.7, q_index=1, generator=_gen(3))
    out = loss(td, t=t, noise=noise)
    with torch.no_grad():
        ab = torch.cumprod(1 - pol.schedule.betas, 0)[t - 1].unsqueeze(-1)
        bc = ((noise - net(ab.sqrt() * act + (1 - ab).sqrt() * noise, t, obs)) ** 2).mean()
        a = _hand_sample_T2(net, pol, obs, seed=3)
        q = LinQ()(obs, a)
        lq = -q[..., 1].mean() / (q[..., 0].abs().mean() + 1e-6)  # i = 2, scaled by |Q_1|
    torch.testing.assert_close(out["loss_bc"], bc)
    torch.testing.assert_close(out["loss_q"], 0.7 * lq, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(out["q_mean"], q[..., 1].mean(), rtol=1e-5, atol=1e-5)
    assert int(out["q_index"]) == 1


def test_eta_zero_is_pure_bc_and_index_is_random():
    net = LinEps()
    pol = DiffusionPolicy(net, "vp", T=3)
    td = _batch()
    t, noise = torch.full((B, N), 2), torch.randn(B, N, A)
    out = DiffusionActorLoss(pol, lin_critic(), eta=0.0)(td, t=t, noise=noise)
    assert len(net.calls) == 1  # BC only: no reverse chain
    assert out["loss_q"] == 0
    torch.testing.assert_close(out["loss_bc"], pol.loss_bc(td[OBS], td[ACT], t=t, noise=noise))
    loss = DiffusionActorLoss(pol, lin_critic(), eta=1.0, generator=_gen(0))
    with torch.no_grad():
        seen = {int(loss(td)["q_index"]) for _ in range(12)}
    assert seen == {0, 1}


def test_actor_loss_grads_reach_eps_net_not_critic():
    pol = make_diffusion_policy(N, OD, T=3, hidden=8, depth=2)
    critic = make_twin_critic(N, OD, hidden=8)
    out = DiffusionActorLoss(pol, critic, eta=1.0, generator=_gen(1))(_batch())
    out["loss_q"].backward()  # the Q term alone: gradient only through the reverse chain
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in pol.parameters())
    assert all(p.grad is None for p in critic.parameters())


def test_actor_loss_grad_steps():
    net = LinEps()
    pol = DiffusionPolicy(net, "vp", T=3)
    loss = DiffusionActorLoss(pol, lin_critic(), eta=1.0, grad_steps=1, q_index=0)
    out = loss(_batch())
    assert net.calls == [True, False, False, True]  # BC, then chain t = 3, 2 (no grad), 1
    out["loss_q"].backward()
    assert net.w.grad.abs().sum() > 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"eta": -1.0}, "eta must be a finite float >= 0, got -1.0"),
        ({"eta": float("nan")}, "eta must be a finite float >= 0, got nan"),
        ({"q_index": 2}, "q_index must be None, 0 .* or 1 .*, got 2"),
        ({"grad_steps": 0}, "grad_steps must be None or an int >= 1, got 0"),
    ],
)
def test_actor_loss_bad_args(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DiffusionActorLoss(DiffusionPolicy(LinEps(), T=2), lin_critic(), **kwargs)


# ---------------------------------------------------------------- TwinQLoss
def _manual_target(td, cand, gamma):
    """y = r + γ(1 − d)·min_k max_j Q_k(s', a_j), written out element by element."""
    q = LinQ()
    y = torch.empty(B, N, 1)
    with torch.no_grad():
        for b in range(B):
            d = float(td["next", "terminated"][b, 0])
            vals = torch.stack([q(td[NEXT_OBS][b], cand[j, b]) for j in range(cand.shape[0])])
            for n in range(N):
                best = min(vals[:, n, 0].max(), vals[:, n, 1].max())
                y[b, n, 0] = td["next", "agents", "reward"][b, n, 0] + gamma * (1 - d) * best
    return y


def test_twin_q_target_and_loss_by_hand():
    cand = torch.rand(5, B, N, A, generator=_gen(2)) * 2 - 1
    term = torch.tensor([[False], [True], [False], [False]])
    td = _batch(terminated=term)
    loss = TwinQLoss(lin_critic(), candidates=lambda obs: cand, gamma=0.9)
    SoftUpdate(loss, tau=0.5)
    y = _manual_target(td, cand, 0.9)
    torch.testing.assert_close(loss.target_value(td), y)
    out = loss(td)
    with torch.no_grad():
        q = LinQ()(td[OBS], td[ACT])
        expected = ((q[..., :1] - y) ** 2).mean() + ((q[..., 1:] - y) ** 2).mean()  # eq27
    torch.testing.assert_close(out["loss_qvalue"], expected)
    torch.testing.assert_close(out["target_mean"], y.mean())
    assert td["td_error"].shape == (B,)
    torch.testing.assert_close(td["td_error"], (q - y).abs().mean((-1, -2)))


def test_truncation_bootstraps_termination_does_not():
    cand = torch.zeros(1, B, N, A)
    loss = TwinQLoss(lin_critic(), candidates=lambda obs: cand, gamma=0.9)
    SoftUpdate(loss, tau=0.5)
    flags = torch.tensor([[True], [False], [False], [False]])
    trunc = _batch(truncated=flags)
    term = _batch(terminated=flags)
    r = trunc["next", "agents", "reward"]
    y_trunc, y_term = loss.target_value(trunc), loss.target_value(term)
    torch.testing.assert_close(y_term[0], r[0])  # terminated: no bootstrap
    assert not torch.allclose(y_trunc[0], r[0])  # truncated: bootstraps
    torch.testing.assert_close(y_trunc, _manual_target(trunc, cand, 0.9))


def test_twin_q_soft_update_and_critic_grads():
    critic = make_twin_critic(N, OD, hidden=8)
    policy = make_diffusion_policy(N, OD, T=3, hidden=8, depth=2)
    loss = TwinQLoss(critic, DiffusionCandidates(policy, num_candidates=4, generator=_gen(0)))
    updater = SoftUpdate(loss, tau=0.25)
    out = loss(_batch())
    out["loss_qvalue"].backward()
    assert all(p.grad is not None for p in critic.parameters())
    assert all(p.grad is None for p in policy.parameters())
    params = loss.qvalue_network_params.flatten_keys()
    target0 = loss.target_qvalue_network_params.flatten_keys().clone()
    opt = torch.optim.SGD(list(params.values()), lr=0.1)
    opt.step()
    torch.testing.assert_close(loss.target_qvalue_network_params.flatten_keys(), target0)
    updater.step()
    new = loss.target_qvalue_network_params.flatten_keys()
    for key in target0.keys():
        torch.testing.assert_close(new[key], 0.75 * target0[key] + 0.25 * params[key].data)


def test_diffusion_candidates_shape_and_sampler():
    policy = make_diffusion_policy(N, OD, T=3, hidden=8, depth=2)
    obs = torch.randn(B, N, OD)
    cand = DiffusionCandidates(policy, num_candidates=6)(obs)
    assert cand.shape == (6, B, N, A) and cand.abs().max() <= 1 and not cand.requires_grad
    ddim = DiffusionCandidates(policy, num_candidates=2, sampler="ddim", steps=2)(obs)
    assert ddim.shape == (2, B, N, A)
    with pytest.raises(ValueError, match="num_candidates must be an int >= 1, got 0"):
        DiffusionCandidates(policy, num_candidates=0)
    with pytest.raises(ValueError, match="unknown sampler 'ode'"):
        DiffusionCandidates(policy, sampler="ode")


def test_td3_style_target_from_actor():
    actor = make_ddpg_actor(N, OD, hidden=8)
    loss = TwinQLoss(lin_critic(), actor_network=actor, gamma=0.95)
    SoftUpdate(loss, tau=0.01)
    td = _batch()
    with torch.no_grad():
        a_next = actor(TensorDict({OBS: td[NEXT_OBS]}, [B]))[ACT]
    torch.testing.assert_close(loss.target_value(td), _manual_target(td, a_next[None], 0.95))
    noisy = TwinQLoss(lin_critic(), actor_network=actor, policy_noise=0.5, noise_clip=0.1, generator=_gen(0))
    SoftUpdate(noisy, tau=0.01)
    cand = noisy._actor_candidates(td[NEXT_OBS])
    diff = (cand[0] - a_next).abs()
    assert cand.shape == (1, B, N, A) and diff.max() <= 0.1 + 1e-6 and diff.max() > 0


def test_twin_q_bad_args():
    with pytest.raises(ValueError, match="exactly one of candidates"):
        TwinQLoss(lin_critic())
    with pytest.raises(ValueError, match="gamma must be in"):
        TwinQLoss(lin_critic(), candidates=lambda o: o, gamma=1.5)
    msg = "policy_noise must be a finite float >= 0, got -0.1"
    with pytest.raises(ValueError, match=re.escape(msg)):
        TwinQLoss(lin_critic(), candidates=lambda o: o, policy_noise=-0.1)
    loss = TwinQLoss(lin_critic(), candidates=lambda o: torch.zeros(B, N, A))
    SoftUpdate(loss, tau=0.1)
    with pytest.raises(ValueError, match=r"candidates must have shape \[K, 4, 2, A\]"):
        loss(_batch())


# ---------------------------------------------------------------- BCRegularisedActorLoss
def test_bc_regularised_actor_loss_by_hand():
    actor = make_ddpg_actor(N, OD, hidden=8)
    a_diff = torch.rand(B, N, A, generator=_gen(5)) * 2 - 1
    td = _batch()
    loss = BCRegularisedActorLoss(actor, lin_critic(), lambda obs: a_diff, bc_coef=0.3)
    out = loss(td)
    with torch.no_grad():
        a = actor(TensorDict({OBS: td[OBS]}, [B]))[ACT]
        q = LinQ()(td[OBS], a)
    torch.testing.assert_close(out["loss_q"], -q[..., 0].mean())
    torch.testing.assert_close(out["loss_bc_reg"], 0.3 * ((a - a_diff) ** 2).sum(-1).mean())
    for head, ref in (("min", q.min(-1).values), ("mean", q.mean(-1))):
        out = BCRegularisedActorLoss(actor, lin_critic(), lambda obs: a_diff, q_head=head)(td)
        torch.testing.assert_close(out["loss_q"], -ref.mean())


def test_bc_coef_zero_is_plain_maddpg():
    def never(obs):
        raise AssertionError("diffusion policy must not be sampled when bc_coef = 0")

    actor = make_ddpg_actor(N, OD, hidden=8)
    out = BCRegularisedActorLoss(actor, lin_critic(), never, bc_coef=0.0)(_batch())
    assert out["loss_bc_reg"] == 0
    out = BCRegularisedActorLoss(actor, lin_critic(), None, bc_coef=0.0)(_batch())
    assert torch.isfinite(out["loss_q"])
    with pytest.raises(ValueError, match=re.escape("bc_coef=1.0 > 0 needs a diffusion_policy")):
        BCRegularisedActorLoss(actor, lin_critic(), None, bc_coef=1.0)
    with pytest.raises(ValueError, match="q_head must be 'first', 'min' or 'mean', got 'max'"):
        BCRegularisedActorLoss(actor, lin_critic(), never, q_head="max")


def test_bc_regularised_grads_only_reach_actor():
    actor = make_ddpg_actor(N, OD, hidden=8)
    critic = make_twin_critic(N, OD, hidden=8)
    policy = make_diffusion_policy(N, OD, T=3, hidden=8, depth=2)
    out = BCRegularisedActorLoss(actor, critic, policy, bc_coef=1.0)(_batch())
    (out["loss_q"] + out["loss_bc_reg"]).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters())
    assert all(p.grad is None for p in critic.parameters())
    assert all(p.grad is None for p in policy.parameters())
    assert out["bc_mse"] > 0
