"""The one training loop of every recipe: configure, collect, store, update, evaluate, log,
checkpoint, resume.

    cfg = configure(HERE / "maddpg.yaml", argv)   # recipes/defaults.yaml + the recipe's yaml + argv
    metrics = train(cfg, MADDPG)                   # writes the run folder, returns metrics.json

A run folder holds ``config.yaml`` (resolved), ``logs/``, ``checkpoint.pt``, ``curve.json`` (every
evaluation) and ``metrics.json`` (the last evaluation and the mean of the last three). Resuming
(``resume=<run folder>``) rebuilds everything from the folder's own config and continues exactly.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.checkpoint import StopOnSignal

from envs.config import SCENARIOS
from sdamarl.algorithms.base import Algorithm
from sdamarl.config import load_config, run_dir, save_config
from sdamarl.evaluation import format_table
from sdamarl.learner import mean_logs
from sdamarl.loggers import progress_bar
from sdamarl.trainer import (
    LOGGER_BACKENDS,
    batch_stats,
    check_choices,
    evaluate,
    final_metrics,
    load_checkpoint,
    make_env,
    make_logger,
    rng_state,
    save_checkpoint,
    seed_everything,
    set_rng_state,
)
from sdamarl.video import EvalFilm

__all__ = ["COMMON_CHOICES", "LAST_K", "RESUME_KEYS", "configure", "train"]

#: metrics.json also holds the mean of the last LAST_K evaluations (one swings by ±10 points)
LAST_K = 3
#: keys a resumed run may change (everything else is the run's own config)
RESUME_KEYS = (
    "resume",
    "stop_at",
    "collector.total_frames",
    "logger",
    "eval.interval",
    "checkpoint.interval",
    "threads",
)
COMMON_CHOICES = {"env.scenario": tuple(SCENARIOS), "logger.backend": LOGGER_BACKENDS}


def configure(
    recipe_yaml: str | Path, argv: Sequence[str], choices: Mapping[str, Sequence[Any]] = ()
) -> DictConfig:
    """The resolved config of a recipe: ``defaults.yaml`` beside it, the recipe's yaml,
    ``preset=``, the command line; or the saved config of a run to resume (only
    :data:`RESUME_KEYS` may change then). Checks the enum-like keys of ``choices``."""
    recipe_yaml = Path(recipe_yaml)
    cfg = load_config(recipe_yaml, argv, defaults="defaults.yaml")  # the shared file, then the recipe's
    if cfg.resume:
        folder = Path(cfg.resume)
        if not (folder / "config.yaml").exists():
            raise ValueError(f"bad value for 'resume': {str(folder)!r} is not a run folder (no config.yaml)")
        saved = OmegaConf.load(folder / "config.yaml")
        saved.stop_at = None
        for arg in argv:
            key = arg.split("=", 1)[0]
            if not any(key == k or key.startswith(k + ".") for k in RESUME_KEYS):
                raise ValueError(f"cannot change {key!r} when resuming; allowed: {list(RESUME_KEYS)}")
            OmegaConf.update(saved, key, OmegaConf.select(cfg, key), merge=False)
        saved.out_dir = str(folder)
        cfg = saved
    check_choices(cfg, {**COMMON_CHOICES, **dict(choices)})
    sections = ["collector"] + (["harvest"] if "harvest" in cfg else [])
    for section in sections:
        fpb, n = cfg[section].frames_per_batch, cfg[section].num_envs
        if fpb % n:
            raise ValueError(
                f"bad value for '{section}.frames_per_batch': {fpb} must be a multiple of "
                f"{section}.num_envs={n}"
            )
    return cfg


def train(cfg: DictConfig, algorithm: type[Algorithm], quiet: bool = False) -> dict[str, Any]:
    """Run ``algorithm`` under ``cfg``: the loop of Algorithm 3, shared by every recipe.

    Each round: the algorithm's extra rollouts (``before_batch``: SDA-MARL's harvest), one
    behaviour batch, storage (``process_batch``), the due updates, ``after_batch`` (exploration
    annealing), then evaluation, logging and checkpoints on their intervals. The frame budget counts
    every interaction frame (behaviour and extra rollouts). Returns ``metrics.json`` (``{}`` when
    stopped early by ``stop_at``).
    """
    name = algorithm.name
    out = Path(cfg.out_dir) if cfg.resume else run_dir(cfg.out_dir, name, cfg.env.scenario)
    save_config(cfg, out)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed)
    c = cfg.collector

    env = make_env(cfg.env, c.num_envs, cfg.seed, cfg.device)
    eval_env = make_env(cfg.env, cfg.eval.episodes, cfg.eval.seed, cfg.device)
    algo = algorithm(cfg, env)
    collector = algo.make_collector(env)
    rb = algo.make_buffer()
    learner = algo.make_learner(rb)
    sources = algo.sources(rb)

    logger = make_logger(cfg.logger.backend, out.name, out, cfg.logger.project)
    counters = {
        "frames": 0,
        "behaviour_frames": 0,
        "extra_frames": 0,
        "batches": 0,
        "next_eval": cfg.eval.interval,
        "next_checkpoint": cfg.checkpoint.interval,
        "wall_s": 0.0,  # training wall time (evaluations included), summed over resumed pieces
    }
    curve: list[dict] = []

    def checkpoint() -> None:
        save_checkpoint(
            out / "checkpoint.pt",
            {
                "counters": counters,
                "curve": curve,
                "learner": learner.state_dict(),
                "algorithm": algo.state_dict(),
                "collector": collector.state_dict(),
                "replay": None if rb is None else rb.state_dict(),
                "rng": rng_state(),
            },
        )

    if cfg.resume:
        state = load_checkpoint(out)
        learner.load_state_dict(state["learner"])
        algo.load_state_dict(state["algorithm"])
        collector.load_state_dict(state["collector"])
        if rb is not None:
            rb.load_state_dict(state["replay"])
        set_rng_state(state["rng"])
        counters, curve = state["counters"], state["curve"]
        counters.setdefault("wall_s", math.nan)  # a checkpoint from before wall time was counted

    stop = min(c.total_frames, cfg.stop_at or c.total_frames)
    bar = progress_bar(
        c.total_frames, enabled=cfg.logger.progress and not quiet, initial=counters["frames"], unit="frame"
    )
    t0, f0, last_eval = time.perf_counter(), counters["frames"], {}
    wall0 = counters["wall_s"]
    try:
        with StopOnSignal() as signals:  # SIGINT/SIGTERM: finish the batch, checkpoint, stop (resumable)
            while counters["frames"] < stop and not signals.requested:
                extra, stats = algo.before_batch(counters, rb)  # SDA-MARL: harvest (Alg. 3 line 6)
                counters["extra_frames"] += extra
                batch = collector.next()  # the behaviour policy acts (lines 7-9)
                counters["behaviour_frames"] += c.frames_per_batch
                counters["batches"] += 1
                counters["frames"] = frames = counters["behaviour_frames"] + counters["extra_frames"]
                stats.update(algo.process_batch(batch, rb))  # storage (line 10)
                if rb is not None and "beta_end" in cfg.replay:  # importance-weight exponent, annealed
                    r = cfg.replay
                    rb.beta = r.beta + (r.beta_end - r.beta) * min(1.0, frames / c.total_frames)
                logs = [learner.update(sources) for _ in range(algo.updates_due(counters, rb))]  # lines 12-23
                if logs:
                    collector.update_policy_weights_()  # worker processes act with the new weights
                stats.update(algo.after_batch(counters))
                scalars = {
                    **batch_stats(batch, cfg.eval.threshold),
                    **stats,
                    **mean_logs(logs),  # mean over the round, read back once
                    "frames/behaviour": counters["behaviour_frames"],
                    f"frames/{algo.extra_frames_name}": counters["extra_frames"],
                    "updates": learner.updates,
                    "frames_per_s": (frames - f0) / (time.perf_counter() - t0),
                }
                if rb is not None:
                    sizes = rb.size_per_source()
                    scalars.update({"buffer/source0": sizes[0], "buffer/source1": sizes[1]})
                counters["wall_s"] = wall0 + time.perf_counter() - t0
                if frames >= counters["next_eval"] or frames >= c.total_frames:
                    counters["next_eval"] += cfg.eval.interval
                    film = EvalFilm.from_config(cfg.eval, eval_env, out)  # eval.video: sdamarl/video.py
                    policy = algo.eval_policy if film is None else film.wrap(algo.eval_policy)
                    last_eval = evaluate(policy, eval_env, cfg.eval.seed, threshold=cfg.eval.threshold)
                    if film is not None:  # videos/eval_<frames>.mp4 and the loggers
                        film.publish(logger, frames)
                    curve.append({"frames": frames, "wall_s": counters["wall_s"], **last_eval})
                    scalars.update({f"eval/{k}": v for k, v in last_eval.items()})
                logger.log(scalars, frames)
                bar.update(frames - bar.n)
                bar.set_postfix(
                    reward=f"{scalars['train/reward']:.3f}",
                    acc=f"{last_eval.get('tracking_accuracy', math.nan):.1%}",
                )
                if frames >= counters["next_checkpoint"] or frames >= stop:
                    counters["next_checkpoint"] += cfg.checkpoint.interval
                    checkpoint()
            if signals.requested:  # a signal: the batch is done, save where we are
                checkpoint()
                if not quiet:
                    print(f"{signals.signal_name} received: checkpointed at {counters['frames']} frames")
    finally:
        collector.shutdown()  # worker processes (MA-A3C) stop with the run, whatever happens
        bar.close()
    if counters["frames"] < c.total_frames:  # stopped by stop_at or a signal: resumable, no final eval
        if not quiet:
            print(f"stopped at {counters['frames']} frames; resume with: resume={out}")
        return {}

    metrics = final_metrics(curve, LAST_K)  # the deterministic evaluation policy, full episodes
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (out / "curve.json").write_text(json.dumps(curve, indent=2))
    if not quiet:
        rows = {
            f"{name} (last eval)": metrics,
            f"{name} (mean of last {LAST_K})": metrics[f"mean_last_{LAST_K}"],
        }
        print(format_table({cfg.env.scenario: rows}))
        print(f"run folder: {out}")
    return metrics
