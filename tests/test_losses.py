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


# ---------------------------------------------------------------- BC variants (issue 18)
class TableActor(nn.Module):
    """π(s) = A: one free action per (sample, agent), so ∂L/∂A is the per-row gradient."""

    def __init__(self, a: torch.Tensor) -> None:
        super().__init__()
        self.a = nn.Parameter(a.clone())

    def forward(self, obs):
        return self.a + 0.0 * obs[..., :1]


def table_actor(a: torch.Tensor) -> TensorDictModule:
    return TensorDictModule(TableActor(a), in_keys=[OBS], out_keys=[ACT])


def _table_setup(seed=11):
    g = _gen(seed)
    a = torch.rand(B, N, A, generator=g) * 2 - 1
    a_diff = torch.rand(B, N, A, generator=g) * 2 - 1
    return a, a_diff, table_actor(a)


def _bc_grad(loss, td):
    out = loss(td)
    (g,) = torch.autograd.grad(out["loss_bc_reg"], [loss.actor_network_params["module", "a"]])
    return out, g


@pytest.mark.parametrize("head", ["first", "min"])
def test_q_filter_by_hand(head):
    a, a_diff, actor = _table_setup()
    td, lam = _batch(), 0.3
    loss = BCRegularisedActorLoss(
        actor, lin_critic(), lambda obs: a_diff, bc_coef=lam, q_head=head, q_filter=True, diagnostics=True
    )
    out, grad = _bc_grad(loss, td)
    with torch.no_grad():
        q_t, q_pi = LinQ()(td[OBS], a_diff), LinQ()(td[OBS], a)
        if head == "first":
            q_t, q_pi = q_t[..., 0], q_pi[..., 0]
        else:
            q_t, q_pi = q_t.min(-1).values, q_pi.min(-1).values
        keep = q_t > q_pi  # [B, N]: the critic prefers the target
    assert 0 < int(keep.sum()) < keep.numel()  # both kinds of rows in the batch
    sq = ((a - a_diff) ** 2).sum(-1)
    torch.testing.assert_close(out["bc_mse"], (sq * keep).sum() / (B * N))  # divided by all rows
    torch.testing.assert_close(out["loss_bc_reg"], lam * (sq * keep).sum() / (B * N))
    hand = 2 * lam * (a - a_diff) * keep.unsqueeze(-1) / (B * N)
    torch.testing.assert_close(grad, hand)
    assert torch.equal(grad[~keep], torch.zeros_like(grad[~keep]))  # exactly zero
    # the accepted rows get the unfiltered loss's gradient, unscaled
    _, grad_all = _bc_grad(BCRegularisedActorLoss(actor, lin_critic(), lambda obs: a_diff, bc_coef=lam), td)
    torch.testing.assert_close(grad[keep], grad_all[keep])
    torch.testing.assert_close(out["q_prefers_target"], keep.float().mean())
    torch.testing.assert_close(out["bc_share"], keep.float().mean())
    torch.testing.assert_close(out["target_mse"], sq.mean())  # before the filter
    torch.testing.assert_close(out["action_norm"], a.norm(dim=-1).mean())
    torch.testing.assert_close(out["target_action_norm"], a_diff.norm(dim=-1).mean())


def test_q_filter_with_priority_weight():
    a, a_diff, actor = _table_setup()
    td = _batch()
    w = torch.tensor([0.5, 2.0, 1.0, 0.25])
    td["priority_weight"] = w
    loss = BCRegularisedActorLoss(actor, lin_critic(), lambda obs: a_diff, bc_coef=0.5, q_filter=True)
    out, grad = _bc_grad(loss, td)
    with torch.no_grad():
        keep = LinQ()(td[OBS], a_diff)[..., 0] > LinQ()(td[OBS], a)[..., 0]
    wk = w[:, None] * keep  # the mask multiplies each row's weight; Σ w over all rows divides
    sq = ((a - a_diff) ** 2).sum(-1)
    torch.testing.assert_close(out["bc_mse"], (wk * sq).sum() / (N * w.sum()))
    torch.testing.assert_close(grad, 2 * 0.5 * (a - a_diff) * wk.unsqueeze(-1) / (N * w.sum()))
    torch.testing.assert_close(
        out["loss_q"], -(w[:, None] * LinQ()(td[OBS], a)[..., 0]).sum() / (N * w.sum())
    )


def _never(obs):
    raise AssertionError("the diffusion policy must not be sampled with bc_target='stored'")


@pytest.mark.parametrize("source_shape", [(B,), (B, 1)])
def test_stored_target_on_source_one_rows_only(source_shape):
    a, _, actor = _table_setup()
    td = _batch()
    src = torch.tensor([0, 1, 1, 0])
    td["source"] = src.reshape(source_shape)
    # stored = A ± 0.2·w1/|w1|: Q_1 (= a·w1 + ...) prefers the stored action on the + rows only
    sign = -torch.ones(B, N)
    sign[1, 0] = sign[2, 1] = sign[0, 0] = 1.0  # (0, 0) is source 0: no BC term anyway
    w1 = LinQ().w1.detach()
    td[ACT] = a + 0.2 * sign.unsqueeze(-1) * w1 / w1.norm()
    stored, lam = td[ACT], 0.7
    loss = BCRegularisedActorLoss(
        actor, lin_critic(), _never, bc_coef=lam, bc_target="stored", diagnostics=True
    )
    assert loss.in_keys == [OBS, ACT, "source"]
    out, grad = _bc_grad(loss, td)
    one = (src == 1).float()[:, None]  # [B, 1]
    sq = ((a - stored) ** 2).sum(-1)
    # rows 1, 2 by hand: Σ_k ||A_bk − a_stored_bk||², over all B·N rows
    by_hand = (sq[1].sum() + sq[2].sum()) / (B * N)
    torch.testing.assert_close(out["bc_mse"], by_hand)
    torch.testing.assert_close(out["loss_bc_reg"], lam * by_hand)
    torch.testing.assert_close(grad, 2 * lam * (a - stored) * one.unsqueeze(-1) / (B * N))
    assert torch.equal(grad[src == 0], torch.zeros_like(grad[src == 0]))
    torch.testing.assert_close(out["bc_share"], torch.tensor(0.5))
    torch.testing.assert_close(out["target_mse"], (sq[1].sum() + sq[2].sum()) / (2 * N))
    torch.testing.assert_close(out["q_prefers_target"], torch.tensor(0.5))  # (1, 0), (2, 1) of 4
    # with the Q-filter: source 1 and preferred by the critic, i.e. rows (1, 0) and (2, 1)
    filt = BCRegularisedActorLoss(actor, lin_critic(), None, bc_coef=lam, bc_target="stored", q_filter=True)
    out, grad = _bc_grad(filt, td)
    m = torch.zeros(B, N, dtype=torch.bool)
    m[1, 0] = m[2, 1] = True
    torch.testing.assert_close(out["bc_mse"], (sq * m).sum() / (B * N))
    torch.testing.assert_close(grad, 2 * lam * (a - stored) * m.unsqueeze(-1) / (B * N))


def test_stored_target_without_source_one_rows():
    *_, actor = _table_setup()
    td = _batch()
    td["source"] = torch.zeros(B, dtype=torch.long)
    loss = BCRegularisedActorLoss(actor, lin_critic(), None, bc_target="stored", diagnostics=True)
    out, grad = _bc_grad(loss, td)
    assert out["bc_mse"] == 0 and torch.equal(grad, torch.zeros_like(grad))
    assert torch.isnan(out["q_prefers_target"]) and out["bc_share"] == 0  # no row has a target


def test_mixed_target():
    a, a_diff, actor = _table_setup()
    td = _batch()
    td["source"] = torch.tensor([1, 0, 0, 1])
    loss = BCRegularisedActorLoss(actor, lin_critic(), lambda obs: a_diff, bc_coef=1.0, bc_target="mixed")
    out, grad = _bc_grad(loss, td)
    target = a_diff.clone()
    target[[0, 3]] = td[ACT][[0, 3]]
    torch.testing.assert_close(out["bc_mse"], ((a - target) ** 2).sum(-1).mean())
    torch.testing.assert_close(grad, 2 * (a - target) / (B * N))


def test_bc_variants_bad_args_and_keys():
    actor = make_ddpg_actor(N, OD, hidden=8)
    with pytest.raises(
        ValueError, match=r"bc_target must be one of \('diffusion', 'stored', 'mixed'\), got 'ema'"
    ):
        BCRegularisedActorLoss(actor, lin_critic(), _never, bc_target="ema")
    with pytest.raises(ValueError, match="q_filter must be True or False, got 1"):
        BCRegularisedActorLoss(actor, lin_critic(), _never, q_filter=1)
    with pytest.raises(ValueError, match="diagnostics must be True or False, got 'yes'"):
        BCRegularisedActorLoss(actor, lin_critic(), _never, diagnostics="yes")
    with pytest.raises(ValueError, match="needs a diffusion_policy with bc_target='mixed'"):
        BCRegularisedActorLoss(actor, lin_critic(), None, bc_target="mixed")
    loss = BCRegularisedActorLoss(actor, lin_critic(), None, bc_target="stored")
    with pytest.raises(KeyError, match="reads \\['source'\\]"):
        loss(_batch())


def test_diagnostics_do_not_change_training():
    """Same outputs, gradients and random draws with diagnostics on or off (and the default is
    bit-identical to the paper's loss written out: −Q + λ‖π − a_diff‖²)."""
    actor = make_ddpg_actor(N, OD, hidden=8)
    critic = make_twin_critic(N, OD, hidden=8)
    policy = make_diffusion_policy(N, OD, T=3, hidden=8, depth=2)
    td = _batch()
    td["priority_weight"] = torch.tensor([0.5, 2.0, 1.0, 0.25])
    runs = []
    for diagnostics in (False, True):
        gen = _gen(4)
        torch.manual_seed(0)
        loss = BCRegularisedActorLoss(
            actor, critic, policy, bc_coef=0.4, generator=gen, diagnostics=diagnostics
        )
        out = loss(td)
        grads = torch.autograd.grad(out["loss_q"] + out["loss_bc_reg"], list(actor.parameters()))
        runs.append((out, grads, torch.rand(2, generator=gen), torch.rand(2)))
    (off, g_off, r_off, glob_off), (on, g_on, r_on, glob_on) = runs
    assert set(on.keys()) - set(off.keys()) == {
        "q_prefers_target",
        "bc_share",
        "target_mse",
        "action_norm",
        "target_action_norm",
    }
    for k in off.keys():
        assert torch.equal(off[k], on[k]), k
    assert all(torch.equal(x, y) for x, y in zip(g_off, g_on, strict=True))
    assert torch.equal(r_off, r_on) and torch.equal(glob_off, glob_on)
    with torch.no_grad():
        a = actor(TensorDict({OBS: td[OBS]}, [B]))[ACT]
        a_diff = policy.sample(td[OBS], generator=_gen(4))
        w = td["priority_weight"][:, None]
        bc = (w * ((a - a_diff) ** 2).sum(-1)).sum() / (N * w.sum())
    assert torch.equal(off["bc_mse"], bc)
    loss.bc_coef = 0.0  # no BC target: no diagnostics, nothing sampled
    assert "q_prefers_target" not in loss(td).keys()
