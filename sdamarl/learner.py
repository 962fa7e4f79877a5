"""One learner for every algorithm: update steps, their optimisers, target updates and state.

An algorithm (:mod:`sdamarl.algorithms`) describes its updates as a list of :class:`UpdateStep`:
which loss module, on which batch (``"replay"``, ``"harvested"``, ``"fresh"``...), how often, and
which optimisers (:class:`Objective`: the ``loss_*`` keys it sums, the parameters it trains, its
learning rate and its own period, e.g. a delayed actor). The :class:`Learner` runs them:

- an Adam optimiser per objective, gradient-norm clipping (``grad_clip``); each objective's gradient
  is taken with respect to its own parameters only (``torch.autograd.grad``), all of a step's
  gradients before any of its optimisers steps (losses of one forward, e.g. TorchRL's
  ``DDPGLoss``, share a graph);
- the target update of **every** loss module that has target parameters: after an optimiser
  steps, each ``target_<net>_params`` whose source ``<net>_params`` that optimiser trains moves by
  ``θ' ← (1 − τ) θ' + τ θ`` — so a target actor follows its actor's delay and a critic's target
  moves only on updates where that critic stepped, whatever loss module (ours or TorchRL's) holds it;
- priorities written back to the replay buffer from a step's ``td_error`` when it asks;
- every ``loss_*`` key (and scalar diagnostic) logged as ``<step>/<key>``, accumulated as tensors
  and read back once per round (no host synchronisation per update);
- a ``state_dict`` of every loss module (parameters and targets), optimiser and counter;
- ``precision="bf16"``: each loss forward under ``torch.autocast(dtype=torch.bfloat16)`` (the
  matrix products in bf16, on CPUs with AVX-512 BF16 or AMX and on GPUs), with fp32 parameters,
  gradients and optimiser state (docs/performance.md, "bf16");
- a step's loss computed another way (``UpdateStep.forward``, e.g. :mod:`sdamarl.tensor_losses`:
  TorchRL's losses as plain tensor ops over the loss module's own parameters): the learner calls
  it instead of the loss module, told which ``loss_*`` keys the objectives due on this call sum,
  so it may skip the others (MATD3's delayed actor); everything else (optimisers, targets,
  state) stays the loss module's.

Example:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from sdamarl.losses import TwinQLoss
    >>> from sdamarl.networks import make_critic, make_ddpg_actor
    >>> loss = TwinQLoss(make_critic(2, 4, hidden=8, num_q=1), actor_network=make_ddpg_actor(2, 4, hidden=8))
    >>> td = TensorDict({("agents", "observation"): torch.randn(6, 2, 4),
    ...                  ("agents", "action"): torch.rand(6, 2, 3) * 2 - 1,
    ...                  ("next", "agents", "observation"): torch.randn(6, 2, 4),
    ...                  ("next", "agents", "reward"): torch.randn(6, 2, 1),
    ...                  ("next", "terminated"): torch.zeros(6, 1, dtype=torch.bool)}, [6])
    >>> step = UpdateStep("critic", loss, {"critic": Objective(params(loss, "qvalue_network"), lr=1e-3)})
    >>> learner = Learner([step], tau=0.01)
    >>> sorted(learner.update({"replay": lambda: td}))
    ['critic/loss_qvalue', 'critic/q_mean', 'critic/target_mean']
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import LossModule

__all__ = [
    "PRECISIONS",
    "UPDATE_PATHS",
    "Learner",
    "Objective",
    "UpdateStep",
    "mean_logs",
    "params",
    "soft_update_",
    "target_pairs",
]


def params(loss: LossModule, network: str) -> list[nn.Parameter]:
    """The trainable leaves of ``loss.<network>_params`` (the parameters its optimiser must own:
    for TorchRL losses that copy a network, e.g. ``TD3Loss``'s twin critics, these are the copies)."""
    p = getattr(loss, f"{network}_params", None)
    if p is None:
        raise ValueError(f"{type(loss).__name__} has no {network}_params")
    return [v for v in p.flatten_keys().values() if isinstance(v, torch.Tensor) and v.requires_grad]


def target_pairs(loss: LossModule) -> list[tuple[str, TensorDictBase, TensorDictBase]]:
    """``(network, source params, target params)`` of every target network of ``loss``."""
    out = []
    for name, _ in loss.named_children():
        if name.startswith("target_") and name.endswith("_params"):
            net = name[len("target_") : -len("_params")]
            source = getattr(loss, f"{net}_params", None)
            if source is not None:
                out.append((net, source, getattr(loss, name)))
    return out


@torch.no_grad()
def soft_update_(loss: LossModule, network: str, tau: float) -> bool:
    """``θ' ← (1 − τ) θ' + τ θ`` for the ``target_<network>_params`` of ``loss`` (if it has them).

    TorchRL's ``SoftUpdate`` moves every target of a loss module at once; here each network's
    target moves on the updates where that network stepped. Returns whether a target was found.
    """
    target = getattr(loss, f"target_{network}_params", None)
    if target is None:
        return False
    source = getattr(loss, f"{network}_params").flatten_keys()
    target = target.flatten_keys()
    keys = [k for k in source.keys() if isinstance(target.get(k), torch.Tensor)]
    torch._foreach_lerp_([target[k].data for k in keys], [source[k].data for k in keys], float(tau))
    return True


@dataclass
class Objective:
    """One optimiser: the sum of some ``loss_*`` keys of a step's output, over some parameters.

    Args:
        params: what it trains (``params(loss, "actor_network")``...).
        lr: Adam learning rate.
        keys: the ``loss_*`` keys it sums; ``None`` sums every ``loss_*`` key of the step.
        every: runs on the step's calls where ``calls % every == 0`` (a delayed actor: 2).
    """

    params: Sequence[nn.Parameter]
    lr: float
    keys: Sequence[str] | None = None
    every: int = 1

    def __post_init__(self) -> None:
        self.params = list(self.params)
        if not self.params:
            raise ValueError("an Objective needs at least one parameter to train")
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise ValueError(f"every must be an int >= 1, got {self.every!r}")


@dataclass
class UpdateStep:
    """One loss module, the batch it reads and the optimisers it drives.

    Args:
        name: log prefix and state-dict name (``"critic"``, ``"actor"``, ``"diffusion"``...).
        loss: any TorchRL ``LossModule`` (its ``loss_*`` outputs are what the objectives sum).
        objectives: optimiser name → :class:`Objective`.
        batch: which batch source it reads (a key of the sources passed to :meth:`Learner.update`).
        every: runs on updates where ``update % every == 0``.
        ready: optional ``() -> bool``; the step is skipped while it is False (no batch yet).
        rows: optional ``(batch) -> batch``: the rows of the shared batch this step learns from
            (Alg. 3 line 17: the source-1 rows of B); the step is skipped when none are left.
        priorities: write the batch's ``td_error`` back to the buffer (through ``on_priorities``).
        after: optional hook ``(step_output) -> None`` run after its optimisers stepped (EMA...).
        forward: optional ``(batch, needed=...) -> outputs``: the step's loss computed another way
            (:func:`sdamarl.tensor_losses.tensor_loss`), called instead of ``loss`` (compiled and
            autocast as it would be). It returns what ``loss`` returns that the learner uses (a
            TensorDict or a mapping: the ``loss_*`` keys, scalar diagnostics) and writes the
            priorities into the batch as ``loss`` does. ``needed`` is the frozenset of the
            ``loss_*`` keys the objectives due on this call sum (``None``: every key, when a due
            objective sums all of them): a loss outside it may be left out (the learner neither
            back-propagates nor requires it); the gradients must reach ``loss``'s own parameters
            (the ones the objectives hold). Set it before the :class:`Learner` is built.
    """

    name: str
    loss: LossModule
    objectives: dict[str, Objective]
    batch: str = "replay"
    every: int = 1
    ready: Callable[[], bool] | None = None
    rows: Callable[[TensorDictBase], TensorDictBase] | None = None
    priorities: bool = False
    after: Callable[[TensorDictBase], None] | None = None
    forward: Callable[..., TensorDictBase | Mapping[str, torch.Tensor]] | None = None
    calls: int = field(default=0, init=False)


FUSED_ADAM_DEVICES = ("cpu", "cuda")
#: ``torch.compile`` modes a learner takes; "reduce-overhead" replays CUDA graphs on a GPU
COMPILE_MODES = ("default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")
#: the precisions of a loss forward: fp32, or bf16 autocast over fp32 master weights
PRECISIONS = ("fp32", "bf16")
#: how an off-policy step computes its loss (``update_path``): "fast", TorchRL's loss as plain tensor
#: ops (:mod:`sdamarl.tensor_losses`, where it covers the loss), or "module", the loss module's forward
UPDATE_PATHS = ("fast", "module")


def make_adam(params: Sequence[torch.Tensor], lr: float) -> torch.optim.Adam:
    """Adam with PyTorch's fused kernel where every parameter allows it (floating point, on CPU
    or CUDA): one kernel for all parameters instead of a Python loop of elementwise ops per
    parameter (about 5× cheaper per step on CPU, docs/performance.md); the same update up to
    rounding. Otherwise the default implementation.

    The fused CPU kernel reads a gradient as if it had its parameter's memory layout: a gradient
    with other strides (``torch.autograd.grad`` of a weight used transposed, as in
    :class:`~sdamarl.multiagent_mlp.StackedMultiAgentMLP`) must be made contiguous first, which
    :meth:`Learner.update` does; ``loss.backward()`` already lays gradients out like their
    parameters."""
    fused = bool(params) and all(
        p.is_floating_point() and p.is_contiguous() and p.device.type in FUSED_ADAM_DEVICES for p in params
    )
    return torch.optim.Adam(params, lr=lr, fused=fused or None)


class Learner:
    """Runs the :class:`UpdateStep` list of an algorithm (see the module docstring).

    Args:
        steps: the update steps, in the order they run within one update.
        tau: soft-update coefficient of every target network.
        grad_clip: max gradient norm per objective (``None``/0: no clipping).
        on_priorities: ``(batch) -> None``, e.g. ``rb.update_priority``, for steps with
            ``priorities=True``.
        lr_scale: multiplies every objective's learning rate (``algo.lr_scale``: one knob that
            scales an algorithm's rates together, the benchmark's tuning sweep).
        compile: run each step's loss module (or its ``forward`` when set) under
            ``torch.compile`` (its backward compiled by AOTAutograd); the same losses and
            parameters as eager.
        compile_mode: ``torch.compile``'s mode, one of :data:`COMPILE_MODES`
            ("reduce-overhead": CUDA graphs on a GPU; on CPU the same as "default").
        precision: one of :data:`PRECISIONS`: "bf16" runs each loss forward under bf16 autocast
            (on the device of the step's loss module); parameters and Adam stay fp32.
    """

    def __init__(
        self,
        steps: Sequence[UpdateStep],
        tau: float,
        grad_clip: float | None = None,
        on_priorities: Callable[[TensorDictBase], None] | None = None,
        lr_scale: float = 1.0,
        compile: bool = False,
        compile_mode: str = "default",
        precision: str = "fp32",
    ) -> None:
        if compile_mode not in COMPILE_MODES:
            raise ValueError(f"compile_mode {compile_mode!r} is not allowed: use one of {COMPILE_MODES}")
        if precision not in PRECISIONS:
            raise ValueError(f"precision {precision!r} is not allowed: use one of {PRECISIONS}")
        names = [s.name for s in steps]
        if len(set(names)) != len(names):
            raise ValueError(f"update step names must be unique, got {names}")
        if not 0.0 <= float(tau) <= 1.0:
            raise ValueError(f"tau must be in [0, 1], got {tau!r}")
        if not float(lr_scale) > 0.0:
            raise ValueError(f"lr_scale must be a positive factor, got {lr_scale!r}")
        self.steps = list(steps)
        self.tau, self.grad_clip, self.on_priorities = float(tau), grad_clip, on_priorities
        self.optimisers: dict[str, torch.optim.Optimizer] = {}
        owner: dict[int, str] = {}
        for step in self.steps:
            for name, obj in step.objectives.items():
                if name in self.optimisers:
                    raise ValueError(f"optimiser name {name!r} is used by two objectives")
                self.optimisers[name] = make_adam(obj.params, float(obj.lr) * float(lr_scale))
                for p in obj.params:
                    owner.setdefault(id(p), name)
        # which targets move after which optimiser: a target follows the optimiser of its source
        self._targets: dict[str, list[tuple[LossModule, str]]] = {n: [] for n in self.optimisers}
        seen: set[tuple[int, str]] = set()
        for loss in self.losses().values():
            flags = getattr(loss, "_has_update_associated", {})
            for k in flags:  # the learner moves the targets: silence TorchRL's "no updater" warning
                flags[k] = True
            for net, source, _ in target_pairs(loss):
                if (id(loss), net) in seen:
                    continue
                seen.add((id(loss), net))
                ids = [id(v) for v in source.flatten_keys().values() if isinstance(v, torch.Tensor)]
                opts = {owner[i] for i in ids if i in owner}
                for name in opts:
                    self._targets[name].append((loss, net))
        #: per optimiser, the (targets, sources) its soft updates lerp, as one list each (read once:
        #: the loss modules' tensors are these objects for good, updated in place by the
        #: optimisers, the soft updates and load_state_dict)
        self._lerp = {name: _lerp_lists(pairs) for name, pairs in self._targets.items()}
        self.updates = 0
        self.precision = precision
        #: autocast device of each step (its loss module's first parameter's), for precision="bf16"
        self._device = {s.name: next(s.loss.parameters()).device.type for s in self.steps}
        #: each step's forward: the loss module itself, or ``torch.compile`` of it (same parameters)
        self.compiled = bool(compile)
        if compile:  # several objectives back-propagate one forward (retain_graph): no donated buffers
            torch._functorch.config.donated_buffer = False
        #: the steps computed by their ``forward`` (told what is ``needed``), not their loss module
        self._own_forward = {s.name for s in self.steps if s.forward is not None}
        forwards = {s.name: s.loss if s.forward is None else s.forward for s in self.steps}
        self._forward = {
            name: torch.compile(f, dynamic=False, mode=compile_mode) if compile else f
            for name, f in forwards.items()
        }
        #: per step and due objectives, the loss keys they sum (what a step's ``forward`` needs)
        self._needed: dict[tuple[str, tuple[str, ...]], frozenset[str] | None] = {}

    def losses(self) -> dict[str, LossModule]:
        """Every loss module by the name of its step."""
        return {s.name: s.loss for s in self.steps}

    def update(self, sources: Mapping[str, Callable[[], TensorDictBase]]) -> dict[str, torch.Tensor]:
        """One update: every due step takes its batch, computes its loss and steps its due
        objectives (each objective's keys summed and back-propagated on its own). A batch source
        is drawn once per update: steps that read the same source share the batch (a critic and
        its actor see the same transitions). Returns the detached scalar outputs as
        ``<step>/<key>`` tensors."""
        log: dict[str, torch.Tensor] = {}
        batches: dict[str, TensorDictBase] = {}
        for step in self.steps:
            if self.updates % step.every or (step.ready is not None and not step.ready()):
                continue
            if step.batch not in sources:
                raise ValueError(f"step {step.name!r} reads batch {step.batch!r}; have {sorted(sources)}")
            if step.batch not in batches:
                batches[step.batch] = sources[step.batch]()
            batch = batches[step.batch]
            if step.rows is not None:
                batch = step.rows(batch)
                if batch.batch_size[0] == 0:
                    continue
            due = [(n, o) for n, o in step.objectives.items() if step.calls % o.every == 0]
            bf16 = self.precision == "bf16"
            forward = self._forward[step.name]
            with (
                torch.set_grad_enabled(torch.is_grad_enabled() and bool(due)),  # nothing to step: no
                torch.autocast(self._device[step.name], dtype=torch.bfloat16, enabled=bf16),  # graph
            ):  # (a TD-error-only step, critic_td)
                if step.name in self._own_forward:
                    out = forward(batch, needed=self.needed(step, due))
                else:
                    out = forward(batch)
            loss_keys = [k for k in out.keys() if isinstance(k, str) and k.startswith("loss_")]
            grads = []
            for i, (name, obj) in enumerate(due):  # every gradient first: the losses of one forward
                keys = loss_keys if obj.keys is None else list(obj.keys)  # may share a graph
                missing = [k for k in keys if k not in loss_keys]
                if missing:
                    what = f"{step.forward!r}" if step.name in self._own_forward else type(step.loss).__name__
                    raise KeyError(
                        f"objective {name!r} of step {step.name!r} sums {missing}, which "
                        f"{what} does not output; it outputs {loss_keys}"
                    )
                total = sum(out[k] for k in keys)
                g = torch.autograd.grad(total, obj.params, retain_graph=i < len(due) - 1, allow_unused=True)
                grads.append(g)
            for (name, obj), g in zip(due, grads, strict=True):  # then the optimiser steps
                opt = self.optimisers[name]
                for p, gp in zip(obj.params, g, strict=True):  # in the parameter's layout (fused
                    p.grad = gp if gp is None or gp.stride() == p.stride() else gp.contiguous()  # Adam)
                if self.grad_clip:
                    torch.nn.utils.clip_grad_norm_(obj.params, float(self.grad_clip), foreach=True)
                opt.step()
                opt.zero_grad(set_to_none=True)
                followers, followed = self._lerp[name]  # soft_update_ of each target that follows it
                if followers:
                    with torch.no_grad():
                        torch._foreach_lerp_(followers, followed, self.tau)
            step.calls += 1
            if step.priorities and self.on_priorities is not None:
                self.on_priorities(batch)
            if step.after is not None:
                step.after(out)
            for k, v in out.items():
                if isinstance(k, str) and isinstance(v, torch.Tensor) and v.numel() == 1:
                    log[f"{step.name}/{k}"] = v.detach().float().reshape(())
        self.updates += 1
        return log

    def needed(self, step: UpdateStep, due: Sequence[tuple[str, Objective]]) -> frozenset[str] | None:
        """The ``loss_*`` keys the ``due`` objectives of ``step`` sum (``None``: every key, when one
        of them sums all): what :attr:`UpdateStep.forward` is told it must output."""
        cache = (step.name, tuple(n for n, _ in due))
        if cache not in self._needed:
            self._needed[cache] = (
                None if any(o.keys is None for _, o in due) else frozenset(k for _, o in due for k in o.keys)
            )
        return self._needed[cache]

    # -------------------------------------------------------------- checkpoint
    def modules(self) -> dict[str, nn.Module]:
        return dict(self.losses())

    def state_dict(self) -> dict[str, Any]:
        return {
            "losses": {k: m.state_dict() for k, m in self.losses().items()},
            "optimisers": {k: o.state_dict() for k, o in self.optimisers.items()},
            "calls": {s.name: s.calls for s in self.steps},
            "updates": self.updates,
        }

    def load_state_dict(self, state: Mapping[str, Any], optimisers: bool = True) -> None:
        for k, m in self.losses().items():
            m.load_state_dict(state["losses"][k])
        if optimisers:
            for k, o in self.optimisers.items():
                o.load_state_dict(state["optimisers"][k])
        for s in self.steps:
            s.calls = int(state["calls"][s.name])
        self.updates = int(state["updates"])


def _lerp_lists(pairs: Sequence[tuple[LossModule, str]]) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """The target and source tensors that :func:`soft_update_` lerps for each ``(loss, network)``,
    concatenated (one ``_foreach_lerp_`` for all of an optimiser's targets)."""
    targets, sources = [], []
    for loss, network in pairs:
        target = getattr(loss, f"target_{network}_params", None)
        if target is None:
            continue
        source = getattr(loss, f"{network}_params").flatten_keys()
        target = target.flatten_keys()
        keys = [k for k in source.keys() if isinstance(target.get(k), torch.Tensor)]
        targets += [target[k] for k in keys]
        sources += [source[k] for k in keys]
    return targets, sources


def mean_logs(logs: Iterable[Mapping[str, torch.Tensor]]) -> dict[str, float]:
    """Mean of each key over a round of updates, read back to the host once."""
    acc: dict[str, list[torch.Tensor]] = {}
    for log in logs:
        for k, v in log.items():
            acc.setdefault(k, []).append(v)
    if not acc:
        return {}
    keys = list(acc)
    means = torch.stack([torch.stack(acc[k]).mean() for k in keys]).tolist()
    return dict(zip(keys, means, strict=True))
