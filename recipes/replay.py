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

from envs import AUVTrackingEnv, PursuitExpert
from sdamarl.evaluation import TRACKING_THRESHOLD
from sdamarl.replay_html import replay_html
from sdamarl.runs import load_run, parse_tool_args

DEFAULTS = {
    **dict.fromkeys(("run", "policy", "scenario", "seed", "out", "device", "threads")),
    "world": 0,
    "episodes": 4,
    "max_frames": 200,
    "title": "",
}
POLICIES = ("expert", "random")


def parse(argv: list[str]) -> tuple[dict, dict]:
    args, env_over = parse_tool_args(argv, DEFAULTS, text_keys=("run", "out", "title"))
    if bool(args["run"]) == bool(args["policy"]):
        raise ValueError("give exactly one of run=<run folder> or policy=expert|random")
    if args["policy"] and args["policy"] not in POLICIES:
        raise ValueError(f"bad value for 'policy': {args['policy']!r}; allowed: {list(POLICIES)}")
    if args["run"] and args["scenario"]:
        raise ValueError("scenario= is for policy=...; a run's world changes with env.scenario=...")
    for key, low in (("episodes", 1), ("world", 0), ("max_frames", 2)):
        if isinstance(args[key], bool) or not isinstance(args[key], int) or args[key] < low:
            raise ValueError(f"bad value for {key!r}: {args[key]!r}; allowed: an integer >= {low}")
    if args["world"] >= args["episodes"]:
        raise ValueError(
            f"bad value for 'world': {args['world']}; allowed: 0..{args['episodes'] - 1} (episodes)"
        )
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
        seed = 0 if args["seed"] is None else int(args["seed"])
        scenario = args["scenario"] or overrides.pop("scenario", "2v1")
        env = AUVTrackingEnv(
            scenario=str(scenario),
            num_envs=args["episodes"],
            device=args["device"] or "cpu",
            seed=seed,
            **overrides,
        )
        torch.manual_seed(seed)  # the random policy samples from torch's global generator
        policy = PursuitExpert(env) if args["policy"] == "expert" else None
        rollout = env.rollout(env.cfg.max_steps, policy, break_when_any_done=False)
        threshold = TRACKING_THRESHOLD
        title = f"{args['policy']} policy, {scenario}, world {world}, seed {seed}"
        out = Path(args["out"] or "replay.html")
    path = replay_html(rollout, out, world, args["title"] or title, threshold, args["max_frames"])
    print(path)
    return path


if __name__ == "__main__":
    main(sys.argv[1:])
