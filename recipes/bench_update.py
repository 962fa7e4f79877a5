"""One off-policy update of the Learner beside its bare-tensor floor: the same arithmetic in plain torch ops.

    python recipes/bench_update.py                     # MADDPG, MATD3, IDDPG, MASAC, MAAC; 1 and 2 threads
    python recipes/bench_update.py --algorithms maddpg matd3 --threads 1 --repeats 50 env.scenario=4v2
    python recipes/bench_update.py --no-check network.critic_hidden=256 compile=true

For each algorithm at its recipe's defaults (``recipes/<algo>.yaml`` over ``recipes/defaults.yaml``,
then the ``key=value`` overrides: 2v1, batch 512, 128-unit networks unless told), the run's buffer
is filled as training fills it (to its first update round); then, per ``--threads`` count
(``torch.set_num_threads``), each timing is ``--warmup`` calls, then the median of ``--repeats``:

- ``Learner (ms)``: one ``learner.update(run.sources)`` on ``update_path=module``: the prioritised
  replay sample, the loss module's forward (TorchRL's ``DDPGLoss``/``TD3Loss``/``SACLoss`` over
  our networks), one ``torch.autograd.grad`` per objective, gradient clipping if the recipe clips,
  fused Adam, the soft target updates, the priorities written back to the buffer;
- ``fixed batch (ms)``: the same update with a source that returns one pre-sampled batch: the
  replay sample's share is the difference with the column before;
- ``reference (ms)``: :class:`Reference`, the bare-tensor reference of the same update: copies of
  the loss module's weights as plain tensors, the batch as plain tensors, the losses of
  :mod:`sdamarl.tensor_losses` (the library's home of this arithmetic: the loss module's ops as
  plain ``addmm``/``bmm``/``relu``/``tanh``...), one ``backward``, ``torch._fused_adam_`` (the kernel
  of ``torch.optim.Adam(fused=True)``), ``torch._foreach_lerp_`` for the targets; no TensorDict, no
  TorchRL module, no optimiser object, no replay sampling (the priorities are computed, not written
  back). The floor of the update's arithmetic on this machine;
- ``ratio``: Learner over reference; ``ratio fixed``: fixed batch over reference;
- ``fast (ms)``, ``fast fixed (ms)``: the two Learner columns on ``update_path=fast`` (the step's
  loss computed by :func:`sdamarl.tensor_losses.tensor_loss` of the loss module, the rest the
  same Learner); ``ratio fast``, ``ratio fast fixed``: over the reference;
- ``checked``: ``equal`` when :func:`check_equal` found the reference's losses, gradients,
  priorities and updated weights equal to each Learner's, module and fast path (fp32, two updates
  each on batches sampled from the run's buffer, the same random draws); ``–`` with ``--no-check``.

An algorithm whose objectives run at different periods (MATD3's actor every ``policy_delay``
updates) is timed over whole periods and reported per update. Run it on an idle machine: anything
running beside it changes every figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.learner import Learner, target_pairs
from sdamarl.loop import Run, configure
from sdamarl.tensor_losses import Batch, LossTensors, NotCovered, TD3TensorLoss, TensorLoss, tensor_loss

__all__ = [
    "ALGORITHMS",
    "Batch",
    "FusedAdam",
    "Reference",
    "batch_tensors",
    "bench_algorithm",
    "check_equal",
    "fill",
    "main",
    "make_reference",
    "path_learner",
]

#: the algorithms this script has a reference for
ALGORITHMS = ("maddpg", "matd3", "iddpg", "masac", "maac")
#: what every bench run sets before the command line's overrides (the physics is not timed here)
BASE = ["env.compile_physics=false", "logger.progress=false"]
#: make_adam's Adam: torch's defaults
BETAS, EPS = (0.9, 0.999), 1e-8


# ------------------------------------------------------------------------------------ batch
def batch_tensors(td: TensorDictBase, fast: TensorLoss) -> Batch:
    """The entries of a sampled batch the losses read (:meth:`TensorLoss.batch`), copied out of the
    TensorDict."""
    b = fast.batch(td)
    if b is None:
        raise NotImplementedError("the tensor loss does not read this batch as the loss module does")
    return Batch(*(None if t is None else t.detach().clone() for t in b))


# ------------------------------------------------------------------------------------ Adam
class FusedAdam:
    """``torch.optim.Adam(fused=True)``'s step without the optimizer: per group one
    ``_foreach_add_`` of the step counts and one ``torch._fused_adam_`` (betas (0.9, 0.999),
    eps 1e-8, no weight decay: :func:`sdamarl.learner.make_adam`'s)."""

    def __init__(self, groups: dict[str, tuple[list[Tensor], float]]) -> None:
        self.groups = {
            name: {
                "params": list(params),
                "lr": float(lr),
                "exp_avg": [torch.zeros_like(p, memory_format=torch.preserve_format) for p in params],
                "exp_avg_sq": [torch.zeros_like(p, memory_format=torch.preserve_format) for p in params],
                "step": [torch.zeros((), dtype=torch.float32, device=p.device) for p in params],
            }
            for name, (params, lr) in groups.items()
        }

    @torch.no_grad()
    def step(self, names: Sequence[str]) -> None:
        for name in names:
            g = self.groups[name]
            torch._foreach_add_(g["step"], 1)
            torch._fused_adam_(
                g["params"],
                [p.grad for p in g["params"]],
                g["exp_avg"],
                g["exp_avg_sq"],
                [],
                g["step"],
                amsgrad=False,
                lr=g["lr"],
                beta1=BETAS[0],
                beta2=BETAS[1],
                weight_decay=0.0,
                eps=EPS,
                maximize=False,
                grad_scale=None,
                found_inf=None,
            )

    def load_state(self, name: str, index: int, state: dict[str, Tensor]) -> None:
        """One parameter's state from a ``torch.optim.Adam``."""
        g = self.groups[name]
        for key in ("exp_avg", "exp_avg_sq", "step"):
            g[key][index] = state[key].detach().clone().to(g["params"][index].device)


# ------------------------------------------------------------------------------------ references
class Reference:
    """The bare-tensor reference of one update of an algorithm built by :class:`sdamarl.loop.Run`.

    Holds copies of the loss module's parameters and targets (and SAC's log α) as plain tensors,
    and of a Learner's Adam states and call counter, so it continues that Learner exactly.
    :meth:`update` takes a :class:`Batch` and does one update: the losses of
    :func:`sdamarl.tensor_losses.tensor_loss` of the loss module computed on the copies (the
    library's arithmetic, one home for it), one ``backward`` of their sum (the objectives'
    parameters are disjoint and each loss reaches only its own: the critic is detached in the
    actor loss, the targets are computed without a graph), gradient clipping per objective if
    configured, :class:`FusedAdam` on the due objectives, one ``_foreach_lerp_`` of the targets that
    follow them. Learning rates, τ, clipping and the actor's delay come from the run's config, not
    from the Learner.
    """

    def __init__(self, learner: Learner, cfg: Any) -> None:
        a = cfg.algo
        if a.get("loss") is not None:
            raise NotImplementedError(f"no reference for a swapped loss (algo.loss={a.loss})")
        if str(cfg.get("precision", "fp32")) != "fp32":
            raise NotImplementedError("the reference is fp32")
        (step,) = learner.steps
        self.name, self.loss = step.name, step.loss
        self.calls = step.calls
        self.tau = float(a.tau)
        self.grad_clip = float(a.grad_clip) if a.grad_clip else None
        lr, scale = float(a.lr), float(a.get("lr_scale", 1.0))
        #: learning rate of each objective, as OffPolicyAlgorithm.actor_critic_step sets them
        self.lrs = {
            "critic": float(a.critic_lr or lr) * scale,
            "actor": float(a.actor_lr or lr) * scale,
            "alpha": float(a.get("alpha_lr") or lr) * scale,
        }
        try:
            probe = tensor_loss(self.loss, strict=True)
        except NotCovered as err:
            raise NotImplementedError(f"no reference: {err}") from err
        self.critic = probe.critic_name
        # the weights, as plain tensors: trained ones (leaves), the targets, log α
        self.params: dict[str, dict[str, Tensor]] = {}
        self.targets: dict[str, dict[str, Tensor]] = {}
        self.names: dict[int, tuple[str, str]] = {}  # id of a loss-module tensor → (network, key)
        for net in probe.networks:
            source = getattr(self.loss, f"{net}_params").flatten_keys()
            self.params[net] = {k: v.detach().clone().requires_grad_(True) for k, v in source.items()}
            self.names.update({id(v): (net, k) for k, v in source.items()})
        for net, _, target in target_pairs(self.loss):  # the loss module's own targets (as the Learner's)
            if net in self.params:
                self.targets[net] = {k: v.detach().clone() for k, v in target.flatten_keys().items()}
        self.log_alpha = None
        if isinstance(getattr(self.loss, "log_alpha", None), torch.nn.Parameter):
            self.log_alpha = self.loss.log_alpha.detach().clone().requires_grad_(True)
            self.names[id(self.loss.log_alpha)] = ("alpha", "log_alpha")
        self.fast = tensor_loss(
            self.loss, LossTensors(self.params, self.targets, self.log_alpha), strict=True
        )
        #: objective → its parameters and the loss keys it sums
        self.trained = {"critic": list(self.params[self.critic].values())}
        self.trained["actor"] = list(self.params["actor_network"].values())
        critic_key = "loss_value" if self.critic == "value_network" else "loss_qvalue"
        self.keys = {"critic": {critic_key}, "actor": {"loss_actor"}}
        if self.log_alpha is not None:
            self.trained["alpha"], self.keys["alpha"] = [self.log_alpha], {"loss_alpha"}
        #: updates after which the due objectives repeat (MATD3's actor every policy_delay)
        self.period = int(a.policy_delay) if isinstance(self.fast, TD3TensorLoss) else 1
        self.adam = FusedAdam({n: (ps, self.lrs[n]) for n, ps in self.trained.items()})
        for name, opt in learner.optimisers.items():  # the Learner's Adam states
            for p in opt.param_groups[0]["params"]:
                state = opt.state.get(p)
                if state:
                    ref = self.tensor(*self.names[id(p)])
                    index = [id(q) for q in self.adam.groups[name]["params"]].index(id(ref))
                    self.adam.load_state(name, index, state)
        #: (targets, sources) of each objective: the targets of the networks it trains
        follows = {"critic": self.critic, "actor": "actor_network"}
        self.follow = {
            obj: (list(self.targets[net].values()), [self.params[net][k] for k in self.targets[net]])
            for obj, net in follows.items()
            if net in self.targets
        }
        self._lerp: dict[tuple[str, ...], tuple[list[Tensor], list[Tensor]]] = {}  # by due objectives
        self.grads: dict[tuple[str, str], Tensor] = {}

    def due(self) -> tuple[str, ...]:
        """The objectives that step at this update."""
        if self.calls % self.period:
            return ("critic",)
        return tuple(self.trained)

    def tensor(self, net: str, key: str) -> Tensor:
        return self.log_alpha if net == "alpha" else self.params[net][key]

    def named_tensors(self) -> dict[tuple[str, str], Tensor]:
        """Every trained tensor by (network, key)."""
        out = {(net, k): v for net, p in self.params.items() for k, v in p.items()}
        if self.log_alpha is not None:
            out["alpha", "log_alpha"] = self.log_alpha
        return out

    def batch(self, td: TensorDictBase) -> Batch:
        return batch_tensors(td, self.fast)

    # the update
    def update(self, b: Batch, record: bool = False) -> dict[str, Tensor]:
        """One update on ``b``; returns the losses and ``td_error`` (the priorities, [B, N]).
        ``record``: keep each stepped parameter's (clipped) gradient in :attr:`grads`."""
        due = self.due()
        out = self.fast.losses(b, frozenset(k for n in due for k in self.keys[n]))
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        groups = self.trained
        if self.grad_clip:
            for name in due:
                torch.nn.utils.clip_grad_norm_(groups[name], self.grad_clip, foreach=True)
        if record:
            self.grads = {
                key: p.grad.detach().clone() for key, p in self.named_tensors().items() if p.grad is not None
            }
        self.adam.step(due)
        if due not in self._lerp:  # the targets that follow the due objectives, as one list
            follow = [self.follow[n] for n in due if n in self.follow]
            self._lerp[due] = ([t for f in follow for t in f[0]], [s for f in follow for s in f[1]])
        with torch.no_grad():
            torch._foreach_lerp_(*self._lerp[due], self.tau)
        for name in due:
            for p in groups[name]:
                p.grad = None
        self.calls += 1
        return {k: v.detach() for k, v in out.items()}


def make_reference(run: Run, learner: Learner | None = None) -> Reference:
    """The reference of ``run``'s algorithm, continuing ``learner`` (default the run's: weights,
    Adam, counter)."""
    name = run.cfg.algorithm
    if name not in ALGORITHMS:
        raise NotImplementedError(f"no reference for {name!r}; have {sorted(ALGORITHMS)}")
    return Reference(run.learner if learner is None else learner, run.cfg)


def path_learner(run: Run, fast: bool) -> Learner:
    """A Learner of ``run``'s algorithm on ``update_path=fast`` (its step's loss computed by
    :func:`~sdamarl.tensor_losses.tensor_loss`) or ``=module`` (the loss module's forward),
    whatever the run's config says: the same loss module, a copy of the run's Learner state
    (Adam, counters)."""
    (step,) = run.learner.steps
    forward = tensor_loss(step.loss, strict=True) if fast else None
    copy = dataclasses.replace(step, forward=forward)
    steps, run.algo.steps = run.algo.steps, [copy]
    try:
        learner = run.algo.make_learner(run.rb)
    finally:
        run.algo.steps = steps
    learner.load_state_dict(run.learner.state_dict())
    return learner


# ------------------------------------------------------------------------------------ checks
def fill(run: Run) -> None:
    """Collect, store and update as training does until the Learner's first update round."""
    while run.learner.updates == 0:
        run.round()


def _close(actual: Tensor, expected: Tensor, what: str, rtol: float, atol: float) -> None:
    """``assert_close`` with ``atol`` relative to the expected tensor's largest magnitude."""
    scale = float(expected.detach().abs().max()) if expected.numel() else 1.0
    torch.testing.assert_close(
        actual, expected, rtol=rtol, atol=atol * max(scale, 1e-30), msg=lambda m: f"{what}: {m}"
    )


def check_equal(
    run: Run,
    updates: int = 2,
    seed: int = 0,
    rtol: float = 1e-5,
    atol: float = 1e-5,
    reference_seed: int | None = None,
    perturb: Callable[[Batch], Batch] | None = None,
    learner: Learner | None = None,
) -> Reference:
    """Run ``updates`` updates of ``learner`` (default the run's) and of a fresh
    :func:`make_reference` side by side, each on one batch sampled from the run's buffer, and
    assert they agree (fp32, ``torch.testing.assert_close``; ``atol`` is relative to each expected
    tensor's largest magnitude): every loss the reference computes (the Learner's ``<step>/loss_*``
    logs), the priorities (``td_error``), each stepped parameter's gradient as Adam receives it
    (after clipping; read by a step pre-hook on the Learner's optimisers) and every parameter and
    target after the update.

    The random draws (TD3's smoothing noise, SAC's two reparameterised samples) are the same in
    both: torch's global generator is seeded with ``seed + update`` right before each path, and the
    reference draws the same tensors in the same order as the loss module (``reference_seed``
    seeds the reference's path differently, and ``perturb`` changes its batch: for tests that the
    check can fail). Returns the reference, equal to the Learner after the updates."""
    learner = run.learner if learner is None else learner
    (step,) = learner.steps
    ref = make_reference(run, learner)
    module = {
        (net, k): v
        for net in ref.params
        for k, v in getattr(ref.loss, f"{net}_params").flatten_keys().items()
    }
    if ref.log_alpha is not None:
        module["alpha", "log_alpha"] = ref.loss.log_alpha
    captured: dict[int, Tensor] = {}

    def keep(opt: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
        for group in opt.param_groups:
            captured.update({id(p): p.grad.detach().clone() for p in group["params"] if p.grad is not None})

    hooks = [opt.register_step_pre_hook(keep) for opt in learner.optimisers.values()]
    try:
        for u in range(updates):
            td = run.rb.sample(run.cfg.algo.batch_size)
            b = ref.batch(td)
            if perturb is not None:
                b = perturb(b)
            captured.clear()
            torch.manual_seed(seed + u)
            log = learner.update({"replay": lambda td=td: td})
            torch.manual_seed(seed + u if reference_seed is None else reference_seed + u)
            out = ref.update(b, record=True)
            what = f"{step.name}, update {u}"
            for k, v in out.items():
                if k.startswith("loss_"):
                    _close(v, log[f"{step.name}/{k}"], f"{what}: {k}", rtol, atol)
            _close(out["td_error"], td.get("td_error"), f"{what}: td_error", rtol, atol)
            stepped = {ref.names[i] for i in captured}
            if stepped != set(ref.grads):
                raise AssertionError(
                    f"{what}: the Learner stepped {sorted(stepped)}, the reference {sorted(ref.grads)}"
                )
            for key, g in ref.grads.items():
                _close(g, captured[id(module[key])], f"{what}: gradient of {key}", rtol, atol)
            for key, v in ref.named_tensors().items():
                _close(v.detach(), module[key].detach(), f"{what}: {key} after the update", rtol, atol)
            for net, target in ref.targets.items():
                theirs = getattr(ref.loss, f"target_{net}_params").flatten_keys()
                for k, v in target.items():
                    _close(v, theirs.get(k), f"{what}: target {net} {k} after the update", rtol, atol)
    finally:
        for h in hooks:
            h.remove()
    return ref


# ------------------------------------------------------------------------------------ timing
def median_ms(
    fn: Callable[[], Any], repeats: int, warmup: int, period: int, sync: Callable[[], None]
) -> float:
    """Median over ``repeats`` of the time of ``period`` calls of ``fn``, per call, after ``warmup``
    calls (a whole number of periods)."""
    for _ in range(max(warmup, 1) * period):
        fn()
    sync()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(period):
            fn()
        sync()
        times.append((time.perf_counter() - t0) / period)
    return 1e3 * statistics.median(times)


#: the table's columns
COLUMNS = (
    "algorithm",
    "threads",
    "Learner (ms)",
    "fixed batch (ms)",
    "reference (ms)",
    "ratio",
    "ratio fixed",
    "fast (ms)",
    "fast fixed (ms)",
    "ratio fast",
    "ratio fast fixed",
    "checked",
)


def bench_algorithm(name: str, overrides: list[str], args: argparse.Namespace) -> list[list[str]]:
    """The rows of one algorithm: build and fill its run, check its reference against the Learner
    on either update path, time per thread count."""
    run = Run(configure(name, overrides), evaluation=False)
    rows = []
    try:
        fill(run)
        learners = {"module": path_learner(run, fast=False), "fast": path_learner(run, fast=True)}
        if args.check:
            check_equal(run, learner=learners["module"])
            ref = check_equal(run, learner=learners["fast"])
        else:
            ref = make_reference(run, learners["fast"])
        fixed = run.rb.sample(run.cfg.algo.batch_size)
        fixed_sources = {**run.sources, "replay": lambda: fixed}
        b = ref.batch(fixed)
        cuda = str(run.cfg.device).startswith("cuda")
        sync = torch.cuda.synchronize if cuda else (lambda: None)
        timing = partial(median_ms, repeats=args.repeats, warmup=args.warmup, period=ref.period, sync=sync)
        for t in args.threads:
            torch.set_num_threads(t)
            ms = {}
            for path, learner in learners.items():
                ms[path] = timing(partial(learner.update, run.sources))
                ms[f"{path} fixed"] = timing(partial(learner.update, fixed_sources))
            floor = timing(partial(ref.update, b))
            rows.append(
                [
                    name,
                    str(t),
                    f"{ms['module']:.2f}",
                    f"{ms['module fixed']:.2f}",
                    f"{floor:.2f}",
                    f"{ms['module'] / floor:.2f}",
                    f"{ms['module fixed'] / floor:.2f}",
                    f"{ms['fast']:.2f}",
                    f"{ms['fast fixed']:.2f}",
                    f"{ms['fast'] / floor:.2f}",
                    f"{ms['fast fixed'] / floor:.2f}",
                    "equal" if args.check else "–",
                ]
            )
            print(" | ".join(f"{c:>16}" for c in rows[-1]), flush=True)
    finally:
        run.collector.shutdown()
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--algorithms", nargs="+", default=list(ALGORITHMS), choices=ALGORITHMS)
    p.add_argument("--threads", nargs="+", type=int, default=[1, 2], help="torch.set_num_threads per row")
    p.add_argument("--repeats", type=int, default=20, help="timed calls (periods) per figure; the median")
    p.add_argument("--warmup", type=int, default=5, help="untimed calls (periods) before each figure")
    p.add_argument("--no-check", dest="check", action="store_false", help="skip check_equal")
    p.add_argument("overrides", nargs="*", help="config overrides for every algorithm, e.g. env.scenario=4v2")
    args = p.parse_args(argv)
    extra = [*BASE, *args.overrides]
    threads0 = torch.get_num_threads()
    print(f"overrides: {extra}; {args.warmup} warm-up, median of {args.repeats}")
    print(" | ".join(f"{c:>16}" for c in COLUMNS), flush=True)
    try:
        for name in args.algorithms:
            bench_algorithm(name, extra, args)
    finally:
        torch.set_num_threads(threads0)


if __name__ == "__main__":
    main()
