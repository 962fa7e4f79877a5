"""Observation-conditioned DDPM over actions (paper §4.2, Steps 1–3; eq23–eq25 use it).

Pieces:

- :class:`DiffusionSchedule` / :func:`make_schedule` — β schedules ("vp", "linear", "cosine") and
  every derived coefficient of Step 1 (forward process) and Step 2 (x̂0, posterior mean, σ_t).
- :class:`EpsNetwork` — ε_θ(x_t, t, s): one network per AUV (or shared), batched over agents with
  TorchRL's ``MultiAgentMLP`` (as :class:`~sdamarl.multiagent_mlp.StackedMultiAgentMLP`: one batched
  matrix product per layer over stacked parameters, no Python loop over agents).
- :class:`DiffusionPolicy` — ancestral DDPM sampler with x̂0 clipping, optional truncated
  back-propagation (``grad_steps``), a deterministic DDIM sampler (η = 0) and the ε-MSE loss.
- :class:`DiffusionActor` — TensorDict wrapper (``("agents", "observation")`` →
  ``("agents", "action")``) for ``env.rollout`` and collectors; also usable with
  :class:`torchrl.objectives.DiffusionBCLoss`.
- :func:`ema_update`, :func:`sync`, :func:`ema_copy` — EMA copy of a policy.

Timesteps are 1-based as in the paper (t = 1..T); schedule tensors are stored at index t − 1.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence

import torch
from tensordict.nn.probabilistic import InteractionType, interaction_type
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.data import TensorSpec
from torchrl.modules import SafeModule

from sdamarl.multiagent_mlp import StackedMultiAgentMLP

SCHEDULES = ("vp", "linear", "cosine")
SAMPLERS = ("ddpm", "ddim")

__all__ = [
    "SAMPLERS",
    "SCHEDULES",
    "DiffusionActor",
    "DiffusionPolicy",
    "DiffusionSchedule",
    "EpsNetwork",
    "SinusoidalPosEmb",
    "ema_copy",
    "ema_update",
    "make_diffusion_actor",
    "make_diffusion_policy",
    "make_schedule",
    "sync",
]


def _check_positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return value


# --------------------------------------------------------------------------------------------
# Schedules (Step 1)
# --------------------------------------------------------------------------------------------
def _betas(name: str, T: int) -> Tensor:
    """β_1..β_T in float64."""
    if name == "vp":  # Diffusion-QL: α_t = exp(−b_min/T − ½(b_max − b_min)(2t − 1)/T²)
        t = torch.arange(1, T + 1, dtype=torch.float64)
        b_min, b_max = 0.1, 10.0
        alphas = torch.exp(-b_min / T - 0.5 * (b_max - b_min) * (2 * t - 1) / T**2)
        return 1.0 - alphas
    if name == "linear":
        return torch.linspace(1e-4, 2e-2, T, dtype=torch.float64)
    # cosine (Nichol & Dhariwal): ᾱ(t) = cos²((t/T + s)/(1 + s)·π/2), β clipped at 0.999
    s = 0.008
    x = torch.arange(T + 1, dtype=torch.float64) / T
    f = torch.cos((x + s) / (1 + s) * math.pi / 2) ** 2
    ab = f / f[0]
    return (1.0 - ab[1:] / ab[:-1]).clamp(0.0, 0.999)


class DiffusionSchedule(nn.Module):
    """Noise schedule and the derived coefficients of Steps 1–2 (index ``t − 1`` holds step t).

    Buffers (all shape ``[n]``, float32): ``betas``, ``alphas`` (1 − β), ``alpha_bars`` (ᾱ_t),
    ``alpha_bars_prev`` (ᾱ_{t−1}, with ᾱ_0 = 1), ``sqrt_alpha_bars``,
    ``sqrt_one_minus_alpha_bars``, ``sqrt_recip_alpha_bars``, ``sqrt_recipm1_alpha_bars``,
    ``posterior_mean_coef1`` (on x̂0), ``posterior_mean_coef2`` (on x_t), ``posterior_variance``
    (σ_t² = β̃_t) and ``posterior_log_variance_clipped`` (log max(β̃_t, 1e-20)).

    ``labels`` lists the network timestep of each index: ``[1, ..., T]`` for a full schedule, a
    subsequence for a respaced one (:meth:`respaced`).
    """

    def __init__(
        self, alpha_bars: Tensor, labels: Sequence[int], name: str = "custom", T: int | None = None
    ) -> None:
        super().__init__()
        ab = alpha_bars.to(torch.float64)
        ab_prev = torch.cat([ab.new_ones(1), ab[:-1]])
        betas = 1.0 - ab / ab_prev
        alphas = 1.0 - betas
        post_var = betas * (1.0 - ab_prev) / (1.0 - ab)
        values = {
            "betas": betas,
            "alphas": alphas,
            "alpha_bars": ab,
            "alpha_bars_prev": ab_prev,
            "sqrt_alpha_bars": ab.sqrt(),
            "sqrt_one_minus_alpha_bars": (1.0 - ab).sqrt(),
            "sqrt_recip_alpha_bars": ab.rsqrt(),
            "sqrt_recipm1_alpha_bars": (1.0 / ab - 1.0).sqrt(),
            # posterior q(x_{t-1} | x_t, x0) (Step 2; the paper's printed coefficients are swapped,
            # these are the DDPM ones: coef1 on x̂0, coef2 on x_t)
            "posterior_mean_coef1": betas * ab_prev.sqrt() / (1.0 - ab),
            "posterior_mean_coef2": (1.0 - ab_prev) * alphas.sqrt() / (1.0 - ab),
            "posterior_variance": post_var,
            "posterior_log_variance_clipped": post_var.clamp(min=1e-20).log(),
        }
        for key, val in values.items():
            self.register_buffer(key, val.to(torch.float32))
        self.labels: list[int] = [int(x) for x in labels]
        self.name = name
        self.T = int(T if T is not None else max(self.labels))

    def __len__(self) -> int:
        return len(self.labels)

    def extra_repr(self) -> str:
        return f"name={self.name!r}, T={self.T}, steps={len(self)}"

    @staticmethod
    def _gather(buf: Tensor, t: Tensor, like: Tensor) -> Tensor:
        """buf[t − 1] broadcast to ``like`` (t has the shape of ``like[..., 0]``)."""
        return buf[t - 1].unsqueeze(-1).to(like.dtype)

    def q_sample(self, x0: Tensor, t: Tensor, noise: Tensor) -> Tensor:
        """Step 1: x_t = √ᾱ_t x0 + √(1 − ᾱ_t) ε (needs a full, non-respaced schedule)."""
        return (
            self._gather(self.sqrt_alpha_bars, t, x0) * x0
            + self._gather(self.sqrt_one_minus_alpha_bars, t, x0) * noise
        )

    def predict_x0(self, x_t: Tensor, t: Tensor, eps: Tensor) -> Tensor:
        """Step 2: x̂0 = (x_t − √(1 − ᾱ_t) ε_θ) / √ᾱ_t."""
        return (
            self._gather(self.sqrt_recip_alpha_bars, t, x_t) * x_t
            - self._gather(self.sqrt_recipm1_alpha_bars, t, x_t) * eps
        )

    def posterior_mean(self, x0: Tensor, x_t: Tensor, t: Tensor) -> Tensor:
        """Step 2: μ̃_t = √ᾱ_{t−1} β_t/(1 − ᾱ_t) x̂0 + √α_t (1 − ᾱ_{t−1})/(1 − ᾱ_t) x_t."""
        return (
            self._gather(self.posterior_mean_coef1, t, x_t) * x0
            + self._gather(self.posterior_mean_coef2, t, x_t) * x_t
        )

    def respaced(self, n_steps: int) -> DiffusionSchedule:
        """Schedule over ``n_steps`` evenly spaced timesteps t_i = ⌈iT/n⌉ (ends at T).

        β'_i = 1 − ᾱ_{t_i}/ᾱ_{t_{i−1}} (improved-DDPM respacing); the network still sees t_i.
        """
        _check_positive_int("n_steps", n_steps)
        if n_steps > len(self):
            raise ValueError(f"n_steps must be in 1..{len(self)}, got {n_steps}")
        n, T = n_steps, len(self)
        idx = [(i * T + n - 1) // n for i in range(1, n + 1)]  # 1-based indices into self
        ab = self.alpha_bars.double()[torch.tensor(idx) - 1]
        return DiffusionSchedule(
            ab, [self.labels[i - 1] for i in idx], name=f"{self.name}[{n}]", T=self.T
        ).to(self.betas.device)


def make_schedule(name: str = "vp", T: int = 5) -> DiffusionSchedule:
    """Build a schedule: ``"vp"`` (default, Diffusion-QL), ``"linear"`` or ``"cosine"``.

    >>> round(make_schedule("vp", 5).alpha_bars[-1].item(), 4)
    0.0064
    """
    if name not in SCHEDULES:
        raise ValueError(f"unknown schedule {name!r}; allowed: {', '.join(SCHEDULES)}")
    _check_positive_int("T", T)
    ab = torch.cumprod(1.0 - _betas(name, T), 0)
    return DiffusionSchedule(ab, range(1, T + 1), name=name, T=T)


# --------------------------------------------------------------------------------------------
# ε-network
# --------------------------------------------------------------------------------------------
class SinusoidalPosEmb(nn.Module):
    """Sinusoidal embedding of the (integer) timestep, ``[...]`` → ``[..., dim]``."""

    def __init__(self, dim: int = 16) -> None:
        super().__init__()
        if _check_positive_int("dim", dim) % 2:
            raise ValueError(f"dim must be even, got {dim}")
        self.dim = dim

    def forward(self, t: Tensor) -> Tensor:
        half = self.dim // 2
        scale = math.log(10000.0) / max(half - 1, 1)
        freqs = torch.exp(-scale * torch.arange(half, device=t.device, dtype=torch.float32))
        arg = t.to(torch.float32).unsqueeze(-1) * freqs
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class EpsNetwork(nn.Module):
    """ε_θ(x_t, t, s) per agent: ``x [..., N, A]``, ``t [..., N]`` (int), ``obs [..., N, O]``.

    Diffusion-QL layout: t → sinusoidal(16) → Linear 32 → Mish → Linear 16; then
    [x_t, t_emb, obs] → ``depth`` × ``hidden`` Mish layers → A. Both MLPs are
    :class:`~sdamarl.multiagent_mlp.StackedMultiAgentMLP` (TorchRL's MultiAgentMLP,
    ``centralised=False``): per-agent parameters unless ``share_params``.
    """

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        act_dim: int = 3,
        hidden: int = 256,
        depth: int = 3,
        t_dim: int = 16,
        share_params: bool = False,
        activation_class: type[nn.Module] = nn.Mish,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        for name, val in (
            ("n_agents", n_agents),
            ("obs_dim", obs_dim),
            ("act_dim", act_dim),
            ("hidden", hidden),
            ("depth", depth),
            ("t_dim", t_dim),
        ):
            _check_positive_int(name, val)
        self.n_agents, self.obs_dim, self.act_dim = n_agents, obs_dim, act_dim
        self.time_emb = SinusoidalPosEmb(t_dim)
        common = dict(
            n_agents=n_agents,
            centralised=False,
            share_params=share_params,
            activation_class=activation_class,
            device=device,
        )
        self.time_mlp = StackedMultiAgentMLP(
            n_agent_inputs=t_dim, n_agent_outputs=t_dim, depth=1, num_cells=2 * t_dim, **common
        )
        self.mid = StackedMultiAgentMLP(
            n_agent_inputs=act_dim + t_dim + obs_dim,
            n_agent_outputs=act_dim,
            depth=depth,
            num_cells=hidden,
            **common,
        )

    def forward(self, x: Tensor, t: Tensor, obs: Tensor) -> Tensor:
        t = t.expand(x.shape[:-1])
        t_emb = self.time_mlp(self.time_emb(t).to(x.dtype))
        return self.mid(torch.cat([x, t_emb, obs], dim=-1))


# --------------------------------------------------------------------------------------------
# Policy
# --------------------------------------------------------------------------------------------
class DiffusionPolicy(nn.Module):
    """State-conditioned DDPM policy over actions in ``[low, high]^A`` (§4.2 Steps 1–3).

    Args:
        eps_net: callable module ``(x_t [..., A], t [...] long, obs [..., O]) → ε [..., A]``.
        schedule: a :class:`DiffusionSchedule` or a schedule name for :func:`make_schedule`.
        T: number of diffusion steps when ``schedule`` is a name.
        act_dim: action size A.
        clip_x0: clip x̂0 to the action bounds at every reverse step (Diffusion-QL).
        action_low, action_high: action bounds (the final sample is clamped to them).
        act_sampler, act_steps: what :meth:`forward` (action selection) runs: ``"ddpm"``
            (:meth:`sample`) or ``"ddim"`` (:meth:`ddim_sample`) with ``act_steps`` steps
            (None = T). In ``InteractionType.DETERMINISTIC`` forward runs DDIM from x_T = 0.

    Example:
        >>> pol = make_diffusion_policy(n_agents=2, obs_dim=4, T=3, hidden=8)
        >>> pol.sample(torch.zeros(5, 2, 4)).shape
        torch.Size([5, 2, 3])
    """

    def __init__(
        self,
        eps_net: nn.Module,
        schedule: DiffusionSchedule | str = "vp",
        T: int = 5,
        act_dim: int = 3,
        clip_x0: bool = True,
        action_low: float = -1.0,
        action_high: float = 1.0,
        act_sampler: str = "ddpm",
        act_steps: int | None = None,
    ) -> None:
        super().__init__()
        self.eps_net = eps_net
        self.schedule = make_schedule(schedule, T) if isinstance(schedule, str) else schedule
        self.act_dim = _check_positive_int("act_dim", act_dim)
        if not action_low < action_high:
            raise ValueError(f"need action_low < action_high, got {action_low}, {action_high}")
        if act_sampler not in SAMPLERS:
            raise ValueError(f"unknown act_sampler {act_sampler!r}; allowed: {SAMPLERS}")
        self.clip_x0 = clip_x0
        self.action_low, self.action_high = float(action_low), float(action_high)
        self.act_sampler = act_sampler
        self.act_steps = None if act_steps is None else self._check_steps(act_steps)
        self._respaced_cache: dict[tuple[int, torch.device], DiffusionSchedule] = {}

    @property
    def T(self) -> int:
        return len(self.schedule)

    # ---- helpers -------------------------------------------------------------------------
    def _check_steps(self, steps: int) -> int:
        if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= self.T:
            raise ValueError(f"steps must be an int in 1..{self.T} (T), got {steps!r}")
        return steps

    def _check_grad_steps(self, grad_steps: int | None) -> int | None:
        if grad_steps is None:
            return None
        if isinstance(grad_steps, bool) or not isinstance(grad_steps, int) or grad_steps < 1:
            raise ValueError(f"grad_steps must be None or an int >= 1, got {grad_steps!r}")
        return grad_steps

    def _respaced(self, n: int) -> DiffusionSchedule:
        """The schedule over n steps (cached per device; the full schedule when n == T)."""
        if n == self.T:
            return self.schedule
        key = (n, self.schedule.betas.device)
        if key not in self._respaced_cache:
            self._respaced_cache[key] = self.schedule.respaced(n)
        return self._respaced_cache[key]

    def _clip(self, x: Tensor) -> Tensor:
        return x.clamp(self.action_low, self.action_high)

    def _x_T(self, obs: Tensor, x_T: Tensor | None, generator: torch.Generator | None) -> Tensor:
        shape = (*obs.shape[:-1], self.act_dim)
        if x_T is not None:
            if x_T.shape != shape:
                raise ValueError(f"x_T must have shape {tuple(shape)}, got {tuple(x_T.shape)}")
            return x_T.to(obs.dtype)
        return torch.randn(shape, generator=generator, device=obs.device, dtype=obs.dtype)

    def _predict_x0(self, x: Tensor, i: int, sched, obs: Tensor) -> Tensor:
        """x̂0 from the predicted noise at reverse step ``i`` (Step 2), clipped to the action box."""
        eps = self._eps(x, sched.labels[i], obs)
        x0 = x * sched.sqrt_recip_alpha_bars[i] - eps * sched.sqrt_recipm1_alpha_bars[i]
        return self._clip(x0) if self.clip_x0 else x0

    def _eps(self, x: Tensor, label: int, obs: Tensor) -> Tensor:
        t = torch.full(x.shape[:-1], label, dtype=torch.long, device=x.device)
        return self.eps_net(x, t, obs)

    def denoise(self, x_t: Tensor, t: Tensor, obs: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """One model evaluation at timestep ``t`` (full schedule): ``(ε_θ, x̂0, μ̃)``.

        x̂0 is clipped to the action bounds when ``clip_x0``.
        """
        eps = self.eps_net(x_t, t, obs)
        x0 = self.schedule.predict_x0(x_t, t, eps)
        if self.clip_x0:
            x0 = self._clip(x0)
        return eps, x0, self.schedule.posterior_mean(x0, x_t, t)

    def _chain(
        self, x: Tensor, n: int, step: Callable[[Tensor, int], Tensor], grad_steps: int | None
    ) -> Tensor:
        """Run ``step(x, i)`` for i = n−1..0; only the last ``grad_steps`` steps keep gradient."""
        grad = torch.is_grad_enabled()
        for i in reversed(range(n)):
            with torch.set_grad_enabled(grad and (grad_steps is None or i < grad_steps)):
                x = step(x, i)
        return self._clip(x)

    # ---- samplers ------------------------------------------------------------------------
    def sample(
        self,
        obs: Tensor,
        generator: torch.Generator | None = None,
        steps: int | None = None,
        deterministic: bool = False,
        grad_steps: int | None = None,
        x_T: Tensor | None = None,
    ) -> Tensor:
        """Ancestral DDPM sampling (Step 2): x_T ~ N(0, I), then for t = T..1
        x̂0 = clip((x_t − √(1−ᾱ_t) ε_θ)/√ᾱ_t), x_{t−1} = μ̃_t(x̂0, x_t) + σ_t z (no noise at t = 1).

        Args:
            obs: ``[..., O]`` (``[..., N, O]`` for the multi-agent ε-net).
            generator: source of x_T and of the per-step noise z (drawn in that order).
            steps: run a respaced chain of this many steps (None = all T).
            deterministic: start from x_T = 0 and add no noise.
            grad_steps: only the last ``k`` reverse steps carry gradient (None = full chain).
            x_T: explicit starting latent ``[..., A]`` (overrides the draw).

        Returns:
            actions ``[..., A]`` clamped to the bounds.
        """
        grad_steps = self._check_grad_steps(grad_steps)
        sched = self._respaced(self.T if steps is None else self._check_steps(steps))
        if deterministic and x_T is None:
            x_T = obs.new_zeros((*obs.shape[:-1], self.act_dim))
        x = self._x_T(obs, x_T, generator)

        def step(x: Tensor, i: int) -> Tensor:
            x0 = self._predict_x0(x, i, sched, obs)
            mean = sched.posterior_mean_coef1[i] * x0 + sched.posterior_mean_coef2[i] * x
            if i == 0 or deterministic:
                return mean
            z = torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
            return mean + (0.5 * sched.posterior_log_variance_clipped[i]).exp() * z

        return self._chain(x, len(sched), step, grad_steps)

    def ddim_sample(
        self,
        obs: Tensor,
        n_steps: int | None = None,
        generator: torch.Generator | None = None,
        x_T: Tensor | None = None,
        grad_steps: int | None = None,
    ) -> Tensor:
        """Deterministic DDIM (η = 0) over ``n_steps`` evenly spaced timesteps (None = T).

        x̂0 = clip(...), ε̂ = (x_t − √ᾱ_t x̂0)/√(1−ᾱ_t), x_s = √ᾱ_s x̂0 + √(1−ᾱ_s) ε̂. The only
        randomness is x_T (from ``generator`` unless given), so equal inputs give equal actions.
        """
        grad_steps = self._check_grad_steps(grad_steps)
        n = self.T if n_steps is None else self._check_steps(n_steps)
        sched = self._respaced(n)
        x = self._x_T(obs, x_T, generator)

        def step(x: Tensor, i: int) -> Tensor:
            x0 = self._predict_x0(x, i, sched, obs)
            eps = (x - sched.sqrt_alpha_bars[i] * x0) / sched.sqrt_one_minus_alpha_bars[i]
            ab_s = sched.alpha_bars_prev[i]
            return ab_s.sqrt() * x0 + (1.0 - ab_s).sqrt() * eps

        return self._chain(x, n, step, grad_steps)

    def forward(self, obs: Tensor) -> Tensor:
        """Action selection (what :class:`DiffusionActor` calls)."""
        if interaction_type() == InteractionType.DETERMINISTIC:
            return self.ddim_sample(obs, self.act_steps, x_T=obs.new_zeros((*obs.shape[:-1], self.act_dim)))
        if self.act_sampler == "ddim":
            return self.ddim_sample(obs, self.act_steps)
        return self.sample(obs, steps=self.act_steps)

    # ---- training (Step 3, eq24/eq25) ----------------------------------------------------
    def loss_bc(
        self,
        obs: Tensor,
        action: Tensor,
        t: Tensor | None = None,
        noise: Tensor | None = None,
        generator: torch.Generator | None = None,
        reduction: str = "mean",
    ) -> Tensor:
        """ε-MSE of eq25/eq24: ‖ε − ε_θ(√ᾱ_t a + √(1−ᾱ_t) ε, t, s)‖², t ~ U{1..T}, ε ~ N(0, I).

        One t per action vector (per sample and agent). ``t`` (long, shape ``action[..., 0]``) and
        ``noise`` (shape of ``action``) may be given; otherwise t then ε are drawn from
        ``generator``. ``reduction="mean"`` averages over all elements (Diffusion-QL),
        ``"none"`` returns the per-action-vector mean ``[...]``.
        """
        if reduction not in ("mean", "none"):
            raise ValueError(f"reduction must be 'mean' or 'none', got {reduction!r}")
        if len(self.schedule) != self.schedule.T:
            raise ValueError("loss_bc needs a full (not respaced) schedule")
        shape = action.shape[:-1]
        if t is None:
            t = torch.randint(1, self.T + 1, shape, generator=generator, device=action.device)
        elif t.shape != shape or int(t.min()) < 1 or int(t.max()) > self.T:
            raise ValueError(f"t must have shape {tuple(shape)} and values in 1..{self.T}")
        if noise is None:
            noise = torch.randn(action.shape, generator=generator, device=action.device, dtype=action.dtype)
        x_t = self.schedule.q_sample(action, t, noise)  # Step 1
        err = (self.eps_net(x_t, t, obs) - noise).pow(2)
        return err.mean() if reduction == "mean" else err.mean(-1)

    # ---- TorchRL DiffusionBCLoss compatibility ------------------------------------------
    @property
    def num_steps(self) -> int:
        return self.T

    def add_noise(self, clean_action: Tensor, t: Tensor) -> tuple[Tensor, Tensor]:
        """TorchRL ``_DDPMModule.add_noise`` contract: ``t`` is a 0-based index in [0, T)."""
        noise = torch.randn_like(clean_action)
        return self.schedule.q_sample(clean_action, t + 1, noise), noise

    @property
    def score_network(self) -> Callable[[Tensor], Tensor]:
        """TorchRL contract: a callable on ``cat([x_t, obs, t_index], -1)``."""

        def score(inp: Tensor) -> Tensor:
            a = self.act_dim
            t = inp[..., -1].round().long() + 1
            return self.eps_net(inp[..., :a], t, inp[..., a:-1])

        return score


class DiffusionActor(SafeModule):
    """TensorDict wrapper of a :class:`DiffusionPolicy` (same base class as TorchRL's
    :class:`~torchrl.modules.DiffusionActor`): reads ``("agents", "observation")``, writes
    ``("agents", "action")``. ``actor.module`` is the policy; it also works with
    :class:`torchrl.objectives.DiffusionBCLoss`.

    >>> from tensordict import TensorDict
    >>> actor = make_diffusion_actor(n_agents=2, obs_dim=4, T=3, hidden=8)
    >>> td = TensorDict({("agents", "observation"): torch.zeros(5, 2, 4)}, batch_size=[5])
    >>> actor(td)["agents", "action"].shape
    torch.Size([5, 2, 3])
    """

    def __init__(
        self,
        policy: DiffusionPolicy,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        spec: TensorSpec | None = None,
        **kwargs,
    ) -> None:
        super().__init__(
            policy,
            in_keys=list(in_keys) if in_keys is not None else [("agents", "observation")],
            out_keys=list(out_keys) if out_keys is not None else [("agents", "action")],
            spec=spec,
            **kwargs,
        )

    @property
    def policy(self) -> DiffusionPolicy:
        return self.module


def make_diffusion_policy(
    n_agents: int,
    obs_dim: int,
    act_dim: int = 3,
    T: int = 5,
    schedule: str = "vp",
    hidden: int = 256,
    depth: int = 3,
    t_dim: int = 16,
    share_params: bool = False,
    device: torch.device | str | None = None,
    **policy_kwargs,
) -> DiffusionPolicy:
    """Per-agent (default) or shared :class:`EpsNetwork` inside a :class:`DiffusionPolicy`."""
    net = EpsNetwork(
        n_agents,
        obs_dim,
        act_dim,
        hidden=hidden,
        depth=depth,
        t_dim=t_dim,
        share_params=share_params,
        device=device,
    )
    policy = DiffusionPolicy(net, schedule=schedule, T=T, act_dim=act_dim, **policy_kwargs)
    return policy if device is None else policy.to(device)


def make_diffusion_actor(
    n_agents: int, obs_dim: int, act_dim: int = 3, spec: TensorSpec | None = None, **kwargs
) -> DiffusionActor:
    """:func:`make_diffusion_policy` wrapped in a :class:`DiffusionActor`."""
    return DiffusionActor(make_diffusion_policy(n_agents, obs_dim, act_dim, **kwargs), spec=spec)


# --------------------------------------------------------------------------------------------
# EMA
# --------------------------------------------------------------------------------------------
def _paired(target: nn.Module, source: nn.Module, what: str):
    tgt = dict(getattr(target, f"named_{what}")())
    src = dict(getattr(source, f"named_{what}")())
    if tgt.keys() != src.keys():
        raise ValueError(f"target and source {what} differ: {sorted(tgt.keys() ^ src.keys())}")
    return [(tgt[k], src[k]) for k in tgt]


@torch.no_grad()
def ema_update(target: nn.Module, source: nn.Module, decay: float) -> None:
    """θ_ema ← decay·θ_ema + (1 − decay)·θ, in place; buffers are copied."""
    if not (isinstance(decay, (int, float)) and 0.0 <= decay <= 1.0):
        raise ValueError(f"decay must be a float in [0, 1], got {decay!r}")
    for t, s in _paired(target, source, "parameters"):
        t.lerp_(s, 1.0 - decay)
    for t, s in _paired(target, source, "buffers"):
        t.copy_(s)


def sync(target: nn.Module, source: nn.Module) -> None:
    """Hard copy θ_ema ← θ (use it before EMA starts, so the copy is never stale)."""
    ema_update(target, source, 0.0)


def ema_copy(module: nn.Module) -> nn.Module:
    """A frozen deep copy (``requires_grad=False``) to serve as the EMA model."""
    return copy.deepcopy(module).requires_grad_(False)
