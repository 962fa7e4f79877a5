"""update_path=fast (sdamarl.tensor_losses): TorchRL's DDPGLoss/TD3Loss/SACLoss as plain tensor ops
over the loss module's own parameters give the module path's updates bit for bit, and every
configuration they do not reproduce falls back to the module.

The bit-identity checks run on one thread: with several, the BLAS may split a product differently
from one call to the next on a busy machine (MKL's dynamic threading), and then two runs of the same
path differ in the last bit too.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from recipe_runs import TINY, build_algorithm, loss_params
from torchrl.objectives import DDPGLoss, SACLoss, ValueEstimators

from sdamarl.algorithms.maddpg import MULTIAGENT_KEYS
from sdamarl.algorithms.registry import LOSS_REGISTRIES, register_loss
from sdamarl.config import BEFORE_IT_EXISTED
from sdamarl.learner import Learner, params, target_pairs
from sdamarl.loop import Run, configure, train
from sdamarl.networks import make_critic
from sdamarl.tensor_losses import DDPGTensorLoss, NotCovered, SACTensorLoss, TD3TensorLoss, tensor_loss

ALGORITHMS = ("maddpg", "matd3", "iddpg", "masac", "maac")


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _filled(name: str, path: str, *extra: str) -> Run:
    """A TINY run of ``name`` on ``path``, its buffer filled, its first update round done."""
    run = Run(configure(name, [*TINY, f"update_path={path}", *extra]), evaluation=False)
    while run.learner.updates == 0:
        run.round()
    return run


def _tensors(learner: Learner) -> dict[str, torch.Tensor]:
    """Every parameter and target of the loss modules, and every optimiser state tensor."""
    sd = learner.state_dict()
    out = {
        f"{s}.{k}": v for s, m in sd["losses"].items() for k, v in m.items() if isinstance(v, torch.Tensor)
    }
    for name, opt in sd["optimisers"].items():
        for i, st in opt["state"].items():
            out.update({f"adam.{name}.{i}.{k}": v for k, v in st.items() if isinstance(v, torch.Tensor)})
    return out


def _grads(learner: Learner) -> tuple[dict[str, torch.Tensor], list]:
    """The gradients each optimiser steps on (after clipping), by optimiser and index; hooks."""
    seen: dict[str, torch.Tensor] = {}

    def keep(name: str):
        def hook(opt, args, kwargs):
            for i, p in enumerate(opt.param_groups[0]["params"]):
                if p.grad is not None:
                    seen[f"{name}.{i}"] = p.grad.detach().clone()

        return hook

    return seen, [opt.register_step_pre_hook(keep(n)) for n, opt in learner.optimisers.items()]


def _equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], what: str) -> None:
    assert a.keys() == b.keys(), what
    diff = [k for k in a if not torch.equal(a[k], b[k])]
    assert not diff, f"{what}: {diff[:5]} differ"


def _three_updates_match(name: str, *extra: str) -> None:
    runs = {path: _filled(name, path, *extra) for path in ("fast", "module")}
    try:
        fast, module = runs["fast"].learner, runs["module"].learner
        assert fast.steps[0].forward is not None and module.steps[0].forward is None
        _equal(_tensors(fast), _tensors(module), "after the first round")  # its updates too
        due_actor, expected = [], []
        actor = fast.steps[0].objectives["actor"]
        for u in range(3):
            expected.append(fast.steps[0].calls % actor.every == 0)
            td = runs["module"].rb.sample(runs["module"].cfg.algo.batch_size)
            logs, grads, written = {}, {}, {}
            moved = _targets_moved(fast)
            for path, learner in (("fast", fast), ("module", module)):
                batch = td.clone()
                seen, hooks = _grads(learner)
                torch.manual_seed(100 + u)  # the same random draws (TD3's noise, SAC's samples)
                logs[path] = learner.update({"replay": lambda b=batch: b})
                for h in hooks:
                    h.remove()
                grads[path], written[path] = seen, batch.get("td_error")
            moved()  # each target moved by its own soft update, after its own network's step
            _equal(grads["fast"], grads["module"], f"{name} update {u}: gradients")
            assert torch.equal(written["fast"], written["module"]), f"{name} update {u}: priorities"
            _equal(_tensors(fast), _tensors(module), f"{name} update {u}: parameters, targets, Adam")
            # the same logged scalars; a loss the due objectives do not sum is left out (MATD3's actor)
            assert set(logs["fast"]) <= set(logs["module"])
            _equal(logs["fast"], {k: logs["module"][k] for k in logs["fast"]}, f"{name} update {u}: logs")
            due_actor.append(any(k.endswith("loss_actor") for k in logs["fast"]))
        assert due_actor == expected  # MATD3: the actor's loss on the updates where it steps
        if name == "matd3" and actor.every == 2:  # calls 2, 3, 4 after the first round's two
            assert due_actor == [True, False, True]
    finally:
        for run in runs.values():
            run.collector.shutdown()


def _targets_moved(learner: Learner):
    """Before an update: a check, for after it, that every target of the step's loss module moved
    as ``θ' ← lerp(θ', θ, τ)`` if an optimiser due on this update trains its source, and stayed
    otherwise (from the loss module's own target pairs, not the learner's wiring)."""
    (step,) = learner.steps
    due = {n for n, o in step.objectives.items() if step.calls % o.every == 0}
    owner = {id(p): n for n, o in step.objectives.items() for p in o.params}
    before = []
    for _, source, target in target_pairs(step.loss):
        src, tgt = source.flatten_keys(), target.flatten_keys()
        for k, t in tgt.items():
            before.append((k, t, t.detach().clone(), src[k], owner.get(id(src[k])) in due))

    def check() -> None:
        for k, t, old, src, steps in before:
            want = torch._foreach_lerp([old], [src.detach()], learner.tau)[0] if steps else old
            assert torch.equal(t, want), f"target {k}: {'not moved' if steps else 'moved'} as it should"

    return check


@pytest.mark.parametrize("name", ALGORITHMS)
def test_fast_path_is_bit_identical_to_the_module_path_over_three_updates(one_thread, name):
    """Same seed, same batches: after three updates (MATD3: a delayed actor update between two
    actor updates) the gradients, priorities, logged losses and every parameter, target and Adam
    state are equal with torch.equal."""
    _three_updates_match(name)


@pytest.mark.parametrize(
    ("name", "extra"),
    [
        (
            "maddpg",
            ["network.share_critic=false", "network.share_actor=true", "algo.loss_function=smooth_l1"],
        ),
        (
            "matd3",
            ["env.scenario=4v2", "network.share_critic=false", "algo.policy_delay=3", "algo.grad_clip=0.5"],
        ),
        ("iddpg", ["network.share_critic=false", "algo.loss_function=l1"]),
        ("masac", ["env.scenario=4v2", "network.share_critic=false", "algo.loss_function=l1"]),
        (
            "maac",
            ["network.share_critic=false", "algo.attention_query=state_action", "algo.attention_heads=2"],
        ),
    ],
)
def test_fast_path_is_bit_identical_off_the_defaults(one_thread, name, extra):
    _three_updates_match(name, *extra)


@pytest.mark.parametrize("name", ["matd3", "maac"])
def test_fast_path_is_bit_identical_under_bf16_autocast(one_thread, name):
    """precision=bf16 (the speed preset's cells): the same ops under the same autocast, the same
    bits (MAAC: its own autograd function runs its backward under the forward's autocast)."""
    _three_updates_match(name, "precision=bf16")


@pytest.mark.parametrize("name", ["maddpg", "matd3"])
def test_a_short_run_gives_the_same_metrics_and_checkpoint_on_either_path(tmp_path, name):
    """A whole TINY run (collection, updates, evaluation, checkpoints) on update_path=fast and
    =module: identical metrics.json and checkpoint tensors (and, for MADDPG, every logged value)."""
    outs = {}
    for path in ("fast", "module"):
        out = tmp_path / path
        train(configure(name, [*TINY, "threads=1", f"update_path={path}", f"out_dir={out}"]), quiet=True)
        outs[path] = out
    assert json.loads((outs["fast"] / "metrics.json").read_text()) == json.loads(
        (outs["module"] / "metrics.json").read_text()
    )
    _equal(loss_params(outs["fast"]), loss_params(outs["module"]), "checkpoint")
    logs = {p: _csv_logs(out) for p, out in outs.items()}
    if name == "matd3":  # loss_actor is the mean over the due updates on the fast path
        logs = {p: {k: v for k, v in lg.items() if "loss_actor" not in k} for p, lg in logs.items()}
    assert logs["fast"] == logs["module"] and any("loss_q" in k or "loss_v" in k for k in logs["fast"])


def _csv_logs(folder: Path) -> dict[str, str]:
    """Every scalar the CSV logger wrote but the timings, by name: ``step,value`` lines."""
    scalars = folder / "logs" / folder.name / "scalars"  # the CSV logger's experiment: the run's name
    return {
        str(f.relative_to(scalars)): f.read_text() for f in scalars.rglob("*.csv") if f.stem != "frames_per_s"
    }


# ------------------------------------------------------------------------------------ the learner
def test_the_learner_tells_the_forward_which_losses_the_due_objectives_sum(monkeypatch):
    algo, _ = build_algorithm("matd3", "update_path=fast")
    (step,) = algo.steps
    assert isinstance(step.forward, TD3TensorLoss) and step.forward.loss is step.loss
    learner = Learner(algo.steps, tau=0.01)
    due = [(n, o) for n, o in step.objectives.items()]
    assert learner.needed(step, due) == frozenset({"loss_qvalue", "loss_actor"})
    assert learner.needed(step, due[:1]) == frozenset({"loss_qvalue"})
    seen = []
    forward = learner._forward[step.name]
    monkeypatch.setitem(
        learner._forward, step.name, lambda td, needed: seen.append(needed) or forward(td, needed=needed)
    )
    rb = algo.make_buffer()
    rb.extend(_random_transitions(algo, 64), source=0)
    logs = [learner.update(algo.sources(rb)) for _ in range(3)]
    both, critic = frozenset({"loss_qvalue", "loss_actor"}), frozenset({"loss_qvalue"})
    assert seen == [both, critic, both]  # policy_delay 2: the actor on calls 0 and 2
    assert ["matd3/loss_actor" in lg for lg in logs] == [True, False, True]


def _random_transitions(algo, n: int):
    """``n`` random transitions of the algorithm's world layout (what the buffer stores)."""
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(1)
    na, od = algo.env.n_agents, algo.env.obs_dim
    return TensorDict(
        {
            ("agents", "observation"): torch.randn(n, na, od, generator=g),
            ("agents", "action"): torch.rand(n, na, 3, generator=g) * 2 - 1,
            ("next", "agents", "observation"): torch.randn(n, na, od, generator=g),
            ("next", "agents", "reward"): torch.randn(n, na, 1, generator=g),
            ("next", "agents", "done"): torch.zeros(n, na, 1, dtype=torch.bool),
            ("next", "agents", "terminated"): torch.rand(n, na, 1, generator=g) < 0.2,
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        },
        [n],
    )


def test_compile_compiles_the_fast_forward_and_bf16_wraps_it_in_autocast(monkeypatch):
    compiled = []
    monkeypatch.setattr(torch, "compile", lambda fn, **kw: compiled.append(fn) or fn)
    algo, _ = build_algorithm("maddpg", "compile=true")
    algo.make_learner(None)
    assert len(compiled) == 1 and isinstance(compiled[0], DDPGTensorLoss)
    monkeypatch.undo()

    algo, _ = build_algorithm("maac", "precision=bf16")  # its own autograd function under autocast too
    learner = algo.make_learner(None)
    (step,) = algo.steps
    dtypes = []
    real = step.forward.losses

    def spy(b, needed=None):
        out = real(b, needed)
        dtypes.append(torch.get_autocast_dtype("cpu") if torch.is_autocast_enabled("cpu") else None)
        return out

    monkeypatch.setattr(step.forward, "losses", spy)
    rb = algo.make_buffer()
    rb.extend(_random_transitions(algo, 64), source=0)
    log = learner.update(algo.sources(rb))
    assert dtypes == [torch.bfloat16] and math.isfinite(float(log["maac/loss_qvalue"]))


@pytest.mark.slow  # torch.compile of the tensor forward and its backward: ~60 s
def test_the_compiled_fast_forward_traces_and_matches_eager(monkeypatch):
    """MATD3 on update_path=fast, compile=true: a graph per set of needed losses (with and without
    the delayed actor), the same updates as eager up to float rounding (inductor's random numbers
    made eager's, ``fallback_random``, so that the smoothing noise is the same)."""
    import torch._inductor.config as inductor
    from torch._dynamo.utils import counters

    monkeypatch.setattr(inductor, "fallback_random", True)
    runs = {}
    for compile_ in (False, True):
        before = counters["stats"]["unique_graphs"]
        algo, _ = build_algorithm("matd3", f"compile={str(compile_).lower()}")
        rb = algo.make_buffer()
        rb.extend(_random_transitions(algo, 64), source=0)
        learner = algo.make_learner(rb)
        torch.manual_seed(3)
        runs[compile_] = [learner.update(algo.sources(rb)) for _ in range(3)]
        assert (counters["stats"]["unique_graphs"] > before) is compile_
    for e, c in zip(runs[False], runs[True], strict=True):
        assert e.keys() == c.keys()
        for k in e:
            torch.testing.assert_close(c[k], e[k], rtol=1e-4, atol=1e-5)


# ------------------------------------------------------------------------------------ fallbacks
def _ddpg(**kwargs) -> DDPGLoss:
    from sdamarl.networks import make_ddpg_actor

    loss = DDPGLoss(
        make_ddpg_actor(2, 4, hidden=8),
        kwargs.pop("critic", None) or make_critic(2, 4, hidden=8, num_q=1),
        delay_actor=True,
        delay_value=True,
        **kwargs,
    )
    loss.set_keys(**MULTIAGENT_KEYS)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    return loss


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda: _ddpg(reduction="sum"), "reduction='sum'"),
        (lambda: _ddpg(critic=make_critic(2, 4, hidden=8, num_q=1, ego_first=False)), "centralised"),
        (lambda: type("MyDDPG", (DDPGLoss,), {})(*_ddpg().actor_critic.module), "no tensor loss for MyDDPG"),
    ],
)
def test_a_configuration_it_does_not_reproduce_gets_no_tensor_loss(make, reason):
    loss = make()
    assert tensor_loss(loss) is None
    with pytest.raises(NotCovered, match=reason):
        tensor_loss(loss, strict=True)


def test_a_clamped_temperature_a_swapped_loss_and_dsbm_keep_the_module_path():
    algo, _ = build_algorithm("masac")
    assert isinstance(algo.steps[0].forward, SACTensorLoss)  # the default: fast
    a = algo.algo
    clamped = SACLoss(algo.actor, algo.critic, num_qvalue_nets=2, min_alpha=0.01, max_alpha=10.0)
    clamped.set_keys(action=("agents", "action"), log_prob=("agents", "action_log_prob"), **MULTIAGENT_KEYS)
    clamped.make_value_estimator(ValueEstimators.TD0, gamma=a.gamma)
    with pytest.raises(NotCovered, match="clamped SAC temperature"):
        tensor_loss(clamped, strict=True)

    name = "fast_path_swap_for_test"
    register_loss("step", name, lambda algorithm, algo: algorithm._default_loss())
    try:  # the very loss the default builds, but swapped in by algo.loss: the user's, the module's
        algo, _ = build_algorithm("maddpg", f"algo.loss={name}")
        assert algo.steps[0].forward is None
    finally:
        LOSS_REGISTRIES["step"].pop(name, None)
    algo, _ = build_algorithm("maddpg", "update_path=module")
    assert algo.steps[0].forward is None
    algo, _ = build_algorithm("dsbm")  # a DDPGLoss over the switching-attention actor
    assert algo.steps[0].forward is None and type(algo.loss) is DDPGLoss


def test_a_batch_it_does_not_read_as_the_module_goes_to_the_module():
    loss = _ddpg()
    fast = tensor_loss(loss, strict=True)
    td = _batch(6)
    td.set(("collector", "mask"), torch.tensor([True] * 5 + [False]))  # a loss mask: TorchRL's reduction
    out = fast(td.clone())
    ref = loss(td.clone())
    assert all(torch.equal(out[k], ref[k]) for k in ("loss_value", "loss_actor"))
    assert fast.batch(td) is None and fast.batch(_batch(6)) is not None


def test_the_loss_modules_hyperparameters_are_read_at_each_call(one_thread):
    """The loss module stays the source of truth after the forward is built: a changed smoothing
    noise or γ reaches it; a new value estimator hands the calls to the module."""
    algo, _ = build_algorithm("matd3")
    loss, fast = algo.loss, algo.steps[0].forward
    td = _random_transitions(algo, 16)
    td.set("priority_weight", torch.rand(16))

    def same() -> bool:
        outs = []
        for f in (loss, fast):
            torch.manual_seed(0)
            out = f(td.clone())
            outs.append((out["loss_qvalue"], out["loss_actor"]))
        return all(torch.equal(a, b) for a, b in zip(*outs, strict=True))

    assert same()
    loss.policy_noise, loss.noise_clip = 0.9, 0.7
    loss.value_estimator.gamma.fill_(0.5)
    assert same() and fast.uncovered() is None
    loss.make_value_estimator(ValueEstimators.TD1, gamma=0.9)
    assert "another value estimator" in fast.uncovered() and same()


def _batch(n: int):
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            ("agents", "observation"): torch.randn(n, 2, 4, generator=g),
            ("agents", "action"): torch.rand(n, 2, 3, generator=g) * 2 - 1,
            ("next", "agents", "observation"): torch.randn(n, 2, 4, generator=g),
            ("next", "agents", "reward"): torch.randn(n, 2, 1, generator=g),
            ("next", "agents", "done"): torch.zeros(n, 2, 1, dtype=torch.bool),
            ("next", "agents", "terminated"): torch.rand(n, 2, 1, generator=g) < 0.3,
            "priority_weight": torch.rand(n, generator=g),
        },
        [n],
    )


def test_it_reads_the_loss_modules_own_tensors_before_and_after_a_checkpoint_is_loaded():
    algo, _ = build_algorithm("matd3")
    fast, loss = algo.steps[0].forward, algo.loss
    learner = algo.make_learner(None)
    other, _ = build_algorithm("matd3", "seed=1")
    state = other.make_learner(None).state_dict()

    def own() -> None:
        for net in ("actor_network", "qvalue_network"):
            mine = fast.tensors.params[net]
            assert all(a is b for a, b in zip(mine.values(), params(loss, net), strict=True))
            target = getattr(loss, f"target_{net}_params").flatten_keys()
            assert all(v is target[k] for k, v in fast.tensors.targets[net].items())
        lerped = {id(t) for targets, _ in learner._lerp.values() for t in targets}
        assert lerped == {id(t) for ts in fast.tensors.targets.values() for t in ts.values()}

    own()
    learner.load_state_dict(state)  # in place: the same tensors, the checkpoint's values
    own()
    key = next(iter(fast.tensors.params["actor_network"]))
    assert torch.equal(
        fast.tensors.params["actor_network"][key], state["losses"]["matd3"][f"actor_network_params.{key}"]
    )


# ------------------------------------------------------------------------------------ config
def test_update_path_is_checked_and_old_runs_resolve_to_the_fast_path():
    with pytest.raises(
        ValueError, match=r"bad value for 'update_path': 'quick'; allowed: \['fast', 'module'\]"
    ):
        configure("maddpg", ["update_path=quick"])
    assert configure("maac", []).update_path == "fast"
    assert BEFORE_IT_EXISTED["update_path"] == "fast"
