"""Shared pieces of the recipe-level tests: loading a recipe script, tiny and short-run configs."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import torch

from sdamarl.checkpoint import load_checkpoint

ROOT = Path(__file__).resolve().parents[1]

#: A run of a few seconds: 4 worlds of 20 decisions, 400 frames, tiny networks.
TINY = [
    "env.max_steps=20",
    "env.compile_physics=false",
    "env.n_obstacles=1",
    "collector.num_envs=4",
    "collector.frames_per_batch=40",
    "collector.total_frames=400",
    "explore.anneal_frames=200",
    "network.actor_hidden=16",
    "network.critic_hidden=16",
    "algo.batch_size=32",
    "algo.min_buffer=80",
    "algo.update_interval=40",
    "algo.updates_per_step=2",
    "replay.capacity=2000",
    "replay.source1_capacity=1000",
    "eval.episodes=2",
    "eval.interval=200",
    "eval.video=false",  # tests/test_video.py films; the other recipe tests need no video
    "checkpoint.interval=200",
    "logger.backend=[csv]",
    "logger.progress=false",
]

#: A short seeded learning run on 2v1 (100-decision episodes, 32 k frames).
SHORT = [
    "env.max_steps=100",
    "env.compile_physics=false",
    "collector.num_envs=16",
    "collector.frames_per_batch=320",
    "collector.total_frames=32000",
    "explore.anneal_frames=24000",
    "algo.updates_per_step=20",
    "algo.update_interval=320",
    "algo.min_buffer=2000",
    "replay.capacity=50000",
    "replay.source1_capacity=1000",
    "eval.episodes=16",
    "eval.interval=32000",
    "checkpoint.interval=32000",
    "logger.backend=[csv]",
    "logger.progress=false",
]


def load_recipe(name: str):
    """``recipes/<name>.py`` as a module (recipes are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location(f"recipe_{name}", ROOT / "recipes" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def build_algorithm(name: str, *extra: str):
    """``(algorithm, env)`` of recipe ``name`` on the TINY config (+ ``extra`` overrides), 4 worlds."""
    from sdamarl.algorithms import ALGORITHMS
    from sdamarl.collect import make_env
    from sdamarl.loop import configure

    torch.manual_seed(0)
    cfg = configure(name, [*TINY, *extra])
    env = make_env(cfg.env, 4, seed=0)
    return ALGORITHMS[name](cfg, env), env


def assert_beats_random(name: str, metrics: dict) -> None:
    """A SHORT run's final evaluation tracks closer than, and earns more than, a random policy on
    16 worlds of the same episode length (figures printed)."""
    from sdamarl.collect import make_env
    from sdamarl.evaluation import evaluate

    env = make_env({"scenario": "2v1", "max_steps": 100}, 16, seed=1000003)
    rand = evaluate(None, env, 1000003)
    print(
        f"{name}: learned {metrics['mean_distance']:.0f} m, return {metrics['episode_reward']:.1f}; "
        f"random {rand['mean_distance']:.0f} m, return {rand['episode_reward']:.1f}"
    )
    assert not math.isnan(metrics["mean_distance"])
    assert metrics["mean_distance"] < 0.9 * rand["mean_distance"]
    assert metrics["episode_reward"] > rand["episode_reward"]


def flat(metrics: dict) -> dict:
    """``metrics.json`` nests the mean of the last evaluations: flatten it for ``pytest.approx``."""
    out = {}
    for k, v in metrics.items():
        out.update({f"{k}/{kk}": vv for kk, vv in v.items()} if isinstance(v, dict) else {k: v})
    return out


def loss_params(folder: Path) -> dict[str, torch.Tensor]:
    """Every tensor of every loss module (parameters and targets) and of the algorithm's state."""
    state = load_checkpoint(folder)
    mods = {**state["learner"]["losses"], "ema_policy": state["algorithm"].get("ema_policy", {})}
    return {f"{m}.{k}": v for m, sd in mods.items() for k, v in sd.items() if isinstance(v, torch.Tensor)}
