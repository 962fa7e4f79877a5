"""SDA-MARL loss modules (paper eq23–eq29 and contribution 3), TorchRL ``LossModule`` subclasses.

- :class:`DiffusionActorLoss` — eq23–eq26: L = L_BC + η·L_Q for the diffusion policy.
- :class:`TwinQLoss` — eq27–eq29: twin critics with a min-over-critics, max-over-candidates target;
  candidates from a diffusion policy (:class:`DiffusionCandidates`) or a target DDPG actor (TD3).
- :class:`BCRegularisedActorLoss` — DDPG actor: −Q(s, π(s)) + λ‖π(s) − a_diff(s)‖².

Every forward returns a TensorDict of scalar ``loss_*`` terms (sum them to back-propagate) plus
diagnostics without the prefix. Critic parameters are used detached in the actor losses, so the
critic gets no gradient from them. Build optimisers from the parameter TensorDicts
(``loss.actor_network_params`` / ``loss.qvalue_network_params``), not ``loss.parameters()``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives import LossModule
from torchrl.objectives.utils import distance_loss

from sdamarl.diagnostics import q_prefers_share
from sdamarl.diffusion import SAMPLERS, DiffusionActor, DiffusionPolicy
from sdamarl.networks import ACTION_KEY, OBS_KEY, q_values

__all__ = [
    "BC_TARGETS",
    "BCRegularisedActorLoss",
    "DiffusionActorLoss",
    "DiffusionCandidates",
    "TwinQLoss",
]

Candidates = Callable[[Tensor], Tensor]  # next obs [*B, N, O] -> joint actions [K, *B, N, A]


def _check_coef(name: str, value: float) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value >= 0)
    ):
        raise ValueError(f"{name} must be a finite float >= 0, got {value!r}")
    return float(value)


def _weighted_mean(x: Tensor, weight: Tensor | None) -> Tensor:
    """Mean of ``x [*B, ...]``, importance-weighted by ``weight [*B]`` when given (prioritised
    replay): ``sum(w x) / sum(w)``, the reduction TorchRL's losses use for ``priority_weight``."""
    if weight is None:
        return x.mean()
    w = weight.reshape(*weight.shape, *([1] * (x.dim() - weight.dim()))).to(x.dtype).expand_as(x)
    return (w * x).sum() / w.sum().clamp_min(torch.finfo(x.dtype).tiny)


def _policy_of(actor: DiffusionPolicy | DiffusionActor) -> DiffusionPolicy:
    policy = actor.module if isinstance(actor, DiffusionActor) else actor
    if not isinstance(policy, DiffusionPolicy):
        name = type(actor).__name__
        raise ValueError(f"expected a DiffusionPolicy or DiffusionActor, got {name}")
    return policy


def _sample_actions(
    policy: DiffusionPolicy,
    obs: Tensor,
    sampler: str,
    steps: int | None,
    generator: torch.Generator | None,
) -> Tensor:
    if sampler == "ddim":
        return policy.ddim_sample(obs, steps, generator=generator)
    return policy.sample(obs, generator=generator, steps=steps)


class DiffusionCandidates:
    """Candidate set 𝒜 of eq29 from a (EMA) diffusion policy: ``obs [*B,N,O] → [K,*B,N,A]``.

    Candidate j is a joint action of all agents (one reverse chain per candidate, batched).
    Runs under ``no_grad``. Not an ``nn.Module``: the policy stays outside the loss parameters.
    """

    def __init__(
        self,
        policy: DiffusionPolicy | DiffusionActor,
        num_candidates: int = 10,
        sampler: str = "ddpm",
        steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> None:
        if isinstance(num_candidates, bool) or not isinstance(num_candidates, int) or (num_candidates < 1):
            raise ValueError(f"num_candidates must be an int >= 1, got {num_candidates!r}")
        if sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {sampler!r}; allowed: {SAMPLERS}")
        self.policy = _policy_of(policy)
        self.num_candidates, self.sampler, self.steps = num_candidates, sampler, steps
        self.generator = generator

    @torch.no_grad()
    def __call__(self, obs: Tensor) -> Tensor:
        obs_k = obs.unsqueeze(0).expand(self.num_candidates, *obs.shape)
        return _sample_actions(self.policy, obs_k, self.sampler, self.steps, self.generator)


class DiffusionActorLoss(LossModule):
    r"""Q-guided diffusion behaviour cloning (eq23–eq26, Diffusion-QL).

    .. math::
        \mathcal{L} = \underbrace{\mathbb{E}\,\|\epsilon - \epsilon_\theta(\sqrt{\bar\alpha_t}a +
        \sqrt{1-\bar\alpha_t}\epsilon, t, s)\|^2}_{L_{BC}\ (eq24, eq25)}
        + \eta\,\underbrace{\left(-\frac{\mathbb{E}[Q_i(s, \pi_\theta(s))]}
        {\mathbb{E}|Q_{3-i}(s, \pi_\theta(s))|_{\text{detached}} + \varepsilon}\right)}
        _{L_Q\ (eq26)}

    i is drawn uniformly from {1, 2} at each call (``q_index`` fixes it; 0-based: 0 → Q_1).
    π_θ(s) is a DDPM sample; gradient flows through the whole reverse chain or its last
    ``grad_steps`` steps. Critic parameters are used detached: the critic gets no gradient.
    ``eta=0`` is pure BC (no sampling). ``normalize_q=False`` drops the divisor (plain eq26).

    Random draws, in order, from ``generator``: t, ε (unless passed to :meth:`forward`), i,
    x_T, then the per-step noise of the chain.

    Example:
        >>> from sdamarl.diffusion import make_diffusion_policy
        >>> from sdamarl.networks import make_twin_critic
        >>> pol = make_diffusion_policy(n_agents=2, obs_dim=4, T=3, hidden=8)
        >>> loss = DiffusionActorLoss(pol, make_twin_critic(2, 4, hidden=8), eta=1.0)
        >>> td = TensorDict({("agents", "observation"): torch.randn(6, 2, 4),
        ...                  ("agents", "action"): torch.rand(6, 2, 3) * 2 - 1}, [6])
        >>> out = loss(td)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_bc', 'loss_q']
        >>> (out["loss_bc"] + out["loss_q"]).backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read from the batch.

        Attributes:
            observation: per-agent observation ``[*B, N, O]``.
            action: replay action ``[*B, N, A]`` (BC target).
            priority_weight: importance weight ``[*B]`` of a prioritised draw (used when present).
        """

        observation: NestedKey = OBS_KEY
        action: NestedKey = ACTION_KEY
        priority_weight: NestedKey = "priority_weight"

    tensor_keys: _AcceptedKeys
    actor_network: DiffusionPolicy
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    qvalue_network: TensorDictModule
    qvalue_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: DiffusionPolicy | DiffusionActor,
        qvalue_network: TensorDictModule,
        *,
        eta: float = 1.0,
        grad_steps: int | None = None,
        q_index: int | None = None,
        normalize_q: bool = True,
        q_norm_eps: float = 1e-6,
        generator: torch.Generator | None = None,
    ) -> None:
        self._in_keys = None
        super().__init__()
        policy = _policy_of(actor_network)
        self.eta = _check_coef("eta", eta)
        self.q_norm_eps = _check_coef("q_norm_eps", q_norm_eps)
        self.grad_steps = policy._check_grad_steps(grad_steps)
        if q_index not in (None, 0, 1) or isinstance(q_index, bool):
            raise ValueError(f"q_index must be None, 0 (Q_1) or 1 (Q_2), got {q_index!r}")
        self.q_index, self.normalize_q, self.generator = q_index, normalize_q, generator
        self.convert_to_functional(policy, "actor_network")
        self.convert_to_functional(qvalue_network, "qvalue_network")

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._in_keys = None

    @property
    def in_keys(self) -> list[NestedKey]:
        if self._in_keys is None:
            self._in_keys = [self.tensor_keys.observation, self.tensor_keys.action]
        return self._in_keys

    @property
    def out_keys(self) -> list[str]:
        return ["loss_bc", "loss_q", "q_mean", "q_scale", "q_index"]

    def forward(
        self, tensordict: TensorDictBase, *, t: Tensor | None = None, noise: Tensor | None = None
    ) -> TensorDict:
        """``t``/``noise``: optional fixed BC timesteps and noise (see ``loss_bc``)."""
        obs = tensordict.get(self.tensor_keys.observation)
        action = tensordict.get(self.tensor_keys.action)
        policy = self.actor_network
        zero = obs.new_zeros(())
        weight = self._maybe_get_priority_weight(tensordict)
        with self.actor_network_params.to_module(policy):
            per_action = policy.loss_bc(
                obs, action, t=t, noise=noise, generator=self.generator, reduction="none"
            )
            loss_bc = _weighted_mean(per_action, weight)
            if self.eta == 0.0:
                return TensorDict(
                    {
                        "loss_bc": loss_bc,
                        "loss_q": zero,
                        "q_mean": zero,
                        "q_scale": zero,
                        "q_index": zero.long(),
                    },
                    batch_size=[],
                )
            i = self.q_index
            if i is None:
                i = int(torch.randint(2, (1,), generator=self.generator))
            a_pi = policy.sample(obs, generator=self.generator, grad_steps=self.grad_steps)
        with self.qvalue_network_params.detach().to_module(self.qvalue_network):
            q = q_values(self.qvalue_network, obs, a_pi)  # [*B, N, 2]
        q_i, q_other = q[..., i], q[..., 1 - i]
        scale = q_other.abs().mean().detach() + self.q_norm_eps if self.normalize_q else 1.0
        loss_q = -_weighted_mean(q_i, weight) / scale  # eq26 (Diffusion-QL normalisation)
        return TensorDict(
            {
                "loss_bc": loss_bc,
                "loss_q": self.eta * loss_q,
                "q_mean": q_i.mean().detach(),
                "q_scale": torch.as_tensor(scale, dtype=obs.dtype).detach(),
                "q_index": torch.tensor(i),
            },
            batch_size=[],
        )


class TwinQLoss(LossModule):
    r"""Twin-critic TD loss with a max-over-candidates backup (eq27–eq29).

    .. math::
        y = r + \gamma (1 - d)\, \min_{k\in\{1,2\}} \max_{a_j\in\mathcal{A}}
        Q_k^{\text{target}}(s', a_j), \qquad
        \mathcal{L} = \mathbb{E}(Q_1(s,a) - y)^2 + \mathbb{E}(Q_2(s,a) - y)^2

    per agent (each agent's reward and its own Q_k; the max over the K joint candidates is taken
    per agent and per critic, then the min over the two critics). d is ``terminated`` only:
    truncated transitions bootstrap. With a one-head critic (``make_critic(num_q=1)``) the min is
    the identity: MADDPG's ``y = r + γ(1 − d) Q'(s', μ'(s'))``. Under prioritised replay each
    sample's squared error is weighted by ``priority_weight`` (``Σ w·l / Σ w``, as TorchRL's losses).

    The candidate set comes from exactly one of:

    - ``candidates``: a callable ``next_obs [*B,N,O] → [K,*B,N,A]``, e.g.
      :class:`DiffusionCandidates` on the EMA diffusion policy (K = 10 in Diffusion-QL);
    - ``actor_network``: a DDPG actor (TensorDictModule); its target copy gives K = 1 candidate,
      plus optional TD3 target smoothing noise clip(N(0, σ²), ±c), clamped to [-1, 1].

    Target parameters: ``convert_to_functional(..., create_target_params=True)`` for the critic
    (and the actor when given), so ``SoftUpdate(loss, tau=...)`` updates them. Writes the per-sample
    ``|Q − y|`` (mean over agents and critics) to ``tensordict[priority]`` for prioritised replay.

    Example:
        >>> from sdamarl.networks import make_ddpg_actor, make_twin_critic
        >>> from torchrl.objectives import SoftUpdate
        >>> loss = TwinQLoss(make_twin_critic(2, 4, hidden=8),
        ...                  actor_network=make_ddpg_actor(2, 4, hidden=8), gamma=0.95)
        >>> updater = SoftUpdate(loss, tau=0.01)
        >>> td = TensorDict({("agents", "observation"): torch.randn(6, 2, 4),
        ...                  ("agents", "action"): torch.rand(6, 2, 3) * 2 - 1,
        ...                  ("next", "agents", "observation"): torch.randn(6, 2, 4),
        ...                  ("next", "agents", "reward"): torch.randn(6, 2, 1),
        ...                  ("next", "terminated"): torch.zeros(6, 1, dtype=torch.bool)}, [6])
        >>> out = loss(td)
        >>> out["loss_qvalue"].backward(); updater.step()
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read from the batch (next-step keys are read under ``"next"``).

        Attributes:
            observation: per-agent observation ``[*B, N, O]``.
            action: taken action ``[*B, N, A]``.
            reward: per-agent reward ``("next", reward)``, ``[*B, N, 1]``.
            terminated: ``("next", terminated)``, ``[*B, 1]`` (or ``[*B, N, 1]``).
            priority: where ``|Q − y|`` per sample is written.
            priority_weight: importance weight ``[*B]`` of a prioritised draw (used when present).
        """

        observation: NestedKey = OBS_KEY
        action: NestedKey = ACTION_KEY
        reward: NestedKey = ("agents", "reward")
        terminated: NestedKey = "terminated"
        priority: NestedKey = "td_error"
        priority_weight: NestedKey = "priority_weight"

    tensor_keys: _AcceptedKeys
    qvalue_network: TensorDictModule
    qvalue_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams
    actor_network: TensorDictModule
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(
        self,
        qvalue_network: TensorDictModule,
        candidates: Candidates | None = None,
        *,
        actor_network: TensorDictModule | None = None,
        gamma: float = 0.95,
        policy_noise: float = 0.0,
        noise_clip: float = 0.5,
        loss_function: str = "l2",
        generator: torch.Generator | None = None,
    ) -> None:
        self._in_keys = None
        super().__init__()
        if (candidates is None) == (actor_network is None):
            raise ValueError("give exactly one of candidates (callable) or actor_network")
        if candidates is not None and not callable(candidates):
            raise ValueError(f"candidates must be callable, got {type(candidates).__name__}")
        if not (isinstance(gamma, (int, float)) and 0.0 <= gamma <= 1.0):
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
        if loss_function not in ("l2", "l1", "smooth_l1"):
            raise ValueError(f"loss_function must be 'l2', 'l1' or 'smooth_l1', got {loss_function!r}")
        self.gamma, self.loss_function, self.generator = float(gamma), loss_function, generator
        self.policy_noise = _check_coef("policy_noise", policy_noise)
        self.noise_clip = _check_coef("noise_clip", noise_clip)
        self.__dict__["_candidates"] = candidates  # not registered: not part of the loss params
        self.convert_to_functional(qvalue_network, "qvalue_network", create_target_params=True)
        if actor_network is not None:
            self.convert_to_functional(actor_network, "actor_network", create_target_params=True)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._in_keys = None

    @property
    def in_keys(self) -> list[NestedKey]:
        if self._in_keys is None:
            k = self.tensor_keys
            self._in_keys = [
                k.observation,
                k.action,
                ("next", k.observation),
                ("next", k.reward),
                ("next", k.terminated),
            ]
        return self._in_keys

    @property
    def out_keys(self) -> list[str]:
        return ["loss_qvalue", "q_mean", "target_mean"]

    def _actor_candidates(self, next_obs: Tensor) -> Tensor:
        actor = self.actor_network
        td = TensorDict({actor.in_keys[0]: next_obs}, batch_size=next_obs.shape[:-2])
        with self.target_actor_network_params.to_module(actor):
            a = actor(td).get(actor.out_keys[0])
        if self.policy_noise > 0:  # TD3 target policy smoothing
            eps = torch.randn(a.shape, generator=self.generator, device=a.device, dtype=a.dtype)
            eps = (eps * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
            a = (a + eps).clamp(-1.0, 1.0)
        return a.unsqueeze(0)

    @torch.no_grad()
    def target_value(self, tensordict: TensorDictBase) -> Tensor:
        """y of eq29, ``[*B, N, 1]``."""
        k = self.tensor_keys
        next_obs = tensordict.get(("next", k.observation))
        reward = tensordict.get(("next", k.reward))
        term = tensordict.get(("next", k.terminated)).to(reward.dtype)
        while term.dim() < reward.dim():
            term = term.unsqueeze(-2)  # [*B, 1] -> [*B, 1, 1], broadcast over agents
        fn = self._candidates
        cand = self._actor_candidates(next_obs) if fn is None else fn(next_obs)
        if cand.dim() != next_obs.dim() + 1 or cand.shape[1:-1] != next_obs.shape[:-1]:
            dims = ", ".join(map(str, next_obs.shape[:-1]))
            raise ValueError(f"candidates must have shape [K, {dims}, A], got {tuple(cand.shape)}")
        obs_k = next_obs.unsqueeze(0).expand(cand.shape[0], *next_obs.shape)
        with self.target_qvalue_network_params.to_module(self.qvalue_network):
            q = q_values(self.qvalue_network, obs_k, cand)  # [K, *B, N, 2]
        q_next = q.max(dim=0).values.min(dim=-1, keepdim=True).values  # eq29: min_k max_j
        return reward + self.gamma * (1.0 - term) * q_next

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        y = self.target_value(tensordict)
        obs, action = tensordict.get(k.observation), tensordict.get(k.action)
        with self.qvalue_network_params.to_module(self.qvalue_network):
            q = q_values(self.qvalue_network, obs, action)  # [*B, N, 2]
        y2 = y.expand_as(q)
        per_elem = distance_loss(q, y2, self.loss_function)  # eq28, [*B, N, K]
        # eq27: L_Q1 + L_Q2 (sum over heads of the per-head mean), importance-weighted under PER
        loss = q.shape[-1] * _weighted_mean(per_elem, self._maybe_get_priority_weight(tensordict))
        td_error = (q - y2).abs().detach().mean(dim=(-1, -2))
        if td_error.shape == tensordict.batch_size:
            tensordict.set(k.priority, td_error)
        return TensorDict(
            {"loss_qvalue": loss, "q_mean": q.mean().detach(), "target_mean": y.mean()}, batch_size=[]
        )


BC_TARGETS = ("diffusion", "stored", "mixed")
Q_HEADS = ("first", "min", "mean")


class BCRegularisedActorLoss(LossModule):
    r"""DDPG actor loss with a behaviour-cloning term (paper contribution 3), optionally Q-filtered.

    .. math::
        \mathcal{L} = -\mathbb{E}[Q(s, \pi(s))]
        + \lambda\,\frac{\sum_{b,k} w_b\, m_{bk}\, \|\pi_k(s_b) - a^{tgt}_{bk}\|^2}
        {\sum_{b,k} w_b},
        \qquad m_{bk} = h_{bk}\, \mathbb{1}\big[Q_k(s_b, a^{tgt}_b) > Q_k(s_b, \pi(s_b))\big]

    over samples b and agents k ("rows"); the indicator is 1 unless ``q_filter``, h_bk is 1
    unless ``bc_target="stored"`` (below). With the defaults this is the paper's
    −𝔼 Q(s, π(s)) + λ 𝔼‖π(s) − a_diff(s)‖². Q is the first critic head (``q_head="first"``,
    default), or ``"min"`` / ``"mean"`` of the twins; ‖·‖² sums over action dims; w_b is the
    prioritised-replay weight (1 when absent). The critic is used detached; the target carries no
    gradient. ``bc_coef=0`` (λ = 0) is the plain MADDPG actor loss and samples nothing.

    - **Target** a^tgt (``bc_target``): ``"diffusion"`` (default, the paper): a_diff(s) sampled
      without gradient from ``diffusion_policy`` (the EMA policy, or any callable obs → action);
      h ≡ 1. ``"stored"``: the replay action ``("agents", "action")`` of the batch, on rows with
      ``source == 1`` only (the harvested steps, "using high-quality replay actions", abstract):
      h_bk = 1[source_b = 1], source-0 rows get no BC term and nothing is sampled. ``"mixed"``:
      the stored action on source-1 rows, a_diff on source-0 rows; h ≡ 1. The stored targets are
      beyond the paper's eq.
    - **Q-filter** (``q_filter=True``, f = 1; Nair et al. 2018, "Overcoming Exploration in RL with
      Demonstrations", beyond the paper): clone only where the critic prefers the target,
      Q_k(s, a^tgt) > Q_k(s, π(s)), per sample and agent, with the same head as the Q term and
      both joint actions (all agents' targets against all agents' π) in one extra critic forward
      under ``no_grad``. A rejected row gets exactly zero BC gradient; an accepted row gets the
      unfiltered gradient: the mean divides by **all** rows (Σ w over samples × agents), not by the
      accepted ones, so λ is not rescaled by the share accepted. Under prioritised replay the
      mask multiplies each row's weight.

    Outputs: ``loss_q``, ``loss_bc_reg`` (= λ·``bc_mse``), ``q_mean`` and ``bc_mse``: the masked
    mean above (with a mask it is *not* the distance to the target on the active rows; see
    ``target_mse``). With ``diagnostics=True`` and λ > 0 (absent when λ = 0), detached extras
    (unweighted means; one extra critic forward unless ``q_filter``, no random draws); the
    conditional ones are NaN when no row has a target (``"stored"`` on a batch without source 1):

    - ``q_prefers_target``: share of rows with a target where Q(s, a^tgt) > Q(s, π(s));
    - ``bc_share``: share of all rows that get BC gradient (m_bk = 1);
    - ``target_mse``: mean ‖π(s) − a^tgt‖² over rows with a target, before the filter;
    - ``action_norm`` / ``target_action_norm``: mean ‖π(s)‖ over all rows / ‖a^tgt‖ over rows
      with a target.

    Toggle ``loss.diagnostics`` between calls to compute them every k-th update; training is
    unchanged by it (same outputs, same draws from ``generator`` or the global RNG).

    Example:
        >>> from sdamarl.networks import make_ddpg_actor, make_twin_critic
        >>> from sdamarl.diffusion import make_diffusion_policy
        >>> loss = BCRegularisedActorLoss(make_ddpg_actor(2, 4, hidden=8),
        ...     make_twin_critic(2, 4, hidden=8),
        ...     make_diffusion_policy(2, 4, T=3, hidden=8), bc_coef=0.5)
        >>> td = TensorDict({("agents", "observation"): torch.randn(6, 2, 4)}, [6])
        >>> out = loss(td)
        >>> (out["loss_q"] + out["loss_bc_reg"]).backward()
        >>> stored = BCRegularisedActorLoss(make_ddpg_actor(2, 4, hidden=8),
        ...     make_twin_critic(2, 4, hidden=8), bc_target="stored", q_filter=True, diagnostics=True)
        >>> td = TensorDict({("agents", "observation"): torch.randn(6, 2, 4),
        ...                  ("agents", "action"): torch.rand(6, 2, 3) * 2 - 1,
        ...                  "source": torch.tensor([0, 1, 1, 0, 0, 1])}, [6])
        >>> out = stored(td)
        >>> 0 <= float(out["bc_share"]) <= 0.5
        True
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read from the batch.

        Attributes:
            observation: per-agent observation ``[*B, N, O]``.
            action: stored replay action ``[*B, N, A]`` (the target of ``bc_target="stored"`` /
                ``"mixed"``; not read with ``"diffusion"``).
            source: replay source ``[*B]`` (or ``[*B, 1]``), 1 = harvested (``sdamarl.replay``
                ``SOURCE_KEY``); read with ``"stored"`` / ``"mixed"``.
            priority_weight: importance weight ``[*B]`` of a prioritised draw (used when present).
        """

        observation: NestedKey = OBS_KEY
        action: NestedKey = ACTION_KEY
        source: NestedKey = "source"
        priority_weight: NestedKey = "priority_weight"

    tensor_keys: _AcceptedKeys
    actor_network: TensorDictModule
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    qvalue_network: TensorDictModule
    qvalue_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: TensorDictModule,
        diffusion_policy: DiffusionPolicy | DiffusionActor | Callable[[Tensor], Tensor] | None = None,
        *,
        bc_coef: float = 1.0,
        q_head: str = "first",
        diffusion_sampler: str = "ddpm",
        diffusion_steps: int | None = None,
        bc_target: str = "diffusion",
        q_filter: bool = False,
        diagnostics: bool = False,
        generator: torch.Generator | None = None,
    ) -> None:
        self._in_keys = None
        super().__init__()
        self.bc_coef = _check_coef("bc_coef", bc_coef)
        if q_head not in Q_HEADS:
            raise ValueError(f"q_head must be 'first', 'min' or 'mean', got {q_head!r}")
        if diffusion_sampler not in SAMPLERS:
            raise ValueError(f"unknown diffusion_sampler {diffusion_sampler!r}; allowed: {SAMPLERS}")
        if bc_target not in BC_TARGETS:
            raise ValueError(f"bc_target must be one of {BC_TARGETS}, got {bc_target!r}")
        for name, flag in (("q_filter", q_filter), ("diagnostics", diagnostics)):
            if not isinstance(flag, bool):
                raise ValueError(f"{name} must be True or False, got {flag!r}")
        if self.bc_coef > 0 and diffusion_policy is None and bc_target != "stored":
            raise ValueError(
                f"bc_coef={bc_coef} > 0 needs a diffusion_policy with bc_target={bc_target!r} "
                "(only 'stored' needs none)"
            )
        if isinstance(diffusion_policy, DiffusionActor):
            diffusion_policy = diffusion_policy.module
        self.q_head, self.generator = q_head, generator
        self.diffusion_sampler, self.diffusion_steps = diffusion_sampler, diffusion_steps
        self.bc_target, self.q_filter, self.diagnostics = bc_target, q_filter, diagnostics
        self.__dict__["_diffusion"] = diffusion_policy  # not registered: EMA model stays outside
        self.convert_to_functional(actor_network, "actor_network")
        self.convert_to_functional(qvalue_network, "qvalue_network")

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._in_keys = None

    @property
    def in_keys(self) -> list[NestedKey]:
        if self._in_keys is None:
            k = self.tensor_keys
            stored = [k.action, k.source] if self.bc_target != "diffusion" else []
            self._in_keys = [k.observation, *stored]
        return self._in_keys

    @property
    def out_keys(self) -> list[str]:
        diag = list(DIAGNOSTIC_KEYS) if self.diagnostics and self.bc_coef > 0 else []
        return ["loss_q", "loss_bc_reg", "q_mean", "bc_mse", *diag]

    @torch.no_grad()
    def _diffusion_action(self, obs: Tensor) -> Tensor:
        diff = self._diffusion
        if isinstance(diff, DiffusionPolicy):
            return _sample_actions(diff, obs, self.diffusion_sampler, self.diffusion_steps, self.generator)
        return diff(obs)

    def _head(self, q2: Tensor) -> Tensor:
        if self.q_head == "first":
            return q2[..., 0]
        return q2.min(-1).values if self.q_head == "min" else q2.mean(-1)

    def _target(self, tensordict: TensorDictBase, obs: Tensor, a: Tensor) -> tuple[Tensor, Tensor | None]:
        """``(a_tgt [*B, N, A], has_target [*B, 1] bool or None = every row)``."""
        if self.bc_target == "diffusion":
            return self._diffusion_action(obs), None
        k = self.tensor_keys
        missing = [key for key in (k.action, k.source) if tensordict.get(key, None) is None]
        if missing:
            raise KeyError(f"bc_target={self.bc_target!r} reads {missing} from the batch; it has none")
        stored = tensordict.get(k.action).detach()
        if stored.shape != a.shape:
            raise ValueError(
                f"stored action {k.action} has shape {tuple(stored.shape)}, the actor's {tuple(a.shape)}"
            )
        src1 = tensordict.get(k.source).reshape(*obs.shape[:-2], -1)[..., :1] == 1  # [*B, 1]
        if self.bc_target == "stored":
            return stored, src1
        return torch.where(src1.unsqueeze(-1), stored, self._diffusion_action(obs)), None  # mixed

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        obs = tensordict.get(self.tensor_keys.observation)
        actor = self.actor_network
        td = TensorDict({actor.in_keys[0]: obs}, batch_size=obs.shape[:-2])
        with self.actor_network_params.to_module(actor):
            a = actor(td).get(actor.out_keys[0])
        with self.qvalue_network_params.detach().to_module(self.qvalue_network):
            q2 = q_values(self.qvalue_network, obs, a)
        q = self._head(q2)
        weight = self._maybe_get_priority_weight(tensordict)
        loss_q = -_weighted_mean(q, weight)
        diag: dict[str, Tensor] = {}
        if self.bc_coef > 0:
            target, has = self._target(tensordict, obs, a)
            sq = (a - target).pow(2).sum(-1)  # [*B, N]
            q_tgt = prefers = None
            if self.q_filter or self.diagnostics:  # one extra critic forward, no gradient
                with torch.no_grad(), self.qvalue_network_params.detach().to_module(self.qvalue_network):
                    q_tgt = self._head(q_values(self.qvalue_network, obs, target))
                prefers = q_tgt > q.detach()
            mask = has
            if self.q_filter:
                mask = prefers if mask is None else mask & prefers
            # a row outside the mask contributes exactly 0 (and 0 gradient); the mean is over all rows
            bc_mse = _weighted_mean(sq if mask is None else torch.where(mask, sq, 0.0), weight)
            if self.diagnostics:
                diag = _bc_diagnostics(a, target, sq, q_tgt, q.detach(), has, mask)
        else:
            bc_mse = obs.new_zeros(())
        return TensorDict(
            {
                "loss_q": loss_q,
                "loss_bc_reg": self.bc_coef * bc_mse,
                "q_mean": q.mean().detach(),
                "bc_mse": bc_mse.detach(),
                **diag,
            },
            batch_size=[],
        )


DIAGNOSTIC_KEYS = ("q_prefers_target", "bc_share", "target_mse", "action_norm", "target_action_norm")


@torch.no_grad()
def _bc_diagnostics(
    a: Tensor,
    target: Tensor,
    sq: Tensor,
    q_tgt: Tensor,
    q_pi: Tensor,
    has: Tensor | None,
    mask: Tensor | None,
) -> dict[str, Tensor]:
    """The detached extras of :class:`BCRegularisedActorLoss` (unweighted means over rows)."""
    rows = torch.ones_like(sq, dtype=torch.bool) if has is None else has.expand_as(sq)
    n = rows.sum().to(sq.dtype)  # 0 -> the conditional means are NaN (0 / 0)
    active = rows if mask is None else mask.expand_as(sq)
    return {
        "q_prefers_target": q_prefers_share(q_tgt, q_pi, has),
        "bc_share": active.to(sq.dtype).mean(),
        "target_mse": torch.where(rows, sq, 0.0).sum() / n,
        "action_norm": torch.linalg.vector_norm(a, dim=-1).mean(),
        "target_action_norm": torch.where(rows, torch.linalg.vector_norm(target, dim=-1), 0.0).sum() / n,
    }
