"""The benchmark's reference rows: the scripted pursuit expert and a random policy on the very
worlds every cell of a scenario is evaluated on (the recipes' evaluation seed and world config).

    metrics = reference_metrics("2v1", ["env.max_steps=20"])   # {"expert": {...}, "random": {...}}
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import torch

from envs import PursuitExpert
from sdamarl.benchmark.cells import REPO
from sdamarl.collect import make_env
from sdamarl.evaluation import episode_metrics, summarize, tracking_metrics
from sdamarl.loop import configure

__all__ = ["reference_metrics", "write_references"]


def reference_metrics(scenario: str, overrides: Sequence[str] = ()) -> dict[str, dict[str, float]]:
    """Expert and random on ``scenario``'s evaluation worlds under the cells' ``env.*``/``eval.*``
    overrides (the other overrides do not change the worlds): each cell's evaluation metrics
    (:func:`tracking_metrics`), their SD over episodes (``<key>_sd``) and the episode count."""
    world = [o for o in overrides if o.split("=", 1)[0].split(".")[0] in ("env", "eval", "device")]
    cfg = configure(REPO / "recipes" / "maddpg.yaml", [f"env.scenario={scenario}", *world])
    env = make_env(cfg.env, cfg.eval.episodes, cfg.eval.seed, cfg.device)
    out = {}
    for name, policy in (("expert", PursuitExpert(env)), ("random", None)):
        env.set_seed(cfg.eval.seed)
        with torch.no_grad():
            rollout = env.rollout(cfg.env.max_steps, policy, break_when_any_done=False)
        per_episode = summarize(episode_metrics(rollout, cfg.eval.threshold))
        out[name] = {
            **tracking_metrics(rollout, cfg.eval.threshold),  # what every cell's evaluation reports
            **{k: v for k, v in per_episode.items() if k.endswith("_sd")},  # SD over episodes
            "episodes": int(cfg.eval.episodes),
        }
    return out


def write_references(root: str | Path, scenarios: Sequence[str], overrides: Sequence[str] = ()) -> list[str]:
    """``reference/<scenario>/metrics.json`` for each scenario that has none yet; returns the new."""
    new = []
    for sc in scenarios:
        path = Path(root) / "reference" / sc / "metrics.json"
        if path.exists():
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(reference_metrics(sc, overrides), indent=2))
        new.append(sc)
    return new
