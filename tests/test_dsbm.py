"""DSBM (sdamarl.algorithms.dsbm, sdamarl.algorithms.switching_attention, recipes/dsbm.py): each part on
its own against hand numbers, then the recipe's smoke run and exact resume."""

from __future__ import annotations

import json
import math
import re

import pytest
import torch
from omegaconf import OmegaConf
from recipe_runs import ROOT, TINY, load_recipe, loss_params
from tensordict import TensorDict

from envs import AUVTrackingEnv
from sdamarl.algorithms.dsbm import DSBM, DSBM_CHOICES, EarlyPhaseShaping, ResamplingSwitch, uniform_sample
from sdamarl.algorithms.switching_attention import (
    GATE_MODES,
    ObservationSlots,
    SwitchingAttentionActor,
    gated_mix,
    ramp,
)
from sdamarl.checkpoint import load_checkpoint
from sdamarl.collect import make_env
from sdamarl.evaluation import METRIC_KEYS
from sdamarl.loop import configure
from sdamarl.replay import SourceTaggedReplayBuffer

dsbm_recipe = load_recipe("dsbm")
ATTENTION = ("query", "slot", "w_q", "w_k", "w_v", "combine")


def _actor(gate: str = "scheduled", **kw) -> SwitchingAttentionActor:
    torch.manual_seed(0)
    slots = ObservationSlots(n_targets=2, n_neighbours=2, n_obstacles=1)  # obs_dim 10+9+7+14+4+1 = 45
    return SwitchingAttentionActor(slots, n_agents=3, hidden=8, depth=2, heads=2, gate=gate, **kw)


def _algo(*extra: str) -> tuple[DSBM, AUVTrackingEnv]:
    torch.manual_seed(0)
    cfg = configure(ROOT / "recipes" / "dsbm.yaml", [*TINY, *extra])
    env = make_env(cfg.env, 4, seed=0)
    return DSBM(cfg, env), env


# ------------------------------------------------------------------------------------ the gate
def test_gate_values_for_each_mode():
    obs = torch.randn(5, 3, 45)
    assert torch.equal(_actor("attention").gate(obs), torch.ones(5, 3, 1))
    assert torch.equal(_actor("plain").gate(obs), torch.zeros(5, 3, 1))
    sched = _actor("scheduled", scheduled_gate=0.3)
    assert torch.equal(sched.gate(obs), torch.full((5, 3, 1), 0.3))
    learned = _actor("learned", gate_init=0.2)  # w = 0 at the start: σ(logit 0.2) = 0.2 for any o
    torch.testing.assert_close(learned.gate(obs), torch.full((5, 3, 1), 0.2))
    with torch.no_grad():  # input-dependent: w = e_0, b = 0 → g = σ(o_0); σ(ln 3) = 3/4
        learned.gate_layer.weight.zero_()
        learned.gate_layer.weight[:, 0, 0] = 1.0
        learned.gate_layer.bias.zero_()
    o = torch.zeros(1, 3, 45)
    o[0, :, 0] = torch.tensor([math.log(3), 0.0, -math.log(3)])
    torch.testing.assert_close(learned.gate(o).flatten(), torch.tensor([0.75, 0.5, 0.25]))


def test_scheduled_ramp_by_hand_and_after_batch():
    assert [ramp(f, start=100, length=200) for f in (0, 100, 200, 300, 1000)] == [0.0, 0.0, 0.5, 1.0, 1.0]
    assert ramp(150, start=100, length=100, g_from=1.0, g_to=0.0) == 0.5
    algo, env = _algo(
        "algo.attention.gate=scheduled", "algo.attention.ramp_start=100", "algo.attention.ramp_frames=200"
    )
    obs = torch.zeros(2, env.n_agents, env.obs_dim)
    assert algo.network.gate(obs).unique().tolist() == [0.0]
    for frames, g in ((200, 0.5), (250, 0.75), (400, 1.0)):
        algo.after_batch({"frames": frames})
        assert algo.network.scheduled_gate == g
        assert algo.eval_policy.module.gate(obs).unique().tolist() == [g]
        assert algo.loss.actor_network.module.scheduled_gate == g  # the target actor reads it too


def test_convex_mix_by_hand_and_in_the_actor():
    assert gated_mix(0.25, torch.tensor([2.0]), torch.tensor([4.0])).item() == 3.5
    assert gated_mix(
        torch.tensor([0.0, 1.0]), torch.tensor([2.0, 2.0]), torch.tensor([4.0, 4.0])
    ).tolist() == [4, 2]
    net, obs = _actor("scheduled", scheduled_gate=0.25), torch.randn(7, 2, 3, 45)
    c, p = net.attend(obs)[0], net.plain_features(obs)
    out = net(obs)
    torch.testing.assert_close(out, torch.tanh(net.head(0.25 * c + 0.75 * p)))
    assert out.shape == (7, 2, 3, 3) and out.abs().max() < 1
    net.scheduled_gate = 1.0
    torch.testing.assert_close(net(obs), torch.tanh(net.head(c)))


# ------------------------------------------------------------------------------------ slots
def _placed_4v2() -> AUVTrackingEnv:
    """4 AUVs at 150 m depth: AUV0 (0, 0), AUV1 (100, 0) moving +x at 1 m/s, AUV2 (0, 300) moving -y,
    AUV3 (-700, 0); target 0 at (200, 0) moving +x at 0.5 m/s, target 1 at (0, 100) at rest; AUVs 0, 1
    track target 0, AUVs 2, 3 target 1; obstacles at (0, 0, -350) r 30 and (500, 500, -300) r 20."""
    env = AUVTrackingEnv(
        scenario="4v2",
        num_envs=1,
        seed=0,
        n_obstacles=2,
        current_strength=0.0,
        sonar={"fluctuation_db": 0.0, "measurement_noise": False},
    )
    env.reset()
    st = env._state
    st["pos"] = torch.tensor([[[0.0, 0, -150], [100, 0, -150], [0, 300, -150], [-700, 0, -150]]])
    st["vel"] = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [0, -1, 0], [0, 0, 0]]])
    st["tgt_pos"] = torch.tensor([[[200.0, 0, -150], [0, 100, -150]]])
    st["tgt_vel"] = torch.tensor([[[0.5, 0, 0], [0, 0, 0]]])
    st["assigned"] = torch.tensor([[0, 0, 1, 1]])
    st["obs_centre"] = torch.tensor([[[0.0, 0, -350], [500, 500, -300]]])
    st["obs_radius"] = torch.tensor([[30.0, 20.0]])
    return env


def test_slots_are_the_env_observations_entities():
    env = _placed_4v2()
    obs = env._observe(with_reward=False)["agents", "observation"]  # [1, 4, 56]
    slots = ObservationSlots.from_env(env)
    assert (slots.n_targets, slots.n_neighbours, slots.n_obstacles, slots.obs_dim) == (2, 3, 2, 56)
    net = SwitchingAttentionActor(slots, n_agents=4, hidden=8, heads=2)
    ent, present = net.entities(obs)
    feats, kind = ent[0, ..., :9], ent[0, ..., 9:]
    vs, e = env.top_speed, math.exp
    gap1 = math.sqrt(500**2 + 500**2 + 150**2) - 20
    want0 = [  # AUV0, by hand (/2000 m, /top speed): assigned target, other target, 3 neighbours, 2 obstacles
        [0.1, 0, 0, 0.5 / vs, 0, 0, 1.0, float(obs[0, 0, 17]), 0.0],
        [0, 0.05, 0, 0, 0, 0, 1.0, 0, 0],
        [0.05, 0, 0, 1 / vs, 0, 0, e(-100 / 80), 0, 0],
        [0, 0.15, 0, 0, -1 / vs, 0, e(-300 / 80), 0, 0],
        [-0.35, 0, 0, 0, 0, 0, e(-700 / 80), 0, 0],
        [0, 0, -0.1, 0, 0, 0, e(-170 / 80), 0, 0],
        [0.25, 0.25, -0.075, 0, 0, 0, e(-gap1 / 80), 0, 0],
    ]
    torch.testing.assert_close(feats[0], torch.tensor(want0), atol=1e-5, rtol=1e-5)
    assert obs[0, 0, 17] > 0  # the EM feature of a detected target
    # AUV2 tracks target 1: it comes first, target 0 is the "other" slot
    torch.testing.assert_close(feats[2, 0, :3], torch.tensor([0, -0.1, 0]), atol=1e-6, rtol=0)
    torch.testing.assert_close(feats[2, 1, :3], torch.tensor([0.1, -0.15, 0]), atol=1e-6, rtol=0)
    types = torch.tensor([0, 1, 2, 2, 2, 3, 3])
    assert torch.equal(kind.argmax(-1), types.expand(4, 7)) and torch.equal(kind.sum(-1), torch.ones(4, 7))
    assert present.all()
    assert slots.ego_index().tolist() == [*range(10), 55]


@pytest.mark.parametrize("share", [True, False])
def test_attention_equals_the_per_slot_formula(share):
    """β = softmax_s((W_q u + b_q)·(W_k z_s)/√d), x = Σ_s β (W_v z_s + b_v), with every slot projected."""
    net = _actor("attention", share_params=share)
    obs = torch.randn(4, 3, 45)
    obs[..., 25] = torch.tensor([1.0, 0.0, 1.0])  # AUV1 does not detect the other target

    def layer(lin, x):  # AgentLinear on [B, N, (S,) in], agent by agent
        w, b = lin.weight.expand(3, -1, -1), lin.bias
        y = torch.stack([x[:, i] @ w[i] for i in range(3)], dim=1)
        return y if b is None else y + b.expand(3, -1).reshape(1, 3, *[1] * (x.ndim - 3), -1)

    u = torch.relu(layer(net.query, obs[..., net.slots.ego_index()]))
    slots, present = net.entities(obs)
    z = torch.relu(layer(net.slot, slots))
    q, k, v = layer(net.w_q, u), layer(net.w_k, z), layer(net.w_v, z)
    c_ref, beta_ref = [], []
    for h in range(2):  # heads of d = 4
        hd = slice(4 * h, 4 * h + 4)
        logits = torch.einsum("bnd,bnsd->bns", q[..., hd], k[..., hd]) / 2.0
        beta = torch.softmax(logits.masked_fill(~present, float("-inf")), -1)
        beta_ref.append(beta)
        c_ref.append(torch.einsum("bns,bnsd->bnd", beta, v[..., hd]))
    c_ref = torch.relu(layer(net.combine, torch.cat([u, *c_ref], -1)))
    c, beta = net.attend(obs)
    torch.testing.assert_close(beta, torch.stack(beta_ref, -2))
    torch.testing.assert_close(c, c_ref)


def test_undetected_targets_are_masked_and_layouts_are_checked():
    net = _actor("attention")  # T = 2: slot 1 is the other target, its flag at column 19 + 6 = 25
    obs = torch.randn(6, 3, 45)
    obs[..., 25] = torch.tensor([1.0, 0.0, 1.0])
    beta = net.attention_weights(obs)  # [6, 3, heads, 5]
    assert beta.shape == (6, 3, 2, 5)
    torch.testing.assert_close(beta.sum(-1), torch.ones(6, 3, 2))
    assert torch.equal(beta[:, 1, :, 1], torch.zeros(6, 2)) and (beta[:, 0, :, 1] > 0).all()

    class Env:  # the env reports one more obstacle feature than the slots account for
        n_targets, n_neighbours, n_obstacles_observed, obs_dim = 2, 2, 1, 46

    with pytest.raises(ValueError, match=re.escape("obs_dim=45, env.obs_dim=46")):
        ObservationSlots.from_env(Env)
    with pytest.raises(ValueError, match=r"\[\*B, 3, 45\]"):
        net(torch.zeros(4, 3, 44))


# ------------------------------------------------------------------------------------ gradients
def _grads(net: SwitchingAttentionActor, obs: torch.Tensor) -> dict[str, float]:
    net.zero_grad(set_to_none=True)
    net(obs).square().sum().backward()
    out: dict[str, float] = {}
    for name, p in net.named_parameters():
        group = name.split(".")[0]
        out[group] = out.get(group, 0.0) + (0.0 if p.grad is None else p.grad.abs().sum().item())
    return out


def test_gradients_reach_the_branches_the_gate_opens():
    obs = torch.randn(16, 3, 45)
    net = _actor("scheduled")
    for g, att_on, plain_on in ((0.0, False, True), (1.0, True, False), (0.5, True, True)):
        net.scheduled_gate = g
        grads = _grads(net, obs)
        for name in ATTENTION:
            assert (grads[name] > 0) == att_on, (g, name, grads[name])
        assert (grads["plain"] > 0) == plain_on and grads["head"] > 0
    learned = _grads(_actor("learned"), obs)
    assert all(learned[k] > 0 for k in (*ATTENTION, "plain", "gate_layer", "head"))
    off = _actor("plain")  # a plain MLP actor: no attention parameters at all
    assert {n.split(".")[0] for n, _ in off.named_parameters()} == {"plain", "head"}
    assert {n.split(".")[0] for n, _ in _actor("attention").named_parameters()} == {*ATTENTION, "head"}


# ------------------------------------------------------------------------------------ resampling
def test_switch_rule_on_a_hand_made_reward_sequence():
    # patience 3, min_delta 0.1: best 1.0 (0), stall (1), best 1.2 (2), stall 1, 2, 3 (3-5: 1.29 is not
    # > 1.3) → switch at 5; best 2.0 (6), stall 1, 2, 3 (7-9: 2.05 is not > 2.1) → switch back at 9
    rewards = [1.0, 1.05, 1.2, 1.25, 1.29, 1.28, 2.0, 1.9, 1.95, 2.05, 2.5]
    s = ResamplingSwitch("prioritised", patience=3, min_delta=0.1)
    switched, schemes = [], []
    for i, r in enumerate(rewards):
        if s.observe(r):
            switched.append(i)
        schemes.append(s.scheme[0].upper())
    assert switched == [5, 9] and s.switches == 2
    assert "".join(schemes) == "PPPPPUUUUPP"
    assert s.best == 2.5 and s.stall == 0
    # the state after batch 7 continues exactly as the uninterrupted switch did
    a = ResamplingSwitch("prioritised", patience=3, min_delta=0.1)
    for r in rewards[:8]:
        a.observe(r)
    b = ResamplingSwitch("uniform", patience=3, min_delta=0.1)
    b.load_state_dict(a.state_dict())
    assert [b.observe(r) for r in rewards[8:]] == [False, True, False] and b.state_dict() == s.state_dict()


def test_uniform_draw_ignores_priorities_and_the_prioritised_draw_does_not():
    rb = SourceTaggedReplayBuffer(capacity=100, alpha=1.0, batch_size=8, seed=0)
    rb.extend(TensorDict({"x": torch.arange(50.0)}, [50]), source=0)
    stored = TensorDict({"index": torch.arange(50), "source": torch.zeros(50, dtype=torch.long)}, [50])
    rb.update_priority(stored, torch.tensor([1e4] + [1e-4] * 49))  # item 0 holds ~all the mass
    per = rb.sample(400)
    assert (per["index"] == 0).float().mean() > 0.95
    uni = uniform_sample(rb, 400)
    assert (uni["index"] == 0).float().mean() < 0.1 and uni["index"].unique().numel() > 40
    assert torch.equal(uni["x"], uni["index"].float()) and torch.equal(
        uni["source"], torch.zeros(400, dtype=torch.long)
    )
    assert torch.equal(uni["priority_weight"], torch.ones(400))
    state = rb.generator.get_state()
    again = uniform_sample(rb, 400)
    rb.generator.set_state(state)
    assert torch.equal(uniform_sample(rb, 400)["index"], again["index"])  # the buffer's own generator


def test_process_batch_feeds_the_switch_the_raw_batch_reward():
    algo, env = _algo("algo.resampling.patience=1", "algo.shaping.apply=store", "algo.shaping.weight=5.0")
    rb = algo.make_buffer()
    batch = env.rollout(3, algo.actor)
    raw = batch["next", "agents", "reward"].clone()
    logs = algo.process_batch(batch, rb)
    assert logs["replay/prioritised"] == 1.0 and algo.resampling.best == pytest.approx(raw.mean().item())
    logs = algo.process_batch(batch, rb)  # the same reward again: no improvement, patience 1 → switch
    assert logs["replay/prioritised"] == 0.0 and logs["replay/switches"] == 1.0
    assert torch.equal(
        batch["next", "agents", "reward"], raw
    )  # the batch (train/reward) keeps the raw reward
    assert algo.draw(rb, 4)["priority_weight"].eq(1).all()


# ------------------------------------------------------------------------------------ shaping
def test_shaping_term_and_weight_by_hand():
    sh = EarlyPhaseShaping(weight=2.0, frames=1000, gamma=0.95)
    obs, nxt = torch.zeros(2, 1, 20), torch.zeros(2, 1, 20)
    obs[..., 10:13] = torch.tensor([0.3, 0.4, 0.0])  # Φ = −0.5
    nxt[..., 10:13] = torch.tensor([0.06, 0.08, 0.0])  # Φ' = −0.1
    td = TensorDict(
        {
            ("agents", "observation"): obs,
            ("next", "agents", "observation"): nxt,
            ("next", "agents", "terminated"): torch.tensor([[[False]], [[True]]]),
            ("next", "agents", "reward"): torch.full((2, 1, 1), -1.0),
        },
        [2],
    )
    # F = 0.95 · (−0.1) + 0.5 = 0.405; terminated: F = 0 + 0.5
    torch.testing.assert_close(sh.term(td).flatten(), torch.tensor([0.405, 0.5]))
    assert [sh.weight_at(f) for f in (0, 250, 500, 1000, 5000)] == [2.0, 1.5, 1.0, 0.0, 0.0]
    shaped = sh.shape(td.clone(), sh.weight_at(250))  # r + 1.5 F
    torch.testing.assert_close(shaped["next", "agents", "reward"].flatten(), torch.tensor([-0.3925, -0.25]))
    assert sh.shape(td, 0.0) is td


@pytest.mark.parametrize("apply", ["store", "sample"])
def test_shaped_rewards_stored_or_sampled(apply):
    algo, env = _algo(f"algo.shaping.apply={apply}", "algo.shaping.weight=3.0", "algo.shaping.frames=400")
    rb = algo.make_buffer()
    algo.after_batch({"frames": 100})  # w = 3 (1 − 100/400) = 2.25
    batch = env.rollout(3, algo.actor)
    raw = batch["next", "agents", "reward"].clone()
    assert algo.process_batch(batch, rb)["shaping/weight"] == 2.25
    flat = algo.transitions(batch.clone())
    shaped = raw.reshape(flat.batch_size[0], env.n_agents, 1) + 2.25 * algo.shaping.term(flat)
    stored = rb.buffer(0).storage[: len(rb)]["next", "agents", "reward"]
    torch.testing.assert_close(stored, shaped if apply == "store" else flat["next", "agents", "reward"])
    algo.resampling.prioritised = False
    torch.manual_seed(0)
    drawn = algo.draw(rb, 5)
    expect = shaped[drawn["index"]]  # the sample is shaped once, whichever way it was stored
    torch.testing.assert_close(drawn["next", "agents", "reward"], expect)


# ------------------------------------------------------------------------------------ config
@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("algo.attention.gate", "sometimes"),
        ("algo.resampling.start", "random"),
        ("algo.shaping.apply", "never"),
        ("algo.loss_function", "l3"),
    ],
)
def test_bad_enum_values_raise_naming_the_key(key, value):
    with pytest.raises(ValueError, match=re.escape(f"bad value for '{key}': '{value}'")):
        dsbm_recipe.configure([f"{key}={value}"])
    if key != "algo.loss_function":  # the algorithm checks its own keys when built without the recipe
        cfg = configure(ROOT / "recipes" / "dsbm.yaml", TINY)
        OmegaConf.update(cfg, key, value)
        env = make_env(cfg.env, 2, seed=0)
        with pytest.raises(ValueError, match=re.escape(f"'{key}'")):
            DSBM(cfg, env)


def test_every_enum_value_is_accepted_from_the_command_line():
    """Plain words on the command line (YAML would read on/off/yes/no as booleans)."""
    for key, allowed in DSBM_CHOICES.items():
        for value in allowed:
            assert OmegaConf.select(dsbm_recipe.configure([f"{key}={value}"]), key) == value
    for gate in GATE_MODES:
        algo, _ = _algo(f"algo.attention.gate={gate}")
        assert algo.network.mode == gate


@pytest.mark.parametrize(
    ("arg", "match"),
    [
        ("algo.resampling.patience=0", "algo.resampling.patience"),
        ("algo.resampling.min_delta=-1.0", "algo.resampling.min_delta"),
        ("algo.shaping.weight=-0.5", "algo.shaping.weight"),
        ("algo.shaping.frames=0", "algo.shaping.frames"),
        ("algo.attention.heads=3", "multiple of heads=3"),
        ("algo.attention.gate_init=1.0", "gate_init must be in"),
    ],
)
def test_bad_numbers_raise(arg, match):
    with pytest.raises(ValueError, match=re.escape(match)):
        _algo(arg)


# ------------------------------------------------------------------------------------ runs
RUNS = {
    "learned-sample": ["algo.resampling.patience=2", "algo.shaping.frames=300"],
    "scheduled-store": [
        "algo.attention.gate=scheduled",
        "algo.attention.ramp_start=100",
        "algo.attention.ramp_frames=200",
        "algo.resampling.start=uniform",
        "algo.resampling.patience=2",
        "algo.shaping.apply=store",
        "algo.shaping.frames=300",
    ],
}


@pytest.mark.parametrize("run", sorted(RUNS))
def test_recipe_smoke_and_exact_resume(tmp_path, run):
    args = [*TINY, *RUNS[run], "threads=1"]
    straight = dsbm_recipe.main([*args, f"out_dir={tmp_path / 'a'}"])
    assert set(METRIC_KEYS) <= set(straight) and "mean_last_3" in straight
    logs = tmp_path / "a" / "logs"
    for name in ("shaping/weight", "replay/prioritised", "replay/switches", "attention/gate"):
        assert list(logs.rglob(f"{name}.csv")), name
    assert dsbm_recipe.main([*args, f"out_dir={tmp_path / 'b'}", "stop_at=200"]) == {}
    mid = load_checkpoint(tmp_path / "b")["algorithm"]
    resumed = dsbm_recipe.main([f"resume={tmp_path / 'b'}", "logger.progress=false"])
    assert json.dumps(resumed, sort_keys=True) == json.dumps(straight, sort_keys=True)
    a, b = loss_params(tmp_path / "a"), loss_params(tmp_path / "b")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    end_a, end_b = load_checkpoint(tmp_path / "a")["algorithm"], load_checkpoint(tmp_path / "b")["algorithm"]
    assert end_a["resampling"] == end_b["resampling"] and end_a["frames"] == end_b["frames"] == 400
    assert (
        end_a["resampling"]["switches"] > mid["resampling"]["switches"] >= 0
    )  # a switch after the resume point
    if run == "scheduled-store":
        assert mid["scheduled_gate"] == 0.5 and end_a["scheduled_gate"] == 1.0
