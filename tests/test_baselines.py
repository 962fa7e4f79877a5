"""The off-policy baselines on the algorithm layer: structure, smoke runs, exact resume, learning.

Structure is checked on the built loss modules (what a paper reader would check: MADDPG has one
critic and no target smoothing, MATD3 two critics and a delayed actor, MASAC a learned temperature);
the learner's wiring (which targets follow which optimiser) against hand soft-updates.
"""

from __future__ import annotations

import json

import pytest
import torch
from recipe_runs import SHORT, TINY, assert_beats_random, build_algorithm, load_recipe
from tensordict import TensorDict

from sdamarl.algorithms import ALGORITHMS, MADDPG, MASAC, MATD3
from sdamarl.checkpoint import load_checkpoint
from sdamarl.evaluation import METRIC_KEYS

BASELINES = ("maddpg", "matd3", "masac")


def _batch(env, n: int = 32) -> TensorDict:
    """Random transitions of the env's layout, with the per-agent done flags TorchRL's losses read."""
    g = torch.Generator().manual_seed(1)
    na, od = env.n_agents, env.obs_dim
    return TensorDict(
        {
            ("agents", "observation"): torch.randn(n, na, od, generator=g),
            ("agents", "action"): torch.rand(n, na, 3, generator=g) * 2 - 1,
            ("next", "agents", "observation"): torch.randn(n, na, od, generator=g),
            ("next", "agents", "reward"): torch.randn(n, na, 1, generator=g),
            ("next", "agents", "done"): torch.zeros(n, na, 1, dtype=torch.bool),
            ("next", "agents", "terminated"): torch.zeros(n, na, 1, dtype=torch.bool),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        },
        [n],
    )


def _snap(p) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in p.flatten_keys().items()}


# ------------------------------------------------------------------------------------ structure
def test_maddpg_has_one_critic_and_no_target_smoothing():
    algo, env = build_algorithm("maddpg")
    from torchrl.objectives import DDPGLoss

    assert isinstance(algo.loss, DDPGLoss)
    td = _batch(env, 5)
    q = algo.critic(td.select(("agents", "observation"), ("agents", "action")))[
        "agents", "state_action_value"
    ]
    assert q.shape == (5, env.n_agents, 1)
    # no target smoothing: the TD(0) target does not depend on the random state
    torch.manual_seed(0)
    l1 = algo.loss(td.clone())["loss_value"]
    torch.manual_seed(1)
    assert torch.equal(l1, algo.loss(td.clone())["loss_value"])
    assert set(algo.steps[0].objectives) == {"critic", "actor"}
    assert all(o.every == 1 for o in algo.steps[0].objectives.values())


def test_matd3_has_twin_critics_smoothing_and_a_delayed_actor():
    algo, env = build_algorithm("matd3")
    from torchrl.objectives import TD3Loss

    assert isinstance(algo.loss, TD3Loss) and algo.loss.num_qvalue_nets == 2
    assert algo.loss.policy_noise == 0.2 and algo.loss.noise_clip == 0.5
    assert algo.steps[0].objectives["actor"].every == 2 and algo.steps[0].objectives["critic"].every == 1
    # target smoothing is random: two evaluations of the TD target differ
    td = _batch(env, 5)
    torch.manual_seed(0)
    l1 = algo.loss(td.clone())["loss_qvalue"]
    torch.manual_seed(1)
    l2 = algo.loss(td.clone())["loss_qvalue"]
    assert not torch.equal(l1, l2)


def test_matd3_target_actor_follows_the_delay():
    algo, env = build_algorithm("matd3", "algo.tau=0.1")
    rb = algo.make_buffer()
    rb.extend(_batch(env, 64), source=0)
    learner = algo.make_learner(rb)
    loss = algo.loss
    for call in range(4):
        ta, tq = _snap(loss.target_actor_network_params), _snap(loss.target_qvalue_network_params)
        learner.update(algo.sources(rb))
        src_a, src_q = _snap(loss.actor_network_params), _snap(loss.qvalue_network_params)
        for k, v in _snap(loss.target_qvalue_network_params).items():  # every update
            torch.testing.assert_close(v, 0.9 * tq[k] + 0.1 * src_q[k], rtol=0, atol=1e-6)
        for k, v in _snap(loss.target_actor_network_params).items():
            expected = 0.9 * ta[k] + 0.1 * src_a[k] if call % 2 == 0 else ta[k]
            torch.testing.assert_close(v, expected, rtol=0, atol=1e-6)


def test_masac_learns_its_temperature():
    algo, env = build_algorithm("masac")
    from torchrl.objectives import SACLoss

    assert isinstance(algo.loss, SACLoss)
    assert algo.loss.log_alpha.requires_grad
    assert algo.steps[0].objectives["alpha"].params == [algo.loss.log_alpha]
    rb = algo.make_buffer()
    rb.extend(_batch(env, 64), source=0)
    learner = algo.make_learner(rb)
    before = algo.loss.log_alpha.detach().clone()
    learner.update(algo.sources(rb))
    assert not torch.equal(algo.loss.log_alpha.detach(), before)


@pytest.mark.parametrize(
    ("name", "key"), [("maddpg", "loss_value"), ("matd3", "loss_qvalue"), ("masac", "loss_qvalue")]
)
def test_every_off_policy_loss_reads_the_priority_weights(name, key):
    """TorchRL's losses weight by ``priority_weight`` (Σ w·l / Σ w): with the random draws fixed,
    the loss weighted on either half of the batch averages to the unweighted loss."""
    algo, env = build_algorithm(name)
    td = _batch(env, 8)

    def loss(w):
        torch.manual_seed(3)
        batch = td.clone() if w is None else td.clone().set("priority_weight", w)
        return algo.loss(batch)[key]

    first, second = torch.tensor([1.0] * 4 + [0.0] * 4), torch.tensor([0.0] * 4 + [1.0] * 4)
    a, b, plain = loss(first), loss(second), loss(None)
    assert not torch.allclose(a, b)
    torch.testing.assert_close((a + b) / 2, plain)


# ------------------------------------------------------------------------------------ runs
@pytest.mark.parametrize("name", BASELINES)
def test_recipe_smoke_and_exact_resume(tmp_path, name):
    recipe = load_recipe(name)
    straight = recipe.main([*TINY, f"out_dir={tmp_path / 'a'}"])
    assert set(METRIC_KEYS) <= set(straight) and "mean_last_3" in straight
    saved = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert saved["tracking_accuracy"] == straight["tracking_accuracy"]
    assert (tmp_path / "a" / "config.yaml").exists() and list((tmp_path / "a" / "logs").rglob("*.csv"))
    assert recipe.main([*TINY, f"out_dir={tmp_path / 'b'}", "stop_at=200"]) == {}
    resumed = recipe.main([f"resume={tmp_path / 'b'}", "logger.progress=false"])
    assert json.dumps(resumed, sort_keys=True) == json.dumps(straight, sort_keys=True)
    pa, pb = load_checkpoint(tmp_path / "a")["learner"], load_checkpoint(tmp_path / "b")["learner"]
    for step, sd in pa["losses"].items():
        for k, v in sd.items():
            if isinstance(v, torch.Tensor):
                assert torch.equal(v, pb["losses"][step][k]), (step, k)


@pytest.mark.slow
@pytest.mark.parametrize("name", [*BASELINES, "maac", "dsbm"])
def test_short_run_beats_random_policy(tmp_path, name):
    """A short seeded run on 2v1 tracks closer than a random policy (figures printed)."""
    recipe = load_recipe(name)
    assert_beats_random(name, recipe.main([*SHORT, f"out_dir={tmp_path / name}"]))


def test_registry_lists_every_algorithm():
    assert {"sdamarl", "maddpg", "matd3", "masac"} <= set(ALGORITHMS)
    assert ALGORITHMS["maddpg"] is MADDPG and ALGORITHMS["matd3"] is MATD3 and ALGORITHMS["masac"] is MASAC
    from sdamarl.algorithms import get_algorithm

    with pytest.raises(ValueError, match="allowed"):
        get_algorithm("qmix")


def test_a_baselines_step_loss_swaps_from_config():
    """``algo.loss=<registered name | module:factory>`` replaces a baseline's update-step loss."""
    from torchrl.objectives import DDPGLoss, ValueEstimators

    from sdamarl.algorithms import register_loss
    from sdamarl.algorithms.maddpg import MULTIAGENT_KEYS

    @register_loss("step", "ddpg_huber")
    def ddpg_huber(algorithm, algo):
        loss = DDPGLoss(algorithm.actor, algorithm.critic, loss_function="smooth_l1")
        loss.set_keys(**MULTIAGENT_KEYS)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=algo.gamma)
        return loss

    algo, _ = build_algorithm("maddpg", "algo.loss=ddpg_huber")
    assert algo.loss.loss_function == "smooth_l1" and algo.steps[0].loss is algo.loss
    assert set(algo.steps[0].objectives) == {"critic", "actor"}
    with pytest.raises(ValueError, match=r"algo\.loss"):
        build_algorithm("maddpg", "algo.loss=no_such_loss")


def test_compile_mode_reaches_torch_compile_and_a_bad_one_is_refused(monkeypatch):
    seen = []
    monkeypatch.setattr(torch, "compile", lambda fn, **kw: seen.append(kw) or fn)
    algo, _ = build_algorithm("maddpg", "compile=true", "compile_mode=reduce-overhead")
    algo.make_learner(None)
    assert seen and all(kw["mode"] == "reduce-overhead" for kw in seen)
    algo, _ = build_algorithm("maddpg", "compile_mode=cudagraphs")
    with pytest.raises(ValueError, match=r"compile_mode 'cudagraphs' is not allowed.*reduce-overhead"):
        algo.make_learner(None)


@pytest.mark.slow  # torch.compile of the critic and actor losses: ~30 s
def test_compiled_updates_match_eager_updates():
    """compile=true runs each step's loss under torch.compile: the same losses, the same steps."""
    from torch._dynamo.utils import counters

    runs, graphs = {}, {}
    for compile_ in (False, True):
        before = counters["stats"]["unique_graphs"]
        algo, env = build_algorithm("maddpg", f"compile={str(compile_).lower()}")
        rb = algo.make_buffer()
        rb.extend(_batch(env, 64), source=0)
        learner = algo.make_learner(rb)
        assert learner.compiled is compile_
        torch.manual_seed(3)  # the same sampled batches
        logs = [learner.update(algo.sources(rb)) for _ in range(3)]
        graphs[compile_] = counters["stats"]["unique_graphs"] - before
        runs[compile_] = (logs, _snap(algo.loss.actor_network_params), _snap(algo.loss.value_network_params))
    assert graphs[False] == 0 and graphs[True] > 0  # the compiled run really traced graphs
    (eager_logs, ea, eq), (comp_logs, ca, cq) = runs[False], runs[True]
    for e, c in zip(eager_logs, comp_logs, strict=True):
        assert e.keys() == c.keys()
        for k in e:
            torch.testing.assert_close(c[k], e[k], rtol=1e-4, atol=1e-5)
    for e, c in ((ea, ca), (eq, cq)):
        for k in e:
            torch.testing.assert_close(c[k], e[k], rtol=1e-4, atol=1e-5)
