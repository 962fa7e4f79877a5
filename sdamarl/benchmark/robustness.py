"""Robustness of a trained policy: its evaluation on worlds it was not trained on (not in the paper).

    python -m sdamarl.benchmark.robustness <run folder> [--current=0,0.5,1,2,3] [--sonar-noise=2]
        [--episodes=64] [--threads=1]

Conditions: the ocean current scaled by each factor of ``--current`` (x the run's own
``current_strength``), and every sonar measurement SD (range, range fraction, azimuth, elevation)
scaled by each factor of ``--sonar-noise``. Every condition faces the same ``episodes`` worlds
(the run's evaluation seed). Writes ``robustness.json`` into the run folder:
``{"current_x2.0": <tracking metrics>, "sonar_noise_x2.0": ..., ...}``.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path

import torch
from omegaconf import OmegaConf

from envs.config import build_world_config
from sdamarl.evaluation import evaluate
from sdamarl.runs import load_run

__all__ = ["SONAR_NOISE_KEYS", "conditions", "evaluate_robustness"]

#: the sonar's measurement SDs that ``sonar_noise`` scales (envs.config.SonarParams)
SONAR_NOISE_KEYS = ("range_noise", "range_noise_fraction", "azimuth_noise_deg", "elevation_noise_deg")


def conditions(
    env_cfg: dict, current: Sequence[float] = (), sonar_noise: Sequence[float] = ()
) -> dict[str, dict]:
    """``{name: world overrides}`` of each condition for a run whose ``env`` section is ``env_cfg``."""
    for name, values in (("current", current), ("sonar_noise", sonar_noise)):
        bad = [v for v in values if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0)]
        if bad:
            raise ValueError(f"bad {name} factors {bad}: each must be a finite number >= 0")
    env_cfg = dict(env_cfg)
    scenario = env_cfg.pop("scenario", None)
    world = build_world_config(scenario, **{k: v for k, v in env_cfg.items() if k != "compile_physics"})
    out: dict[str, dict] = {}
    for f in current:
        out[f"current_x{float(f)}"] = {"current_strength": world.current_strength * float(f)}
    for f in sonar_noise:
        out[f"sonar_noise_x{float(f)}"] = {
            "sonar": {k: getattr(world.sonar, k) * float(f) for k in SONAR_NOISE_KEYS}
        }
    return out


def evaluate_robustness(
    folder: str | Path,
    current: Sequence[float] = (0.0, 0.5, 1.0, 2.0, 3.0),
    sonar_noise: Sequence[float] = (2.0,),
    episodes: int = 64,
) -> dict[str, dict[str, float]]:
    """The run's deterministic policy under every condition; writes ``robustness.json``."""
    folder = Path(folder)
    run = load_run(folder, episodes=episodes)  # the checkpoint is read once
    env_cfg = OmegaConf.to_container(run.cfg.env, resolve=True)
    results = {}
    for name, overrides in conditions(env_cfg, current, sonar_noise).items():
        env = run.world(overrides)
        results[name] = evaluate(run.policy, env, run.seed, threshold=run.threshold)
    (folder / "robustness.json").write_text(json.dumps(results, indent=2))
    return results


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError as e:
        raise ValueError(f"bad factor list {text!r}: comma-separated numbers, e.g. 0,0.5,1") from e


def main(argv: Sequence[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("folder")
    p.add_argument("--current", default="0,0.5,1,2,3")
    p.add_argument("--sonar-noise", default="2")
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--threads", type=int, default=None)
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    return evaluate_robustness(args.folder, _floats(args.current), _floats(args.sonar_noise), args.episodes)


if __name__ == "__main__":
    main()
