"""Evaluate the scripted pursuit expert and a random policy on every scenario.

    python recipes/expert.py [num_envs=64] [scenarios=[2v1,8v3]] [env.current_strength=0.5] ...

Prints the metrics table, writes ``metrics.json``, the resolved ``config.yaml`` and one 3-D
trajectory PNG per scenario into the run folder.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envs import AUVTrackingEnv, PursuitExpert
from sdamarl.config import load_config, run_dir, save_config
from sdamarl.evaluation import format_table, tracking_metrics
from sdamarl.loggers import progress_bar
from sdamarl.plotting import plot_trajectories_3d

POLICIES = ("expert", "random")


def main(argv: list[str]) -> dict:
    cfg = load_config(Path(__file__).with_name("expert.yaml"), argv)
    bad = [p for p in cfg.policies if p not in POLICIES]
    if bad:
        raise ValueError(f"unknown policies {bad}; allowed: {list(POLICIES)}")
    out = run_dir(cfg.out_dir, "expert", "all")
    save_config(cfg, out)
    torch.manual_seed(cfg.seed)
    world_kwargs = OmegaConf.to_container(cfg.env, resolve=True)
    steps = world_kwargs.get("max_steps", 400)
    results: dict[str, dict[str, dict[str, float]]] = {}
    bar = progress_bar(len(cfg.scenarios) * len(cfg.policies) * steps, unit="step", desc="evaluating")
    for scenario in cfg.scenarios:
        env = AUVTrackingEnv(
            scenario=scenario, num_envs=cfg.num_envs, device=cfg.device, seed=cfg.seed, **world_kwargs
        )
        for name in cfg.policies:
            env.set_seed(cfg.seed)  # both policies face the same worlds
            bar.set_postfix(scenario=scenario, policy=name)
            policy = PursuitExpert(env) if name == "expert" else None
            rollout = env.rollout(steps, policy, break_when_any_done=False, callback=lambda *_: bar.update(1))
            results.setdefault(scenario, {})[name] = tracking_metrics(rollout, cfg.threshold)
            if cfg.figures and name == "expert":
                plot_trajectories_3d(
                    rollout,
                    out / f"trajectories_{scenario}.png",
                    title=f"{scenario}: scripted pursuit expert, world 0",
                    obstacles=_obstacles(rollout),
                )
    bar.update(bar.total - bar.n)
    bar.close()
    print(format_table(results))
    (out / "metrics.json").write_text(json.dumps(results, indent=2))
    print(f"run folder: {out}")
    return results


def _obstacles(rollout):
    if "obstacles" not in rollout.keys():
        return None
    first = rollout[0, 0]
    centres = first["obstacles", "position"].cpu().numpy()
    return centres, first["obstacles", "radius"].squeeze(-1).cpu().numpy()


if __name__ == "__main__":
    main(sys.argv[1:])
