r"""TorchRL's off-policy losses at their arithmetic: plain tensor ops over the loss module's own weights.

A forward of TorchRL's ``DDPGLoss``, ``TD3Loss`` or ``SACLoss`` spends most of its time on
bookkeeping around a few matrix products: ``TensorDict`` selections and copies, parameters swapped
into the networks (``to_module``) per call, ``vmap`` over the critic copies, the value estimator's
``step_mdp``. For the small networks of this project that costs more than the products
(docs/performance.md, "Updates at their arithmetic"). :func:`tensor_loss` builds, for a built loss
module, a forward that computes the same losses with the same ops in the same order on plain
tensors: it reads the loss module's **own** parameter tensors (the ``nn.Parameter`` objects of
``loss.actor_network_params``, ``loss.qvalue_network_params``/``value_network_params``, the
targets of ``loss.target_*_params``, SAC's ``log_alpha``), so gradients land on the loss module's
parameters, and the optimisers, target updates, ``state_dict`` and checkpoints of the
:class:`~sdamarl.learner.Learner` are the loss module's, untouched. The loss module stays the
source of truth: every hyperparameter (γ, the distance, smoothing noise, bounds, the number of
critic copies, the target entropy, the keys) is read from it, and a configuration these forwards
do not reproduce gets ``None`` from :func:`tensor_loss` (the module's own forward is used).

With the batch ``(o, a, r, d, o')`` per agent ``[B, N, ·]``, importance weights ``w`` of the
prioritised sample (``ℓ̄ = Σ ℓ·w / Σ w`` over batch and agents, else the mean), the distance
``D`` of ``loss.loss_function`` (l2, l1, smooth_l1), γ of the loss's TD(0) estimator and
``y = r + γ (1 − d) V'`` (TorchRL's ``td0_return_estimate``):

* :class:`DDPGTensorLoss` (``DDPGLoss``; MADDPG, IDDPG): ``V' = Q_θ'(o', μ_φ'(o'))``;
  ``loss_value = D̄(Q_θ(o, a), y)``; ``loss_actor = −Q̄_{sg(θ)}(o, μ_φ(o))``; priorities
  ``(Q_θ(o, a) − y)²``; diagnostics ``pred_value_max``, ``target_value_max``.
* :class:`TD3TensorLoss` (``TD3Loss``; MATD3): K critic copies, ε ~ N(0, 1) drawn first
  (``randn_like`` of the action), ``ã' = clip(μ_φ'(o') + clip(σ ε, ±c), [low, high])``,
  ``V' = min_k Q_θ'_k(o', ã')``; ``loss_qvalue = Σ_k D̄(Q_θk(o, a), y)`` (the sum inside the
  weighted mean); ``loss_actor = −Q̄_{sg(θ_1)}(o, μ_φ(o))`` (the first copy); priorities
  ``max_k (Q_θk − y)²``.
* :class:`SACTensorLoss` (``SACLoss`` without value network, "v2"; MASAC, MAAC): the TanhNormal
  policy π_φ (``NormalParamExtractor``: loc, ``softplus(s + b) + m`` bounded below), α =
  exp(log α) without a graph; ``a' ~ π_φ(·|o')`` drawn first (no graph),
  ``V' = min_k (Q_θ'_k(o', a') − α log π_φ(a'|o'))``; ``loss_qvalue = Σ_k D̄(Q_θk(o, a), y)``;
  ``ã ~ π_φ(·|o)`` drawn second (reparameterised: x = loc + ε·scale, ã = tanh x, log π = Σ log
  N(x) − Σ 2(log 2 − x − softplus(−2x))); ``loss_actor = mean_w(α log π(ã|o) −
  min_k Q_{sg(θ)k}(o, ã))``; ``loss_alpha = mean_w(−log α (log π(ã|o) + H̄))``; priorities
  ``max_k |Q_θk − y|``; diagnostics ``alpha``, ``entropy`` (−mean log π).

The critics and actors they read: :class:`~sdamarl.networks.TwinQNet` with one head
(centralised ego-first or local) and :class:`~sdamarl.algorithms.attention.AttentionCritic`;
deterministic ``tanh`` actors and TanhNormal actors over
:class:`~sdamarl.multiagent_mlp.StackedMultiAgentMLP` (shared or one network per agent).

**What is the same.** The same bits as the loss module's forward for all five (MADDPG, MATD3,
IDDPG, MASAC, MAAC; fp32 and bf16 autocast): the losses, the priorities, the gradients, hence every
parameter and target after any number of updates (``tests/test_tensor_losses.py``). Where TorchRL
evaluates the critic copies under ``torch.vmap`` (``TD3Loss``, ``SACLoss``), the ops are the ones
vmap's batching rules produce, not the shortest equivalent: each linear layer one ``bmm`` and the
bias added after (a fused ``baddbmm`` rounds otherwise), added on the layout vmap adds it on (its
gradient sums in that order), the attention critic's agent-shared maps as ``matmul``'s broadcast
product where their input is not contiguous, and the gradient of its first encoder's input (the
same for every copy) one product over the copies' weights side by side (:class:`_SameInputMM`).
With several threads the BLAS may itself split a product differently from call to call on a busy
machine (MKL's dynamic threading): then two calls of either forward differ in the last bit too.

**What is left out.** On a call whose due objectives do not sum a loss (``needed``, see
:meth:`TensorLoss.__call__`: MATD3's actor between its delayed steps), that loss is not computed
(the loss module computes it and the learner discards it): the logged ``loss_actor`` of MATD3 is
then the mean over the updates where the actor stepped. Random draws are never skipped (the
random stream is the module's). A batch the forward does not read as the module would (a loss
mask entry, other than ``[B, N, ·]`` entries, per-element weights) is handed to the loss module.

Example:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl.objectives import DDPGLoss, ValueEstimators
    >>> from sdamarl.networks import make_critic, make_ddpg_actor
    >>> _ = torch.manual_seed(0)
    >>> loss = DDPGLoss(make_ddpg_actor(2, 4, hidden=8), make_critic(2, 4, hidden=8, num_q=1),
    ...                 delay_actor=True, delay_value=True)
    >>> loss.set_keys(state_action_value=("agents", "state_action_value"), reward=("agents", "reward"),
    ...               done=("agents", "done"), terminated=("agents", "terminated"))
    >>> loss.make_value_estimator(ValueEstimators.TD0, gamma=0.95)
    >>> td = TensorDict({("agents", "observation"): torch.randn(6, 2, 4),
    ...                  ("agents", "action"): torch.rand(6, 2, 3) * 2 - 1,
    ...                  ("next", "agents", "observation"): torch.randn(6, 2, 4),
    ...                  ("next", "agents", "reward"): torch.randn(6, 2, 1),
    ...                  ("next", "agents", "done"): torch.zeros(6, 2, 1, dtype=torch.bool),
    ...                  ("next", "agents", "terminated"): torch.zeros(6, 2, 1, dtype=torch.bool)}, [6])
    >>> fast = tensor_loss(loss)
    >>> out, ref = fast(td.clone()), loss(td.clone())
    >>> sorted(out)
    ['loss_actor', 'loss_value', 'pred_value_max', 'target_value_max']
    >>> all(torch.equal(out[k], ref[k]) for k in out)
    True
    >>> sorted(fast(td, needed=frozenset({"loss_value"})))  # the actor not due: its loss skipped
    ['loss_value', 'pred_value_max', 'target_value_max']
    >>> tensor_loss(DDPGLoss(make_ddpg_actor(2, 4, hidden=8), make_critic(2, 4, hidden=8, num_q=1),
    ...                      loss_function="l2", reduction="sum")) is None  # not covered: the module
    True
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule
from tensordict.nn.utils import biased_softplus
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.objectives import DDPGLoss, LossModule, SACLoss, TD3Loss
from torchrl.objectives.value import TD0Estimator

from sdamarl.multiagent_mlp import StackedMultiAgentMLP
from sdamarl.networks import TwinQNet

__all__ = [
    "DISTANCES",
    "TENSOR_LOSSES",
    "Batch",
    "DDPGTensorLoss",
    "LossTensors",
    "NotCovered",
    "SACTensorLoss",
    "TD3TensorLoss",
    "TensorLoss",
    "module_tensors",
    "tensor_loss",
]


class NotCovered(ValueError):
    """A loss-module configuration the tensor losses do not reproduce (the reason is the message)."""


class Batch(NamedTuple):
    """The entries of a replay batch a loss reads, as plain tensors (``[B, N, ·]`` per agent)."""

    obs: Tensor  # [B, N, O]
    action: Tensor  # [B, N, A]
    next_obs: Tensor  # [B, N, O]
    reward: Tensor  # [B, N, 1]
    terminated: Tensor  # [B, N, 1] bool
    weight: Tensor | None = None  # [B] importance weights of the prioritised sample
    steps: Tensor | None = None  # steps to the next observation (TorchRL's n-step key), if any


@dataclass
class LossTensors:
    """The tensors a tensor loss reads, by network and flat key (``"module.0.params.0.weight"``):
    the trained ones (``params``, differentiable), the targets (``targets``) and SAC's ``log_alpha``.
    :func:`module_tensors` gives the loss module's own; a copy (``recipes/bench_update.py``'s bare
    reference) runs the same arithmetic on other tensors."""

    params: dict[str, dict[str, Tensor]]
    targets: dict[str, dict[str, Tensor]] = field(default_factory=dict)
    log_alpha: Tensor | None = None


def module_tensors(loss: LossModule, networks: Sequence[str]) -> LossTensors:
    """The loss module's own tensors of ``networks`` (the objects its optimisers and target
    updates hold: ``nn.Parameter`` leaves and target buffers, updated in place)."""
    params, targets = {}, {}
    for net in networks:
        params[net] = dict(getattr(loss, f"{net}_params").flatten_keys().items())
        target = getattr(loss, f"target_{net}_params", None)
        if target is not None:
            targets[net] = dict(target.flatten_keys().items())
    return LossTensors(params, targets, getattr(loss, "log_alpha", None))


# ------------------------------------------------------------------------------------ networks
#: a layer of an MLP: the keys of its weight and bias, or an activation
Layer = tuple[str, str] | Callable[[Tensor], Tensor]


def _activation(module: nn.Module) -> Callable[[Tensor], Tensor]:
    """The op an activation module calls (the same kernel, without the module call)."""
    if type(module) is nn.ReLU and not module.inplace:
        return torch.relu
    if type(module) is nn.Tanh:
        return torch.tanh
    if type(module) is nn.LeakyReLU and not module.inplace:
        return partial(F.leaky_relu, negative_slope=module.negative_slope)
    raise NotCovered(f"no tensor loss for the activation {module!r}")


def _mlp_layers(mlp: nn.Module, prefix: str) -> list[Layer]:
    """The layers of a :class:`StackedMultiAgentMLP` taking its stacked forward, as keys (under
    ``prefix``) of the loss module's flat parameters."""
    if type(mlp) is not StackedMultiAgentMLP or mlp._plan is None:
        raise NotCovered(f"no tensor loss for {type(mlp).__name__} (not a StackedMultiAgentMLP on its plan)")
    if mlp.centralized:
        raise NotCovered("no tensor loss for TorchRL's centralised MultiAgentMLP forward")
    return [
        _activation(act) if key is None else (f"{prefix}params.{key}.weight", f"{prefix}params.{key}.bias")
        for key, act in mlp._plan
    ]


def _bind(layers: Sequence[Layer], p: Mapping[str, Tensor]) -> list[Any]:
    """The layers with their tensors in place of their keys (a bias-free layer is not covered)."""
    out = []
    for layer in layers:
        if callable(layer):
            out.append(layer)
            continue
        if layer[0] not in p or layer[1] not in p:
            raise NotCovered(f"no tensors {layer} among the loss module's parameters")
        out.append((p[layer[0]], p[layer[1]]))
    return out


def _run(x: Tensor, layers: Sequence[Any]) -> Tensor:
    """One network as :class:`StackedMultiAgentMLP` computes it: ``x`` ``[M, in]`` through 2-D
    weights (``addmm``, as ``F.linear``), or ``[N, M, in]`` through an agent's ``[N, out, in]``
    (one ``baddbmm`` per layer)."""
    for layer in layers:
        if callable(layer):
            x = layer(x)
            continue
        w, b = layer
        if w.dim() == 2:
            x = torch.addmm(b, x, w.t())
        else:
            x = torch.baddbmm(b.unsqueeze(-2), x, w.transpose(-1, -2))
    return x


def _run_vmapped(x: Tensor, layers: Sequence[Any]) -> Tensor:
    """Stacked copies of a network as ``torch.vmap`` over their parameters computes them (TorchRL's
    critic copies), each layer one ``bmm`` then the bias added (vmap's batching rule of
    ``linear``/``baddbmm``; a fused ``baddbmm`` rounds otherwise): ``x`` ``[K, M, in]`` through
    ``[K, out, in]`` weights (a shared network), or ``[K, N, M, in]`` through ``[K, N, out, in]``
    (one network per agent; the bias added on ``[K, N, M, out]``, as vmap does, so that its
    gradient sums in the same order)."""
    for layer in layers:
        if callable(layer):
            x = layer(x)
            continue
        w, b = layer
        if w.dim() == 4:
            k, n, m = x.shape[:3]
            y = torch.bmm(x.reshape(k * n, m, -1), w.flatten(0, 1).transpose(-1, -2)).view(k, n, m, -1)
        else:
            y = torch.bmm(x, w.transpose(-1, -2))
        x = y + b.unsqueeze(-2)
    return x


def _agents(x: Tensor, layers: Sequence[Any], shared: bool) -> Tensor:
    """Each agent's network on its own input, ``[B, N, in] → [B, N, out]`` (agents first for
    unshared networks, as :class:`StackedMultiAgentMLP`)."""
    b, n = x.shape[:2]
    if shared:
        return _run(x.reshape(b * n, -1), layers).view(b, n, -1)
    return _run(x.transpose(0, 1), layers).transpose(0, 1)


def _copies(x: Tensor, layers: Sequence[Any], shared: bool, copies: int) -> Tensor:
    """``copies`` stacked copies of a per-agent network with one output (TorchRL's critic copies
    under ``vmap``), on the same input: ``[B, N, in] → [K, B, N]``."""
    b, n, d = x.shape
    if shared:
        return _run_vmapped(x.reshape(1, b * n, d).expand(copies, -1, -1), layers).view(copies, b, n)
    xt = x.transpose(0, 1).unsqueeze(0).expand(copies, -1, -1, -1)  # [K, N, B, in]
    return _run_vmapped(xt, layers).transpose(1, 2).squeeze(-1)


def _one_key(module: TensorDictModule, which: str) -> NestedKey:
    keys = getattr(module, which)
    if len(keys) != 1:
        raise NotCovered(f"{type(module).__name__} has {which} {keys}: one expected")
    return keys[0]


class _Critic:
    """Q of a critic module as tensor ops: one copy ``[B, N]`` or K stacked copies ``[K, B, N]``."""

    obs_key: NestedKey
    action_key: NestedKey
    value_key: NestedKey

    def bind(self, p: Mapping[str, Tensor]) -> Any:
        raise NotImplementedError

    def q(self, obs: Tensor, action: Tensor, bound: Any) -> Tensor:
        raise NotImplementedError

    def copies(self, obs: Tensor, action: Tensor, bound: Any, k: int) -> Tensor:
        raise NotImplementedError


def _critic_keys(critic: _Critic, module: nn.Module, cls: type) -> nn.Module:
    if type(module) is not TensorDictModule or type(module.module) is not cls:
        inner = type(getattr(module, "module", None)).__name__
        raise NotCovered(f"no tensor loss for the critic {type(module).__name__}({inner})")
    if len(module.in_keys) != 2 or len(module.out_keys) != 1:
        raise NotCovered(f"critic keys {module.in_keys} → {module.out_keys}: (obs, action) → Q expected")
    critic.obs_key, critic.action_key = module.in_keys
    critic.value_key = module.out_keys[0]
    return module.module


class _TwinQCritic(_Critic):
    """:class:`~sdamarl.networks.TwinQNet` with one head (the losses make the copies): the input
    ``[o, a]`` per agent, ego-first joint (``sdamarl.networks.ego_first``) when centralised."""

    def __init__(self, module: nn.Module, n_agents: int) -> None:
        twin = _critic_keys(self, module, TwinQNet)
        if twin.q2 is not None:
            raise NotCovered("a TwinQNet with two heads (the TorchRL losses copy one head)")
        self.layers = _mlp_layers(twin.q1, "module.q1.")
        self.shared = bool(twin.q1.share_params)
        self.centralised = bool(twin.centralised)  # and ego-first: else q1 is centralised (refused)
        if twin.q1.n_agents != n_agents:
            raise NotCovered("the critic's agents are not the actor's")
        ar = torch.arange(n_agents, device=next(twin.q1.parameters()).device)
        self.ego = (ar[:, None] + ar[None, :]) % n_agents

    def bind(self, p: Mapping[str, Tensor]) -> list[Any]:
        return _bind(self.layers, p)

    def _input(self, obs: Tensor, action: Tensor) -> Tensor:
        x = torch.cat([obs, action], -1)
        return x[:, self.ego].flatten(-2) if self.centralised else x  # [B, N, N·(O+A)]

    def q(self, obs: Tensor, action: Tensor, bound: Any) -> Tensor:
        return _agents(self._input(obs, action), bound, self.shared).squeeze(-1)

    def copies(self, obs: Tensor, action: Tensor, bound: Any, k: int) -> Tensor:
        return _copies(self._input(obs, action), bound, self.shared, k)


class _AttentionCritic(_Critic):
    """:class:`~sdamarl.algorithms.attention.AttentionCritic`'s K copies batched: per copy and
    agent e = g(o, a), s = f^s(o) (or e), q = W_q s, k = W_k e, v = LeakyReLU(W_v e + b),
    α = softmax over j ≠ i of q·k/√d per head, x = Σ_j α v, Q = f_2(LeakyReLU(f_1([e, x])))."""

    def __init__(self, module: nn.Module, n_agents: int) -> None:
        from sdamarl.algorithms.attention import AttentionCritic

        crit = _critic_keys(self, module, AttentionCritic)
        if crit.n_agents != n_agents:
            raise NotCovered("the critic's agents are not the actor's")
        self.hidden, self.heads, self.n = crit.hidden, crit.heads, crit.n_agents
        self.slope = float(crit.act.negative_slope)
        self.shared = bool(crit.f1.share_params)

        def layers(mods: nn.ModuleList | None, name: str) -> list[tuple[str, str]] | None:
            return (
                None
                if mods is None
                else [(f"module.{name}.{i}.weight", f"module.{name}.{i}.bias") for i in range(len(mods))]
            )

        self.sa_keys = layers(crit.sa_encoder, "sa_encoder")
        self.s_keys = layers(crit.s_encoder, "s_encoder")
        self.other = ["module.w_q.weight", "module.w_k.weight", "module.w_v.weight", "module.w_v.bias"]
        self.other += ["module.f1.weight", "module.f1.bias", "module.f2.weight", "module.f2.bias"]

    def bind(self, p: Mapping[str, Tensor]) -> Any:
        missing = [k for k in self.other if k not in p]
        if missing:
            raise NotCovered(f"no tensors {missing} among the attention critic's parameters")
        sa = _bind(self.sa_keys, p)
        s = None if self.s_keys is None else _bind(self.s_keys, p)
        return sa, s, [p[k] for k in self.other]

    def _linear(self, x: Tensor, w: Tensor, b: Tensor) -> Tensor:
        """AgentLinear of K copies: ``[K, B, N, in] → [K, B, N, out]``, w ``[K, g, in, out]``."""
        k, bs, n, _ = x.shape
        if self.shared:  # vmap's batching: one bmm, then the bias
            return (torch.bmm(x.reshape(k, bs * n, -1), w[:, 0]) + b[:, 0].unsqueeze(1)).view(k, bs, n, -1)
        xt = x.transpose(1, 2).reshape(k * n, bs, -1)
        y = torch.bmm(xt, w.reshape(k * n, *w.shape[2:])).view(k, n, bs, -1)
        return y.transpose(1, 2) + b.unsqueeze(1)  # the bias added on [K, B, N, out], as vmap

    def _encode(self, x: Tensor, layers: list[Any], k: int) -> Tensor:
        """An encoder of K copies on the same input ``x`` ``[B, N, in]`` → ``[K, B, N, H]``."""
        (w, b), rest = layers[0], layers[1:]
        bs, n, _ = x.shape
        if self.shared:  # vmap's matmul of an unbatched input: its own gradient (_SameInputMM)
            y = _SameInputMM.apply(x.reshape(bs * n, -1), w[:, 0]) + b[:, 0].unsqueeze(1)
            x = F.leaky_relu(y.view(k, bs, n, -1), self.slope)
        else:
            x = F.leaky_relu(self._linear(x.unsqueeze(0).expand(k, -1, -1, -1), w, b), self.slope)
        for w, b in rest:
            x = F.leaky_relu(self._linear(x, w, b), self.slope)
        return x

    def copies(self, obs: Tensor, action: Tensor, bound: Any, k: int) -> Tensor:
        sa, s_layers, (w_q, w_k, w_v, b_v, w_1, b_1, w_2, b_2) = bound
        (bs, n), hidden, heads = obs.shape[:2], self.hidden, self.heads
        d = hidden // heads
        e = self._encode(torch.cat([obs, action], -1), sa, k)  # [K, B, N, H]
        s = e if s_layers is None else self._encode(obs, s_layers, k)
        if n == 1:
            att = torch.zeros_like(e)
        else:
            q, kk = _all_agents(s, w_q), _all_agents(e, w_k)
            v = F.leaky_relu(_all_agents(e, w_v) + b_v.view(k, 1, 1, -1), self.slope)
            q, kk, v = (t.view(k, bs, n, heads, d).transpose(2, 3) for t in (q, kk, v))  # [K, B, h, N, d]
            logits = q @ kk.transpose(-1, -2) / math.sqrt(d)  # [K, B, h, i, j]
            self_pair = torch.eye(n, dtype=torch.bool, device=e.device)
            alpha = torch.softmax(logits.masked_fill(self_pair, float("-inf")), dim=-1)
            att = (alpha @ v).transpose(2, 3).reshape(k, bs, n, hidden)
        h = F.leaky_relu(self._linear(torch.cat([e, att], -1), w_1, b_1), self.slope)
        return self._linear(h, w_2, b_2).squeeze(-1)


class _SameInputMM(torch.autograd.Function):
    """``x`` ``[M, in]``, the same for every copy, times K weights ``[K, in, out]`` → ``[K, M, out]``,
    as ``torch.vmap`` over the weights computes ``x @ w`` (an input outside the vmap) and its
    gradient: forward one ``bmm`` over ``x`` expanded; the gradient of ``x`` one ``mm`` over the
    copies' weights side by side (vmap's batching of ``mm``'s backward sums over the copies inside
    the product; autograd of the expanded ``bmm`` would sum the copies' products after it, which
    rounds otherwise); the gradient of the weights one ``bmm``."""

    @staticmethod
    def forward(x: Tensor, w: Tensor) -> Tensor:
        return torch.bmm(x.unsqueeze(0).expand(w.shape[0], -1, -1), w)

    @staticmethod
    def setup_context(ctx: Any, inputs: tuple[Tensor, Tensor], output: Tensor) -> None:
        ctx.save_for_backward(*inputs)
        device = inputs[0].device.type  # the backward's products under the forward's autocast
        ctx.autocast = (device, torch.get_autocast_dtype(device), torch.is_autocast_enabled(device))

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, Tensor | None]:
        x, w = ctx.saved_tensors
        k, m, out = grad.shape
        gx = gw = None
        device, dtype, enabled = ctx.autocast
        with torch.autocast(device, dtype=dtype, enabled=enabled):
            if ctx.needs_input_grad[0]:
                g = grad.transpose(1, 2).contiguous().view(k * out, m).t()  # [M, K·out], vmap's layout
                gx = torch.mm(g, w.transpose(1, 2).reshape(k * out, -1))
            if ctx.needs_input_grad[1]:
                gw = torch.bmm(x.t().unsqueeze(0).expand(k, -1, -1), grad)
        return gx, gw


def _all_agents(x: Tensor, w: Tensor) -> Tensor:
    """A linear map shared by every agent (``nn.Linear`` in the critic) of K copies, as ``vmap``
    computes it: ``x`` ``[K, B, N, in]``, ``w`` ``[K, out, in]`` → ``[K, B, N, out]``; one ``bmm``
    over the copies on a contiguous input, else ``matmul``'s broadcast one over copies × batch."""
    k, bs, n, _ = x.shape
    if x.is_contiguous():
        return torch.bmm(x.reshape(k, bs * n, -1), w.transpose(1, 2)).view(k, bs, n, -1)
    return torch.matmul(x, w.transpose(1, 2).unsqueeze(1))


def _critic(module: nn.Module, n_agents: int) -> _Critic:
    from sdamarl.algorithms.attention import AttentionCritic  # sdamarl.algorithms imports this module

    inner = getattr(module, "module", None)
    if isinstance(inner, AttentionCritic):
        return _AttentionCritic(module, n_agents)
    return _TwinQCritic(module, n_agents)


def _deterministic_actor(module: nn.Module) -> tuple[list[Layer], bool, int, NestedKey, NestedKey]:
    """``μ(o) = tanh(MLP(o))`` (:func:`sdamarl.networks.make_ddpg_actor`): its layers, sharing,
    agents and keys."""
    seq = getattr(module, "module", None)
    if type(module) is not TensorDictModule or type(seq) is not nn.Sequential or len(seq) != 2:
        raise NotCovered(f"no tensor loss for the actor {type(module).__name__}")
    mlp, squash = seq
    if type(squash) is not nn.Tanh:
        raise NotCovered(f"the actor ends with {type(squash).__name__}, not Tanh")
    layers = _mlp_layers(mlp, "module.0.")
    return (
        layers,
        bool(mlp.share_params),
        mlp.n_agents,
        _one_key(module, "in_keys"),
        _one_key(module, "out_keys"),
    )


# ------------------------------------------------------------------------------------ shared pieces
def _reduce(loss: Tensor, weight: Tensor | None) -> Tensor:
    """TorchRL's ``_reduce_loss`` (reduction "mean"): ``Σ loss·w / Σ w`` with the weights
    broadcast over the agents (``_expand_loss_mask``), else the mean."""
    if weight is None:
        return loss.mean()
    if weight.shape != loss.shape:
        weight = weight.reshape(weight.shape + (1,) * (loss.ndim - weight.ndim)).expand_as(loss)
    return (loss * weight).sum() / weight.sum()


#: TorchRL's ``distance_loss`` by ``loss_function``
DISTANCES: dict[str, Callable[..., Tensor]] = {
    "l2": F.mse_loss,
    "l1": F.l1_loss,
    "smooth_l1": F.smooth_l1_loss,
}


class TensorLoss:
    """A loss module's forward as tensor ops (module docstring); built by :func:`tensor_loss`.

    Args:
        loss: the built TorchRL loss module; its networks and keys are read here, its
            hyperparameters (γ, the distance, the smoothing noise and bounds, the target entropy)
            at each call, so that a change to them reaches this forward.
        tensors: the tensors to compute with (default: the loss module's own,
            :func:`module_tensors`).

    Raises:
        NotCovered: a configuration this forward does not reproduce (the reason).
    """

    #: the TorchRL loss class it reproduces (exactly: a subclass may change the forward)
    reproduces: type[LossModule]
    #: the critic's name in the loss module (``<critic>_params``)
    critic_name: str
    #: the loss keys the actor's part of the forward outputs (skipped when none is needed)
    actor_keys: frozenset[str] = frozenset({"loss_actor"})

    def __init__(self, loss: LossModule, tensors: LossTensors | None = None) -> None:
        if type(loss) is not self.reproduces:
            raise NotCovered(f"{type(loss).__name__} is not {self.reproduces.__name__}")
        self.loss = loss
        if getattr(loss, "deactivate_vmap", False):
            raise NotCovered("deactivate_vmap=True (a loop over the critic copies)")
        est = loss._value_estimator
        if type(est) is not TD0Estimator:
            raise NotCovered(f"value estimator {type(est).__name__} (TD(0) is covered)")
        #: the value estimator read (γ at each call): another one made since hands calls to the module
        self.estimator = est
        reason = self.uncovered()
        if reason:
            raise NotCovered(reason)
        keys = loss.tensor_keys
        ek = est.tensor_keys
        self.reward_key, self.steps_key = ("next", *_tuple(ek.reward)), ek.steps_to_next_obs
        self.done_key, self.terminated_key = ("next", *_tuple(ek.done)), ("next", *_tuple(ek.terminated))
        self.priority_key = keys.priority
        self.weight_key = keys.priority_weight if loss.use_prioritized_weights in (True, "auto") else None
        self.mask_keys = tuple(loss._loss_mask_keys())
        self.setup(loss)
        self.tensors = tensors if tensors is not None else module_tensors(loss, self.networks)
        self.bind(self.tensors)

    # hooks of each loss
    networks: tuple[str, ...] = ()

    def uncovered(self) -> str | None:
        """Why the loss module's settings that may change after it was built (read from it at each
        call: the reduction, the distance, the value estimator...) are not covered now; None if
        they are."""
        loss = self.loss
        if loss.reduction != "mean":
            return f"reduction={loss.reduction!r} (the tensor losses reduce by the mean)"
        if loss.loss_function not in DISTANCES:
            return f"loss_function={loss.loss_function!r}"
        if loss._value_estimator is not self.estimator:
            return "another value estimator than the one it was built with"
        if self.estimator.average_rewards:
            return "a value estimator that standardises the rewards"
        return None

    def setup(self, loss: LossModule) -> None:
        """Read the networks and hyperparameters of ``loss`` (raise :class:`NotCovered`)."""
        raise NotImplementedError

    def bind(self, t: LossTensors) -> None:
        """The networks' layers with the tensors of ``t``."""
        raise NotImplementedError

    def losses(self, b: Batch, needed: frozenset[str] | None = None) -> dict[str, Tensor]:
        """The losses and diagnostics of batch ``b``, plus ``"td_error"`` (the priorities)."""
        raise NotImplementedError

    def write_priority(self, td: TensorDictBase, td_error: Tensor) -> None:
        td.set(self.priority_key, td_error)

    # the forward
    def batch(self, td: TensorDictBase) -> Batch | None:
        """The plain tensors of a sampled batch, or None where this forward would not read it as the
        loss module does (a loss mask entry, a batch not ``[B]`` of ``[B, N, ·]`` entries,
        importance weights not ``[B]``)."""
        for k in self.mask_keys:
            if td.get(k, None) is not None:
                return None
        obs = td.get(self.obs_key)
        if td.batch_dims != 1 or obs.dim() != 3:
            return None
        weight = None if self.weight_key is None else td.get(self.weight_key, None)
        if weight is not None and weight.shape != td.batch_size:
            return None
        terminated = td.get(self.terminated_key, None)
        if terminated is None:
            terminated = td.get(self.done_key)
        return Batch(
            obs,
            td.get(self.action_key),
            td.get(("next", *_tuple(self.obs_key))),
            td.get(self.reward_key),
            terminated,
            weight,
            td.get(self.steps_key, None),
        )

    def __call__(self, td: TensorDictBase, needed: frozenset[str] | None = None) -> Mapping[str, Tensor]:
        """The loss module's forward on the sampled batch ``td``: its ``loss_*`` outputs and scalar
        diagnostics (the keys it logs), its priorities written into ``td`` at its priority key.

        Args:
            td: the sampled batch.
            needed: the ``loss_*`` keys the objectives due on this call sum
                (:class:`~sdamarl.learner.Learner` passes them); a loss outside it may be skipped.
                ``None``: all of them.
        """
        b = None if self.uncovered() else self.batch(td)
        if b is None:  # what this forward does not compute or read as the module does: the module
            return self.loss(td)
        out = self.losses(b, needed)
        self.write_priority(td, out.pop("td_error"))
        return out

    def td0(self, b: Batch, next_value: Tensor) -> Tensor:
        """TorchRL's TD(0) target ``r + γ (1 − d) V'`` (``td0_return_estimate``), ``[B, N, 1]``."""
        gamma = self.estimator.gamma
        if b.steps is not None:
            gamma = gamma ** b.steps.view_as(b.reward)
        return b.reward + gamma * (~b.terminated).int() * next_value

    def distance(self, a: Tensor, b: Tensor) -> Tensor:
        """TorchRL's ``distance_loss`` of the loss module's ``loss_function``, elementwise."""
        return DISTANCES[self.loss.loss_function](a, b, reduction="none")

    def _actor_needed(self, needed: frozenset[str] | None) -> bool:
        return needed is None or bool(self.actor_keys & needed)


def _tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


def _detached(p: Mapping[str, Tensor]) -> dict[str, Tensor]:
    return {k: v.detach() for k, v in p.items()}


class DDPGTensorLoss(TensorLoss):
    """TorchRL's ``DDPGLoss`` (MADDPG, IDDPG; module docstring): ``loss_value``, ``loss_actor``,
    ``pred_value_max``, ``target_value_max``; priorities ``(Q − y)²`` written in place."""

    reproduces = DDPGLoss
    critic_name = "value_network"
    networks = ("actor_network", "value_network")

    def setup(self, loss: LossModule) -> None:
        if not (loss.delay_actor and loss.delay_value):
            raise NotCovered("DDPGLoss without target actor and critic (delay_actor, delay_value)")
        self.actor_layers, self.actor_shared, n, self.obs_key, act = _deterministic_actor(loss.actor_network)
        self.critic = _critic(loss.value_network, n)
        if not isinstance(self.critic, _TwinQCritic):
            raise NotCovered("DDPGLoss over an attention critic")
        self.action_key = act
        if (self.critic.obs_key, self.critic.action_key) != (self.obs_key, act):
            raise NotCovered("the critic does not read the actor's observation and action")
        if self.critic.value_key != loss.tensor_keys.state_action_value:
            raise NotCovered("the critic does not write the loss's state_action_value")

    def bind(self, t: LossTensors) -> None:
        actor, critic = t.params["actor_network"], t.params["value_network"]
        self.actor = _bind(self.actor_layers, actor)
        self.q_params = self.critic.bind(critic)
        self.q_detached = self.critic.bind(_detached(critic))
        self.target_actor = _bind(self.actor_layers, t.targets["actor_network"])
        self.target_q = self.critic.bind(t.targets["value_network"])

    def mu(self, obs: Tensor, layers: Sequence[Any]) -> Tensor:
        return torch.tanh(_agents(obs, layers, self.actor_shared))

    def losses(self, b: Batch, needed: frozenset[str] | None = None) -> dict[str, Tensor]:
        pred = self.critic.q(b.obs, b.action, self.q_params)
        with torch.no_grad():
            next_q = self.critic.q(b.next_obs, self.mu(b.next_obs, self.target_actor), self.target_q)
            target = self.td0(b, next_q.unsqueeze(-1)).squeeze(-1)
        out = {"loss_value": _reduce(self.distance(pred, target), b.weight)}
        td_error = (pred - target).pow(2).detach()
        with torch.no_grad():
            out["target_value_max"] = target.max()
            out["pred_value_max"] = pred.max()
        if self._actor_needed(needed):
            q_pi = self.critic.q(b.obs, self.mu(b.obs, self.actor), self.q_detached)
            out["loss_actor"] = _reduce(-q_pi, b.weight)
        out["td_error"] = td_error
        return out

    def write_priority(self, td: TensorDictBase, td_error: Tensor) -> None:
        td.set(self.priority_key, td_error, inplace=True)  # as DDPGLoss


class TD3TensorLoss(TensorLoss):
    """TorchRL's ``TD3Loss`` (MATD3; module docstring): ``loss_qvalue``, ``loss_actor`` (on calls
    that need it); priorities ``max_k (Q_k − y)²``."""

    reproduces = TD3Loss
    critic_name = "qvalue_network"
    networks = ("actor_network", "qvalue_network")

    def setup(self, loss: LossModule) -> None:
        if not (loss.delay_actor and loss.delay_qvalue):
            raise NotCovered("TD3Loss without target actor and critic (delay_actor, delay_qvalue)")
        self.actor_layers, self.actor_shared, n, self.obs_key, act = _deterministic_actor(loss.actor_network)
        self.critic = _critic(loss.qvalue_network, n)
        if not isinstance(self.critic, _TwinQCritic):
            raise NotCovered("TD3Loss over an attention critic")
        self.action_key = loss.tensor_keys.action
        if act != self.action_key or (self.critic.obs_key, self.critic.action_key) != (self.obs_key, act):
            raise NotCovered("the actor and critic do not read and write the loss's observation and action")
        if self.critic.value_key != loss.tensor_keys.state_action_value:
            raise NotCovered("the critic does not write the loss's state_action_value")
        self.copies = int(loss.num_qvalue_nets)

    def bind(self, t: LossTensors) -> None:
        actor, critic = t.params["actor_network"], t.params["qvalue_network"]
        self.actor = _bind(self.actor_layers, actor)
        self.q_params = self.critic.bind(critic)
        self.q_first = self.critic.bind({k: v.detach()[:1] for k, v in critic.items()})
        self.target_actor = _bind(self.actor_layers, t.targets["actor_network"])
        self.target_q = self.critic.bind(t.targets["qvalue_network"])

    def mu(self, obs: Tensor, layers: Sequence[Any]) -> Tensor:
        return torch.tanh(_agents(obs, layers, self.actor_shared))

    def losses(self, b: Batch, needed: frozenset[str] | None = None) -> dict[str, Tensor]:
        out = {}
        if self._actor_needed(needed):  # TD3Loss: the actor's loss first (no random draw)
            q1 = self.critic.copies(b.obs, self.mu(b.obs, self.actor), self.q_first, 1)[0]
            out["loss_actor"] = _reduce(-q1, b.weight)
        loss = self.loss  # its smoothing noise and action bounds, read at each call
        noise = (torch.randn_like(b.action) * loss.policy_noise).clamp(-loss.noise_clip, loss.noise_clip)
        with torch.no_grad():
            next_a = (self.mu(b.next_obs, self.target_actor) + noise).clamp(loss.min_action, loss.max_action)
            next_q = self.critic.copies(b.next_obs, next_a, self.target_q, self.copies).min(0)[0]
        target = self.td0(b, next_q.unsqueeze(-1)).squeeze(-1)
        pred = self.critic.copies(b.obs, b.action, self.q_params, self.copies)
        td_error = (pred - target).pow(2)
        loss = self.distance(pred, target.expand_as(pred)).sum(0)
        out["loss_qvalue"] = _reduce(loss, b.weight)
        out["td_error"] = td_error.detach().max(0)[0]
        return out


class SACTensorLoss(TensorLoss):
    """TorchRL's ``SACLoss`` without a value network (MASAC, MAAC; module docstring):
    ``loss_qvalue``, ``loss_actor``, ``loss_alpha``, ``alpha``, ``entropy``; priorities
    ``max_k |Q_k − y|``. The same random draws in the same order as the module (the next action,
    then the current one), drawn even where the actor's losses are not needed."""

    reproduces = SACLoss
    critic_name = "qvalue_network"
    networks = ("actor_network", "qvalue_network")
    actor_keys = frozenset({"loss_actor", "loss_alpha"})

    def setup(self, loss: LossModule) -> None:
        from torchrl.modules import TanhNormal
        from torchrl.modules.distributions.utils import safetanh_noeps

        if loss._version != 2:
            raise NotCovered("SACLoss with a value network (v1)")
        if loss.skip_done_states:
            raise NotCovered("SACLoss(skip_done_states=True)")
        if loss.delay_actor:
            raise NotCovered("SACLoss with a target actor (delay_actor)")
        self.safetanh = safetanh_noeps
        actor = loss.actor_network
        mods = list(getattr(actor, "module", []))
        if len(mods) != 2 or type(mods[0]) is not TensorDictModule:
            raise NotCovered(f"no tensor loss for the actor {type(actor).__name__}")
        params_module, dist_module = mods
        if getattr(dist_module, "distribution_class", None) is not TanhNormal:
            raise NotCovered("a policy that is not a TanhNormal")
        kwargs = dict(dist_module.distribution_kwargs)
        defaults = {"low": -1.0, "high": 1.0, "tanh_loc": False, "safe_tanh": True, "event_dims": 1}
        if any(k not in defaults or _number(v) != defaults[k] for k, v in kwargs.items()):
            raise NotCovered(f"TanhNormal({kwargs}): low=-1, high=1, no tanh_loc, safe tanh covered")
        seq = params_module.module
        if type(seq) is not nn.Sequential or len(seq) != 2 or type(seq[1]) is not NormalParamExtractor:
            raise NotCovered("a policy head that is not MLP + NormalParamExtractor")
        mapping = seq[1].scale_mapping
        if type(mapping) is not biased_softplus:
            raise NotCovered(f"the scale mapping {mapping!r} (biased_softplus covered)")
        self.scale_bias, self.scale_min, self.scale_lb = mapping.bias, mapping.min_val, seq[1].scale_lb
        if list(dist_module.in_keys) != list(params_module.out_keys) or len(params_module.out_keys) != 2:
            raise NotCovered("the distribution does not read the policy head's (loc, scale)")
        mlp = seq[0]
        self.actor_layers = _mlp_layers(mlp, "module.0.module.0.")
        self.actor_shared = bool(mlp.share_params)
        self.obs_key = _one_key(params_module, "in_keys")
        self.action_key = loss.tensor_keys.action
        self.critic = _critic(loss.qvalue_network, mlp.n_agents)
        if (self.critic.obs_key, self.critic.action_key) != (self.obs_key, self.action_key):
            raise NotCovered("the critic does not read the policy's observation and the loss's action")
        if self.critic.value_key != loss.tensor_keys.state_action_value:
            raise NotCovered("the critic does not write the loss's state_action_value")
        self.copies = int(loss.num_qvalue_nets)
        if loss.target_entropy is None:
            raise NotCovered("SACLoss without a target entropy")

    def uncovered(self) -> str | None:
        loss = self.loss
        if loss.min_log_alpha is not None or loss.max_log_alpha is not None:
            return "a clamped SAC temperature (min_alpha, max_alpha)"
        return super().uncovered()

    def bind(self, t: LossTensors) -> None:
        critic = t.params["qvalue_network"]
        self.actor = _bind(self.actor_layers, t.params["actor_network"])
        self.q_params = self.critic.bind(critic)
        self.q_detached = self.critic.bind(_detached(critic))
        self.target_q = self.critic.bind(t.targets["qvalue_network"])
        if t.log_alpha is None:
            raise NotCovered("no log_alpha")
        self.log_alpha = t.log_alpha

    def pi(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """loc and scale of the TanhNormal (``NormalParamExtractor``: biased softplus, lower bound)."""
        loc, s = _agents(obs, self.actor, self.actor_shared).chunk(2, -1)
        return loc, (F.softplus(s + self.scale_bias) + self.scale_min).clamp_min(self.scale_lb)

    def sample(self, loc: Tensor, scale: Tensor) -> tuple[Tensor, Tensor]:
        """TorchRL's ``TanhNormal(low=-1, high=1).rsample_and_log_prob()``: x = loc + ε·scale (ε from
        ``normal_``, as ``torch.distributions.Normal.rsample``), a = safe tanh(x) (TorchRL's own op
        and gradient), log π = Σ log N(x; loc, scale) − Σ 2(log 2 − x − softplus(−2x))."""
        eps = torch.empty(loc.shape, dtype=loc.dtype, device=loc.device).normal_()
        x = loc + eps * scale
        action = self.safetanh(x)
        normal = -((x - loc) ** 2) / (2 * scale**2) - scale.log() - math.log(math.sqrt(2 * math.pi))
        ladj = 2.0 * (math.log(2.0) - x - F.softplus(-2.0 * x))
        return action, normal.sum(-1) - ladj.sum(-1)

    def losses(self, b: Batch, needed: frozenset[str] | None = None) -> dict[str, Tensor]:
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            next_a, next_lp = self.sample(*self.pi(b.next_obs))
            next_q = self.critic.copies(b.next_obs, next_a, self.target_q, self.copies)
            next_v = (next_q.unsqueeze(-1) - alpha * next_lp.unsqueeze(-1)).min(0)[0]
            target = self.td0(b, next_v).squeeze(-1)
        pred = self.critic.copies(b.obs, b.action, self.q_params, self.copies)
        td_error = (pred - target).abs()
        loss = self.distance(pred, target.expand_as(pred)).sum(0)
        out = {"loss_qvalue": _reduce(loss, b.weight)}
        if self._actor_needed(needed):
            a, lp = self.sample(*self.pi(b.obs))
            q_pi = self.critic.copies(b.obs, a, self.q_detached, self.copies).min(0)[0]
            out["loss_actor"] = _reduce(alpha * lp - q_pi, b.weight)
            lp = lp.detach()
            out["loss_alpha"] = _reduce(-self.log_alpha * (lp + self.loss.target_entropy), b.weight)
            out["alpha"] = alpha
            out["entropy"] = (-lp).mean()
        else:  # the module draws the current action anyway: the same random stream
            torch.empty(b.action.shape, dtype=b.action.dtype, device=b.action.device).normal_()
        out["td_error"] = td_error.detach().max(0)[0]
        return out


def _number(v: Any) -> Any:
    return float(v) if isinstance(v, Tensor) and v.numel() == 1 else v


#: the tensor loss of each TorchRL loss class (by exact type)
TENSOR_LOSSES: dict[type[LossModule], type[TensorLoss]] = {
    DDPGLoss: DDPGTensorLoss,
    TD3Loss: TD3TensorLoss,
    SACLoss: SACTensorLoss,
}


def tensor_loss(
    loss: LossModule, tensors: LossTensors | None = None, strict: bool = False
) -> TensorLoss | None:
    """The tensor forward of ``loss`` (module docstring), or ``None`` where ``loss`` is not a
    configuration it reproduces (then use the loss module; ``strict=True`` raises
    :class:`NotCovered` with the reason instead).

    Args:
        loss: a built ``DDPGLoss``, ``TD3Loss`` or ``SACLoss`` (exactly those classes) with its
            TD(0) value estimator made.
        tensors: compute with these tensors instead of the loss module's own (a copy of them).
        strict: raise instead of returning ``None``.
    """
    cls = TENSOR_LOSSES.get(type(loss))
    try:
        if cls is None:
            raise NotCovered(f"no tensor loss for {type(loss).__name__}")
        return cls(loss, tensors)
    except NotCovered:
        if strict:
            raise
        return None
