"""Write an interactive 3-D replay (one self-contained HTML file) of one evaluation episode.

    python recipes/replay.py run=<run folder> [world=0] [episodes=4] [seed=...] [out=...] [env.<key>=...]
    python recipes/replay.py policy=expert [scenario=2v1] [world=0] [episodes=4] [seed=0] [out=replay.html]

With ``run=`` the run's deterministic evaluation policy (``sdamarl.runs.load_run``) drives
``episodes`` worlds (seed: the run's ``eval.seed`` unless given) and the file goes to
``<run folder>/replay.html``; with ``policy=expert|random`` the scripted pursuit expert or a random
policy flies ``scenario`` (no trained run needed) and the file goes to ``replay.html``. ``world``
picks the world shown; ``max_frames`` (200) caps the slider's frames. Prints the file's path.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envs import PursuitExpert
from sdamarl.evaluation import TRACKING_THRESHOLD
from sdamarl.replay_html import replay_html
from sdamarl.runs import check_tool_args, load_run, parse_tool_args, scripted_world

DEFAULTS = {
    **dict.fromkeys(("run", "policy", "scenario", "seed", "out", "device", "threads")),
    "world": 0,
    "episodes": 4,
    "max_frames": 200,
    "title": "",
}


def parse(argv: list[str]) -> tuple[dict, dict]:
    args, env_over = parse_tool_args(argv, DEFAULTS, text_keys=("run", "out", "title"))
    check_tool_args(args, {"episodes": 1, "world": 0, "max_frames": 2})
    return args, env_over


def main(argv: list[str]) -> Path:
    args, env_over = parse(argv)
    if args["threads"]:
        torch.set_num_threads(int(args["threads"]))
    overrides = env_over
    world = args["world"]
    if args["run"]:
        run = load_run(args["run"], args["episodes"], args["seed"], overrides, args["device"])
        with torch.no_grad():
            rollout, threshold = run.rollout(), run.threshold
        title = f"{run.algorithm}@{run.frames} frames, {run.cfg.env.scenario}, world {world}, seed {run.seed}"
        out = Path(args["out"] or run.folder / "replay.html")
    else:
        env, seed = scripted_world(args, overrides)
        policy = PursuitExpert(env) if args["policy"] == "expert" else None
        rollout = env.rollout(env.cfg.max_steps, policy, break_when_any_done=False)
        threshold = TRACKING_THRESHOLD
        title = f"{args['policy']} policy, {env.scenario}, world {world}, seed {seed}"
        out = Path(args["out"] or "replay.html")
    path = replay_html(rollout, out, world, args["title"] or title, threshold, args["max_frames"])
    print(path)
    return path


if __name__ == "__main__":
    main(sys.argv[1:])
