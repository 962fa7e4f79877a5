"""Load a finished (or checkpointed) run folder of any recipe and roll out its evaluation policy.

    run = load_run("runs/sdamarl-2v1-...", episodes=16, env_overrides={"current_strength": 2.0})
    metrics = evaluate(run.policy, run.env, run.seed, threshold=run.threshold)
    rollout = run.rollout()          # [episodes, max_steps] TensorDict, deterministic policy

The world is the run's own (``config.yaml``'s ``env``) unless ``env_overrides`` change it; a
scenario with another agent count or observation size than the trained one raises when the
policy first acts. Used by ``recipes/evaluate.py``, the benchmark's robustness study and the
replay/figure tools.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from envs import AUVTrackingEnv
from sdamarl.algorithms import get_algorithm
from sdamarl.checkpoint import load_checkpoint
from sdamarl.collect import make_env
from sdamarl.loop import saved_run_config

__all__ = ["LoadedRun", "load_run", "parse_tool_args", "with_overrides"]


@dataclass
class LoadedRun:
    """A run's resolved config, an evaluation world, its deterministic policy and its frames;
    ``model`` is the rebuilt algorithm with the checkpoint's weights (its critics, for tools that
    read them: ``recipes/critic_bias.py``)."""

    folder: Path
    cfg: DictConfig
    env: AUVTrackingEnv
    policy: Callable[[TensorDictBase], TensorDictBase]
    algorithm: str
    frames: int
    seed: int
    model: Any = None

    @property
    def threshold(self) -> float:
        return float(self.cfg.eval.threshold)

    def world(self, env_overrides: Mapping[str, Any] | None = None, episodes: int | None = None):
        """Another evaluation world for this run's policy: its own world config with
        ``env_overrides`` merged in, ``episodes`` worlds (default as many as ``self.env``)."""
        env_cfg = with_overrides(self.cfg.env, env_overrides)
        return make_env(env_cfg, episodes or self.env.num_envs, self.seed, self.cfg.device)

    def rollout(self, steps: int | None = None, seed: int | None = None) -> TensorDictBase:
        """One full episode in every world (reseeded with ``seed``, default the run's eval seed)."""
        self.env.set_seed(self.seed if seed is None else seed)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.env.rollout(steps or self.env.cfg.max_steps, self.policy, break_when_any_done=False)


def load_run(
    folder: str | Path,
    episodes: int | None = None,
    seed: int | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    device: str | None = None,
) -> LoadedRun:
    """Rebuild ``folder``'s algorithm on an evaluation world and load its checkpoint's weights.

    ``episodes`` worlds (default the run's ``eval.episodes``), reseeded with ``seed`` (default
    ``eval.seed``: the worlds every evaluation of the run faced); ``env_overrides`` are world
    keywords merged into the run's ``env`` section (nested groups as dicts or dotted keys).
    """
    folder = Path(folder)
    if not (folder / "config.yaml").exists():
        raise ValueError(f"bad value for 'run': {str(folder)!r} is not a run folder (no config.yaml)")
    if not (folder / "checkpoint.pt").exists():
        raise ValueError(f"bad value for 'run': {str(folder)!r} has no checkpoint.pt (not trained yet)")
    cfg = saved_run_config(folder)  # a run of an older commit: new keys at their defaults
    OmegaConf.set_struct(cfg, False)
    cfg.env = with_overrides(cfg.env, env_overrides)
    if device:
        cfg.device = device
    seed = int(cfg.eval.seed if seed is None else seed)
    episodes = int(cfg.eval.episodes if episodes is None else episodes)
    env = make_env(cfg.env, episodes, seed, cfg.device)
    name = cfg.get("algorithm", "sdamarl")
    algo = get_algorithm(name)(cfg, env)
    state = load_checkpoint(folder)
    algo.make_learner(None).load_state_dict(state["learner"], optimisers=False)
    algo.load_state_dict(state["algorithm"])
    frames = int(state["counters"]["frames"])
    return LoadedRun(folder, cfg, env, algo.eval_policy, name, frames, seed, model=algo)


def with_overrides(env_cfg: DictConfig, overrides: Mapping[str, Any] | None) -> DictConfig:
    """The ``env`` section with world keywords merged in (nested groups as dicts; dotted keys
    such as ``"sonar.range_noise"`` pass through to the world, which accepts them)."""
    return OmegaConf.merge(env_cfg, OmegaConf.create(dict(overrides))) if overrides else env_cfg


def parse_tool_args(
    argv: Sequence[str], defaults: Mapping[str, Any], text_keys: Sequence[str] = ("run", "out")
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``key=value`` arguments of the run tools (``recipes/evaluate.py``, ``recipes/replay.py``):
    the keys of ``defaults`` (values parsed as YAML, except ``text_keys``, kept as strings) and
    ``env.<world keyword>`` overrides, returned as a nested dict. Unknown keys raise, naming them."""
    args, env_over = dict(defaults), []
    for arg in argv:
        if "=" not in arg:
            raise ValueError(f"bad argument {arg!r}: overrides look like key=value (e.g. run=runs/...)")
        key, value = arg.split("=", 1)
        if key.startswith("env."):
            env_over.append(arg)
        elif key in args:
            args[key] = value if key in text_keys else OmegaConf.from_dotlist([arg])[key]
        else:
            raise ValueError(f"unknown key {key!r}; allowed: {list(args)} or env.<world keyword>")
    return args, OmegaConf.to_container(OmegaConf.from_dotlist(env_over)).get("env", {})


#: the scripted policies the run tools (``recipes/replay.py``, ``recipes/film.py``) can show
TOOL_POLICIES = ("expert", "random")


def check_tool_args(args: Mapping[str, Any], int_keys: Mapping[str, int]) -> None:
    """The checks the run tools share: exactly one of ``run=`` / ``policy=``, a known policy,
    ``scenario=`` only with a policy, ``int_keys`` integers at or above their bound, and ``world``
    one of the ``episodes`` worlds. Raises ``ValueError`` naming the key and what is allowed."""
    if bool(args["run"]) == bool(args["policy"]):
        raise ValueError("give exactly one of run=<run folder> or policy=expert|random")
    if args["policy"] and args["policy"] not in TOOL_POLICIES:
        raise ValueError(f"bad value for 'policy': {args['policy']!r}; allowed: {list(TOOL_POLICIES)}")
    if args["run"] and args["scenario"]:
        raise ValueError("scenario= is for policy=...; a run's world changes with env.scenario=...")
    for key, low in int_keys.items():
        if isinstance(args[key], bool) or not isinstance(args[key], int) or args[key] < low:
            raise ValueError(f"bad value for {key!r}: {args[key]!r}; allowed: an integer >= {low}")
    if args["world"] >= args["episodes"]:
        raise ValueError(
            f"bad value for 'world': {args['world']}; allowed: 0..{args['episodes'] - 1} (episodes)"
        )


def scripted_world(args: Mapping[str, Any], env_over: dict[str, Any]) -> tuple[AUVTrackingEnv, int]:
    """``(env, seed)`` for a run tool's ``policy=``: ``episodes`` worlds of ``scenario`` (or
    ``env.scenario``, default 2v1) seeded with ``seed`` (default 0), torch's global generator seeded
    too (the random policy samples from it)."""
    seed = 0 if args["seed"] is None else int(args["seed"])
    scenario = str(args["scenario"] or env_over.pop("scenario", "2v1"))
    env = AUVTrackingEnv(
        scenario=scenario, num_envs=args["episodes"], device=args["device"] or "cpu", seed=seed, **env_over
    )
    torch.manual_seed(seed)
    return env, seed
