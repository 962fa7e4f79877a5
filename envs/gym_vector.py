"""Gymnasium views of the batched worlds, for tools outside TorchRL (``docs/environment.md``).

``AUVTrackingVectorEnv`` is a ``gymnasium.vector.VectorEnv`` over the ``num_envs`` worlds of one
:class:`envs.AUVTrackingEnv`; ``AUVTrackingGymEnv`` is a single-world ``gymnasium.Env``. Both flatten
the agents into joint spaces: observation ``N * obs_dim`` floats, action ``N * 3`` in ``[-1, 1]``
(AUV ``i`` takes ``action[3 i : 3 i + 3]``), and give a team reward (the mean over agents, or the sum
with ``reward_mode="sum"``; per-agent rewards are in ``info["agent_reward"]``). The info dict holds
every ``("agents", "info", *)`` entry as a float numpy array with the world (vector) or nothing
(single world) in front of ``[N, ...]``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from tensordict import TensorDict, TensorDictBase

from envs.auv_tracking import AUVTrackingEnv

#: How the agents' rewards become the one reward of a world.
REWARD_MODES: tuple[str, ...] = ("mean", "sum")
#: Render modes of both views: ``render()`` returns ``H x W x 3`` uint8 frames (``envs.render``).
RENDER_MODES: tuple[str, ...] = ("rgb_array",)
#: Frames per second to play rendered frames at (one frame per decision).
RENDER_FPS = 20
#: Autoreset modes the vector view implements (gymnasium 1.x ``AutoresetMode`` values).
AUTORESET_MODES: tuple[str, ...] = (AutoresetMode.NEXT_STEP.value, AutoresetMode.SAME_STEP.value)


def _joint_spaces(env: AUVTrackingEnv) -> tuple[spaces.Box, spaces.Box]:
    obs = spaces.Box(-np.inf, np.inf, (env.n_agents * env.obs_dim,), np.float32)
    act = spaces.Box(-1.0, 1.0, (env.n_agents * 3,), np.float32)
    return obs, act


def _numpy(x: torch.Tensor) -> np.ndarray:
    return x.detach().cpu().numpy().copy()  # a copy: nothing returned shares memory with the env


class _View:
    """What both views share: the wrapped env, the reward reduction, tensor <-> numpy."""

    def _setup(self, env: AUVTrackingEnv, reward_mode: str, render_mode: str | None) -> None:
        if reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode={reward_mode!r} is not allowed: one of {list(REWARD_MODES)}")
        if render_mode not in (None, *RENDER_MODES):
            raise ValueError(
                f"render_mode={render_mode!r} is not supported: None or one of {list(RENDER_MODES)}"
            )
        self.env, self.reward_mode, self.render_mode = env, reward_mode, render_mode

    def _frame(self, env_index: int) -> np.ndarray:
        return self.env.render(mode="rgb_array", env_index=env_index)

    def _reward(self, td: TensorDictBase) -> torch.Tensor:
        r = td.get(("agents", "reward")).squeeze(-1)  # [B, N]
        return r.mean(-1) if self.reward_mode == "mean" else r.sum(-1)

    def _obs(self, td: TensorDictBase) -> np.ndarray:
        obs = td.get(("agents", "observation"))
        return _numpy(obs.reshape(obs.shape[0], -1))

    def _info(self, td: TensorDictBase) -> dict[str, np.ndarray]:
        info = {k: _numpy(v) for k, v in td.get(("agents", "info")).items()}
        if ("agents", "reward") in td.keys(True, True):
            info["agent_reward"] = _numpy(td.get(("agents", "reward")).squeeze(-1))
        return info

    def _step_td(self, actions: Any, expected: tuple[int, ...]) -> TensorDictBase:
        """One TorchRL step of every world with the joint ``actions`` of shape ``expected``."""
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != expected:
            raise ValueError(f"action shape {a.shape} is not allowed: expected {expected}")
        b, n = self.env.num_envs, self.env.n_agents
        a = torch.as_tensor(a.reshape(b, n, 3), device=self.env.device)
        td = TensorDict({"agents": TensorDict({"action": a}, [b, n])}, [b], device=self.env.device)
        return self.env.step(td)["next"]

    def _reset_worlds(self, nxt: TensorDictBase, mask: np.ndarray) -> TensorDictBase:
        """Reset the worlds in ``mask`` (TorchRL partial reset); the others keep ``nxt``."""
        m = torch.as_tensor(mask, device=self.env.device).view(-1, 1)
        return self.env.reset(nxt.clone().set("_reset", m))


class AUVTrackingVectorEnv(_View, VectorEnv):
    """``gymnasium.vector.VectorEnv`` over the batched worlds of one :class:`AUVTrackingEnv`.

    Args:
        scenario, n_agents, n_targets, device, seed, **world: as for :class:`AUVTrackingEnv`.
        num_envs: the number of worlds (sub-environments).
        reward_mode: ``"mean"`` (team mean over agents, default) or ``"sum"``.
        render_mode: ``None`` or ``"rgb_array"``: ``render()`` returns one frame per world (a tuple).
        autoreset_mode: ``"NextStep"`` (gymnasium's default: the step after a world ends resets it,
            ignoring its action, reward 0) or ``"SameStep"`` (the ending step returns the reset
            observation; the last one is in ``info["final_obs"]``, its info in ``info["final_info"]``).
            Declared in ``metadata["autoreset_mode"]``.

    ``reset(seed=s)`` reseeds the env's generator (same seed, same data); ``reset()`` continues it.
    ``reset(options={"reset_mask": mask})`` resets only the worlds in ``mask``. Info values are numpy
    arrays ``[num_envs, N, ...]`` with gymnasium's ``"_key"`` masks (all true: every world has every key).

    Example:
        >>> envs = AUVTrackingVectorEnv("2v1", num_envs=4, max_steps=5)
        >>> obs, info = envs.reset(seed=0)
        >>> obs.shape == (4, 2 * envs.env.obs_dim), envs.action_space.shape
        (True, (4, 6))
    """

    metadata: ClassVar[dict[str, Any]] = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": list(RENDER_MODES),
        "render_fps": RENDER_FPS,
    }

    def __init__(
        self,
        scenario: str | None = None,
        num_envs: int = 1,
        *,
        n_agents: int | None = None,
        n_targets: int | None = None,
        reward_mode: str = "mean",
        render_mode: str | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        **world,
    ):
        mode = autoreset_mode.value if isinstance(autoreset_mode, AutoresetMode) else autoreset_mode
        if mode not in AUTORESET_MODES:
            raise ValueError(
                f"autoreset_mode={autoreset_mode!r} is not allowed: one of {list(AUTORESET_MODES)}"
            )
        env = AUVTrackingEnv(
            scenario, n_agents, n_targets, num_envs=num_envs, device=device, seed=seed, **world
        )
        self._setup(env, reward_mode, render_mode)
        self.autoreset_mode = AutoresetMode(mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _joint_spaces(env)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._last: TensorDictBase | None = None

    def _vector_info(self, td: TensorDictBase) -> dict[str, Any]:
        info: dict[str, Any] = self._info(td)
        info.update({f"_{k}": np.ones(self.num_envs, dtype=bool) for k in list(info)})
        return info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)):
            raise ValueError(
                f"seed={seed!r} is not allowed: one int for all worlds (they share a generator) or None"
            )
        super().reset(seed=None if seed is None else int(seed))
        if seed is not None:
            self.env.set_seed(int(seed))
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; allowed: ['reset_mask']")
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (self.num_envs,) or self._last is None:
                raise ValueError(
                    f"reset_mask of shape {mask.shape} is not allowed: expected ({self.num_envs},) bools, "
                    "after a first full reset"
                )
            td = self._reset_worlds(self._last, mask)
            self._autoreset &= ~mask
        else:
            td = self.env.reset()
            self._autoreset[:] = False
        self._last = td
        return self._obs(td), self._vector_info(td)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._last is None:
            raise ValueError("step() called before reset(); call reset() first")
        nxt = self._step_td(actions, self.action_space.shape)  # every world steps (see below)
        reward = _numpy(self._reward(nxt)).astype(np.float64)
        terminated = _numpy(nxt.get("terminated").view(-1))
        truncated = _numpy(nxt.get("truncated").view(-1))
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            # worlds that ended at the previous step are reset now; their step is discarded
            reset = self._autoreset.copy()
            out = self._reset_worlds(nxt, reset) if reset.any() else nxt
            reward[reset], terminated[reset], truncated[reset] = 0.0, False, False
            self._autoreset = terminated | truncated
            info = self._vector_info(out)
            info["agent_reward"][reset] = 0.0
        else:  # SAME_STEP: worlds that end now return their reset observation
            ended = terminated | truncated
            out = self._reset_worlds(nxt, ended) if ended.any() else nxt
            info = self._vector_info(out)
            if ended.any():
                final_obs = np.full(self.num_envs, None, dtype=object)
                last = self._obs(nxt)
                for i in np.flatnonzero(ended):  # an object array, as gymnasium's SyncVectorEnv builds
                    final_obs[i] = last[i]
                info.update(
                    final_obs=final_obs,
                    _final_obs=ended.copy(),
                    final_info=self._vector_info(nxt),
                    _final_info=ended.copy(),
                )
        self._last = out
        return self._obs(out), reward, terminated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``H x W x 3`` uint8 frame per world (as ``SyncVectorEnv`` returns), ``None`` without
        a render mode."""
        if self.render_mode is None:
            return None
        if self._last is None:
            raise ValueError("render() called before reset(); call reset() first")
        return tuple(self._frame(i) for i in range(self.num_envs))


class AUVTrackingGymEnv(_View, gym.Env):
    """A single world as a ``gymnasium.Env`` (joint spaces as in :class:`AUVTrackingVectorEnv`).

    ``render_mode="rgb_array"``: ``render()`` returns the world's frame (``envs.render``).

    ``terminated`` is always false; ``truncated`` turns true at ``max_steps``; then call ``reset``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(
        self,
        scenario: str | None = None,
        *,
        n_agents: int | None = None,
        n_targets: int | None = None,
        reward_mode: str = "mean",
        render_mode: str | None = None,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        **world,
    ):
        env = AUVTrackingEnv(scenario, n_agents, n_targets, num_envs=1, device=device, seed=seed, **world)
        self._setup(env, reward_mode, render_mode)
        self.observation_space, self.action_space = _joint_spaces(env)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(int(seed))
        td = self.env.reset()
        return self._obs(td)[0], {k: v[0] for k, v in self._info(td).items()}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        nxt = self._step_td(action, self.action_space.shape)
        info = {k: v[0] for k, v in self._info(nxt).items()}
        reward = float(self._reward(nxt)[0])
        return self._obs(nxt)[0], reward, bool(nxt.get("terminated")[0]), bool(nxt.get("truncated")[0]), info

    def render(self) -> np.ndarray | None:
        """The world's ``H x W x 3`` uint8 frame (``render_mode="rgb_array"``), ``None`` without one."""
        if self.render_mode is None:
            return None
        return self._frame(0)
