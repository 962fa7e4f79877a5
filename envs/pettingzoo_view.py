"""A PettingZoo ``ParallelEnv`` view of one world, for the libraries that speak PettingZoo.

    env = AUVTrackingParallelEnv("4v2", render_mode="rgb_array", max_steps=400)
    obs, infos = env.reset(seed=0)                    # {"auv_0": obs_dim floats, ...}
    actions = {a: env.action_space(a).sample() for a in env.agents}
    obs, rewards, terminations, truncations, infos = env.step(actions)
    frame = env.render()                              # H x W x 3 uint8, envs.render

Agents ``auv_0 .. auv_{N-1}``; each observes ``Box(-inf, inf, (obs_dim,))`` and acts in
``Box(-1, 1, (3,))`` (float32). Rewards are each AUV's own (``("agents", "reward")``). There is no
terminal state: every agent is truncated together at ``max_steps`` and then leaves ``agents``
(PettingZoo's convention); call ``reset`` to start again. ``infos[agent]`` holds that AUV's
``("agents", "info", *)`` entries as float32 numpy arrays (``docs/environment.md``). ``state()`` is
the joint observation (agent-major), for centralised critics.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch
from gymnasium import logger as gym_logger
from gymnasium import spaces
from pettingzoo import ParallelEnv
from tensordict import TensorDict, TensorDictBase

from envs.auv_tracking import AUVTrackingEnv

__all__ = ["RENDER_FPS", "AUVTrackingParallelEnv"]

#: Frames per second a viewer or a video recorder should play rendered frames at (one per decision).
RENDER_FPS = 20


class AUVTrackingParallelEnv(ParallelEnv):
    """One :class:`envs.AUVTrackingEnv` world as a PettingZoo ``ParallelEnv`` (see the module doc).

    Args:
        scenario, n_agents, n_targets, device, seed, **world: as for :class:`AUVTrackingEnv`.
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns the frame).

    ``reset(seed=s)`` reseeds the world's generator (same seed, same episode); ``reset()`` continues
    its stream. ``options`` are accepted and ignored (the world has none).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "auv_tracking_v0",
        "render_modes": ["rgb_array"],
        "render_fps": RENDER_FPS,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | None = None,
        *,
        n_agents: int | None = None,
        n_targets: int | None = None,
        render_mode: str | None = None,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        **world,
    ):
        modes = self.metadata["render_modes"]
        if render_mode not in (None, *modes):
            raise ValueError(f"render_mode={render_mode!r} is not supported: None or one of {modes}")
        self.env = AUVTrackingEnv(
            scenario, n_agents, n_targets, num_envs=1, device=device, seed=seed, **world
        )
        self.render_mode = render_mode
        self.possible_agents = [f"auv_{i}" for i in range(self.env.n_agents)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        obs = spaces.Box(-np.inf, np.inf, (self.env.obs_dim,), np.float32)
        # one space object per agent, returned as is (PettingZoo seeds them one by one)
        self.observation_spaces = {
            a: spaces.Box(obs.low, obs.high, obs.shape, np.float32) for a in self._index
        }
        self.action_spaces = {a: spaces.Box(-1.0, 1.0, (3,), np.float32) for a in self._index}
        self.state_space = spaces.Box(-np.inf, np.inf, (self.env.n_agents * self.env.obs_dim,), np.float32)
        self._last: TensorDictBase | None = None

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self._index:
            raise ValueError(f"agent {agent!r} is not allowed: one of {self.possible_agents}")
        return agent

    # ------------------------------------------------------------------ the episode
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, np.ndarray]]]:
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
                raise ValueError(f"seed={seed!r} is not allowed: an int or None")
            self.env.set_seed(int(seed))
        td = self.env.reset()
        self.agents = list(self.possible_agents)
        self._last = td
        return self._obs(td), self._infos(td)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise ValueError("step() with no live agent: the episode has ended (or not begun); call reset()")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            raise ValueError(
                f"actions must have one entry per live agent {self.agents}: "
                f"missing {missing}, unknown {unknown}"
            )
        joint = np.zeros((1, self.env.n_agents, 3), np.float32)
        for agent in self.agents:
            a = np.asarray(actions[agent], dtype=np.float32)
            if a.shape != (3,):
                raise ValueError(f"action of {agent!r} has shape {a.shape}: expected (3,)")
            joint[0, self._index[agent]] = a
        act = torch.as_tensor(joint, device=self.env.device)
        td = TensorDict({"agents": TensorDict({"action": act}, [1, self.env.n_agents])}, [1])
        nxt = self.env.step(td.to(self.env.device))["next"]
        self._last = nxt
        reward = nxt.get(("agents", "reward")).squeeze(-1)[0].tolist()
        terminated, truncated = bool(nxt.get("terminated").item()), bool(nxt.get("truncated").item())
        agents = self.agents
        rewards = {a: float(reward[self._index[a]]) for a in agents}
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        obs, infos = self._obs(nxt), self._infos(nxt)
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        """The ``H x W x 3`` uint8 frame of the world (``render_mode="rgb_array"``); ``None`` with a
        warning when no render mode was given."""
        if self.render_mode is None:
            gym_logger.warn("render() without a render_mode: construct with render_mode='rgb_array'")
            return None
        return self.env.render(mode="rgb_array")

    def state(self) -> np.ndarray:
        """The joint observation ``[N * obs_dim]`` (agent-major) of the last reset or step."""
        if self._last is None:
            raise ValueError("state() before reset(); call reset() first")
        return self._last.get(("agents", "observation"))[0].reshape(-1).cpu().numpy().copy()

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------ tensors -> per-agent numpy
    def _obs(self, td: TensorDictBase) -> dict[str, np.ndarray]:
        obs = td.get(("agents", "observation"))[0].cpu().numpy()
        return {a: obs[self._index[a]].copy() for a in self.agents}

    def _infos(self, td: TensorDictBase) -> dict[str, dict[str, np.ndarray]]:
        info = {k: v[0].cpu().numpy() for k, v in td.get(("agents", "info")).items()}
        return {a: {k: v[self._index[a]].copy() for k, v in info.items()} for a in self.agents}
