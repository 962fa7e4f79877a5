"""The on-policy baselines MAPPO and MA-A3C: GAE by hand, minibatch epochs, structure, asynchronous
workers, smoke runs, exact resume and learning."""

from __future__ import annotations

import json

import pytest
import torch
from omegaconf import OmegaConf
from recipe_runs import SHORT, TINY, assert_beats_random, build_algorithm, load_recipe
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.objectives import ValueEstimators
from torchrl.objectives.multiagent import IPPOLoss, MAPPOLoss

from sdamarl.algorithms import ALGORITHMS, MAA3C, MAPPO
from sdamarl.algorithms.masac import build_stochastic_actor
from sdamarl.algorithms.onpolicy import (
    ADVANTAGE_KEY,
    VALUE_TARGET_KEY,
    MinibatchEpochs,
    compute_advantages,
    multiagent_keys,
)
from sdamarl.checkpoint import load_checkpoint
from sdamarl.collect import make_env
from sdamarl.evaluation import METRIC_KEYS
from sdamarl.networks import VALUE_KEY, StateValueNet

ON_POLICY = ("mappo", "ma_a3c")


# ------------------------------------------------------------------------------------ GAE by hand
class _FirstFeature(nn.Module):
    """V(s) = the first observation feature (a "critic" whose values are set by hand)."""

    def __init__(self) -> None:
        super().__init__()
        self.unused = nn.Parameter(torch.zeros(()))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs[..., :1] + 0 * self.unused


def test_gae_matches_a_hand_computation_with_a_truncation_and_a_termination():
    """Two worlds × 4 steps, 2 agents, γ = 0.9, λ = 0.8. World 0 is truncated after step 1 (the
    episode limit: bootstrap from V(s'_1), restart the recursion) and ends the batch mid-episode
    (bootstrap from V(s'_3)); world 1 terminates at step 2 (V(s'_2) counts 0)."""
    gamma, lmbda = 0.9, 0.8
    v = torch.tensor([[1.0, 2.0, 3.0, 4.0], [0.5, 0.5, 0.5, 0.5]])  # V(s_t), agent 0
    nv = torch.tensor([[2.0, 10.0, 4.0, 5.0], [0.5, 0.5, 7.0, 0.5]])  # V(s'_t): world 0 t=1 is final obs
    r = torch.tensor([[1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 1.0, 0.0]])
    done = torch.tensor([[False, True, False, False], [False, False, True, False]])
    term = torch.tensor([[False, False, False, False], [False, False, True, False]])

    obs = torch.zeros(2, 4, 2, 3)
    obs[..., 0, 0], obs[..., 1, 0] = v, 2 * v  # agent 1's values are twice agent 0's
    nobs = torch.zeros(2, 4, 2, 3)
    nobs[..., 0, 0], nobs[..., 1, 0] = nv, 2 * nv
    batch = TensorDict(
        {
            ("agents", "observation"): obs,
            ("next", "agents", "observation"): nobs,
            ("next", "agents", "reward"): torch.stack([r, 2 * r], -1).unsqueeze(-1),
            ("next", "done"): done.unsqueeze(-1),
            ("next", "terminated"): term.unsqueeze(-1),
        },
        [2, 4],
    )
    critic = TensorDictModule(_FirstFeature(), in_keys=[("agents", "observation")], out_keys=[VALUE_KEY])
    net = {"share_actor": True, "actor_depth": 1, "actor_hidden": 4}
    cfg = OmegaConf.create({"network": net, "device": "cpu"})
    env = make_env({"scenario": "2v1", "compile_physics": False}, 1, seed=0)
    loss = MAPPOLoss(build_stochastic_actor(cfg, env), critic)
    loss.set_keys(**multiagent_keys())
    loss.make_value_estimator(ValueEstimators.GAE, gamma=gamma, lmbda=lmbda)
    flat = compute_advantages(loss, batch)

    # by hand, world 0 (agent 0): δ = r + γ(1 − term)V' − V
    d0 = [1 + 0.9 * 2 - 1, 1 + 0.9 * 10 - 2, 1 + 0.9 * 4 - 3, 1 + 0.9 * 5 - 4]  # 1.8, 8.0, 1.6, 1.5
    a0 = [0.0] * 4
    a0[3] = d0[3]  # the batch ends mid-episode: only δ_3 (bootstrapped from V(s'_3))
    a0[2] = d0[2] + gamma * lmbda * a0[3]  # 1.6 + 0.72 · 1.5 = 2.68
    a0[1] = d0[1]  # truncated at t = 1: the recursion restarts, the bootstrap stays
    a0[0] = d0[0] + gamma * lmbda * a0[1]  # 1.8 + 0.72 · 8.0 = 7.56
    assert a0 == pytest.approx([7.56, 8.0, 2.68, 1.5])
    # world 1: terminated at t = 2, so V(s'_2) = 7 does not count
    d1 = [0 + 0.9 * 0.5 - 0.5, 0 + 0.9 * 0.5 - 0.5, 1 + 0 - 0.5, 0 + 0.9 * 0.5 - 0.5]
    a1 = [0.0] * 4
    a1[3] = d1[3]
    a1[2] = d1[2]
    a1[1] = d1[1] + gamma * lmbda * a1[2]
    a1[0] = d1[0] + gamma * lmbda * a1[1]
    expected = torch.tensor([a0, a1])

    adv = flat.get(ADVANTAGE_KEY).reshape(2, 4, 2)
    torch.testing.assert_close(adv[..., 0], expected)
    torch.testing.assert_close(adv[..., 1], 2 * expected)  # per-agent rewards and values
    torch.testing.assert_close(flat.get(VALUE_TARGET_KEY).reshape(2, 4, 2)[..., 0], expected + v)
    assert flat.batch_size == torch.Size([8])


def test_mappo_built_from_its_recipe_config_uses_that_gamma_and_lambda():
    """MAPPO as the recipe builds it with ``algo.gamma=0.9 algo.lmbda=0.8``: its GAE equals a
    hand recursion with those values over its own critic's V(s), V(s') (one truncation, one
    termination), and differs from λ = 1 (the recipe's λ is used, not a default)."""
    gamma, lmbda = 0.9, 0.8
    algo, env = build_algorithm("mappo", f"algo.gamma={gamma}", f"algo.lmbda={lmbda}")
    n, dim = env.n_agents, env.obs_dim
    gen = torch.Generator().manual_seed(3)
    obs, nobs = torch.randn(2, 4, n, dim, generator=gen), torch.randn(2, 4, n, dim, generator=gen)
    r = torch.randn(2, 4, n, 1, generator=gen)
    done = torch.tensor([[False, True, False, False], [False, False, True, False]]).unsqueeze(-1)
    term = torch.tensor([[False, False, False, False], [False, False, True, False]]).unsqueeze(-1)
    batch = TensorDict(
        {
            ("agents", "observation"): obs,
            ("next", "agents", "observation"): nobs,
            ("next", "agents", "reward"): r,
            ("next", "done"): done,
            ("next", "terminated"): term,
        },
        [2, 4],
    )
    with torch.no_grad():
        v = algo.critic(TensorDict({("agents", "observation"): obs}, [2, 4]))[VALUE_KEY][..., 0]
        nv = algo.critic(TensorDict({("agents", "observation"): nobs}, [2, 4]))[VALUE_KEY][..., 0]

    def by_hand(lam: float) -> torch.Tensor:  # [2, 4, n]
        delta = r[..., 0] + gamma * (~term).float() * nv - v
        adv = torch.zeros_like(delta)
        for t in reversed(range(4)):
            after = adv[:, t + 1] if t < 3 else torch.zeros_like(adv[:, 0])
            adv[:, t] = delta[:, t] + gamma * lam * (~done[:, t]).float() * after
        return adv

    flat = compute_advantages(algo.loss, batch)
    adv = flat.get(ADVANTAGE_KEY).reshape(2, 4, n)
    torch.testing.assert_close(adv, by_hand(lmbda))
    assert not torch.allclose(adv, by_hand(1.0), atol=1e-3)
    torch.testing.assert_close(flat.get(VALUE_TARGET_KEY).reshape(2, 4, n), by_hand(lmbda) + v)


def test_ppo_objective_is_clipped_on_a_hand_made_ratio():
    """MAPPO's surrogate on ratios set by hand (old log-probability = new − log r): each term is
    min(r A, clip(r, 1 − ε, 1 + ε) A), so ratios beyond 1 ± ε stop helping where A > 0 and stop
    hurting only inside the clip where A < 0."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from sdamarl.algorithms.onpolicy import LOG_PROB_KEY
    from sdamarl.networks import ACTION_KEY

    algo, env = build_algorithm("mappo", "algo.normalize_advantage=false", "algo.clip_epsilon=0.3")
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        algo.actor(td)
        new_log_prob = algo.actor.get_dist(td).log_prob(td.get(ACTION_KEY))  # [worlds, agents]
    assert new_log_prob.shape == td.get(LOG_PROB_KEY).shape
    ratio = torch.tensor([[0.5, 0.9], [1.0, 1.1], [1.5, 2.0], [0.6, 1.4]])  # 4 worlds x 2 AUVs (2v1)
    adv = torch.tensor([[1.0, -1.0], [1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]])
    td.set(LOG_PROB_KEY, new_log_prob - ratio.log())
    td.set(ADVANTAGE_KEY, adv.unsqueeze(-1))
    td.set(VALUE_TARGET_KEY, torch.zeros(*adv.shape, 1))
    out = algo.loss(td)
    clipped = ratio.clamp(0.7, 1.3)  # ε = 0.3, the recipe's config
    expected = -torch.minimum(ratio * adv, clipped * adv).mean()
    torch.testing.assert_close(out["loss_objective"], expected, rtol=1e-4, atol=1e-5)
    unclipped = -(ratio * adv).mean()
    assert not torch.isclose(expected, unclipped, atol=1e-3)  # the case tells clipping apart
    assert out["clip_fraction"].item() == pytest.approx(5 / 8)  # 0.5, 1.5, 2.0, 0.6, 1.4 are outside


def test_compute_advantages_needs_a_worlds_by_time_batch():
    algo, _ = build_algorithm("mappo")
    with pytest.raises(ValueError, match="worlds, time"):
        compute_advantages(algo.loss, TensorDict({}, [8]))


# ------------------------------------------------------------------------------------ minibatches
def test_minibatch_epochs_cover_the_batch_once_per_epoch_and_resume():
    it = MinibatchEpochs(epochs=3, minibatches=4, seed=7)
    it.set_batch(TensorDict({"i": torch.arange(10)}, [10]))
    seen = [it.next()["i"] for _ in range(len(it))]
    assert len(seen) == 12 and [b.numel() for b in seen[:4]] == [3, 3, 2, 2]
    epochs = [torch.cat(seen[4 * e : 4 * e + 4]) for e in range(3)]
    for e in epochs:
        assert sorted(e.tolist()) == list(range(10))  # every transition once per epoch
    assert not torch.equal(epochs[0], epochs[1])  # a new permutation each epoch
    with pytest.raises(RuntimeError, match="set_batch"):
        it.next()
    state = it.state_dict()
    a, b = MinibatchEpochs(3, 4, seed=0), MinibatchEpochs(3, 4, seed=0)
    a.load_state_dict(state)
    b.load_state_dict(state)
    a.set_batch(TensorDict({"i": torch.arange(10)}, [10]))
    b.set_batch(TensorDict({"i": torch.arange(10)}, [10]))
    assert torch.equal(a.next()["i"], b.next()["i"])


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_minibatch_epochs_refuse_bad_counts(bad):
    with pytest.raises(ValueError, match="epochs"):
        MinibatchEpochs(epochs=bad, minibatches=2)
    with pytest.raises(ValueError, match="minibatches"):
        MinibatchEpochs(epochs=2, minibatches=bad)


# ------------------------------------------------------------------------------------ structure
def test_mappo_is_torchrls_mappo_loss_with_a_centralised_critic_and_ippo_without():
    algo, env = build_algorithm("mappo")
    assert isinstance(algo.loss, MAPPOLoss) and not isinstance(algo.loss, IPPOLoss)
    net = algo.critic.module
    assert isinstance(net, StateValueNet) and net.centralised
    obs = torch.randn(5, env.n_agents, env.obs_dim)
    # the centralised V_0 changes when only agent 1's observation changes; IPPO's does not
    other = obs.clone()
    other[:, 1] += 1.0
    assert not torch.allclose(net(obs)[:, 0], net(other)[:, 0])
    ippo, _ = build_algorithm("mappo", "algo.centralised_critic=false")
    assert isinstance(ippo.loss, IPPOLoss) and not ippo.critic.module.centralised
    torch.testing.assert_close(ippo.critic.module(obs)[:, 0], ippo.critic.module(other)[:, 0])
    assert ippo.loss.value_norm is None
    normed, _ = build_algorithm("mappo", "algo.value_norm=true")
    assert normed.loss.value_norm is not None


def test_on_policy_steps_train_the_actor_on_the_surrogate_and_the_critic_on_the_value_loss():
    for name in ON_POLICY:
        algo, _ = build_algorithm(name)
        (step,) = algo.steps
        assert step.batch == "fresh"
        assert set(step.objectives["actor"].keys) == {"loss_objective", "loss_entropy"}
        assert list(step.objectives["critic"].keys) == ["loss_critic"]
        actor_ids = {id(p) for p in step.objectives["actor"].params}
        critic_ids = {id(p) for p in step.objectives["critic"].params}
        assert actor_ids and critic_ids and not actor_ids & critic_ids


def test_updates_per_batch_are_epochs_times_minibatches():
    algo, _ = build_algorithm("mappo", "algo.epochs=3", "algo.minibatches=2")
    assert algo.updates_due({"behaviour_frames": 40}, None) == 6
    a3c, _ = build_algorithm("ma_a3c")
    assert a3c.updates_due({"behaviour_frames": 40}, None) == 1  # one step per arriving fragment


@pytest.mark.parametrize("bad", ["0", "-2", "two"])
def test_ma_a3c_refuses_bad_worker_counts(bad):
    with pytest.raises(ValueError, match=r"collector\.workers"):
        build_algorithm("ma_a3c", f"collector.workers={bad}")


# ------------------------------------------------------------------------------------ asynchrony
def test_two_workers_collect_while_the_learner_updates(tmp_path):
    """With 2 workers, batches arrive from policies older than the learner's: collection overlapped
    the updates (the synchronous collector's lag is 0 by construction)."""
    recipe = load_recipe("ma_a3c")
    argv = [*TINY, "collector.total_frames=800", "collector.workers=2", f"out_dir={tmp_path / 'a3c'}"]
    metrics = recipe.main(argv)
    assert set(METRIC_KEYS) <= set(metrics)
    logs = tmp_path / "a3c" / "logs"
    lag_max = [float(x.split(",")[1]) for x in next(logs.rglob("policy_lag/max.csv")).read_text().split()]
    lag_mean = [float(x.split(",")[1]) for x in next(logs.rglob("policy_lag/mean.csv")).read_text().split()]
    print(f"policy lag per batch (updates behind the learner): max {lag_max}, mean {lag_mean}")
    assert len(lag_max) == 20 and lag_max[0] == 0  # the first batch: no update yet
    assert max(lag_max) >= 1 and sum(lag_mean) > 0  # frames of older policies kept arriving
    # ... yet new weights reach the workers: the lag stays bounded (a worker acts on at most the
    # batches its neighbour delivered since its last push), and the learner has made one update
    # per batch, so batch k's oldest policy is version k - lag: later batches carry newer ones
    assert max(lag_max) <= 2 + 2
    oldest = [k - lag for k, lag in enumerate(lag_max)]
    assert min(oldest[-5:]) > max(oldest[:5]), oldest


def test_a_run_with_workers_resumes_from_its_checkpoint(tmp_path):
    """Workers are new processes after a resume: the learner, optimisers and counters continue from
    the checkpoint (not bit-exact: arrival order and the workers' worlds are new)."""
    recipe = load_recipe("ma_a3c")
    out = tmp_path / "w"
    argv = [*TINY, "collector.workers=2", f"out_dir={out}"]
    assert recipe.main([*argv, "stop_at=200"]) == {}
    saved = load_checkpoint(out)
    assert saved["counters"]["frames"] == 200 and saved["collector"] == {"frames": 200, "version": 5}
    metrics = recipe.main([f"resume={out}", "logger.progress=false"])
    assert set(METRIC_KEYS) <= set(metrics)
    final = load_checkpoint(out)
    assert final["counters"]["frames"] == 400 and final["learner"]["updates"] == 10
    assert final["collector"]["frames"] == 400


# ------------------------------------------------------------------------------------ runs
@pytest.mark.parametrize("name", ON_POLICY)
def test_recipe_smoke_and_exact_resume(tmp_path, name):
    """MA-A3C with ``collector.workers=1`` (synchronous A2C: exactly resumable)."""
    recipe = load_recipe(name)
    extra = ["collector.workers=1"] if name == "ma_a3c" else ["algo.minibatches=2"]
    straight = recipe.main([*TINY, *extra, f"out_dir={tmp_path / 'a'}"])
    assert set(METRIC_KEYS) <= set(straight) and "mean_last_3" in straight
    assert recipe.main([*TINY, *extra, f"out_dir={tmp_path / 'b'}", "stop_at=200"]) == {}
    resumed = recipe.main([f"resume={tmp_path / 'b'}", "logger.progress=false"])
    assert json.dumps(resumed, sort_keys=True) == json.dumps(straight, sort_keys=True)
    pa, pb = load_checkpoint(tmp_path / "a")["learner"], load_checkpoint(tmp_path / "b")["learner"]
    assert pa["updates"] == pb["updates"] > 0
    for step, sd in pa["losses"].items():
        for k, v in sd.items():
            if isinstance(v, torch.Tensor):
                assert torch.equal(v, pb["losses"][step][k]), (step, k)


def test_registry_has_the_on_policy_algorithms():
    assert ALGORITHMS["mappo"] is MAPPO and ALGORITHMS["ma_a3c"] is MAA3C
    assert MAPPO.on_policy and MAA3C.on_policy


#: MAPPO needs bigger fresh batches than SHORT's 320 frames; MA-A3C (one small step per 5-decision
#: fragment, lr 1e-4) needs more updates: 64 k frames of 80 give 800 (at 32 k it was 6 % closer than
#: random, at its default budget 58 %)
SHORT_ON_POLICY = {
    "mappo": ["collector.frames_per_batch=1600"],
    "ma_a3c": [
        "collector.workers=1",
        "collector.frames_per_batch=80",
        "collector.total_frames=64000",
        "eval.interval=64000",
        "checkpoint.interval=64000",
    ],
}


@pytest.mark.slow
@pytest.mark.parametrize("name", ON_POLICY)
def test_short_run_beats_random_policy(tmp_path, name):
    """A short seeded run on 2v1 tracks closer than a random policy (figures printed)."""
    recipe = load_recipe(name)
    assert_beats_random(name, recipe.main([*SHORT, *SHORT_ON_POLICY[name], f"out_dir={tmp_path / name}"]))
