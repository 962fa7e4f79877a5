"""Run-time diagnostics of SDA-MARL (issue 18): pure, batched functions, no Python loop over rows.

- :func:`bc_q_gradient_stats` — cosine and norm ratio of the BC and Q gradients of the DDPG actor
  loss (:class:`~sdamarl.losses.BCRegularisedActorLoss`) on a set of parameters.
- :func:`q_prefers_share` — share of rows where the critic rates the BC target above π(s)
  (the loss's ``q_prefers_target`` with ``diagnostics=True``).
- :func:`ema_online_distance` — mean action distance of the EMA and the online diffusion policy
  under the same noise, and of two draws of the online policy (the sampling-noise reference).
- :func:`source_share` — share of a sampled batch drawn from one replay source.
- :func:`ema_snapshot_weight`, :func:`ema_decay_for_horizon`, :func:`ema_horizon` — the EMA
  schedule (Alg. 3 lines 18–20) as weights and time constants in updates.
- :func:`discounted_returns`, :func:`return_horizon`, :func:`critic_return_bias` — how far a
  critic's Q(s_t, π(s_t)) is from the discounted return G_t its policy earned from s_t
  (``recipes/critic_bias.py``: what the labelled source-1 rows do to the critic).

None of them changes a parameter, a ``.grad``, an optimiser or the global RNG: computing them
leaves training bit-identical (what each consumes is said in its docstring).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor

from sdamarl.diffusion import SAMPLERS, DiffusionActor, DiffusionPolicy

__all__ = [
    "bc_q_gradient_stats",
    "critic_return_bias",
    "discounted_returns",
    "ema_decay_for_horizon",
    "ema_horizon",
    "ema_online_distance",
    "ema_snapshot_weight",
    "q_prefers_share",
    "return_horizon",
    "source_share",
]


def _grads(loss: Tensor, params: Sequence[Tensor], retain_graph: bool) -> list[Tensor]:
    """∂loss/∂p for each p (zeros where ``loss`` does not depend on p, e.g. λ = 0)."""
    if not isinstance(loss, Tensor) or loss.numel() != 1:
        shape = tuple(loss.shape) if isinstance(loss, Tensor) else ""
        raise ValueError(f"a loss must be a scalar tensor, got {type(loss).__name__} {shape}")
    if not loss.requires_grad:
        return [torch.zeros_like(p) for p in params]
    g = torch.autograd.grad(loss, list(params), retain_graph=retain_graph, allow_unused=True)
    return [torch.zeros_like(p) if gi is None else gi for p, gi in zip(params, g, strict=True)]


def bc_q_gradient_stats(
    loss_q: Tensor, loss_bc: Tensor, params: Sequence[Tensor], *, retain_graph: bool = True
) -> dict[str, Tensor]:
    r"""How the BC term pulls against the Q term on the actor parameters θ.

    .. math::
        g_Q = \nabla_\theta \mathcal{L}_Q,\quad g_{BC} = \nabla_\theta \mathcal{L}_{BC},\quad
        \cos = \frac{g_Q \cdot g_{BC}}{\|g_Q\|\,\|g_{BC}\|},\quad
        \text{ratio} = \frac{\|g_{BC}\|}{\|g_Q\|}

    over the flattened concatenation of every parameter in ``params``. Pass the actor loss's
    ``loss_q`` and ``loss_bc_reg`` (λ included) of the forward the training step is about to
    back-propagate, before its own gradient: the gradients come from ``torch.autograd.grad`` on
    that graph (kept with ``retain_graph=True``, the default), so no ``.grad``, parameter,
    optimiser state or random generator is touched and the step's own gradient is bit-identical.
    Costs two backward passes. The raw gradients, before any clipping.

    Args:
        loss_q: scalar, the −Q term.
        loss_bc: scalar, the λ·BC term (may be a constant, e.g. λ = 0: g_BC = 0).
        params: the parameters (e.g. ``sdamarl.learner.params(loss, "actor_network")``).
        retain_graph: keep the graph after the second backward (False only if nothing else will
            back-propagate it).

    Returns:
        detached scalars ``grad_cos_bc_q`` (NaN if either gradient is 0), ``grad_ratio_bc_q``
        (NaN if g_Q = 0), ``grad_norm_q``, ``grad_norm_bc``.
    """
    params = list(params)
    if not params:
        raise ValueError("params is empty: give the actor parameters the gradients are taken on")
    g_q = _grads(loss_q, params, retain_graph=True)
    g_bc = _grads(loss_bc, params, retain_graph=retain_graph)
    dot = torch.stack([(a * b).sum() for a, b in zip(g_q, g_bc, strict=True)]).sum()
    n_q = torch.stack([a.pow(2).sum() for a in g_q]).sum().sqrt()
    n_bc = torch.stack([b.pow(2).sum() for b in g_bc]).sum().sqrt()
    nan = torch.full_like(n_q, math.nan)
    return {
        "grad_cos_bc_q": torch.where((n_q > 0) & (n_bc > 0), dot / (n_q * n_bc), nan).detach(),
        "grad_ratio_bc_q": torch.where(n_q > 0, n_bc / n_q, nan).detach(),
        "grad_norm_q": n_q.detach(),
        "grad_norm_bc": n_bc.detach(),
    }


@torch.no_grad()
def q_prefers_share(q_target: Tensor, q_policy: Tensor, mask: Tensor | None = None) -> Tensor:
    r"""Share of rows where the critic prefers the target action:
    :math:`\frac{1}{|M|}\sum_{r \in M} \mathbb{1}[Q(s_r, a^{tgt}_r) > Q(s_r, \pi(s_r))]`.

    Args:
        q_target, q_policy: Q values ``[*B, N]`` (one head) of the target and of π(s).
        mask: bool, broadcastable to ``[*B, N]``: the rows M that have a target (None: all).

    Returns:
        a scalar in [0, 1]; NaN when M is empty.
    """
    if q_target.shape != q_policy.shape:
        raise ValueError(f"q_target {tuple(q_target.shape)} and q_policy {tuple(q_policy.shape)} differ")
    prefers = q_target > q_policy
    if mask is None:
        return prefers.to(q_target.dtype).mean()
    rows = mask.to(torch.bool).expand_as(prefers)
    return (prefers & rows).sum().to(q_target.dtype) / rows.sum().to(q_target.dtype)


def _policy(policy: DiffusionPolicy | DiffusionActor, name: str) -> DiffusionPolicy:
    policy = policy.module if isinstance(policy, DiffusionActor) else policy
    if not isinstance(policy, DiffusionPolicy):
        raise ValueError(f"{name} must be a DiffusionPolicy or DiffusionActor, got {type(policy).__name__}")
    return policy


@torch.no_grad()
def ema_online_distance(
    ema_policy: DiffusionPolicy | DiffusionActor,
    online_policy: DiffusionPolicy | DiffusionActor,
    obs: Tensor,
    *,
    sampler: str = "ddpm",
    steps: int | None = None,
    generator: torch.Generator | None = None,
    seed: int = 0,
) -> dict[str, Tensor]:
    r"""How far the EMA diffusion policy acts from the online one, against its own sampling noise.

    .. math::
        d_{EMA} = \mathbb{E}_{b,k}\|a^{EMA}_{bk}(z) - a^{on}_{bk}(z)\|, \qquad
        d_{ref} = \mathbb{E}_{b,k}\|a^{on}_{bk}(z) - a^{on}_{bk}(z')\|

    z is one noise draw (x_T and, for DDPM, every step's noise) shared by both policies, so
    d_EMA is the networks' difference, 0 when the EMA equals the online policy; z' is an
    independent draw, so d_ref is the spread of the online policy itself. ‖·‖ over the action
    dims, mean over samples and agents of ``obs [*B, N, O]``.

    Random draws: three reverse chains (online on z, online on z', EMA on z again) from
    ``generator`` if given (it ends two chains' draws on), else from a fresh generator seeded with
    ``seed`` on ``obs.device`` (the same probe noise on every call). The global RNG is never used.

    Returns:
        ``{"ema_online_distance": d_EMA, "online_resample_distance": d_ref}``, scalars.
    """
    ema, online = _policy(ema_policy, "ema_policy"), _policy(online_policy, "online_policy")
    if sampler not in SAMPLERS:
        raise ValueError(f"unknown sampler {sampler!r}; allowed: {SAMPLERS}")
    g = generator if generator is not None else torch.Generator(device=obs.device).manual_seed(seed)

    def draw(policy: DiffusionPolicy) -> Tensor:
        if sampler == "ddim":
            return policy.ddim_sample(obs, steps, generator=g)
        return policy.sample(obs, generator=g, steps=steps)

    z = g.get_state()
    a_on = draw(online)
    a_on2 = draw(online)  # z': the generator has moved on
    end = g.get_state()
    g.set_state(z)
    a_ema = draw(ema)  # z again
    g.set_state(end)
    return {
        "ema_online_distance": torch.linalg.vector_norm(a_ema - a_on, dim=-1).mean(),
        "online_resample_distance": torch.linalg.vector_norm(a_on2 - a_on, dim=-1).mean(),
    }


def source_share(batch: TensorDictBase, source: int = 1, key: NestedKey = "source") -> Tensor:
    """Share of the rows of a sampled batch tagged ``source`` (``sdamarl.replay.SOURCE_KEY``):
    ``mean(batch[key] == source)`` over the batch (a ``[*B, 1]`` tag counts once per row)."""
    if source not in (0, 1) or isinstance(source, bool):
        raise ValueError(f"source must be 0 (interaction) or 1 (harvested), got {source!r}")
    tags = batch.get(key, None)
    if tags is None:
        raise KeyError(f"the batch has no {key!r} entry (sample it from a SourceTaggedReplayBuffer)")
    tags = tags.reshape(*batch.batch_size, -1)[..., 0]
    return (tags == source).to(torch.get_default_dtype()).mean()


def _check_decay(decay: float) -> float:
    if isinstance(decay, bool) or not isinstance(decay, int | float) or not (0.0 <= decay <= 1.0):
        raise ValueError(f"decay must be a number in [0, 1], got {decay!r}")
    return float(decay)


def _check_positive(name: str, value: float, integer: bool = False) -> float:
    kinds = int if integer else int | float
    if isinstance(value, bool) or not isinstance(value, kinds) or not (math.isfinite(value) and value > 0):
        kind = "an int >= 1" if integer else "a finite number > 0"
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    return value


def ema_snapshot_weight(decay: float, steps: int) -> float:
    r"""Weight the EMA copy still gives the snapshot it started from after ``steps`` EMA steps:
    :math:`d^k`.

    With θ_ema ← d θ_ema + (1 − d) θ (:func:`sdamarl.diffusion.ema_update`) started from the
    hard copy θ_0 at ``ema_start``, θ_ema = d^k θ_0 + Σ_{j=1..k} (1 − d) d^{k−j} θ_j. Count only
    the EMA steps (one every ``ema_interval`` updates), not the updates.
    """
    decay = _check_decay(decay)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ValueError(f"steps must be an int >= 0 (EMA steps since ema_start), got {steps!r}")
    return decay**steps


def ema_decay_for_horizon(horizon: float, interval: int = 1) -> float:
    r"""Per-step decay that gives the EMA a time constant of ``horizon`` updates when it steps
    every ``interval`` updates: :math:`d = e^{-I/H}`.

    After u updates (u/I EMA steps) an old weight has decayed to d^{u/I} = e^{−u/H}: to 1/e at
    u = H, whatever I. (1 − I/H is its first-order form; the exponential stays in (0, 1) even for
    H < I.) Example: H = 997.5, I = 5 gives d = 0.995, the default schedule.
    """
    horizon = _check_positive("horizon", horizon)
    interval = _check_positive("interval", interval, integer=True)
    return math.exp(-interval / horizon)


def ema_horizon(decay: float, interval: int = 1) -> float:
    """Inverse of :func:`ema_decay_for_horizon`: the time constant ``H = −I / ln d`` in updates
    (0 for d = 0, inf for d = 1)."""
    decay = _check_decay(decay)
    interval = _check_positive("interval", interval, integer=True)
    if decay == 0.0:
        return 0.0
    return math.inf if decay == 1.0 else -interval / math.log(decay)


def _check_gamma(gamma: float) -> float:
    if isinstance(gamma, bool) or not isinstance(gamma, int | float) or not (0.0 <= gamma < 1.0):
        raise ValueError(f"gamma must be a number in [0, 1), got {gamma!r}")
    return float(gamma)


@torch.no_grad()
def discounted_returns(reward: Tensor, gamma: float, dim: int = 1) -> Tensor:
    r"""Discounted return to the end of the rollout along ``dim`` (time):
    :math:`G_t = \sum_{k=0}^{T-1-t} \gamma^k r_{t+k}`, by :math:`G_t = r_t + \gamma G_{t+1}`
    backwards from :math:`G_{T-1} = r_{T-1}`.

    The rollout is cut at T (nothing is bootstrapped), so G_t misses at most
    :math:`\gamma^{T-t} \max|r| / (1 - \gamma)`: read only the rows :func:`return_horizon` leaves.
    Same shape as ``reward``.
    """
    gamma = _check_gamma(gamma)
    r = reward.movedim(dim, 0)
    out = torch.empty_like(r)
    acc = torch.zeros_like(r[0])
    for t in range(r.shape[0] - 1, -1, -1):  # over time, after the rollout (not an env step)
        acc = r[t] + gamma * acc
        out[t] = acc
    return out.movedim(0, dim)


def return_horizon(gamma: float, tol: float = 0.01) -> int:
    r"""Steps H after which the discount weight is at most ``tol``: the smallest H with
    :math:`\gamma^H \le` ``tol`` (γ = 0.95, tol = 0.01: H = 90). A return cut H or more steps after
    t misses at most ``tol`` × max|r| / (1 − γ)."""
    gamma = _check_gamma(gamma)
    if isinstance(tol, bool) or not isinstance(tol, int | float) or not (0.0 < tol < 1.0):
        raise ValueError(f"tol must be a number in (0, 1), got {tol!r}")
    return 0 if gamma == 0.0 else math.ceil(math.log(tol) / math.log(gamma) - 1e-9)


@torch.no_grad()
def critic_return_bias(q: Tensor, reward: Tensor, gamma: float, tol: float = 0.01) -> dict[str, float]:
    r"""How far a critic is from the returns its policy earns on one rollout per world.

    ``q`` ``[B, T, N, K]`` is Q_k(s_t, π(s_t)) of each head k along the rollout that ``reward``
    ``[B, T, N, 1]`` (each agent's reward r_{t+1}) came from. With :math:`G_t` from
    :func:`discounted_returns` and H = :func:`return_horizon` (γ, ``tol``), over the rows
    t < T − H of every world and agent:

    - ``q_mean``: mean over heads of mean Q; ``q_min_mean``: mean of min_k Q (the clipped target);
    - ``return_mean``: mean G;
    - ``bias``: mean(min_k Q − G) (> 0: the critic overestimates), ``bias_mean_head``: mean over
      heads of mean(Q_k − G), ``relative_bias``: ``bias`` / mean|G|;
    - ``corr``: Pearson correlation of min_k Q and G across rows (does it rank states right);
    - ``rows``: how many (world, step, agent) rows, ``horizon``: H.

    Raises when T ≤ H (no row has a return the cut leaves within ``tol``).
    """
    if q.dim() != 4 or reward.dim() != 4 or q.shape[:3] != reward.shape[:3] or reward.shape[-1] != 1:
        raise ValueError(
            f"q must be [B, T, N, K] and reward [B, T, N, 1] with the same B, T, N; got "
            f"{tuple(q.shape)} and {tuple(reward.shape)}"
        )
    h = return_horizon(gamma, tol)
    steps = q.shape[1]
    if steps <= h:
        raise ValueError(
            f"a rollout of {steps} steps has no row {h} steps before its end (gamma {gamma}, tol {tol})"
        )
    g = discounted_returns(reward, gamma)[:, : steps - h]
    qv = q[:, : steps - h]
    q_min = qv.min(dim=-1, keepdim=True).values
    x, y = q_min.flatten().double(), g.flatten().double()
    xc, yc = x - x.mean(), y - y.mean()
    denom = xc.norm() * yc.norm()
    corr = (xc @ yc / denom).item() if denom > 0 else math.nan
    bias = (q_min - g).mean().item()
    g_abs = g.abs().mean().item()
    return {
        "q_mean": qv.mean().item(),
        "q_min_mean": q_min.mean().item(),
        "return_mean": g.mean().item(),
        "bias": bias,
        "bias_mean_head": (qv - g).mean().item(),
        "relative_bias": bias / g_abs if g_abs > 0 else math.nan,
        "corr": corr,
        "rows": int(g.numel()),
        "horizon": h,
    }
