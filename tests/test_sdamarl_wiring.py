"""How the learner and the loop wire SDA-MARL together (issue items 9-11), checked by hand.

Each test computes the expected effect independently: target parameters after a soft update
from the parameters before and after the step, importance weights against a batch that leaves a
sample out, the harvest against hand-placed positions whose labels are worked out by hand.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from recipe_runs import build_algorithm
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from sdamarl.algorithms import SDAMARL
from sdamarl.algorithms.sdamarl import make_harvest_policy, store_harvest, store_transitions
from sdamarl.collect import make_env
from sdamarl.config import load_config
from sdamarl.diffusion import make_diffusion_policy
from sdamarl.labels import QualityLabeller
from sdamarl.losses import BCRegularisedActorLoss, TwinQLoss
from sdamarl.networks import make_critic, make_ddpg_actor, q_values
from sdamarl.replay import SourceTaggedReplayBuffer

ROOT = Path(__file__).resolve().parents[1]
N, OD = 2, 27  # the 2v1 world without obstacles
OBS, ACT = ("agents", "observation"), ("agents", "action")
TAU = 0.05


def _cfg(*extra: str):
    return load_config(
        ROOT / "recipes" / "sdamarl.yaml",
        [
            "network.actor_hidden=8",
            "network.critic_hidden=8",
            "network.eps_hidden=8",
            "algo.batch_size=16",
            "algo.diffusion_steps=3",
            "algo.num_candidates=2",
            f"algo.tau={TAU}",
            "algo.ema_start=2",
            "algo.ema_interval=2",
            "algo.ema_decay=0.9",
            *extra,
        ],
        defaults="defaults.yaml",
    )


def _transitions(n: int, seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            OBS: torch.randn(n, N, OD, generator=g),
            ACT: torch.rand(n, N, 3, generator=g) * 2 - 1,
            ("next", "agents", "observation"): torch.randn(n, N, OD, generator=g),
            ("next", "agents", "reward"): torch.randn(n, N, 1, generator=g),
            ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "agents", "terminated"): torch.zeros(n, N, 1, dtype=torch.bool),
            ("next", "agents", "done"): torch.zeros(n, N, 1, dtype=torch.bool),
        },
        [n],
    )


class _Run:
    """An SDA-MARL algorithm on a tiny world, its learner and a buffer of random transitions."""

    def __init__(self, *extra: str) -> None:
        torch.manual_seed(0)
        cfg = _cfg(*extra)
        env = make_env({"scenario": "2v1", "n_obstacles": 0, "compile_physics": False}, 2, seed=0)
        assert env.obs_dim == OD
        self.algo = SDAMARL(cfg, env)
        self.rb = self.algo.make_buffer()
        self.rb.extend(_transitions(64, 1), source=0)
        self.rb.extend(_transitions(32, 2), source=1)
        self.learner = self.algo.make_learner(self.rb)
        self.sources = self.algo.sources(self.rb)

    def update(self) -> None:
        self.learner.update(self.sources)


def _snap(params) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in params.flatten_keys().items()}


def _assert_soft_updated(before: dict, target_after, source_after) -> None:
    """θ'_new = (1 − τ) θ'_old + τ θ_new, from the snapshots (not from the project's update)."""
    tgt, src = _snap(target_after), _snap(source_after)
    for k, old in before.items():
        torch.testing.assert_close(tgt[k], (1 - TAU) * old + TAU * src[k], rtol=0, atol=1e-6)


def _assert_same(before: dict, params) -> None:
    now = _snap(params)
    for k, v in before.items():
        assert torch.equal(now[k], v), k


# ------------------------------------------------------------------------------------ algo.base
def test_maddpg_base_has_one_critic_no_smoothing_no_delay():
    run = _Run("algo.base=maddpg")
    learner = run.algo
    q = q_values(learner.critic, torch.zeros(3, N, OD), torch.zeros(3, N, 3))
    assert q.shape == (3, N, 1)  # one centralised critic per agent
    assert learner.critic_loss.policy_noise == 0.0 and learner.steps[1].every == 1
    # the diffusion agents keep their twin critics (eq27)
    assert q_values(learner.d_critic, torch.zeros(3, N, OD), torch.zeros(3, N, 3)).shape == (3, N, 2)


def test_matd3_base_has_twin_critics_smoothing_and_delay():
    run = _Run("algo.base=matd3")
    learner = run.algo
    assert q_values(learner.critic, torch.zeros(3, N, OD), torch.zeros(3, N, 3)).shape == (3, N, 2)
    assert learner.critic_loss.policy_noise == 0.2 and learner.critic_loss.noise_clip == 0.5
    assert learner.steps[1].every == 2
    # an explicit value beats the base's default
    run = _Run("algo.base=maddpg", "algo.policy_delay=3", "algo.target_policy_noise=0.1")
    learner = run.algo
    assert learner.steps[1].every == 3 and learner.critic_loss.policy_noise == 0.1


def test_maddpg_target_is_the_single_target_critic_at_the_target_actor():
    """y = r + γ Q'(s', μ'(s')) with one critic: checked against a hand evaluation."""
    torch.manual_seed(0)
    critic, actor = make_critic(N, OD, hidden=8, num_q=1), make_ddpg_actor(N, OD, hidden=8)
    loss = TwinQLoss(critic, actor_network=actor, gamma=0.9)
    td = _transitions(4, 3)
    a_next = actor(TensorDict({OBS: td["next", "agents", "observation"]}, [4]))[
        ACT
    ]  # target = online at creation
    q_next = q_values(critic, td["next", "agents", "observation"], a_next)
    expected = td["next", "agents", "reward"] + 0.9 * q_next
    torch.testing.assert_close(loss.target_value(td), expected)


# ------------------------------------------------------------------------------------ targets
def test_target_actor_follows_the_policy_delay_and_critic_target_its_steps():
    run = _Run("algo.base=matd3", "algo.diffusion=false")
    learner = run.algo
    loss = learner.critic_loss
    for update in range(3):  # policy_delay 2: the actor steps on updates 0 and 2
        tq, ta, actor = (
            _snap(loss.target_qvalue_network_params),
            _snap(loss.target_actor_network_params),
            _snap(loss.actor_network_params),
        )
        run.update()
        _assert_soft_updated(tq, loss.target_qvalue_network_params, loss.qvalue_network_params)
        if update % 2 == 0:
            _assert_soft_updated(ta, loss.target_actor_network_params, loss.actor_network_params)
            assert any(not torch.equal(v, actor[k]) for k, v in _snap(loss.actor_network_params).items())
        else:  # no actor step: neither the actor nor its target moves
            _assert_same(ta, loss.target_actor_network_params)
            _assert_same(actor, loss.actor_network_params)


def test_diffusion_critic_target_moves_only_when_the_diffusion_agents_step():
    run = _Run("algo.diffusion_interval=2")
    learner = run.algo
    loss = learner.d_critic_loss
    for update in range(3):
        before = _snap(loss.target_qvalue_network_params)
        run.update()
        if update % 2 == 0:
            _assert_soft_updated(before, loss.target_qvalue_network_params, loss.qvalue_network_params)
        else:
            _assert_same(before, loss.target_qvalue_network_params)
    assert learner.diffusion_updates == 2


def test_ema_schedule_and_bc_switch():
    """Hard copy before ema_start (2), then θ_ema ← 0.9 θ_ema + 0.1 θ every 2nd diffusion update;
    the DDPG actor's BC term is off until ema_start diffusion updates."""
    run = _Run("algo.diffusion_interval=1", "algo.bc_weight=0.3")
    learner = run.algo
    ema, pol = learner.ema_policy, learner.policy
    run.update()  # diffusion update 1 < ema_start: copy
    for (k, e), p in zip(ema.named_parameters(), pol.parameters(), strict=True):
        assert torch.equal(e, p), k
    assert learner.actor_loss.bc_coef == 0.0
    before = {k: v.clone() for k, v in ema.named_parameters()}
    run.update()  # diffusion update 2: 2 % 2 == 0 -> one EMA step
    for k, p in pol.named_parameters():
        torch.testing.assert_close(
            dict(ema.named_parameters())[k], 0.9 * before[k] + 0.1 * p, rtol=0, atol=1e-6
        )
    assert learner.actor_loss.bc_coef == 0.3
    before = {k: v.clone() for k, v in ema.named_parameters()}
    run.update()  # diffusion update 3: no EMA step
    for k, e in ema.named_parameters():
        assert torch.equal(e, before[k]), k


def _diffusion_batches(run: _Run, updates: int = 3) -> tuple[list, list]:
    """The ``source`` column of every batch the diffusion actor and the diffusion critic saw."""
    actor_seen, critic_seen = [], []
    _seen_by(run.algo.diffusion_loss, actor_seen)
    _seen_by(run.algo.d_critic_loss, critic_seen)
    for _ in range(updates):
        run.update()
    assert len(actor_seen) == len(critic_seen) == updates
    return actor_seen, critic_seen


def test_diffusion_agents_draw_from_source_one_only():
    """With supervision the diffusion losses see harvested transitions only (Alg. 3 line 17)."""
    run = _Run("algo.diffusion_interval=1")
    learner = run.algo
    harvested = _transitions(32, 2)[OBS]
    seen = []
    original = learner.diffusion_loss.forward
    learner.diffusion_loss.forward = lambda td, **kw: (seen.append(td[OBS]), original(td, **kw))[1]
    for _ in range(3):
        run.update()
    flat = harvested.flatten(1)
    for obs in seen:
        # every row of every diffusion batch is one of the 32 source-1 observations
        assert (obs.flatten(1)[:, None] == flat[None]).all(-1).any(-1).all()


@pytest.mark.parametrize(
    ("extra", "both_sources"),
    [
        ((), False),  # null with supervision: harvested (line 17)
        (("algo.diffusion_batch=harvested",), False),
        (("algo.diffusion_batch=mixed",), True),  # decoupled: the replay, labels still on
        (("algo.supervised=false",), True),  # null without supervision: the replay
    ],
)
def test_diffusion_batch_chooses_what_the_diffusion_agents_learn_from(extra, both_sources):
    """``algo.diffusion_batch``: the diffusion actor and critic both draw source 1 only
    (``harvested``) or the replay's two sources (``mixed``, 64 of 96 rows source 0); ``mixed``
    keeps the labeller, so the harvest still fills source 1 for the normal agents' BC rows."""
    run = _Run("algo.diffusion_interval=1", *extra)
    actor_seen, critic_seen = _diffusion_batches(run)
    rows = torch.cat(actor_seen + critic_seen)
    if both_sources:
        assert (rows == 0).any() and (rows == 1).any()
    else:
        assert (rows == 1).all()
    assert (run.algo.labeller is not None) == ("algo.supervised=false" not in extra)


def test_diffusion_batch_harvested_needs_supervision():
    env = make_env({"scenario": "2v1", "n_obstacles": 0, "compile_physics": False}, 2, seed=0)
    cfg = _cfg("algo.supervised=false", "algo.diffusion_batch=harvested")
    with pytest.raises(ValueError, match=r"'algo.diffusion_batch': 'harvested' with algo.supervised=false"):
        SDAMARL(cfg, env)
    cfg = _cfg("algo.supervised=false", "algo.diffusion_batch=replay_harvested")
    with pytest.raises(ValueError, match=r"'replay_harvested' with algo.supervised=false"):
        SDAMARL(cfg, env)  # no harvest: B holds no source-1 rows
    cfg = _cfg("algo.diffusion_batch=fresh")
    allowed = r"allowed: \[None, 'harvested', 'replay_harvested', 'mixed'\]"
    with pytest.raises(ValueError, match=r"'algo.diffusion_batch': 'fresh'; " + allowed):
        SDAMARL(cfg, env)


# ------------------------------------------------------------------------------------ importance weights
def test_twin_q_loss_applies_importance_weights():
    torch.manual_seed(0)
    critic, actor = make_critic(N, OD, hidden=8, num_q=2), make_ddpg_actor(N, OD, hidden=8)
    loss = TwinQLoss(critic, actor_network=actor, gamma=0.9)
    td = _transitions(3, 4)
    plain = loss(td.clone())["loss_qvalue"]
    ones = loss(td.clone().set("priority_weight", torch.ones(3)))["loss_qvalue"]
    torch.testing.assert_close(ones, plain)
    # weight 0 on the last sample equals the loss of the first two alone
    w = loss(td.clone().set("priority_weight", torch.tensor([0.5, 0.5, 0.0])))["loss_qvalue"]
    torch.testing.assert_close(w, loss(td[:2].clone())["loss_qvalue"])
    # weight 3:1 equals the sample repeated three times
    w = loss(td[:2].clone().set("priority_weight", torch.tensor([3.0, 1.0])))["loss_qvalue"]
    rep = torch.cat([td[:1], td[:1], td[:1], td[1:2]])
    torch.testing.assert_close(w, loss(rep.clone())["loss_qvalue"])


def test_actor_loss_applies_importance_weights():
    torch.manual_seed(0)
    critic, actor = make_critic(N, OD, hidden=8, num_q=1), make_ddpg_actor(N, OD, hidden=8)
    loss = BCRegularisedActorLoss(actor, critic, lambda obs: torch.zeros(*obs.shape[:-1], 3), bc_coef=0.5)
    td = _transitions(3, 5)
    w = loss(td.clone().set("priority_weight", torch.tensor([2.0, 0.0, 1.0])))
    rep = loss(torch.cat([td[:1], td[:1], td[2:3]]).clone())
    for key in ("loss_q", "loss_bc_reg"):
        torch.testing.assert_close(w[key], rep[key])


def test_diffusion_bc_applies_importance_weights():
    from sdamarl.losses import DiffusionActorLoss

    torch.manual_seed(0)
    pol = make_diffusion_policy(N, OD, T=3, hidden=8)
    loss = DiffusionActorLoss(pol, make_critic(N, OD, hidden=8), eta=0.0)
    td = _transitions(3, 6)
    t = torch.tensor([[1, 2], [3, 1], [2, 2]])
    noise = torch.randn(3, N, 3)
    w = loss(td.clone().set("priority_weight", torch.tensor([1.0, 0.0, 1.0])), t=t, noise=noise)
    keep = torch.tensor([0, 2])
    ref = loss(td[keep].clone(), t=t[keep], noise=noise[keep])
    torch.testing.assert_close(w["loss_bc"], ref["loss_bc"])


def test_learner_losses_read_the_buffer_weights():
    """A prioritised draw carries ``priority_weight`` < 1 somewhere once priorities differ."""
    run = _Run("replay.alpha=0.6")
    for _ in range(3):
        run.update()  # writes |TD| priorities
    batch = run.rb.sample(16)
    w = batch["priority_weight"]
    assert w.shape == (16,) and (w <= 1).all() and (w < 1).any()


# ------------------------------------------------------------------------------------ harvest
def _hand_batch() -> TensorDict:
    """Two steps of 2 AUVs chasing a target at x = 1000 m (current off):
    step 0: AUV 0 moves 10 m straight at it (valid), AUV 1 stays (invalid) -> harvested (1 >= 1);
    step 1: both stay -> not harvested."""
    td = _transitions(2, 7)
    p0 = torch.tensor([[[0.0, 0, -100], [0, 50, -100]], [[10.0, 0, -100], [0, 50, -100]]])
    p1 = torch.tensor([[[10.0, 0, -100], [0, 50, -100]], [[10.0, 0, -100], [0, 50, -100]]])
    tgt = torch.tensor([1000.0, 0, -100]).expand(2, 1, 3)
    td.set(("agents", "info", "position"), p0)
    td.set(("next", "agents", "info", "position"), p1)
    td.set(("agents", "info", "current"), torch.zeros(2, N, 3))
    td.set(("agents", "info", "assigned_target"), torch.zeros(2, N))
    td.set(("targets", "position"), tgt.clone())
    td.set(("next", "targets", "position"), tgt.clone())
    return td


def test_store_harvest_keeps_only_the_valid_steps_as_source_one():
    rb = SourceTaggedReplayBuffer(capacity=10, source1_capacity=10, batch_size=1, seed=0)
    td = _hand_batch()
    stats = store_harvest(td, rb, QualityLabeller(eps_min=2.0, theta_threshold=math.pi / 6))
    assert rb.size_per_source() == {0: 0, 1: 1} and stats["harvest/harvest_share"] == 0.5
    stored = rb.sample_harvested(1)
    assert torch.equal(stored[ACT][0], td[ACT][0])
    # without supervision nothing is judged: every step is source 0
    rb2 = SourceTaggedReplayBuffer(capacity=10, source1_capacity=10, batch_size=1, seed=0)
    store_harvest(_hand_batch(), rb2, None)
    assert rb2.size_per_source() == {0: 2, 1: 0}


def test_store_harvest_all_keeps_every_step_as_source_zero_too():
    rb = SourceTaggedReplayBuffer(capacity=10, source1_capacity=10, batch_size=1, seed=0)
    td = _hand_batch()
    store_harvest(td, rb, QualityLabeller(eps_min=2.0, theta_threshold=math.pi / 6), store="all")
    assert rb.size_per_source() == {0: 2, 1: 1}  # both steps unselected, the valid one also harvested
    assert torch.equal(rb.sample_harvested(1)[ACT][0], td[ACT][0])
    with pytest.raises(
        ValueError, match=r"bad value for 'harvest.store': 'some'; allowed: \['labelled', 'all'\]"
    ):
        store_harvest(td, rb, None, store="some")
    assert rb.size_per_source() == {0: 2, 1: 1}  # the refused call stored nothing


@pytest.mark.parametrize(("store", "source0"), [("labelled", 0), ("all", 40)])
def test_a_harvest_round_stores_what_harvest_store_says(store, source0):
    algo, _ = build_algorithm(
        "sdamarl", "harvest.num_envs=4", "harvest.frames_per_batch=40", f"harvest.store={store}"
    )
    rb = SourceTaggedReplayBuffer(capacity=1000, source1_capacity=1000, batch_size=4, seed=0)
    frames, stats = algo.before_batch({"batches": 0}, rb)
    assert frames == 40 and rb.size_per_source()[0] == source0
    assert rb.size_per_source()[1] == round(stats["harvest/harvest_share"] * 40)


def test_behaviour_steps_are_source_zero_only_in_diffusion_harvest_mode():
    rb = SourceTaggedReplayBuffer(capacity=10, source1_capacity=10, batch_size=1, seed=0)
    store_transitions(_hand_batch(), rb, None)  # what the recipe does with algo.harvest=diffusion
    assert rb.size_per_source() == {0: 2, 1: 0}
    rb = SourceTaggedReplayBuffer(capacity=10, source1_capacity=10, batch_size=1, seed=0)
    store_transitions(_hand_batch(), rb, QualityLabeller(eps_min=2.0, theta_threshold=math.pi / 6))
    assert rb.size_per_source() == {0: 2, 1: 1}  # algo.harvest=behaviour: relabelled, stored twice


@set_exploration_type(ExplorationType.RANDOM)  # as in the collector
def test_harvest_policy_acts_with_the_diffusion_policy_plus_noise():
    env = make_env({"scenario": "2v1", "n_obstacles": 0, "compile_physics": False}, 3, seed=0)
    pol = make_diffusion_policy(env.n_agents, env.obs_dim, T=3, hidden=8)
    td = env.reset()
    obs = td[OBS]
    quiet = make_harvest_policy(pol, env, sigma=0.0, sampler="ddpm")
    torch.manual_seed(11)
    a = quiet(td.clone())[ACT]
    torch.manual_seed(11)
    torch.testing.assert_close(a, pol.sample(obs))  # σ = 0: exactly the DDPM sample
    noisy = make_harvest_policy(pol, env, sigma=0.3, sampler="ddpm")
    diffs = []
    for s in range(20):
        torch.manual_seed(s)
        clean = pol.sample(obs)
        torch.manual_seed(s)
        diffs.append((noisy(td.clone())[ACT] - clean)[clean.abs() < 0.5])
    d = torch.cat(diffs)  # away from the clip: the added noise is N(0, 0.3²)
    assert abs(d.std().item() - 0.3) < 0.05 and abs(d.mean().item()) < 0.05
    with pytest.raises(ValueError, match="steps"):
        make_harvest_policy(pol, env, steps=9)


def test_critic_td_errors_become_the_sampled_transitions_priorities():
    """After an update, exactly the transitions of the normal agents' batch carry new priorities
    (p + eps)^α, ordered like their |TD| errors; the others keep the initial one."""
    run = _Run("replay.alpha=0.6", "algo.diffusion=false")
    trees = [run.rb.buffer(s).sampler._sum_tree for s in (0, 1)]
    sizes = (64, 32)
    before = [torch.as_tensor(t[torch.arange(n)]).clone() for t, n in zip(trees, sizes, strict=True)]
    seen = []
    draw = run.sources["replay"]
    run.sources["replay"] = lambda: seen.append(draw()) or seen[-1]
    run.update()
    batch = seen[0]
    src, idx = batch["source"].reshape(-1).long(), batch["index"].reshape(-1).long()
    for s in (0, 1):  # the mixed batch holds both partitions; "index" is within the partition
        after = torch.as_tensor(trees[s][torch.arange(sizes[s])])
        mine = idx[src == s]
        changed = (after != before[s]).nonzero().reshape(-1)
        assert set(changed.tolist()) <= set(mine.tolist())
        # a sampled transition's priority is (|td| + eps)^0.6 of its last occurrence in the batch
        last = {
            int(i): float(e) for i, e in zip(mine.tolist(), batch["td_error"][src == s].tolist(), strict=True)
        }
        for i, e in last.items():
            assert abs(float(after[i]) - (abs(e) + 1e-6) ** 0.6) < 1e-4 * max(1.0, float(after[i]))
    assert (src == 0).any() and (src == 1).any()


# ------------------------------------------------------------------------------------ swapped losses
def test_torchrl_td3_critic_and_ddpg_actor_swap_in_with_working_targets():
    """``algo.critic_loss=td3 algo.actor_loss=ddpg``: TorchRL's own losses in the normal agents'
    steps; the actor maximises the critic the TD3 step trains, and both targets move by hand."""
    from torchrl.objectives import DDPGLoss, TD3Loss

    run = _Run("algo.critic_loss=td3", "algo.actor_loss=ddpg", "algo.diffusion=false")
    crit, act = run.algo.critic_loss, run.algo.actor_loss
    assert isinstance(crit, TD3Loss) and isinstance(act, DDPGLoss)
    # the actor's value network is copy 0 of the critic TD3Loss trains
    td = _transitions(4, 9)
    with crit.qvalue_network_params[0].to_module(crit.qvalue_network):
        q0 = q_values(crit.qvalue_network, td[OBS], td[ACT])
    torch.testing.assert_close(q_values(act.value_network, td[OBS], td[ACT]), q0)
    for _ in range(2):
        tq, ta = _snap(crit.target_qvalue_network_params), _snap(crit.target_actor_network_params)
        run.update()
        _assert_soft_updated(tq, crit.target_qvalue_network_params, crit.qvalue_network_params)
        _assert_soft_updated(ta, crit.target_actor_network_params, crit.actor_network_params)
    # the actor's parameters are the actor module's (one optimiser, shared by both losses)
    ids = {id(p) for p in run.algo.actor.parameters()}
    assert {id(p) for p in run.learner.steps[1].objectives["actor"].params} == ids


# ------------------------------------------------------------------------------------ learning
def test_diffusion_bc_fits_a_labelled_dataset():
    """The supervised path on its own: Q-free diffusion BC (eq24-25, η = 0) on a fixed dataset of
    labelled actions (the unit direction to a target written in the observation, as the quality
    labels select) reproduces them: the DDIM action error falls far below the untrained one."""
    from sdamarl.losses import DiffusionActorLoss

    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(512, N, 4, generator=g)
    labels = obs[..., :3] / obs[..., :3].norm(dim=-1, keepdim=True)  # head for the target
    data = TensorDict({OBS: obs, ACT: labels}, [512])
    pol = make_diffusion_policy(N, 4, T=5, hidden=64, depth=2)
    loss = DiffusionActorLoss(pol, make_critic(N, 4, hidden=8), eta=0.0)
    opt = torch.optim.Adam(pol.parameters(), lr=3e-3)

    def error() -> float:
        with torch.no_grad():
            a = pol.ddim_sample(obs, x_T=torch.zeros_like(labels))
        return (a - labels).pow(2).sum(-1).mean().item()

    before = error()
    for _ in range(400):
        idx = torch.randint(0, 512, (128,), generator=g)
        out = loss(data[idx])
        opt.zero_grad()
        out["loss_bc"].backward()
        opt.step()
    after = error()
    print(f"BC action error: untrained {before:.3f}, trained {after:.3f}")
    assert after < 0.1 * before and after < 0.2


# ------------------------------------------------------------------------------------ algo.critic_batch
def _seen_by(loss, seen: list) -> None:
    original = loss.forward
    loss.forward = lambda td, **kw: (seen.append(td.get("source").clone()), original(td, **kw))[1]


@pytest.mark.parametrize("critic_batch", ["replay", "interaction"])
def test_critic_batch_interaction_keeps_source_one_out_of_the_critic_only(critic_batch):
    """``algo.critic_batch=interaction``: the critic's TD loss sees source-0 rows only, on a draw of
    its own; the actor still reads both sources. ``replay`` (line 16): both read one batch."""
    run = _Run(f"algo.critic_batch={critic_batch}")
    critic_seen, actor_seen = [], []
    _seen_by(run.algo.critic_loss, critic_seen)
    _seen_by(run.algo.actor_loss, actor_seen)
    for _ in range(4):
        run.update()
    assert len(critic_seen) == len(actor_seen) == 4
    actor_rows = torch.cat(actor_seen)
    critic_rows = torch.cat(critic_seen)
    assert (actor_rows == 1).any()  # 32 of 96 stored rows are source 1: the actors draw them
    if critic_batch == "interaction":
        assert (critic_rows == 0).all()
    else:
        for c, a in zip(critic_seen, actor_seen, strict=True):
            assert torch.equal(c, a)  # one shared batch
        assert (critic_rows == 1).any()


@pytest.mark.parametrize("flag", [False, True])
def test_actor_batch_priorities_let_the_critic_rate_source_one(flag):
    """Under ``critic_batch=interaction`` no critic step sees a source-1 row, so source 1 keeps the
    priorities it was stored with (the maximum) and fills the actors' mixed batches;
    ``algo.actor_batch_priorities`` writes the critic's TD errors on the actors' batch too (a
    forward without an optimiser: the critic's parameters move only in its own step)."""
    run = _Run("algo.critic_batch=interaction", f"algo.actor_batch_priorities={str(flag).lower()}")
    tree = lambda: run.rb._tree_stats(run.rb.buffer(1))  # noqa: E731 (sum, min) of source 1
    before = tree()
    critic_seen = []
    _seen_by(run.algo.critic_loss, critic_seen)
    for _ in range(4):
        run.update()
    names = [s.name for s in run.learner.steps]
    assert ("critic_td" in names) == flag and run.learner.optimisers.keys() >= {"critic", "actor"}
    assert "critic_td" not in run.learner.optimisers
    if flag:
        assert tree() != before  # the source-1 rows of the actors' batches were rated
        assert any((c == 1).any() for c in critic_seen[1::2])  # its forwards on the actors' batch
        assert all((c == 0).all() for c in critic_seen[0::2])  # the TD loss still source 0 only
    else:
        assert tree() == before and all((c == 0).all() for c in critic_seen)
    with pytest.raises(
        ValueError, match=r"'algo.actor_batch_priorities' \(command line\): 1 is not true or false"
    ):
        _cfg("algo.actor_batch_priorities=1")
    cfg = _cfg()  # a config that skipped the loader (user code) meets the class's own check
    cfg.algo.actor_batch_priorities = "yes"
    with pytest.raises(ValueError, match=r"'algo.actor_batch_priorities': 'yes'; allowed: true or false"):
        SDAMARL.check(cfg)


def test_critic_batch_rejects_an_unknown_value():
    cfg = _cfg("algo.critic_batch=harvested")
    env = make_env({"scenario": "2v1", "n_obstacles": 0, "compile_physics": False}, 2, seed=0)
    with pytest.raises(ValueError, match=r"critic_batch.*'harvested'.*replay.*interaction"):
        SDAMARL(cfg, env)
