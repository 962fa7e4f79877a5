"""Tests for MAAC: the attention critic (sdamarl.algorithms.attention), its SACLoss wiring
(sdamarl.algorithms.maac) and the recipe (recipes/maac.py): smoke run and exact resume."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import pytest
import torch
from recipe_runs import TINY, flat, load_recipe, loss_params
from tensordict import TensorDict

from sdamarl.algorithms import ALGORITHMS, MAAC
from sdamarl.algorithms.attention import AttentionCritic, make_attention_critic
from sdamarl.checkpoint import load_checkpoint
from sdamarl.evaluation import METRIC_KEYS
from sdamarl.networks import q_values

maac_recipe = load_recipe("maac")


def _leaky(z: float) -> float:
    return z if z > 0 else 0.01 * z


# ------------------------------------------------------------------------------------ attention
@pytest.mark.parametrize("n", [2, 4])
def test_weights_sum_to_one_over_the_others_and_zero_on_self(n):
    torch.manual_seed(0)
    net = AttentionCritic(n, obs_dim=5, hidden=16, heads=4)
    alpha = net.attention_weights(torch.randn(6, 2, n, 5), torch.rand(6, 2, n, 3) * 2 - 1)
    assert alpha.shape == (6, 2, n, 4, n)
    diag = alpha.diagonal(dim1=-3, dim2=-1)  # α[..., i, h, i]
    assert torch.equal(diag, torch.zeros_like(diag))
    torch.testing.assert_close(alpha.sum(-1), torch.ones(6, 2, n, 4))
    assert (alpha >= 0).all()
    if n == 2:  # one other agent: it gets all the weight
        assert torch.equal(alpha[..., 0, :, 1], torch.ones(6, 2, 4))
    else:  # four agents: the weights over the three others are not uniform (they depend on the input)
        assert not torch.allclose(alpha[..., 0, :, 1], torch.full((6, 2, 4), 1 / 3))


def _hand_set(net: AttentionCritic) -> None:
    """e = leaky(o + a), s = leaky(o), W_q = W_k = V = I (no bias), Q_i = Σ leaky(e_i + x_i) + 0.5."""
    eye = torch.eye(2)
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net.sa_encoder[0].weight[0] = torch.cat([eye, eye])  # [o, a] (4) → o + a (2)
        if net.s_encoder is not None:
            net.s_encoder[0].weight[0] = eye
        net.w_q.weight.copy_(eye)
        net.w_k.weight.copy_(eye)
        net.w_v.weight.copy_(eye)
        net.f1.weight[0] = torch.cat([eye, eye])  # [e, x] (4) → e + x (2)
        net.f2.weight[0] = torch.ones(2, 1)
        net.f2.bias.fill_(0.5)


OBS = [[0.5, -1.0], [1.0, 0.2], [-0.3, 0.8]]
ACT = [[0.1, 0.4], [-0.6, 0.5], [0.2, -1.5]]


@pytest.mark.parametrize("query", ["state", "state_action"])
@pytest.mark.parametrize("heads", [1, 2])
def test_hand_computed_attention_three_agents(heads, query):
    net = AttentionCritic(3, obs_dim=2, act_dim=2, hidden=2, heads=heads, query=query)
    _hand_set(net)
    # plain math: e_i = leaky(o_i + a_i), query s_i = leaky(o_i) (or e_i), head h holds dims idx[h]
    e = [[_leaky(o + a) for o, a in zip(oi, ai, strict=True)] for oi, ai in zip(OBS, ACT, strict=True)]
    s = [[_leaky(o) for o in oi] for oi in OBS] if query == "state" else e
    d = 2 // heads
    idx = [list(range(h * d, (h + 1) * d)) for h in range(heads)]
    alpha = [[[0.0] * 3 for _ in range(heads)] for _ in range(3)]
    x = [[0.0, 0.0] for _ in range(3)]
    for i in range(3):
        others = [j for j in range(3) if j != i]
        for h in range(heads):
            logit = {j: sum(s[i][c] * e[j][c] for c in idx[h]) / math.sqrt(d) for j in others}
            z = sum(math.exp(v) for v in logit.values())
            for j in others:
                alpha[i][h][j] = math.exp(logit[j]) / z
                for c in idx[h]:
                    x[i][c] += alpha[i][h][j] * _leaky(e[j][c])  # h(V e_j), V = I
    q = [sum(_leaky(e[i][c] + x[i][c]) for c in range(2)) + 0.5 for i in range(3)]
    obs, act = torch.tensor([OBS]), torch.tensor([ACT])
    torch.testing.assert_close(net.attention_weights(obs, act)[0], torch.tensor(alpha))
    torch.testing.assert_close(net(obs, act)[0, :, 0], torch.tensor(q))
    # agent 0, one head, state query: s_0 = (0.5, -0.01), e_1 = (0.4, 0.7), e_2 = (-0.001, -0.007):
    # logits 0.5·0.4 - 0.01·0.7 = 0.193 and -0.0005 + 0.00007 = -0.00043, over √d = √2: α_01 = σ(0.19343 / √2)
    if heads == 1 and query == "state":
        torch.testing.assert_close(
            net.attention_weights(obs, act)[0, 0, 0, 1],
            torch.tensor(1 / (1 + math.exp(-0.19343 / math.sqrt(2)))),
        )


def test_single_agent_has_no_others():
    net = AttentionCritic(1, obs_dim=2, act_dim=2, hidden=2, heads=2)
    _hand_set(net)
    obs, act = torch.tensor([[OBS[0]]]), torch.tensor([[ACT[0]]])
    alpha = net.attention_weights(obs, act)
    assert alpha.shape == (1, 1, 2, 1) and torch.equal(alpha, torch.zeros(1, 1, 2, 1))
    e = [_leaky(0.5 + 0.1), _leaky(-1.0 + 0.4)]  # x = 0: Q = Σ leaky(e) + 0.5
    torch.testing.assert_close(net(obs, act)[0, 0, 0], torch.tensor(sum(_leaky(v) for v in e) + 0.5))
    act2 = act.clone()
    act2[..., 0] = -0.9  # its own action still moves Q (through e_i in the output MLP)
    assert not torch.allclose(net(obs, act), net(obs, act2))


def test_permutation_equivariance_with_sharedloss_params():
    torch.manual_seed(1)
    obs, act = torch.randn(7, 4, 5), torch.rand(7, 4, 3) * 2 - 1
    perm = [0, 2, 1, 3]  # swap agents 1 and 2
    net = AttentionCritic(4, obs_dim=5, hidden=16, heads=4, share_params=True)
    q, qp = net(obs, act), net(obs[:, perm], act[:, perm])
    torch.testing.assert_close(qp[:, 0], q[:, 0])  # Q_0 and Q_3 do not care who is who among the others
    torch.testing.assert_close(qp[:, 3], q[:, 3])
    torch.testing.assert_close(qp[:, 1], q[:, 2])  # and the swapped agents swap their Q
    assert not torch.allclose(q[:, 1], q[:, 2])
    own = AttentionCritic(4, obs_dim=5, hidden=16, heads=4, share_params=False)  # per-agent encoders
    assert not torch.allclose(own(obs[:, perm], act[:, perm])[:, 0], own(obs, act)[:, 0])


def test_q_depends_on_other_agents_actions_and_own():
    torch.manual_seed(2)
    obs, act = torch.randn(7, 3, 5), torch.rand(7, 3, 3) * 2 - 1
    for share in (True, False):
        net = AttentionCritic(3, obs_dim=5, hidden=16, heads=4, share_params=share)
        q = net(obs, act)
        other, mine = act.clone(), act.clone()
        other[:, 2] = -other[:, 2]
        mine[:, 0] = -mine[:, 0]
        assert (net(obs, other)[:, 0] - q[:, 0]).abs().min() > 0  # centralised: sees a_2
        assert (net(obs, mine)[:, 0] - q[:, 0]).abs().min() > 0


def test_shapes_params_and_bad_input():
    critic = make_attention_critic(3, 5, hidden=8, heads=2, share_params=False)
    assert q_values(critic, torch.zeros(4, 6, 3, 5), torch.zeros(4, 6, 3, 3)).shape == (4, 6, 3, 1)
    net = critic.module
    assert net.sa_encoder[0].weight.shape == (3, 8, 8) and net.f1.weight.shape == (3, 16, 8)
    assert net.w_q.weight.shape == (8, 8)  # shared across agents
    shared = AttentionCritic(3, 5, hidden=8, heads=2, encoder_depth=2)
    assert shared.sa_encoder[1].weight.shape == (1, 8, 8) and len(shared.s_encoder) == 2
    assert AttentionCritic(3, 5, hidden=8, heads=2, query="state_action").s_encoder is None
    with pytest.raises(ValueError, match="hidden=10 must be a multiple of heads=4"):
        AttentionCritic(3, 5, hidden=10, heads=4)
    with pytest.raises(ValueError, match="query must be one of"):
        AttentionCritic(3, 5, hidden=8, heads=2, query="action")
    with pytest.raises(ValueError, match="heads"):
        AttentionCritic(3, 5, hidden=8, heads=0)
    with pytest.raises(ValueError, match=r"\[\*B, 3, dim\]"):
        net(torch.zeros(4, 2, 5), torch.zeros(4, 2, 3))


# ------------------------------------------------------------------------------------ SACLoss wiring
def _algo(n: int = 3, obs_dim: int = 7) -> MAAC:
    cfg = maac_recipe.configure(["network.actor_hidden=16", "network.critic_hidden=16", "algo.batch_size=8"])
    return MAAC(cfg, SimpleNamespace(n_agents=n, obs_dim=obs_dim))


def _batch(n: int = 3, obs_dim: int = 7, b: int = 8) -> TensorDict:
    g = torch.Generator().manual_seed(3)
    done = torch.zeros(b, n, 1, dtype=torch.bool)
    done[0] = True
    return TensorDict(
        {
            ("agents", "observation"): torch.randn(b, n, obs_dim, generator=g),
            ("agents", "action"): torch.rand(b, n, 3, generator=g) * 2 - 1,
            ("next", "agents", "observation"): torch.randn(b, n, obs_dim, generator=g),
            ("next", "agents", "reward"): torch.randn(b, n, 1, generator=g),
            ("next", "agents", "done"): done,
            ("next", "agents", "terminated"): done.clone(),
        },
        [b],
    )


def test_registered_and_config():
    assert ALGORITHMS["maac"] is MAAC
    cfg = maac_recipe.configure([])
    assert cfg.algorithm == "maac" and cfg.algo.attention_heads == 4 and cfg.algo.attention_query == "state"
    with pytest.raises(ValueError, match=r"algo\.attention_query"):
        maac_recipe.configure(["algo.attention_query=keys"])


def test_sacloss_twin_attention_critics_forward_backward():
    torch.manual_seed(4)
    algo = _algo()
    loss, learner = algo.loss, algo.make_learner(None)
    assert isinstance(algo.critic.module, AttentionCritic) and loss.num_qvalue_nets == 2
    out = loss(_batch())
    assert {"loss_qvalue", "loss_actor", "loss_alpha"} <= set(out.keys())
    qp = loss.qvalue_network_params
    w_q = qp["module", "w_q", "weight"]
    assert w_q.shape == (2, 16, 16) and not torch.equal(w_q[0], w_q[1])  # two independent copies
    names = ["w_q", "w_k", "w_v"]
    attn = [qp["module", m, "weight"] for m in names]
    grads = torch.autograd.grad(out["loss_qvalue"], attn)
    for name, g in zip(names, grads, strict=True):
        assert torch.isfinite(g).all() and (g.flatten(1).abs().sum(1) > 0).all(), name  # both copies
    actor = [p for p in loss.actor_network_params.values(True, True) if p.requires_grad]
    g_actor = torch.autograd.grad(out["loss_actor"], actor, allow_unused=True)
    assert any(g is not None and g.abs().sum() > 0 for g in g_actor)
    # one learner update moves the attention parameters of both critics
    before = w_q.detach().clone()
    log = learner.update({"replay": lambda: _batch()})
    assert {"maac/loss_qvalue", "maac/loss_actor", "maac/loss_alpha"} <= set(log)
    assert (loss.qvalue_network_params["module", "w_q", "weight"] - before).flatten(1).abs().sum(1).min() > 0


def test_sacloss_single_agent():
    torch.manual_seed(5)
    algo = _algo(n=1)
    algo.make_learner(None)  # the learner owns the target updates
    out = algo.loss(_batch(n=1))
    assert torch.isfinite(out["loss_qvalue"]) and torch.isfinite(out["loss_actor"])
    (out["loss_qvalue"] + out["loss_actor"]).backward()


# ------------------------------------------------------------------------------------ recipe
def test_smoke_run_and_exact_resume(tmp_path):
    a, b = tmp_path / "straight", tmp_path / "stopped"
    straight = maac_recipe.main([*TINY, f"out_dir={a}"])
    assert {*METRIC_KEYS, "mean_last_3"} <= set(straight)
    assert flat(json.loads((a / "metrics.json").read_text())) == pytest.approx(flat(straight), nan_ok=True)
    state = load_checkpoint(a)
    assert state["learner"]["updates"] > 0 and list(state["learner"]["losses"]) == ["maac"]
    assert any("w_q" in k for k in state["learner"]["losses"]["maac"])
    stopped = maac_recipe.main([*TINY, f"out_dir={b}", "stop_at=200"])
    assert stopped == {} and not (b / "metrics.json").exists()
    resumed = maac_recipe.main([f"resume={b}", "logger.progress=false"])
    assert flat(resumed) == pytest.approx(flat(straight), nan_ok=True, rel=0, abs=0)
    assert json.loads((b / "metrics.json").read_text()) == json.loads((a / "metrics.json").read_text())
    pa, pb = loss_params(a), loss_params(b)
    assert pa.keys() == pb.keys()
    for k in pa:
        assert torch.equal(pa[k], pb[k]), k
