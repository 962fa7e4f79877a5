"""DSBM (Wang et al., arXiv 2404.13654) as we read its abstract: MADDPG with three switchable parts.

Only the abstract is public; ``docs/dsbm.md`` says which words are the source's and which are ours.

1. **Dynamic-switching attention** (``algo.attention``): the decentralised actors are
   :class:`~sdamarl.algorithms.switching_attention.SwitchingAttentionActor`, features
   f = g·attention + (1 − g)·plain with g ``learned`` (σ of one input-dependent layer),
   ``scheduled`` (:func:`~sdamarl.algorithms.switching_attention.ramp` over frames, set in
   :meth:`DSBM.after_batch`),
   ``attention`` (1) or ``plain`` (0: a plain MLP actor).
2. **Dynamic-switching resampling** (``algo.resampling``): :class:`ResamplingSwitch` moves the replay
   source between uniform and prioritised draws when the mean training reward per batch stalls.
3. **Early-phase reward reshaping** (``algo.shaping``): :class:`EarlyPhaseShaping`, the potential-based
   term F = γ(1 − d′)Φ(o′) − Φ(o) (Ng et al. 1999), Φ(o) = −‖believed target offset‖, weighted by
   w(f) = w0·max(0, 1 − f / ``shaping.frames``).

Everything else is :class:`~sdamarl.algorithms.maddpg.MADDPG`: TorchRL ``DDPGLoss`` (TD(0), delayed
target actor and critic), the centralised ego-first critic, Gaussian exploration, one update step
with a critic and an actor optimiser (``OffPolicyAlgorithm.actor_critic_step``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase

from envs import AUVTrackingEnv
from sdamarl.algorithms.base import OffPolicyAlgorithm, build_critic
from sdamarl.algorithms.maddpg import MADDPG
from sdamarl.algorithms.registry import register_algorithm
from sdamarl.algorithms.switching_attention import GATE_MODES, ObservationSlots, make_switching_actor, ramp
from sdamarl.networks import OBS_KEY
from sdamarl.replay import INDEX_KEY, WEIGHT_KEY, SourceTaggedReplayBuffer

__all__ = [
    "DSBM",
    "DSBM_CHOICES",
    "SCHEMES",
    "SHAPING_MODES",
    "EarlyPhaseShaping",
    "ResamplingSwitch",
    "uniform_sample",
]

#: ``algo.resampling.start``: the replay scheme of the first batch
SCHEMES = ("uniform", "prioritised")
#: ``algo.shaping.apply``: shape the sampled batch at the current weight, or the stored transitions
SHAPING_MODES = ("sample", "store")
#: DSBM's enum keys (``DSBM.choices``; ``algo.loss_function`` is a shared key)
DSBM_CHOICES = {
    "algo.attention.gate": GATE_MODES,
    "algo.resampling.start": SCHEMES,
    "algo.shaping.apply": SHAPING_MODES,
}
REWARD_KEY = ("next", "agents", "reward")


def _check(key: str, value: Any, ok: bool, allowed: str) -> None:
    if not ok:
        raise ValueError(f"bad value for {key!r}: {value!r}; allowed: {allowed}")


# ------------------------------------------------------------------------------------ resampling
class ResamplingSwitch:
    """Switch uniform ⇄ prioritised replay when the mean training reward per batch stalls.

    Rule, once per collected batch with mean reward r: if r > best + ``min_delta`` then best ← r and
    stall ← 0; else stall ← stall + 1, and when stall reaches ``patience`` the scheme flips and
    stall ← 0 (best is kept). A NaN reward counts as no improvement.

    >>> s = ResamplingSwitch("prioritised", patience=2, min_delta=0.1)
    >>> [s.observe(r) for r in (1.0, 1.05, 1.08, 2.0)], s.prioritised, s.switches
    ([False, False, True, False], False, 1)
    """

    def __init__(self, start: str = "prioritised", patience: int = 20, min_delta: float = 0.0) -> None:
        _check("algo.resampling.start", start, start in SCHEMES, str(list(SCHEMES)))
        ok = not isinstance(patience, bool) and isinstance(patience, int) and patience >= 1
        _check("algo.resampling.patience", patience, ok, "an int >= 1")
        _check("algo.resampling.min_delta", min_delta, min_delta >= 0, "a number >= 0")
        self.patience, self.min_delta = patience, float(min_delta)
        self.prioritised = start == "prioritised"
        self.best, self.stall, self.switches = -math.inf, 0, 0

    @property
    def scheme(self) -> str:
        return SCHEMES[int(self.prioritised)]

    def observe(self, reward: float) -> bool:
        """Take one batch's mean reward; returns whether the scheme switched now."""
        if reward > self.best + self.min_delta:
            self.best, self.stall = float(reward), 0
            return False
        self.stall += 1
        if self.stall < self.patience:
            return False
        self.prioritised, self.stall, self.switches = not self.prioritised, 0, self.switches + 1
        return True

    def state_dict(self) -> dict[str, Any]:
        return {
            "prioritised": self.prioritised,
            "best": self.best,
            "stall": self.stall,
            "switches": self.switches,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.prioritised, self.best = bool(state["prioritised"]), float(state["best"])
        self.stall, self.switches = int(state["stall"]), int(state["switches"])


def uniform_sample(rb: SourceTaggedReplayBuffer, batch_size: int) -> TensorDictBase:
    """A uniform draw (with replacement) from the interaction partition, in the layout of
    ``rb.sample``: ``"index"``, ``"source"`` (0) and ``"priority_weight"`` = 1. It draws from the
    buffer's own generator (saved in its checkpoint) and leaves the priority trees alone, so the
    learner keeps updating priorities and a switch back to prioritised draws is immediate."""
    part = rb.buffer(0)
    if len(part) == 0:
        raise RuntimeError("cannot sample: the replay buffer's interaction partition is empty")
    index = torch.randint(len(part), (batch_size,), generator=rb.generator)
    td = part.storage[index.to(rb.device)]
    td.set(INDEX_KEY, index.to(td.device))
    td.set(WEIGHT_KEY, torch.ones(batch_size, device=td.device))
    return td


# ------------------------------------------------------------------------------------ shaping
class EarlyPhaseShaping:
    """Potential-based shaping of the per-agent reward that fades out after an early phase.

        Φ(o) = −‖o[target_position]‖              believed offset to the assigned target, ring radii
        F = γ (1 − terminated′) Φ(o′) − Φ(o)      Ng, Harada & Russell (1999)
        w(f) = w0 · max(0, 1 − f / frames)        f: frames collected before the batch
        r̃ = r + w(f) · F

    >>> sh = EarlyPhaseShaping(weight=2.0, frames=1000, gamma=0.95)
    >>> sh.weight_at(0), sh.weight_at(250), sh.weight_at(1000)
    (2.0, 1.5, 0.0)
    """

    def __init__(self, weight: float, frames: int, gamma: float, position: slice = slice(10, 13)) -> None:
        _check("algo.shaping.weight", weight, weight >= 0, "a number >= 0 (0: no shaping)")
        ok = not isinstance(frames, bool) and isinstance(frames, int) and frames >= 1
        _check("algo.shaping.frames", frames, ok, "an int >= 1")
        self.weight, self.frames, self.gamma, self.position = float(weight), frames, float(gamma), position

    def weight_at(self, frames: int) -> float:
        return self.weight * max(0.0, 1.0 - frames / self.frames)

    def potential(self, obs: torch.Tensor) -> torch.Tensor:
        """Φ ``[*B, N, 1]`` of observations ``[*B, N, obs_dim]``."""
        return -torch.linalg.vector_norm(obs[..., self.position], dim=-1, keepdim=True)

    def term(self, td: TensorDictBase) -> torch.Tensor:
        """F ``[*B, N, 1]`` of transitions (observation, next observation, per-agent terminated)."""
        terminated = td.get(("next", "agents", "terminated")).to(torch.float32)
        nxt = self.potential(td.get(("next", *OBS_KEY)))
        return self.gamma * (1 - terminated) * nxt - self.potential(td.get(OBS_KEY))

    def shape(self, td: TensorDictBase, weight: float) -> TensorDictBase:
        """``td`` with its per-agent reward replaced by r + w·F (a new tensor; ``td``'s old reward
        tensor, e.g. the collected batch's, is not written)."""
        if weight == 0:
            return td
        return td.set(REWARD_KEY, td.get(REWARD_KEY) + weight * self.term(td))


# ------------------------------------------------------------------------------------ the algorithm
@register_algorithm
class DSBM(OffPolicyAlgorithm):
    """MADDPG (TorchRL ``DDPGLoss``) with the switching-attention actor, the resampling switch and
    early-phase shaping (module docstring); every part from ``algo.attention``, ``algo.resampling``
    and ``algo.shaping``."""

    name = "dsbm"
    label = "DSBM"
    choices = DSBM_CHOICES
    _default_loss = MADDPG._default_loss  # DDPGLoss, per-agent keys, TD(0): the MADDPG baseline's

    def __init__(self, cfg: DictConfig, env: AUVTrackingEnv) -> None:
        super().__init__(cfg, env)
        a, net = self.algo, cfg.network
        att, rs, sh = a.attention, a.resampling, a.shaping
        self.gate_mode = att.gate
        if self.gate_mode == "scheduled":
            _check("algo.attention.ramp_frames", att.ramp_frames, att.ramp_frames > 0, "a number > 0")
        self.slots = ObservationSlots.from_env(env)
        self.actor = make_switching_actor(
            self.slots,
            env.n_agents,
            hidden=net.actor_hidden,
            depth=net.actor_depth,
            heads=att.heads,
            gate=att.gate,
            gate_init=float(att.gate_init),
            scheduled_gate=self._scheduled(0),
            share_params=net.share_actor,
            device=cfg.device,
        )
        self.critic = build_critic(cfg, env, num_q=1)
        self.loss = self.step_loss(self._default_loss)  # algo.loss swaps it (module:factory)
        self.steps = [self.actor_critic_step(self.loss)]
        self.add_exploration(self.actor)
        self.eval_policy = self.actor
        self.switch_enabled = bool(rs.switch)
        self.resampling = ResamplingSwitch(rs.start, int(rs.patience), float(rs.min_delta))
        self.shaping = EarlyPhaseShaping(
            float(sh.weight), int(sh.frames), float(a.gamma), self.slots.target_position
        )
        self.shaping_at = sh.apply
        self.frames = 0  # frames collected before the current batch (the loop's counter)
        self.shaping_weight = self.shaping.weight_at(0)

    @property
    def network(self):
        """The :class:`~sdamarl.algorithms.switching_attention.SwitchingAttentionActor` of the actors."""
        return self.actor.module

    def _scheduled(self, frames: int) -> float:
        att = self.algo.attention
        return ramp(frames, att.ramp_start, att.ramp_frames, float(att.gate_from), float(att.gate_to))

    # -------------------------------------------------------------- storage and sampling
    def draw(self, rb: SourceTaggedReplayBuffer, batch_size: int) -> TensorDictBase:
        """One replay batch under the current scheme, shaped at the current weight (``apply=sample``)."""
        td = rb.sample(batch_size) if self.resampling.prioritised else uniform_sample(rb, batch_size)
        return self.shaping.shape(td, self.shaping_weight) if self.shaping_at == "sample" else td

    def sources(self, rb: SourceTaggedReplayBuffer | None) -> dict[str, Callable[[], TensorDictBase]]:
        bs = self.algo.batch_size
        return {"replay": lambda: self.draw(rb, bs)}

    def process_batch(self, batch: TensorDictBase, rb: SourceTaggedReplayBuffer | None) -> dict[str, float]:
        """Store the batch (shaped first when ``apply=store``), feed the switch the batch's mean raw
        reward, and report the shaping weight, the replay scheme and the mean gate on the batch."""
        self.shaping_weight = w = self.shaping.weight_at(self.frames)
        td = self.transitions(batch)
        if self.shaping_at == "store":
            td = self.shaping.shape(td, w)
        rb.extend(td, source=0)
        if self.switch_enabled:
            self.resampling.observe(batch.get(REWARD_KEY).mean().item())  # the raw reward
        with torch.no_grad():
            gate = self.network.gate(batch.get(OBS_KEY)).mean().item()
        return {
            "shaping/weight": w,
            "replay/prioritised": float(self.resampling.prioritised),
            "replay/switches": float(self.resampling.switches),
            "attention/gate": gate,
        }

    def after_batch(self, counters: Mapping[str, int]) -> dict[str, float]:
        out = super().after_batch(counters)  # the exploration noise
        self.frames = int(counters["frames"])
        if self.gate_mode == "scheduled":
            self.network.scheduled_gate = self._scheduled(self.frames)
        return out

    # -------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict[str, Any]:
        return {
            **super().state_dict(),
            "resampling": self.resampling.state_dict(),
            "frames": self.frames,
            "scheduled_gate": self.network.scheduled_gate,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        super().load_state_dict(state)
        self.resampling.load_state_dict(state["resampling"])
        self.frames = int(state["frames"])
        self.network.scheduled_gate = float(state["scheduled_gate"])
        self.shaping_weight = self.shaping.weight_at(self.frames)
