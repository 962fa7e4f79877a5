"""Training-loop pieces of Algorithm 3 (SDA-MARL), reusable by the baseline recipes.

The algorithms (:mod:`sdamarl.algorithms`) and the loop (:mod:`sdamarl.loop`) are built from them:

- :func:`seed_everything`, :func:`make_env`: deterministic worlds;
- :func:`base_settings`, the loss registry (:func:`register_loss`, :func:`resolve_loss`): what the
  SDA-MARL algorithm (:mod:`sdamarl.algorithms.sdamarl`) builds;
- :func:`make_exploration_policy`: the DDPG actor plus TorchRL's ``AdditiveGaussianModule``;
- :class:`ResumableCollector`: batches ``[num_envs, T]`` from ``env.step_and_maybe_reset``,
  with a ``state_dict`` that restores the worlds mid-episode (see ``docs/training.md``);
- :func:`store_transitions`: quality labels + harvest (Algorithms 1-2) into the
  :class:`~sdamarl.replay.SourceTaggedReplayBuffer`;
- :class:`UpdateSchedule`: S_min and I_update of Algorithm 3;
- :func:`evaluate`: deterministic rollouts + :func:`~sdamarl.evaluation.tracking_metrics`;
- :func:`rng_state`, :func:`set_rng_state` (checkpoints: :mod:`sdamarl.checkpoint`; loggers:
  :mod:`sdamarl.loggers`, re-exported here).
"""

from __future__ import annotations

import importlib
import math
import random
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.checkpoint import GlobalRNGState
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import LossModule

from envs import AUVTrackingEnv
from sdamarl.checkpoint import load_checkpoint, save_checkpoint
from sdamarl.diffusion import (
    DiffusionActor,
    DiffusionPolicy,
)
from sdamarl.evaluation import TRACKING_THRESHOLD, tracking_metrics
from sdamarl.labels import QualityLabeller
from sdamarl.loggers import LOGGER_BACKENDS, MultiLogger, make_logger
from sdamarl.losses import BCRegularisedActorLoss, DiffusionActorLoss, DiffusionCandidates, TwinQLoss
from sdamarl.networks import ACTION_KEY, OBS_KEY
from sdamarl.replay import SourceTaggedReplayBuffer

__all__ = [
    "ACTOR_LOSSES",
    "BASES",
    "CRITIC_LOSSES",
    "DIFFUSION_CRITIC_LOSSES",
    "DIFFUSION_LOSSES",
    "HARVEST_MODES",
    "LOGGER_BACKENDS",
    "TRANSITION_KEYS",
    "MultiLogger",
    "ResumableCollector",
    "UpdateSchedule",
    "base_settings",
    "batch_stats",
    "check_choices",
    "check_loss_names",
    "evaluate",
    "expand_done",
    "final_metrics",
    "load_checkpoint",
    "make_env",
    "make_exploration_policy",
    "make_harvest_policy",
    "make_labeller",
    "make_logger",
    "make_replay_buffer",
    "register_loss",
    "resolve_loss",
    "rng_state",
    "save_checkpoint",
    "seed_everything",
    "set_rng_state",
    "store_harvest",
    "store_transitions",
]

#: What a transition keeps in the replay buffer (labels are computed before storing).
TRANSITION_KEYS: tuple = (
    OBS_KEY,
    ACTION_KEY,
    ("next", *OBS_KEY),
    ("next", "agents", "reward"),
    ("next", "terminated"),
    ("next", "done"),
    ("next", "agents", "terminated"),  # per agent, for TorchRL's multi-agent losses (expand_done)
    ("next", "agents", "done"),
)


def expand_done(batch: TensorDictBase) -> TensorDictBase:
    """Per-agent ``("next", "agents", "done" | "terminated")`` ``[*B, N, 1]`` from the env-level
    flags, the layout TorchRL's multi-agent losses and value estimators read (as in TorchRL's
    multi-agent examples). In place; returns ``batch``."""
    n = batch.get(OBS_KEY).shape[-2]
    for key in ("done", "terminated"):
        flag = batch.get(("next", key))
        batch.set(("next", "agents", key), flag.unsqueeze(-2).expand(*flag.shape[:-1], n, 1))
    return batch


#: ``algo.base``: what the normal agents are (Algorithm 3 line 1 says MADDPG).
BASES = ("maddpg", "matd3")
#: ``algo.harvest``: who produces source 1 (Algorithm 2: the diffusion policy acting in the world).
HARVEST_MODES = ("diffusion", "behaviour")


# ------------------------------------------------------------------------------------ config checks
def check_choices(cfg: DictConfig, choices: Mapping[str, Sequence[Any]]) -> None:
    """Raise ``ValueError`` naming the key and the allowed values for every enum-like option.

    ``choices`` maps dotted keys to allowed values; a list-valued option (e.g. a list of logger
    backends) is checked element by element.
    """
    for key, allowed in choices.items():
        value = OmegaConf.select(cfg, key)
        values = list(value) if isinstance(value, Sequence) and not isinstance(value, str) else [value]
        for v in values:
            if v not in allowed:
                raise ValueError(f"bad value for {key!r}: {v!r}; allowed: {list(allowed)}")


# ------------------------------------------------------------------------------------ seeding / RNG
def seed_everything(seed: int) -> None:
    """Seed python ``random``, NumPy's global RNG and torch's global RNG."""
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - TorchRL samplers draw from the global RNG
    torch.manual_seed(seed)


def rng_state() -> dict[str, Any]:
    """Global RNG states: python, NumPy, torch CPU and every initialised CUDA device
    (``torchrl.checkpoint.GlobalRNGState``)."""
    return GlobalRNGState().state_dict()


def set_rng_state(state: Mapping[str, Any]) -> None:
    GlobalRNGState().load_state_dict(state)


def make_env(env_cfg: Mapping[str, Any], num_envs: int, seed: int, device: str = "cpu") -> AUVTrackingEnv:
    """``AUVTrackingEnv`` from the ``env`` config section (``scenario`` + any world keyword)."""
    if isinstance(env_cfg, DictConfig):
        kwargs = OmegaConf.to_container(env_cfg, resolve=True)
    else:
        kwargs = dict(env_cfg)
    scenario = kwargs.pop("scenario", None)
    return AUVTrackingEnv(scenario=scenario, num_envs=num_envs, device=device, seed=seed, **kwargs)


# ------------------------------------------------------------------------------------ behaviour policy
def make_exploration_policy(
    actor: TensorDictModule,
    env: AUVTrackingEnv,
    sigma_init: float = 0.5,
    sigma_end: float = 0.05,
    annealing_num_steps: int = 100,
) -> TensorDictSequential:
    """DDPG actor + ``AdditiveGaussianModule`` (σ annealed linearly over ``annealing_num_steps``
    calls of ``policy[-1].step()``); the spec projection clips the action to [-1, 1]."""
    noise = AdditiveGaussianModule(
        spec=env.full_action_spec,
        sigma_init=float(sigma_init),
        sigma_end=float(sigma_end),
        annealing_num_steps=max(1, int(annealing_num_steps)),
        action_key=ACTION_KEY,
        device=env.device,
    )
    return TensorDictSequential(actor, noise)


def make_harvest_policy(
    policy: DiffusionPolicy,
    env: AUVTrackingEnv,
    sigma: float = 0.1,
    sampler: str = "ddpm",
    steps: int | None = None,
) -> TensorDictSequential:
    """Algorithm 2 line 6: ``a = π_θ(s) + N(0, σ)`` with the (EMA) diffusion policy ``policy``.

    The policy samples with ``sampler`` over ``steps`` reverse steps (None = all T; set on the
    policy as its acting sampler); the Gaussian noise is constant (TorchRL's
    ``AdditiveGaussianModule`` with ``sigma_init = sigma_end``) and the action is clipped to [-1, 1].
    """
    policy.act_sampler = sampler
    policy.act_steps = None if steps is None else policy._check_steps(int(steps))
    noise = AdditiveGaussianModule(
        spec=env.full_action_spec,
        sigma_init=float(sigma),
        sigma_end=float(sigma),
        annealing_num_steps=1,
        action_key=ACTION_KEY,
        device=env.device,
    )
    return TensorDictSequential(DiffusionActor(policy), noise)


# ------------------------------------------------------------------------------------ collector
class ResumableCollector:
    """Synchronous collector over a batched env, resumable mid-episode.

    Yields ``[num_envs, frames_per_batch // num_envs]`` TensorDicts (the layout of TorchRL's
    ``Collector`` with a batched env) built from ``env.step_and_maybe_reset``, under
    ``ExplorationType.RANDOM``. ``state_dict()`` holds the worlds' physical state, the env's
    generator, the carried observation TensorDict and the running episode returns, so a restored
    collector continues exactly where the saved one stopped (TorchRL's ``Collector.state_dict``
    does not hold the runtime env state: it restarts episodes).

    Each yielded batch also carries ``"episode_reward"`` ``[num_envs, T]``: the per-agent mean
    return of the episode that ended at that step, NaN where no episode ended.
    """

    def __init__(
        self,
        env: AUVTrackingEnv,
        policy: Callable[[TensorDictBase], TensorDictBase],
        frames_per_batch: int,
        total_frames: int,
    ) -> None:
        if frames_per_batch % env.num_envs:
            raise ValueError(
                f"frames_per_batch={frames_per_batch} must be a multiple of num_envs={env.num_envs}"
            )
        self.env, self.policy = env, policy
        self.frames_per_batch, self.total_frames = int(frames_per_batch), int(total_frames)
        self.steps_per_batch = self.frames_per_batch // env.num_envs
        self.frames = 0
        self._td: TensorDictBase | None = None
        self._returns = torch.zeros(env.num_envs, device=env.device)

    def __iter__(self) -> Iterator[TensorDictBase]:
        while self.frames < self.total_frames:
            yield self.next()

    @torch.no_grad()
    def next(self) -> TensorDictBase:
        env = self.env
        if self._td is None:
            self._td = env.reset()
        steps = []
        with set_exploration_type(ExplorationType.RANDOM):
            for _ in range(self.steps_per_batch):
                td = self.policy(self._td)
                td, self._td = env.step_and_maybe_reset(td)
                self._returns += td.get(("next", "agents", "reward")).mean((-2, -1))
                done = td.get(("next", "done")).reshape(-1)
                ep = torch.where(done, self._returns, torch.full_like(self._returns, math.nan))
                td.set("episode_reward", ep)
                self._returns = torch.where(done, 0.0, self._returns)
                steps.append(td)
        self.frames += self.frames_per_batch
        return torch.stack(steps, dim=1)

    def state_dict(self) -> dict[str, Any]:
        env = self.env
        return {
            "frames": self.frames,
            "world": env.get_world_state(),
            "carrier": None if self._td is None else self._td.clone(),
            "returns": self._returns.clone(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        env = self.env
        self.frames = int(state["frames"])
        env.set_world_state(state["world"])
        self._td = None if state["carrier"] is None else state["carrier"].clone()
        self._returns = state["returns"].clone()

    def update_policy_weights_(self) -> None:  # same call as TorchRL collectors (weights are shared)
        pass

    def shutdown(self) -> None:
        self.env.close(raise_if_closed=False)


# ------------------------------------------------------------------------------------ replay
def store_transitions(
    batch: TensorDictBase,
    rb: SourceTaggedReplayBuffer,
    labeller: QualityLabeller | None,
    supervised: bool = True,
) -> dict[str, float]:
    """Algorithm 3 lines 8-12 with Algorithm 2: flatten ``batch`` to transitions, label them,
    store all as source 0 and the harvested ones (also) as source 1.

    With ``supervised=False`` (or no labeller) nothing is labelled or harvested and nothing is
    returned; otherwise the share of harvested steps and of valid agent-steps.
    """
    flat = expand_done(batch).reshape(-1)
    stats: dict[str, float] = {}
    harvest = None
    if supervised and labeller is not None:
        labels, harvest = labeller(flat)
        stats = {"harvest_share": harvest.float().mean().item(), "label_share": labels.float().mean().item()}
    data = flat.select(*TRANSITION_KEYS)
    rb.extend(data, source=0)
    if harvest is not None and harvest.any():
        rb.extend(data[harvest], source=1)
    return stats


def store_harvest(
    batch: TensorDictBase,
    rb: SourceTaggedReplayBuffer,
    labeller: QualityLabeller | None,
) -> dict[str, float]:
    """Algorithm 2 on a rollout of the diffusion policy: label every step (Algorithm 1) and store
    the harvested ones as source 1; the rest is dropped. Without a labeller (``supervised=false``)
    nothing is judged and every step goes to source 0. Returns the harvested share."""
    flat = expand_done(batch).reshape(-1)
    data = flat.select(*TRANSITION_KEYS)
    if labeller is None:
        rb.extend(data, source=0)
        return {"harvest/harvest_share": 0.0, "harvest/label_share": 0.0}
    labels, harvest = labeller(flat)
    if harvest.any():
        rb.extend(data[harvest], source=1)
    return {
        "harvest/harvest_share": harvest.float().mean().item(),
        "harvest/label_share": labels.float().mean().item(),
    }


@dataclass
class UpdateSchedule:
    """Algorithm 3: no update until the buffer holds ``min_buffer`` (S_min) transitions, then
    ``updates_per_step`` gradient updates every ``update_interval`` (I_update) frames."""

    min_buffer: int
    update_interval: int
    updates_per_step: int
    last_update_frame: int = 0

    def due(self, frames: int, buffer_size: int) -> int:
        """Number of gradient updates to run now (0 if none), given the frame counter."""
        if buffer_size < self.min_buffer:
            self.last_update_frame = frames
            return 0
        rounds = (frames - self.last_update_frame) // self.update_interval
        self.last_update_frame += rounds * self.update_interval
        return rounds * self.updates_per_step

    def state_dict(self) -> dict[str, int]:
        return {"last_update_frame": self.last_update_frame}

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        self.last_update_frame = int(state["last_update_frame"])


# ------------------------------------------------------------------------------------ losses registry
#: Loss factories by config name. Each takes ``(algorithm, algo_cfg)`` and returns a LossModule;
#: ``algorithm`` is the built :class:`~sdamarl.algorithms.SDAMARL` (its ``actor``, ``critic``,
#: ``policy``, ``ema_policy``, ``d_critic``, ``bc_weight``, ``base``).
ACTOR_LOSSES: dict[str, Callable[..., LossModule]] = {}
CRITIC_LOSSES: dict[str, Callable[..., LossModule]] = {}
DIFFUSION_LOSSES: dict[str, Callable[..., LossModule]] = {}
DIFFUSION_CRITIC_LOSSES: dict[str, Callable[..., LossModule]] = {}
#: Losses of a baseline's single update step (``algo.loss``), e.g. a variant of TorchRL's DDPGLoss.
STEP_LOSSES: dict[str, Callable[..., LossModule]] = {}
_REGISTRIES = {
    "step": STEP_LOSSES,
    "actor": ACTOR_LOSSES,
    "critic": CRITIC_LOSSES,
    "diffusion": DIFFUSION_LOSSES,
    "diffusion_critic": DIFFUSION_CRITIC_LOSSES,
}


def register_loss(kind: str, name: str, factory: Callable[..., LossModule] | None = None):
    """Register a loss factory ``(algorithm, algo_cfg) -> LossModule`` under ``algo.<kind>_loss=name``.

    ``kind`` is ``"actor"``, ``"critic"``, ``"diffusion"`` or ``"diffusion_critic"`` (SDA-MARL's
    steps), or ``"step"`` (the one update step of a baseline, ``algo.loss``). Usable as a
    decorator: ``@register_loss("actor", "td3_bc")``.
    """
    if kind not in _REGISTRIES:
        raise ValueError(f"unknown loss kind {kind!r}; allowed: {list(_REGISTRIES)}")

    def deco(fn):
        _REGISTRIES[kind][name] = fn
        return fn

    return deco if factory is None else deco(factory)


def make_replay_buffer(
    replay: DictConfig, batch_size: int, seed: int, device="cpu"
) -> SourceTaggedReplayBuffer:
    """The source-tagged buffer of Algorithm 3 line 2 from the ``replay`` config section."""
    return SourceTaggedReplayBuffer(
        capacity=replay.capacity,
        source1_capacity=replay.source1_capacity,
        alpha=replay.alpha,
        beta=replay.beta,
        batch_size=batch_size,
        seed=seed,
        device=device,
    )


def make_labeller(labels: DictConfig, decision_period: float = 8.0) -> QualityLabeller:
    """Algorithm 1 / 2 settings from the ``labels`` config section (angle in degrees);
    ``decision_period`` (s, the world's) converts the held current into its drift over a step."""
    return QualityLabeller(
        labels.eps_min,
        math.radians(labels.theta_threshold_deg),
        labels.min_ratio,
        drift_correction=bool(labels.get("drift_correction", True)),
        decision_period=float(decision_period),
    )


@register_loss("actor", "bc_regularised")
def _bc_actor_loss(algorithm: Any, a: DictConfig) -> LossModule:
    return BCRegularisedActorLoss(
        algorithm.actor,
        algorithm.critic,
        algorithm.ema_policy,
        bc_coef=algorithm.bc_weight,
        q_head=a.q_head,
        diffusion_sampler=a.bc_sampler,
        diffusion_steps=a.bc_steps,
    )


@register_loss("critic", "twin_q")
def _twin_q_critic_loss(algorithm: Any, a: DictConfig) -> LossModule:
    base = algorithm.base
    return TwinQLoss(
        algorithm.critic,
        actor_network=algorithm.actor,
        gamma=a.gamma,
        policy_noise=base["target_policy_noise"],
        noise_clip=base["target_noise_clip"],
        loss_function=a.loss_function,
    )


@register_loss("diffusion", "diffusion_ql")
def _diffusion_ql_loss(algorithm: Any, a: DictConfig) -> LossModule:
    return DiffusionActorLoss(algorithm.policy, algorithm.d_critic, eta=a.eta, grad_steps=a.grad_steps)


@register_loss("diffusion_critic", "twin_q_max")
def _twin_q_max_loss(algorithm: Any, a: DictConfig) -> LossModule:
    cand = DiffusionCandidates(
        algorithm.ema_policy,
        num_candidates=a.num_candidates,
        sampler=a.candidate_sampler,
        steps=a.candidate_steps,
    )
    return TwinQLoss(algorithm.d_critic, cand, gamma=a.gamma, loss_function=a.loss_function)


def _torchrl_keys(loss: LossModule, a: DictConfig) -> LossModule:
    """Point a TorchRL multi-agent loss at this world's keys and give it a TD(0) estimator."""
    from torchrl.objectives import ValueEstimators

    from sdamarl.networks import Q_KEY

    keys = {
        "state_action_value": Q_KEY,
        "reward": ("agents", "reward"),
        "done": ("agents", "done"),
        "terminated": ("agents", "terminated"),
    }
    if "action" in loss._AcceptedKeys.__dataclass_fields__:
        keys["action"] = ACTION_KEY
    loss.set_keys(**keys)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=a.gamma)
    return loss


@register_loss("critic", "td3")
def _td3_critic_loss(algorithm: Any, a: DictConfig) -> LossModule:
    """TorchRL's ``TD3Loss`` as the normal agents' critic step (its ``loss_qvalue``): twin copies
    of the critic, target smoothing N(0, σ²) with σ = ``algo.target_policy_noise`` (0.2 if unset)."""
    from torchrl.objectives import TD3Loss

    noise = a.target_policy_noise if a.get("target_policy_noise") is not None else 0.2
    clip = a.target_noise_clip if a.get("target_noise_clip") is not None else 0.5
    loss = TD3Loss(
        algorithm.actor,
        algorithm.critic,
        bounds=(-1.0, 1.0),
        num_qvalue_nets=2,
        policy_noise=float(noise),
        noise_clip=float(clip),
        loss_function=a.loss_function,
    )
    return _torchrl_keys(loss, a)


@register_loss("actor", "ddpg")
def _ddpg_actor_loss(algorithm: Any, a: DictConfig) -> LossModule:
    """TorchRL's ``DDPGLoss`` as the normal agents' actor step (its ``loss_actor``: −Q₁, no BC term),
    on the critic as the critic step trains it (``sdamarl.networks.critic_view``)."""
    from torchrl.objectives import DDPGLoss

    from sdamarl.networks import critic_view

    crit = algorithm.critic_loss
    net = "qvalue_network" if getattr(crit, "qvalue_network_params", None) is not None else "value_network"
    loss = DDPGLoss(algorithm.actor, critic_view(crit, net), delay_actor=False, delay_value=False)
    return _torchrl_keys(loss, a)


LOSS_KEYS = {
    "step": "loss",
    "actor": "actor_loss",
    "critic": "critic_loss",
    "diffusion": "diffusion_loss",
    "diffusion_critic": "diffusion_critic_loss",
}


def resolve_loss(kind: str, name: str) -> Callable[..., LossModule]:
    """The factory registered as ``name`` for ``kind``, or ``"package.module:function"``."""
    if name in _REGISTRIES[kind]:
        return _REGISTRIES[kind][name]
    key, allowed = f"algo.{LOSS_KEYS[kind]}", [*_REGISTRIES[kind], "<package.module>:<factory>"]
    if isinstance(name, str) and ":" in name:
        module, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as err:
            msg = f"bad value for {key!r}: cannot import {name!r} ({err}); allowed: {allowed}"
            raise ValueError(msg) from None
    raise ValueError(f"bad value for {key!r}: {name!r}; allowed: {allowed}")


def check_loss_names(algo: DictConfig) -> None:
    """Raise ``ValueError`` for a loss name that is neither registered nor importable."""
    kinds = ["actor", "critic"] + (["diffusion", "diffusion_critic"] if algo.diffusion else [])
    for kind in kinds:
        resolve_loss(kind, algo[LOSS_KEYS[kind]])


def _total(out: TensorDictBase) -> torch.Tensor:
    return sum(v for k, v in out.items() if k.startswith("loss_"))


def base_settings(algo: DictConfig) -> dict[str, Any]:
    """What ``algo.base`` makes of the normal agents; explicit ``algo.*`` values override.

    - ``maddpg`` (Algorithm 3 line 1): one centralised critic per agent, no target smoothing,
      the actor updated with every critic update;
    - ``matd3``: twin critics (clipped double-Q), target policy smoothing N(0, 0.2²) clipped at
      ±0.5, the actor (and its target) updated every 2nd critic update (Fujimoto et al. 2018).
    """
    if algo.base not in BASES:
        raise ValueError(f"bad value for 'algo.base': {algo.base!r}; allowed: {list(BASES)}")
    matd3 = algo.base == "matd3"
    out = {
        "num_q": 2 if matd3 else 1,
        "policy_delay": 2 if matd3 else 1,
        "target_policy_noise": 0.2 if matd3 else 0.0,
        "target_noise_clip": 0.5,
    }
    for key in ("policy_delay", "target_policy_noise", "target_noise_clip"):
        if algo.get(key) is not None:
            out[key] = algo[key]
    if (
        isinstance(out["policy_delay"], bool)
        or not isinstance(out["policy_delay"], int)
        or (out["policy_delay"] < 1)
    ):
        raise ValueError(f"bad value for 'algo.policy_delay': {out['policy_delay']!r}; allowed: an int >= 1")
    return out


# ------------------------------------------------------------------------------------ evaluation
@torch.no_grad()
def evaluate(
    policy: Callable[[TensorDictBase], TensorDictBase],
    env: AUVTrackingEnv,
    seed: int,
    max_steps: int | None = None,
    threshold: float = TRACKING_THRESHOLD,
) -> dict[str, float]:
    """One full episode in every world of ``env`` (reseeded with ``seed``, so every call faces the
    same worlds) with ``policy`` in deterministic mode; returns :func:`tracking_metrics`."""
    env.set_seed(seed)
    steps = max_steps or env.cfg.max_steps
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(steps, policy, break_when_any_done=False)
    return tracking_metrics(rollout, threshold)


#: the x-axes of a curve entry (not metrics): frames and training wall time at the evaluation
CURVE_AXES = ("frames", "wall_s")


def final_metrics(curve: Sequence[Mapping[str, float]], last_k: int = 3) -> dict[str, Any]:
    """What ``metrics.json`` holds: the last evaluation's metrics (flat, the keys of
    :func:`tracking_metrics`) and ``mean_last_<k>``, their mean over the last ``k`` evaluations
    (one evaluation of 128 worlds swings by up to 20 points from the next)."""
    if not curve:
        raise ValueError("no evaluation in the curve: nothing to report")
    tail = list(curve[-last_k:])
    keys = [k for k in tail[-1] if k not in CURVE_AXES]
    mean = {k: sum(float(e[k]) for e in tail) / len(tail) for k in keys}
    return {
        **{k: tail[-1][k] for k in keys},
        f"mean_last_{last_k}": {**mean, "evaluations": len(tail), "from_frames": tail[0]["frames"]},
    }


def batch_stats(batch: TensorDictBase, threshold: float = TRACKING_THRESHOLD) -> dict[str, float]:
    """Training-side numbers of one collected batch: mean finished-episode return, the share of
    agent-steps within the tracking threshold and the mean reward per agent-step."""
    ep = batch.get("episode_reward")
    ep = ep[~torch.isnan(ep)]
    norm_d = batch.get(("next", "agents", "info", "normalized_distance"))
    return {
        "train/episode_reward": ep.mean().item() if ep.numel() else math.nan,
        "train/tracking_accuracy": (norm_d < threshold).float().mean().item(),
        "train/reward": batch.get(("next", "agents", "reward")).mean().item(),
    }
