"""Batched 3-D multi-AUV target-tracking world as a TorchRL ``EnvBase`` (§3, §5.1, §6.1).

``num_envs`` independent worlds are stepped together; every operation inside ``_step`` is a tensor op
over ``[num_envs, n_agents, ...]`` (the only Python loop runs over physics sub-steps).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from envs import physics
from envs.assignment import resolve_assignment
from envs.config import WorldConfig, build_world_config, resolve_compile
from envs.integrator import make_substeps
from envs.reward import total_reward
from envs.sonar import SonarModel, alpha_beta_update

#: Sonar feature scale: EM in dB is divided by this and clipped to [-2, 2] in the observation.
_EM_SCALE_DB = 20.0
#: World-state keys of the sonar tracker (``_sonar_contacts``) and the last ping's detections.
_TRACK_KEYS = ("trk_pos", "trk_vel", "trk_on", "trk_time", "detected")
#: What ``render`` can return (VMAS's ``"human"`` window is not offered).
RENDER_MODES = ("rgb_array",)


class AUVTrackingEnv(EnvBase):
    """Cooperative multi-AUV tracking of constant-velocity targets in an ocean current.

    Args:
        scenario: ``"2v1"``, ``"4v2"``, ``"6v2"`` or ``"8v3"`` (AUVs v targets); or give counts.
        n_agents, n_targets: AUV and target counts (instead of a scenario).
        num_envs: worlds stepped together (the env's ``batch_size``).
        device: torch device of every tensor.
        seed: seed of the env's own generator (``set_seed`` reseeds it).
        **world: any field of :class:`envs.config.WorldConfig` (``max_steps``, ``current_strength``,
            ``n_obstacles``, ``substeps``, ``compile``...), nested groups as dicts or dotted keys.

    Keys: ``("agents", "observation" | "action" | "reward")``, ``("agents", "info", *)``,
    ``("targets", "position" | "velocity")`` and root ``done``/``terminated``/``truncated``.

    Example:
        >>> env = AUVTrackingEnv(scenario="2v1", num_envs=4, seed=0)
        >>> td = env.rollout(3)
        >>> td["next", "agents", "reward"].shape
        torch.Size([4, 3, 2, 1])
    """

    batch_locked = True

    def __init__(
        self,
        scenario: str | None = None,
        n_agents: int | None = None,
        n_targets: int | None = None,
        num_envs: int = 1,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        **world,
    ):
        cfg = build_world_config(scenario, n_agents, n_targets, **world)
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs <= 0:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        super().__init__(batch_size=torch.Size([num_envs]), device=torch.device(device))
        self.cfg: WorldConfig = cfg
        self.scenario = scenario or f"{cfg.n_agents}v{cfg.n_targets}"
        self.num_envs = num_envs
        self.n_agents, self.n_targets, self.n_obstacles = cfg.n_agents, cfg.n_targets, cfg.n_obstacles
        self.n_neighbours = min(cfg.n_neighbours, cfg.n_agents - 1)
        self.n_obstacles_observed = min(cfg.n_obstacles_observed, cfg.n_obstacles)
        self.sonar = SonarModel(cfg.sonar)
        self.current = physics.DoubleGyreCurrent(cfg.current, cfg.current_strength)
        self.assign = resolve_assignment(cfg.assignment)  # f(pos, tgt_pos, **context), envs.assignment
        self.top_speed = cfg.top_speed
        c = cfg.current
        # sup of |current| over the tiled gyre (physics.DoubleGyreCurrent) plus the drift: attained
        self.max_current_speed = cfg.current_strength * (
            c.gyre_speed * (1 + 2 * c.gyre_epsilon) + c.drift_speed
        )
        #: whether the sub-steps run compiled (``compile_physics`` True, or "auto" and enough worlds)
        self.compiled_physics = resolve_compile(cfg.compile_physics, num_envs)
        self._substeps = make_substeps(cfg, self.current, compile=self.compiled_physics)
        self._generator = torch.Generator(device=self.device)
        self._make_spec()
        self._state: dict[str, torch.Tensor] = {}
        self._renderer = None  # envs.render.Renderer, built by the first render()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    @property
    def obs_dim(self) -> int:
        return 10 + 9 + 7 * (self.n_targets - 1) + 7 * self.n_neighbours + 4 * self.n_obstacles_observed + 1

    def _make_spec(self) -> None:
        b, n, t = self.num_envs, self.n_agents, self.n_targets
        dev = self.device

        def vec(*shape):
            return Unbounded(shape=(b, *shape), device=dev)

        info = Composite(
            position=vec(n, 3),
            velocity=vec(n, 3),
            current=vec(n, 3),
            distance_to_target=vec(n, 1),
            normalized_distance=vec(n, 1),
            # float, like every info entry, so generic loggers can average them
            assigned_target=Bounded(0.0, float(t - 1), shape=(b, n), device=dev, dtype=torch.float32),
            detected=Bounded(0.0, 1.0, shape=(b, n, t), device=dev, dtype=torch.float32),
            target_rel_position=vec(n, 3),
            target_rel_velocity=vec(n, 3),
            target_velocity=vec(n, 3),
            neighbour_distance=vec(n, 1),
            obstacle_distance=vec(n, 1),
            nearest_obstacle=vec(n, 3),
            r_pos=vec(n, 1),
            r_col=vec(n, 1),
            r_land=vec(n, 1),
            shape=(b, n),
            device=dev,
        )
        self.observation_spec = Composite(
            agents=Composite(observation=vec(n, self.obs_dim), info=info, shape=(b, n), device=dev),
            targets=Composite(position=vec(t, 3), velocity=vec(t, 3), shape=(b, t), device=dev),
            shape=(b,),
            device=dev,
        )
        if self.n_obstacles:
            m = self.n_obstacles
            self.observation_spec["obstacles"] = Composite(
                position=vec(m, 3), radius=vec(m, 1), shape=(b, m), device=dev
            )
        self.action_spec = Composite(
            agents=Composite(
                action=Bounded(-1.0, 1.0, shape=(b, n, 3), device=dev), shape=(b, n), device=dev
            ),
            shape=(b,),
            device=dev,
        )
        self.reward_spec = Composite(
            agents=Composite(reward=vec(n, 1), shape=(b, n), device=dev), shape=(b,), device=dev
        )
        self.done_spec = Composite(
            done=Categorical(2, shape=(b, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(b, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(b, 1), dtype=torch.bool, device=dev),
            shape=(b,),
            device=dev,
        )

    # ------------------------------------------------------------------ rendering
    def render(
        self,
        mode: str = "rgb_array",
        env_index: int = 0,
        agent_index_focus: int | None = None,
        visualize_when_rgb: bool = False,
    ) -> np.ndarray:
        """An ``H x W x 3`` uint8 frame of world ``env_index`` (VMAS's ``render`` signature).

        Top-down view with depth as colour, a side strip (x, depth), the current, obstacles,
        tracking rings and sonar detections (:mod:`envs.render`). ``agent_index_focus=i`` centres a
        zoomed view on AUV ``i``. Only ``mode="rgb_array"``; there is no window, so
        ``visualize_when_rgb`` must be False. Reads the state only (no random draw).
        """
        if mode not in RENDER_MODES:
            raise ValueError(f"mode={mode!r} is not supported: one of {list(RENDER_MODES)} (no window)")
        if visualize_when_rgb:
            raise ValueError("visualize_when_rgb=True is not supported: this world opens no window")
        return np.asarray(self.render_image(env_index, agent_index_focus).convert("RGB"))

    def render_image(self, env_index: int = 0, agent_index_focus: int | None = None):
        """The frame of :meth:`render` as a PIL palette image (``envs.render.PALETTE``): what a video
        keeps and a GIF encodes, with no colour conversion."""
        _check_index("env_index", env_index, self.num_envs)
        if agent_index_focus is not None:
            _check_index("agent_index_focus", agent_index_focus, self.n_agents, none=True)
        if not self._state:
            raise RuntimeError("render() called before reset(): there is no world to draw yet")
        if self._renderer is None:
            from envs.render import Renderer  # PIL is imported only by code that renders

            self._renderer = Renderer(self)
        return self._renderer.frame(
            int(env_index), None if agent_index_focus is None else int(agent_index_focus)
        )

    @property
    def world(self) -> SimpleNamespace:
        """``world.dt``: the physics step (s), as VMAS's ``env.world.dt``, which TorchRL's
        multi-agent examples read to play evaluation videos at ``1 / dt`` frames per second."""
        return SimpleNamespace(dt=self.cfg.dt)

    # ------------------------------------------------------------------ seeding / randomness
    def _set_seed(self, seed: int | None) -> None:
        self._generator.manual_seed(int(seed) % (2**63))

    def get_world_state(self) -> dict:
        """A copy of every world's state and of the env's generator (for exact checkpoints)."""
        return {
            "state": {k: v.clone() for k, v in self._state.items()},
            "generator": self._generator.get_state(),
        }

    def set_world_state(self, world_state: dict) -> None:
        """Restore what :meth:`get_world_state` returned: the run continues exactly."""
        self._state = {k: v.clone().to(self.device) for k, v in world_state["state"].items()}
        self._generator.set_state(world_state["generator"])

    def _rand(self, *shape) -> torch.Tensor:
        return torch.rand(shape, generator=self._generator, device=self.device)

    def _randn(self, *shape) -> torch.Tensor:
        return torch.randn(shape, generator=self._generator, device=self.device)

    # ------------------------------------------------------------------ reset
    def _sample_worlds(self) -> dict[str, torch.Tensor]:
        """Fresh initial states for all worlds (§6.1): targets near the centre, AUVs on a ring."""
        cfg, b, n, t, m = self.cfg, self.num_envs, self.n_agents, self.n_targets, self.n_obstacles
        lo, hi = cfg.depth_range
        # targets: uniform in a disc of radius target_spread, constant velocity
        r = cfg.target_spread * self._rand(b, t).sqrt()
        phi = 2 * math.pi * self._rand(b, t)
        z = lo + (hi - lo) * self._rand(b, t)
        tgt_pos = torch.stack((r * phi.cos(), r * phi.sin(), z), -1)
        heading = 2 * math.pi * self._rand(b, t)
        vz = cfg.target_vertical_speed * (2 * self._rand(b, t) - 1)
        tgt_vel = torch.stack((cfg.target_speed * heading.cos(), cfg.target_speed * heading.sin(), vz), -1)
        # AUVs: evenly spaced on a ring around the targets' centroid, random rotation and jitter
        centre = tgt_pos.mean(1, keepdim=True)
        spacing = 2 * math.pi / n
        ang = (
            2 * math.pi * self._rand(b, 1)
            + spacing * torch.arange(n, device=self.device)
            + 0.25 * spacing * (2 * self._rand(b, n) - 1)
        )
        rad = cfg.ring_radius + cfg.ring_jitter * (2 * self._rand(b, n) - 1)
        z = lo + (hi - lo) * self._rand(b, n)
        pos = torch.stack((rad * ang.cos(), rad * ang.sin(), z), -1)
        pos[..., :2] += centre[..., :2]
        # obstacles: spheres between the ring and the targets
        rad_o = cfg.ring_radius * (0.15 + 0.6 * self._rand(b, m))
        ang_o = 2 * math.pi * self._rand(b, m)
        z_o = lo + (hi - lo) * self._rand(b, m)
        obs_centre = torch.stack((rad_o * ang_o.cos(), rad_o * ang_o.sin(), z_o), -1)
        obs_centre[..., :2] += centre[..., :2]
        rlo, rhi = cfg.obstacle_radius
        obs_radius = rlo + (rhi - rlo) * self._rand(b, m)
        # current: random gyre offset and phase, drift heading
        drift_heading = 2 * math.pi * self._rand(b)
        drift = torch.zeros(b, 3, device=self.device)
        drift[:, 0] = cfg.current_strength * cfg.current.drift_speed * drift_heading.cos()
        drift[:, 1] = cfg.current_strength * cfg.current.drift_speed * drift_heading.sin()
        state = {
            "pos": pos,
            "vel": torch.zeros_like(pos),
            "tgt_pos": tgt_pos,
            "tgt_vel": tgt_vel,
            "obs_centre": obs_centre,
            "obs_radius": obs_radius,
            "current_offset": 2 * self._rand(b, 2),
            "current_drift": drift,
            "time": cfg.current.gyre_period * self._rand(b, 1),
            "step": torch.zeros(b, 1, dtype=torch.long, device=self.device),
        }
        # §4.1 global scheduling: one target per AUV, with the reset state as context (envs.assignment)
        current = (
            self.current(pos, state["time"], state["current_offset"], drift)
            if cfg.current_strength > 0
            else torch.zeros_like(pos)
        )
        state["assigned"] = self.assign(
            pos,
            tgt_pos,
            agent_vel=state["vel"],
            target_vel=tgt_vel,
            current_vel=current,
            top_speed=self.top_speed,
            ring_radius=cfg.ring_radius,
        ).to(torch.long)
        est_pos, est_vel = self._coordinator_fix(tgt_pos, tgt_vel)
        state.update(est_pos=est_pos, est_vel=est_vel, est_age=torch.zeros_like(state["time"]))
        # sonar tracker per (AUV, target): no track yet (see _sonar_contacts)
        state.update(
            trk_pos=torch.zeros(b, n, t, 3, device=self.device),
            trk_vel=torch.zeros(b, n, t, 3, device=self.device),
            trk_on=torch.zeros(b, n, t, dtype=torch.bool, device=self.device),
            trk_time=state["time"].clone(),
        )
        return state

    def _coordinator_fix(self, tgt_pos: torch.Tensor, tgt_vel: torch.Tensor):
        """Coarse target track of the coordinator (§4.1): truth plus Gaussian fix noise."""
        cfg = self.cfg
        est_pos = tgt_pos + cfg.coordinator_noise * self._randn(*tgt_pos.shape)
        est_vel = tgt_vel + cfg.coordinator_velocity_noise * self._randn(*tgt_vel.shape)
        return est_pos, est_vel

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        fresh = self._sample_worlds()
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None or not self._state:
            self._state = fresh
        else:
            mask = mask.reshape(self.num_envs)
            for key, new in fresh.items():
                m = mask.view(-1, *([1] * (new.dim() - 1)))
                self._state[key] = torch.where(m, new, self._state[key])
        kept = {k: self._state[k] for k in _TRACK_KEYS if k in self._state}
        out = self._observe(with_reward=False)
        if mask is not None:  # worlds not reset keep their tracks (their observation is kept too)
            for key, old in kept.items():
                m = mask.view(-1, *([1] * (old.dim() - 1)))
                self._state[key] = torch.where(m, self._state[key], old)
        zeros = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        out.update({"done": zeros, "terminated": zeros.clone(), "truncated": zeros.clone()})
        return out

    # ------------------------------------------------------------------ physics
    def _contact_worlds(self, pos: torch.Tensor, vel: torch.Tensor):
        """Worlds where a contact force can matter in this decision, and which kinds do.

        Drag bounds the water-relative speed by ``max(|u_0|, v_top)`` (lift, whatever the angle of
        attack, is orthogonal to the flow and does no work on it), so over one decision an AUV moves
        less than ``reach = 1.1 T (max(|v|, v_top) + 2 |c|_max)`` (10 % margin; ``|c|_max`` is the
        current's exact bound, ``max_current_speed``). Once the gap exceeds ``15 k`` the soft-plus
        force is below ``F_contact k e^-15`` (3e-5 N by default), which is neglected.
        Returns ``None`` or ``(indices, kinds)`` with ``kinds`` the keyword flags of the sub-step.
        """
        cfg, st = self.cfg, self._state
        speed = torch.linalg.vector_norm(vel, dim=-1).amax().item()
        reach = 1.1 * cfg.decision_period * (max(speed, self.top_speed) + 2 * self.max_current_speed)
        tail = 15 * cfg.contact_smoothing
        r = cfg.auv.collision_radius
        none = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        auv = obstacle = none
        if self.n_agents > 1:
            d = torch.cdist(pos, pos) + 1e9 * torch.eye(self.n_agents, device=self.device)
            auv = (d - 2 * r).flatten(1).amin(-1) < tail + 2 * reach
        if self.n_obstacles > 0:
            gap = torch.cdist(pos, st["obs_centre"]) - st["obs_radius"].unsqueeze(1) - r
            obstacle = gap.flatten(1).amin(-1) < tail + reach
        z = pos[..., 2]
        boundary = (torch.minimum(-z, z + cfg.seabed_depth) - r).amin(-1) < tail + reach
        idx = (auv | obstacle | boundary).nonzero().squeeze(-1)
        if idx.numel() == 0:
            return None
        if idx.numel() == 1:  # keep >= 2 rows so a dynamic-shape compiled graph is reused
            idx = idx.repeat(2)
        flags = torch.stack((auv, obstacle, boundary))[:, idx].any(-1).tolist()
        return idx, {"auv_contact": flags[0], "boundary": flags[2], "obstacle": flags[1]}

    def _current_at(self, pos: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        if self.cfg.current_strength == 0:
            return torch.zeros_like(pos)
        st = self._state
        return self.current(pos, t, st["current_offset"], st["current_drift"])

    def _fly(self, state, thrust, t, offset, drift, held, **contacts):
        """All sub-steps of one decision, in chunks of ``compile_chunk`` fused sub-steps."""
        cfg, done = self.cfg, 0
        while done < cfg.substeps:
            n = min(cfg.compile_chunk, cfg.substeps - done)
            state = self._substeps(state, thrust, t + done * cfg.dt, offset, drift, held, n, **contacts)
            done += n
        return state

    def _advance(self, action: torch.Tensor) -> None:
        cfg, st = self.cfg, self._state
        thrust = physics.thrust_force(action, cfg.auv.max_thrust).unbind(-1)
        pos, vel, t = st["pos"], st["vel"], st["time"]
        offset, drift = st["current_offset"], st["current_drift"]
        near = self._contact_worlds(pos, vel)
        start = tuple(c.contiguous() for c in (*pos.unbind(-1), *vel.unbind(-1)))
        held = None
        if cfg.current_update == "decision" and cfg.current_strength > 0:
            held = tuple(c.contiguous() for c in st["current"][..., :2].unbind(-1))  # from _observe
        state = self._fly(start, thrust, t, offset, drift, held)  # every world, no contacts
        pos, vel = torch.stack(state[:3], -1), torch.stack(state[3:], -1)
        if near is not None:  # worlds near a contact: redo them with contact forces
            idx, kinds = near
            obstacles = None
            if kinds.pop("obstacle"):
                obstacles = (*st["obs_centre"][idx].unbind(-1), st["obs_radius"][idx])
            sub = self._fly(
                tuple(c[idx] for c in start),
                tuple(f[idx] for f in thrust),
                t[idx],
                offset[idx],
                drift[idx],
                None if held is None else tuple(h[idx] for h in held),
                obstacles=obstacles,
                **kinds,
            )
            pos[idx], vel[idx] = torch.stack(sub[:3], -1), torch.stack(sub[3:], -1)
        st["pos"], st["vel"] = pos, vel
        st["time"] = t + cfg.decision_period
        st["tgt_pos"] = st["tgt_pos"] + cfg.decision_period * st["tgt_vel"]  # constant velocity
        st["step"] = st["step"] + 1
        # coordinator: dead-reckon its track, take a fresh fix every coordinator_period decisions
        fix_pos, fix_vel = self._coordinator_fix(st["tgt_pos"], st["tgt_vel"])
        fix = (st["step"] % cfg.coordinator_period == 0).unsqueeze(-1)  # [B, 1, 1]
        dr_pos = st["est_pos"] + cfg.decision_period * st["est_vel"]
        st["est_pos"] = torch.where(fix, fix_pos, dr_pos)
        st["est_vel"] = torch.where(fix, fix_vel, st["est_vel"])
        st["est_age"] = torch.where(fix.squeeze(-1), 0.0, st["est_age"] + 1)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(("agents", "action"))
        expected = (self.num_envs, self.n_agents, 3)
        if tuple(action.shape) != expected:
            raise ValueError(f"action shape {tuple(action.shape)} is not allowed: expected {expected}")
        if not torch.isfinite(action).all():
            raise ValueError("action contains NaN or inf; actions must be finite values in [-1, 1]")
        self._advance(action.to(self.device, torch.float32).clamp(-1.0, 1.0))
        out = self._observe(with_reward=True)
        truncated = self._state["step"] >= self.cfg.max_steps
        terminated = torch.zeros_like(truncated)  # no terminal states: the time limit truncates
        out.update({"done": truncated | terminated, "terminated": terminated, "truncated": truncated})
        return out

    # ------------------------------------------------------------------ sensing, observation, reward
    def _sonar_contacts(self, true_rel: torch.Tensor, detected: torch.Tensor):
        """What each AUV's sonar says of every target, ``[B, N, T, 3]`` relative position and velocity.

        Exact when ``self.sonar.noisy`` is False. Otherwise one ping: a noisy fix (range, azimuth,
        elevation errors) of every target, fed to an alpha-beta tracker per (AUV, target) held in
        ``_state`` (``trk_pos``/``trk_vel`` in world coordinates, ``trk_on``, ``trk_time``). A target
        detected now but not at the previous ping is (re)acquired: the track restarts at the fix with
        the coordinator's velocity estimate of that target. Undetected targets drop their track.
        """
        st, p = self._state, self.cfg.sonar
        pos, vel = st["pos"].unsqueeze(2), st["vel"].unsqueeze(2)
        if not self.sonar.noisy:
            return true_rel, st["tgt_vel"].unsqueeze(1) - vel
        fix = pos + self.sonar.measure(true_rel, self._generator)  # world coordinates
        dt = (st["time"] - st["trk_time"]).view(-1, 1, 1, 1)
        upd_pos, upd_vel = alpha_beta_update(
            st["trk_pos"], st["trk_vel"], fix, dt, p.tracker_alpha, p.tracker_beta
        )
        new = (detected & ~st["trk_on"]).unsqueeze(-1)
        on = detected.unsqueeze(-1)
        prior = st["est_vel"].unsqueeze(1).expand_as(upd_vel)  # coordinator track of each target
        st["trk_pos"] = torch.where(new, fix, torch.where(on, upd_pos, 0.0))
        st["trk_vel"] = torch.where(new, prior, torch.where(on, upd_vel, 0.0))
        st["trk_on"], st["trk_time"] = detected, st["time"].clone()
        return st["trk_pos"] - pos, st["trk_vel"] - vel

    def _observe(self, with_reward: bool) -> TensorDict:
        """Sonar (eq1), the observation of §3.3, the reward (eq_total) and the info entries."""
        cfg, st = self.cfg, self._state
        b, n, t = self.num_envs, self.n_agents, self.n_targets
        pos, vel = st["pos"], st["vel"]
        scale, vscale = cfg.ring_radius, self.top_speed
        current = st["current"] = self._current_at(pos, st["time"])  # held over the next decision

        # targets, the assigned one first (§4.1 scheduling), then the others in index order
        order = torch.argsort(
            (torch.arange(t, device=self.device) != st["assigned"].unsqueeze(-1)).to(torch.int8),
            dim=-1,
            stable=True,
        )  # [B, N, T]
        idx3 = order.unsqueeze(-1).expand(b, n, t, 3)
        true_rel = st["tgt_pos"].unsqueeze(1) - pos.unsqueeze(2)  # [B, N, T, 3], by target index
        true_rng = torch.linalg.vector_norm(true_rel, dim=-1)  # [B, N, T]
        em_all = self.sonar.excess_margin(true_rng, self._generator)  # eq1, by target index
        detected = st["detected"] = em_all > 0  # kept for render
        seen_rel, seen_relv = self._sonar_contacts(true_rel, detected)
        rel, relv = seen_rel.gather(2, idx3), seen_relv.gather(2, idx3)  # assigned target first
        em, det = em_all.gather(2, order), detected.gather(2, order)

        # belief about the assigned target: own sonar if detected, else the coordinator's track
        a_idx = st["assigned"].unsqueeze(-1).expand(b, n, 3)
        d0 = det[..., :1]
        belief_rel = torch.where(d0, rel[:, :, 0], st["est_pos"].gather(1, a_idx) - pos)
        belief_relv = torch.where(d0, relv[:, :, 0], st["est_vel"].gather(1, a_idx) - vel)
        d_t = true_rng.gather(2, st["assigned"].unsqueeze(-1))  # true distance to the assigned target
        detf = det.float()
        em_feat = torch.where(det, (em / _EM_SCALE_DB).clamp(-2, 2), 0.0)
        age = st["est_age"].view(b, 1, 1).expand(b, n, 1) / cfg.coordinator_period
        depth = -pos[..., 2:] / cfg.seabed_depth  # 0 at the surface, 1 at the seabed
        parts = [
            pos[..., :2] / scale,
            depth,
            1 - depth,  # altitude above the (flat) seabed / seabed_depth
            vel / vscale,
            current / vscale,
            belief_rel / scale,
            belief_relv / vscale,
            detf[..., :1],
            em_feat[..., :1],
            torch.where(d0, 0.0, age),
        ]
        if t > 1:  # other targets: sonar contacts only, masked when not detected
            m = det[..., 1:].unsqueeze(-1)
            parts += [
                torch.where(m, rel[:, :, 1:] / scale, 0.0).flatten(2),
                torch.where(m, relv[:, :, 1:] / vscale, 0.0).flatten(2),
                detf[..., 1:],
            ]

        # neighbours (acoustic networking): the nearest AUVs, closest first
        if n > 1:
            dist = torch.cdist(pos, pos) + torch.diag(torch.full((n,), float("inf"), device=self.device))
            d_a = dist.amin(-1, keepdim=True)
        else:
            d_a = torch.full((b, n, 1), float("inf"), device=self.device)
        if self.n_neighbours > 0:
            nd, ni = dist.topk(self.n_neighbours, dim=-1, largest=False)  # [B, N, K]
            ni3 = ni.unsqueeze(-1).expand(-1, -1, -1, 3)
            nrel = _gather_rows(pos, ni3) - pos.unsqueeze(2)
            nrelv = _gather_rows(vel, ni3) - vel.unsqueeze(2)
            parts += [
                (nrel / scale).flatten(2),
                (nrelv / vscale).flatten(2),
                torch.exp(-nd / cfg.reward.auv_margin),
            ]

        # obstacles (charted landmarks): the nearest ones by surface distance
        if self.n_obstacles > 0:
            gap = torch.cdist(pos, st["obs_centre"]) - st["obs_radius"].unsqueeze(1)  # [B, N, M]
            od, oi = gap.topk(self.n_obstacles_observed, dim=-1, largest=False)
            orel = _gather_rows(st["obs_centre"], oi.unsqueeze(-1).expand(-1, -1, -1, 3))
            orel = orel - pos.unsqueeze(2)
            d_l, near_obstacle = od[..., :1], orel[:, :, 0]
            parts += [(orel / scale).flatten(2), torch.exp(-od.clamp_min(0) / cfg.reward.obstacle_margin)]
        else:
            d_l = torch.full((b, n, 1), float("inf"), device=self.device)
            near_obstacle = torch.zeros(b, n, 3, device=self.device)
        parts.append((st["step"].float() / cfg.max_steps).view(b, 1, 1).expand(b, n, 1))
        obs = torch.cat(parts, -1)

        reward, terms = total_reward(d_t, d_a, d_l, cfg.reward, scale)
        info = {
            "position": pos,
            "velocity": vel,
            "current": current,
            "distance_to_target": d_t,
            "normalized_distance": d_t / scale,
            "assigned_target": st["assigned"].float(),  # every info entry is float (generic loggers)
            "detected": detected.float(),
            "target_rel_position": belief_rel,
            "target_rel_velocity": belief_relv,
            "target_velocity": st["tgt_vel"].gather(1, a_idx),  # true
            "neighbour_distance": d_a,
            "obstacle_distance": d_l,
            "nearest_obstacle": near_obstacle,
            **terms,
        }
        agents = {"observation": obs, "info": info}
        if with_reward:
            agents["reward"] = reward
        out = {
            "agents": TensorDict(agents, batch_size=(b, n)),
            "targets": TensorDict({"position": st["tgt_pos"], "velocity": st["tgt_vel"]}, batch_size=(b, t)),
        }
        if self.n_obstacles:
            out["obstacles"] = TensorDict(
                {"position": st["obs_centre"], "radius": st["obs_radius"].unsqueeze(-1)},
                batch_size=(b, self.n_obstacles),
            )
        return TensorDict(out, batch_size=(b,), device=self.device)


def _check_index(name: str, value: object, size: int, none: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value < size:
        allowed = f"an integer in [0, {size - 1}]" + (" or None" if none else "")
        raise ValueError(f"{name}={value!r} is not allowed: {allowed}")


def _gather_rows(rows: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``rows [B, M, 3]`` picked by ``index [B, N, K, 3]`` -> ``[B, N, K, 3]``."""
    b, m, c = rows.shape
    n = index.shape[1]
    return rows.unsqueeze(1).expand(b, n, m, c).gather(2, index)
