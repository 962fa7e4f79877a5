"""Film one evaluation episode as a video (mp4, or gif without an encoder): a trained run or a
scripted policy.

    python recipes/film.py run=<run folder> [world=0] [episodes=4] [seed=...] [out=...] [env.<key>=...]
    python recipes/film.py policy=expert [scenario=4v2] [world=0] [episodes=1] [seed=0] [out=film.mp4]
    python recipes/film.py policy=expert scenario=4v2 png=frame.png frame=150   # one frame as a PNG

With ``run=`` the run's deterministic evaluation policy (``sdamarl.runs.load_run``) drives
``episodes`` worlds (seed: the run's ``eval.seed`` unless given) and the video goes to
``<run folder>/videos/film_world<world>.mp4``; with ``policy=expert|random`` the scripted pursuit
expert or a random policy flies ``scenario`` and the video goes to ``film.mp4``. ``world`` picks the
world filmed, ``focus`` an AUV to follow (``agent_index_focus``), ``fps`` the frame rate (20).
``png=<path>`` also writes frame ``frame`` (a decision index) as a PNG. Prints the paths written.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envs import AUVTrackingEnv, PursuitExpert
from sdamarl.evaluation import evaluate
from sdamarl.runs import check_tool_args, load_run, parse_tool_args, scripted_world
from sdamarl.video import EvalFilm, write_video

DEFAULTS = {
    **dict.fromkeys(("run", "policy", "scenario", "seed", "out", "png", "device", "threads", "focus")),
    "world": 0,
    "episodes": None,
    "fps": 20,
    "frame": 0,
}


def parse(argv: list[str]) -> tuple[dict, dict]:
    args, env_over = parse_tool_args(argv, DEFAULTS, text_keys=("run", "out", "png"))
    if args["episodes"] is None:
        args["episodes"] = 4 if args["run"] else 1
    check_tool_args(args, {"episodes": 1, "world": 0, "frame": 0})
    return args, env_over


def main(argv: list[str]) -> list[Path]:
    args, env_over = parse(argv)
    if args["threads"]:
        torch.set_num_threads(int(args["threads"]))
    if args["run"]:
        run = load_run(args["run"], args["episodes"], args["seed"], env_over, args["device"])
        env, policy, seed = run.env, run.policy, run.seed
        out = Path(args["out"] or run.folder / "videos" / f"film_world{args['world']}.mp4")
    else:
        env, seed = scripted_world(args, env_over)
        policy = PursuitExpert(env) if args["policy"] == "expert" else _Random(env)
        out = Path(args["out"] or "film.mp4")
    film = EvalFilm(env, out.parent, fps=float(args["fps"]), world=args["world"], focus=args["focus"])
    with torch.no_grad():
        evaluate(film.wrap(policy), env, seed)  # the evaluation's own worlds and rollout
    written = []
    if args["png"]:
        if args["frame"] >= len(film.frames):
            raise ValueError(f"bad value for 'frame': {args['frame']}; allowed: 0..{len(film.frames) - 1}")
        png = Path(args["png"])
        png.parent.mkdir(parents=True, exist_ok=True)
        film.frames[args["frame"]].convert("RGB").save(png, optimize=True)
        written.append(png)
    written.insert(0, write_video(film.frames, out, film.fps))
    for path in written:
        print(path)
    return written


class _Random:
    """Uniform random actions (torch's global generator), as ``env.rollout(policy=None)`` acts."""

    def __init__(self, env: AUVTrackingEnv):
        self.env = env

    def __call__(self, td):
        return td.update(self.env.full_action_spec.rand())


if __name__ == "__main__":
    main(sys.argv[1:])
