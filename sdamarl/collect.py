"""Collection: the worlds, the behaviour policy and the collectors that step them.

- :func:`make_env`: an :class:`~envs.AUVTrackingEnv` from the ``env`` config section;
- :func:`make_exploration_policy`: a deterministic actor plus TorchRL's ``AdditiveGaussianModule``;
- :class:`ResumableCollector`: synchronous batches ``[num_envs, T]`` from
  ``env.step_and_maybe_reset``, with a ``state_dict`` that restores the worlds mid-episode (every
  algorithm but MA-A3C; see ``docs/training.md``);
- :class:`AsyncCollector`: MA-A3C's worker processes (TorchRL's ``MultiAsyncCollector``);
- :func:`expand_done`, :data:`TRANSITION_KEYS`: a collected batch as the transitions a replay
  buffer keeps.

Asynchronous collection
-----------------------

:class:`AsyncCollector` wraps TorchRL's ``MultiAsyncCollector``: ``workers`` processes, each with
its own :class:`~envs.AUVTrackingEnv` of ``num_envs`` worlds and its own copy of the policy, keep
collecting while the learner updates; :meth:`AsyncCollector.next` returns whichever worker's batch
of ``frames_per_batch`` frames (``[num_envs, frames_per_batch // num_envs]``, the layout of
:class:`ResumableCollector`) is ready first. After an update the learner calls
:meth:`update_policy_weights_`, which sends the new weights to every worker; a worker switches at
its next policy call, so a batch can hold frames of several policy versions.

Every frame carries ``"policy_version"`` (TorchRL's ``PolicyVersion`` transform in each worker:
how many weight updates that worker had received) and this wrapper adds ``"policy_lag"``: how many
updates the learner is ahead of the policy that acted (0 for synchronous collection), and
``"episode_reward"`` as ``ResumableCollector`` writes it (the per-agent mean return where an
episode ended, NaN elsewhere; from TorchRL's ``RewardSum`` in each worker).

Resume: the learner, optimiser, counters and RNG states are restored exactly; the workers' worlds
are not (their processes and environments are new): they start fresh episodes from
``seed + frames``, so a resumed run does not replay the worlds it has seen. Arrival order depends
on process scheduling, so an asynchronous run is not bit-repeatable from its seed; the synchronous
form (``collector.workers=1``) is.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import MultiAsyncCollector
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import AdditiveGaussianModule
from torchrl.weight_update import SharedMemWeightSyncScheme

from envs import AUVTrackingEnv
from sdamarl.networks import ACTION_KEY, OBS_KEY

__all__ = [
    "EPISODE_REWARD_KEY",
    "TRANSITION_KEYS",
    "AsyncCollector",
    "ResumableCollector",
    "WorkerEnv",
    "expand_done",
    "make_env",
    "make_exploration_policy",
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


def make_env(env_cfg: Mapping[str, Any], num_envs: int, seed: int, device: str = "cpu") -> AUVTrackingEnv:
    """``AUVTrackingEnv`` from the ``env`` config section (``scenario`` + any world keyword)."""
    if isinstance(env_cfg, DictConfig):
        kwargs = OmegaConf.to_container(env_cfg, resolve=True)
    else:
        kwargs = dict(env_cfg)
    scenario = kwargs.pop("scenario", None)
    return AUVTrackingEnv(scenario=scenario, num_envs=num_envs, device=device, seed=seed, **kwargs)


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


# ------------------------------------------------------------------------------------ asynchronous
EPISODE_REWARD_KEY = ("agents", "episode_reward")


class WorkerEnv:
    """Picklable env factory run inside a worker process: ``make_env`` plus TorchRL's
    ``RewardSum`` (per-agent episode returns), with ``threads`` torch threads in that process."""

    def __init__(
        self, env_cfg: Mapping[str, Any], num_envs: int, seed: int, device: str = "cpu", threads: int = 1
    ):
        self.env_cfg, self.num_envs, self.seed = dict(env_cfg), int(num_envs), int(seed)
        self.device, self.threads = device, int(threads)

    def __call__(self) -> TransformedEnv:
        torch.set_num_threads(self.threads)
        env: AUVTrackingEnv = make_env(self.env_cfg, self.num_envs, self.seed, self.device)
        return TransformedEnv(env, RewardSum(in_keys=[("agents", "reward")], out_keys=[EPISODE_REWARD_KEY]))


class AsyncCollector:
    """``workers`` asynchronous collector processes (see the module docstring).

    Args:
        env_cfg: the ``env`` config section (``scenario`` + world keywords).
        policy: the learner's policy module (its weights are sent to the workers on
            :meth:`update_policy_weights_`).
        workers: number of worker processes (>= 2; one would be synchronous collection).
        num_envs: worlds per worker.
        frames_per_batch: frames per yielded batch (one worker's), a multiple of ``num_envs``.
        seed: workers' worlds are seeded from ``seed + frames`` when they start.
        device: env, policy and storing device.
        threads: torch threads per worker process.
    """

    def __init__(
        self,
        env_cfg: Mapping[str, Any],
        policy: Callable[[TensorDictBase], TensorDictBase],
        workers: int,
        num_envs: int,
        frames_per_batch: int,
        seed: int,
        device: str = "cpu",
        threads: int = 1,
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 2:
            raise ValueError(f"bad value for 'collector.workers': {workers!r}; AsyncCollector needs >= 2")
        if frames_per_batch % num_envs:
            raise ValueError(f"frames_per_batch={frames_per_batch} must be a multiple of num_envs={num_envs}")
        self.env_cfg, self.policy, self.workers = dict(env_cfg), policy, workers
        self.num_envs, self.frames_per_batch = int(num_envs), int(frames_per_batch)
        self.seed, self.device, self.threads = int(seed), device, int(threads)
        self.frames = 0
        self.version = 0  # weight updates sent by the learner
        self._version_at_start = 0  # workers count their versions from 0 when they start
        self._collector: MultiAsyncCollector | None = None
        self._iter: Iterator[TensorDictBase] | None = None

    def _start(self) -> None:
        seed = self.seed + self.frames
        factories = [WorkerEnv(self.env_cfg, self.num_envs, seed, self.device, self.threads)] * self.workers
        self._collector = MultiAsyncCollector(
            factories,
            self.policy,
            frames_per_batch=self.frames_per_batch,
            total_frames=-1,  # the training loop decides when to stop
            track_policy_version=True,
            # each worker acts with its own copy, replaced only by update_policy_weights_(): stale,
            # never torn (without atomic, workers read the learner's tensors mid-optimiser-step)
            weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
            device=self.device,
            storing_device=self.device,
        )
        self._collector.set_seed(seed)
        self._version_at_start = self.version
        self._iter = iter(self._collector)

    def next(self) -> TensorDictBase:
        if self._collector is None:
            self._start()
        batch = next(self._iter)
        self.frames += self.frames_per_batch
        behind = self.version - self._version_at_start
        batch.set("policy_lag", behind - batch.get("policy_version").to(torch.long))
        done = batch.get(("next", "done")).squeeze(-1)
        ret = batch.get(("next", *EPISODE_REWARD_KEY)).mean((-2, -1))
        batch.set("episode_reward", torch.where(done, ret, torch.full_like(ret, math.nan)))
        return batch

    def update_policy_weights_(self) -> None:
        self.version += 1
        if self._collector is not None:
            self._collector.update_policy_weights_()

    def state_dict(self) -> dict[str, Any]:
        return {"frames": self.frames, "version": self.version}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if self._collector is not None:
            raise RuntimeError("load_state_dict must come before the first batch")
        self.frames, self.version = int(state["frames"]), int(state["version"])

    def shutdown(self) -> None:
        if self._collector is not None:
            self._collector.shutdown()
            self._collector, self._iter = None, None
