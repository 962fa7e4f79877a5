"""The benchmark's reference rows: the scripted pursuit expert and a random policy on the very
worlds every cell of a scenario is evaluated on (the recipes' evaluation seed and world config).

    metrics = reference_metrics("2v1", ["env.max_steps=20"])   # {"expert": {...}, "random": {...}}
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from envs import PursuitExpert
from sdamarl.benchmark.cells import REPO
from sdamarl.loop import configure
from sdamarl.trainer import evaluate, make_env

__all__ = ["reference_metrics", "write_references"]


def reference_metrics(scenario: str, overrides: Sequence[str] = ()) -> dict[str, dict[str, float]]:
    """Expert and random on ``scenario``'s evaluation worlds under the cells' ``env.*``/``eval.*``
    overrides (the other overrides do not change the worlds)."""
    world = [o for o in overrides if o.split("=", 1)[0].split(".")[0] in ("env", "eval", "device")]
    cfg = configure(REPO / "recipes" / "maddpg.yaml", [f"env.scenario={scenario}", *world])
    env = make_env(cfg.env, cfg.eval.episodes, cfg.eval.seed, cfg.device)
    thr = cfg.eval.threshold
    return {
        "expert": evaluate(PursuitExpert(env), env, cfg.eval.seed, threshold=thr),
        "random": evaluate(None, env, cfg.eval.seed, threshold=thr),
    }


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
