"""The one training loop of every recipe: configure, collect, store, update, evaluate, log,
checkpoint, resume.

    cfg = configure("maddpg", argv)   # recipes/defaults.yaml + recipes/maddpg.yaml + argv, checked
    metrics = train(cfg)               # writes the run folder, returns metrics.json

    configure, main = recipe("maddpg")  # what a recipe script is (recipes/maddpg.py)

:class:`Run` holds what a run builds (worlds, algorithm, collector, buffer, learner) and one round
of the loop (:meth:`Run.round`); :func:`train` adds evaluation, logging and checkpoints around the
rounds, and ``recipes/bench_train.py`` times the same rounds.

A run folder holds ``config.yaml`` (resolved), ``logs/``, ``checkpoint.pt``, ``curve.json`` (every
evaluation) and ``metrics.json`` (the last evaluation and the mean of the last three). Resuming
(``resume=<run folder>``) rebuilds everything from the folder's own config and continues exactly.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.checkpoint import StopOnSignal

from envs.config import SCENARIOS
from sdamarl.algorithms import Algorithm, get_algorithm
from sdamarl.checkpoint import load_checkpoint, rng_state, save_checkpoint, seed_everything, set_rng_state
from sdamarl.collect import make_env
from sdamarl.config import BEFORE_IT_EXISTED, check_choices, load_config, run_dir, save_config
from sdamarl.evaluation import batch_stats, evaluate, final_metrics, format_table
from sdamarl.learner import PRECISIONS, UPDATE_PATHS, mean_logs
from sdamarl.loggers import LOGGER_BACKENDS, flat_hparams, make_logger, progress_bar
from sdamarl.video import EvalFilm

__all__ = ["COMMON_CHOICES", "LAST_K", "RESUME_KEYS", "Run", "configure", "recipe", "train"]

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
COMMON_CHOICES = {
    "env.scenario": tuple(SCENARIOS),
    "logger.backend": LOGGER_BACKENDS,
    "precision": PRECISIONS,
    "update_path": UPDATE_PATHS,
}


def algorithm_of(spec: str | Path | type[Algorithm]) -> type[Algorithm]:
    """The algorithm class of ``spec``: a registered name, a class, or a recipe yaml named after one."""
    if isinstance(spec, type):
        return spec
    name = Path(spec).stem if str(spec).endswith(".yaml") else str(spec)
    return get_algorithm(name)


def configure(spec: str | Path | type[Algorithm], argv: Sequence[str]) -> DictConfig:
    """The resolved, checked config of an algorithm (its name, class, or ``recipes/<name>.yaml``):
    ``recipes/defaults.yaml``, the algorithm's yaml, ``preset=``, the command line; or the saved
    config of a run to resume (only :data:`RESUME_KEYS` may change then). Every enum-like key is
    checked against the shared and the algorithm's own allowed values
    (:meth:`~sdamarl.algorithms.Algorithm.check_config`)."""
    cls = algorithm_of(spec)
    cfg = load_config(cls.config_path(), argv, defaults="defaults.yaml")  # the shared file, then its own
    if cfg.algorithm not in (None, cls.name):
        raise ValueError(
            f"bad value for 'algorithm': {cfg.algorithm!r}; the {cls.name} recipe runs {cls.name!r}"
        )
    cfg.algorithm = cls.name
    if cfg.resume:
        folder = Path(cfg.resume)
        if not (folder / "config.yaml").exists():
            raise ValueError(f"bad value for 'resume': {str(folder)!r} is not a run folder (no config.yaml)")
        saved = with_keys_added_since(OmegaConf.load(folder / "config.yaml"), cfg, f"resuming {folder.name}")
        saved.stop_at = None
        for arg in argv:
            key = arg.split("=", 1)[0]
            if not any(key == k or key.startswith(k + ".") for k in RESUME_KEYS):
                raise ValueError(f"cannot change {key!r} when resuming; allowed: {list(RESUME_KEYS)}")
            OmegaConf.update(saved, key, OmegaConf.select(cfg, key), merge=False)
        saved.out_dir = str(folder)
        cfg = saved
    check_config(cfg, cls)
    return cfg


def keys_added_since(saved: DictConfig, cfg: DictConfig) -> list[str]:
    """The dotted keys of ``cfg`` (the recipe's config now) that the saved config of a run lacks:
    keys added to the code after the run started."""
    have = set(flat_hparams(OmegaConf.to_container(saved, resolve=False)))
    return sorted(k for k in flat_hparams(OmegaConf.to_container(cfg, resolve=False)) if k not in have)


def with_keys_added_since(saved: DictConfig, cfg: DictConfig, what: str) -> DictConfig:
    """``saved`` with the :func:`keys_added_since` it lacks, printed after ``what``: each at the
    value that runs what the code did before the key existed (``BEFORE_IT_EXISTED``), so the run
    continues as it ran even where the default has moved since (``algo.bc_ratio``); a key that
    records no such value at its default in ``cfg`` (the project's rule: a new switch's default is
    the old behaviour). ``saved`` itself when it lacks none."""
    added = keys_added_since(saved, cfg)
    if not added:
        return saved
    known = OmegaConf.create(BEFORE_IT_EXISTED)
    recorded = flat_hparams(known)
    earlier = {k: OmegaConf.select(known, k) for k in added if k in recorded}
    base = cfg.copy()
    for key, value in earlier.items():
        OmegaConf.update(base, key, value, merge=False)
    defaults = [k for k in added if k not in earlier]
    parts = [f"their values before they existed: {earlier}"] if earlier else []
    parts += [f"their defaults: {defaults}"] if defaults else []
    print(f"{what}: keys added since it started take {'; '.join(parts)}")
    return OmegaConf.merge(base, saved)


def saved_run_config(folder: str | Path) -> DictConfig:
    """A run folder's ``config.yaml`` as its algorithm reads it today: with the keys the code gained
    since the run started at their defaults (:func:`with_keys_added_since`), so a tool can rebuild
    a run saved by an older commit (``sdamarl.runs.load_run``)."""
    folder = Path(folder)
    saved = OmegaConf.load(folder / "config.yaml")
    cls = get_algorithm(saved.get("algorithm") or "sdamarl")
    now = load_config(cls.config_path(), [], defaults="defaults.yaml")
    return with_keys_added_since(saved, now, f"loading {folder.name}")


def check_config(cfg: DictConfig, cls: type[Algorithm]) -> None:
    """The shared checks (scenario, logger backends, batch sizes) and the algorithm's own."""
    check_choices(cfg, COMMON_CHOICES)
    cls.check_config(cfg)
    sections = ["collector"] + (["harvest"] if "harvest" in cfg else [])
    for section in sections:
        fpb, n = cfg[section].frames_per_batch, cfg[section].num_envs
        if fpb % n:
            raise ValueError(
                f"bad value for '{section}.frames_per_batch': {fpb} must be a multiple of "
                f"{section}.num_envs={n}"
            )


def recipe(name: str) -> tuple[Callable[[Sequence[str]], DictConfig], Callable[[Sequence[str]], dict]]:
    """A recipe script's two functions for the algorithm ``name``: ``configure(argv)`` and
    ``main(argv)`` (configure, then :func:`train`; returns ``metrics.json``)."""
    get_algorithm(name)  # an unknown name fails at import of the recipe

    def configure_recipe(argv: Sequence[str]) -> DictConfig:
        return configure(name, argv)

    def main(argv: Sequence[str]) -> dict[str, Any]:
        return train(configure(name, argv))

    return configure_recipe, main


class Run:
    """What a run builds from its config, in a fixed order (seeds first, so a run is repeatable),
    and one round of the loop.

    Args:
        cfg: a resolved config (:func:`configure`).
        algorithm: the class (default: ``cfg.algorithm``'s).
        evaluation: also build the evaluation worlds (``eval.episodes`` of them, ``eval.seed``).
    """

    def __init__(
        self, cfg: DictConfig, algorithm: type[Algorithm] | None = None, evaluation: bool = True
    ) -> None:
        self.cfg = cfg
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        seed_everything(cfg.seed)
        c = self.c = cfg.collector
        self.env = make_env(cfg.env, c.num_envs, cfg.seed, cfg.device)
        self.eval_env = (
            make_env(cfg.env, cfg.eval.episodes, cfg.eval.seed, cfg.device) if evaluation else None
        )
        self.algo = (algorithm or get_algorithm(cfg.algorithm))(cfg, self.env)
        self.collector = self.algo.make_collector(self.env)
        self.rb = self.algo.make_buffer()
        self.learner = self.algo.make_learner(self.rb)
        self.sources = self.algo.sources(self.rb)
        self.counters: dict[str, Any] = {
            "frames": 0,
            "behaviour_frames": 0,
            "extra_frames": 0,
            "batches": 0,
            "next_eval": cfg.eval.interval,
            "next_checkpoint": cfg.checkpoint.interval,
            "wall_s": 0.0,  # training wall time (evaluations included), summed over resumed pieces
        }
        self.update_s = 0.0  # time spent in gradient updates (recipes/bench_train.py reads it)

    def round(self) -> tuple[TensorDictBase, dict[str, float], list[dict]]:
        """One round of Algorithm 3: the algorithm's extra rollouts (``before_batch``: SDA-MARL's
        harvest, line 6), one behaviour batch (lines 7-9), storage (``store``, line 10), the due
        updates (lines 12-23), the new weights to the collector, ``after_batch`` (exploration
        annealing). The frame counter counts every interaction frame (behaviour and extra), unless
        the algorithm keeps its extra frames out of the budget (``extra_frames_in_budget``).
        Returns the batch, the algorithm's scalars and the updates' logs."""
        algo, rb, counters = self.algo, self.rb, self.counters
        extra, stats = algo.before_batch(counters, rb)
        counters["extra_frames"] += extra
        batch = self.collector.next()
        counters["behaviour_frames"] += self.c.frames_per_batch
        counters["batches"] += 1
        extra_in_budget = counters["extra_frames"] if algo.extra_frames_in_budget else 0
        counters["frames"] = counters["behaviour_frames"] + extra_in_budget
        stats.update(algo.store(batch, rb, counters))
        t = time.perf_counter()
        logs = [self.learner.update(self.sources) for _ in range(algo.updates_due(counters, rb))]
        self.update_s += time.perf_counter() - t
        if logs:
            self.collector.update_policy_weights_()  # worker processes act with the new weights
        stats.update(algo.after_batch(counters))
        return batch, stats, logs

    def state_dict(self, curve: list[dict]) -> dict[str, Any]:
        return {
            "counters": self.counters,
            "curve": curve,
            "learner": self.learner.state_dict(),
            "algorithm": self.algo.state_dict(),
            "collector": self.collector.state_dict(),
            "replay": None if self.rb is None else self.rb.state_dict(),
            "rng": rng_state(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> list[dict]:
        """Restore a checkpoint; returns its curve."""
        self.learner.load_state_dict(state["learner"])
        self.algo.load_state_dict(state["algorithm"])
        self.collector.load_state_dict(state["collector"])
        if self.rb is not None:
            self.rb.load_state_dict(state["replay"])
        set_rng_state(state["rng"])
        self.counters = state["counters"]
        self.counters.setdefault("wall_s", math.nan)  # a checkpoint from before wall time was counted
        return state["curve"]


def train(cfg: DictConfig, algorithm: type[Algorithm] | None = None, quiet: bool = False) -> dict[str, Any]:
    """Run ``algorithm`` (default: ``cfg.algorithm``'s class) under ``cfg``: the loop of
    Algorithm 3, shared by every recipe.

    Rounds of :meth:`Run.round`, then evaluation, logging and checkpoints on their intervals. The
    frame budget counts every interaction frame (behaviour and extra rollouts). Returns
    ``metrics.json`` (``{}`` when stopped early by ``stop_at`` or a signal).
    """
    cls = algorithm or get_algorithm(cfg.algorithm)
    name = cls.name
    out = Path(cfg.out_dir) if cfg.resume else run_dir(cfg.out_dir, name, cfg.env.scenario)
    save_config(cfg, out)
    run = Run(cfg, cls)
    algo, c = run.algo, cfg.collector
    logger = make_logger(cfg.logger.backend, out.name, out, cfg.logger.project)
    curve: list[dict] = []

    def checkpoint() -> None:
        save_checkpoint(out / "checkpoint.pt", run.state_dict(curve))

    if cfg.resume:
        curve = run.load_state_dict(load_checkpoint(out))
    counters = run.counters

    stop = min(c.total_frames, cfg.stop_at or c.total_frames)
    bar = progress_bar(
        c.total_frames, enabled=cfg.logger.progress and not quiet, initial=counters["frames"], unit="frame"
    )
    t0, f0, last_eval = time.perf_counter(), counters["frames"], {}
    wall0 = counters["wall_s"]
    try:
        with StopOnSignal() as signals:  # SIGINT/SIGTERM: finish the batch, checkpoint, stop (resumable)
            while counters["frames"] < stop and not signals.requested:
                batch, stats, logs = run.round()
                frames = counters["frames"]
                scalars = {
                    **batch_stats(batch, cfg.eval.threshold),
                    **stats,
                    **mean_logs(logs),  # mean over the round, read back once
                    "frames/behaviour": counters["behaviour_frames"],
                    f"frames/{algo.extra_frames_name}": counters["extra_frames"],
                    "updates": run.learner.updates,
                    "frames_per_s": (frames - f0) / (time.perf_counter() - t0),
                }
                counters["wall_s"] = wall0 + time.perf_counter() - t0
                if frames >= counters["next_eval"] or frames >= c.total_frames:
                    counters["next_eval"] += cfg.eval.interval
                    film = EvalFilm.from_config(cfg.eval, run.eval_env, out)  # eval.video: sdamarl/video.py
                    policy = algo.eval_policy if film is None else film.wrap(algo.eval_policy)
                    last_eval = evaluate(policy, run.eval_env, cfg.eval.seed, threshold=cfg.eval.threshold)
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
        run.collector.shutdown()  # worker processes (MA-A3C) stop with the run, whatever happens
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
