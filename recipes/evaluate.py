"""Evaluate a trained run of any recipe: load its checkpoint and print the metrics table.

    python recipes/evaluate.py run=<run folder> [env.scenario=4v2] [seed=7] [episodes=64] [env.<key>=...]

The run's deterministic evaluation policy (its algorithm's ``eval_policy``) drives ``episodes``
worlds for one full episode each (the run's own world config unless overridden; the scenario
must have the same agent count and observation size as the trained one). The scripted expert
and a random policy face the same worlds for reference (``baselines=false`` skips them).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envs import PursuitExpert
from sdamarl.evaluation import evaluate, format_table
from sdamarl.runs import load_run, parse_tool_args

DEFAULTS = {
    "run": None,
    "seed": None,
    "episodes": None,
    "baselines": True,
    "device": None,
    "threads": None,
    "out": None,
}


def parse(argv: list[str]) -> tuple[dict, dict]:
    args, env_over = parse_tool_args(argv, DEFAULTS)
    if not args["run"]:
        raise ValueError("missing run=<run folder> (a folder written by recipes/sdamarl.py)")
    return args, env_over


def main(argv: list[str]) -> dict:
    args, env_over = parse(argv)
    if args["threads"]:
        torch.set_num_threads(int(args["threads"]))
    run = load_run(args["run"], args["episodes"], args["seed"], env_over, args["device"])
    policies = {f"{run.algorithm}@{run.frames}": run.policy}
    if args["baselines"]:
        policies.update(expert=PursuitExpert(run.env), random=None)
    scenario = run.cfg.env.scenario
    results = {
        scenario: {n: evaluate(p, run.env, run.seed, threshold=run.threshold) for n, p in policies.items()}
    }
    print(format_table(results))
    if args["out"]:
        Path(args["out"]).write_text(json.dumps(results, indent=2))
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
