"""The cost of filming an evaluation episode (``eval.video``), on one thread.

    python recipes/bench_render.py                            # 400 decisions, 2v1 and 8v3
    python recipes/bench_render.py --scenarios 4v2 --steps 100 --repeats 3 --eval-worlds 0

The scripted expert flies one world for ``--steps`` decisions; its world states are kept. Each timed
run then films them as an evaluation does (``sdamarl.video.EvalFilm``: ``env.render`` and the
palette frame kept, one per decision), writes the mp4 and encodes TensorBoard's GIF. Median of
``--repeats`` runs after one warm-up. For scale, the last columns time one evaluation of the
default recipes (``--eval-worlds`` worlds, the same decisions, the expert as the policy, physics
compiled as the recipes' ``auto`` does; median of 2 after a warm-up) and the filming's share of it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envs import AUVTrackingEnv, PursuitExpert
from sdamarl.evaluation import evaluate
from sdamarl.video import EvalFilm, gif_bytes, write_video

COLUMNS = [
    "scenario",
    "frames",
    "render s",
    "ms/frame",
    "mp4 s",
    "mp4 MB",
    "gif s",
    "gif MB",
    "film s",
    "eval s",
    "film / eval",
]


def _median(run, repeats: int) -> float:
    run()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def world_states(scenario: str, steps: int) -> tuple[AUVTrackingEnv, list[dict]]:
    """One world flown by the expert: its state before each of ``steps`` decisions."""
    env = AUVTrackingEnv(scenario=scenario, num_envs=1, seed=0, max_steps=steps)
    expert = PursuitExpert(env)
    td = env.reset()
    states = []
    with torch.no_grad():
        for _ in range(steps):
            states.append(env.get_world_state())
            td = env.step(expert(td))["next"]
    return env, states


def bench(scenario: str, steps: int, repeats: int, eval_worlds: int, folder: Path) -> list:
    env, states = world_states(scenario, steps)
    film = EvalFilm(env, folder, fps=20)
    sizes = {}

    def shoot():
        film.frames = []
        for state in states:
            env.set_world_state(state)
            film.shoot()

    def mp4():
        sizes["mp4"] = write_video(film.frames, folder / "bench.mp4", film.fps).stat().st_size

    def gif():
        sizes["gif"] = len(gif_bytes(film.frames, film.fps))

    render_s = _median(shoot, repeats)
    mp4_s, gif_s = _median(mp4, repeats), _median(gif, repeats)
    film_s = render_s + mp4_s + gif_s
    row = [scenario, len(film.frames), render_s, 1000 * render_s / steps, mp4_s, sizes["mp4"] / 1e6]
    row += [gif_s, sizes["gif"] / 1e6, film_s]
    if eval_worlds:
        eval_env = AUVTrackingEnv(scenario=scenario, num_envs=eval_worlds, seed=0, max_steps=steps)
        expert = PursuitExpert(eval_env)
        eval_s = _median(lambda: evaluate(expert, eval_env, seed=1), 2)
        row += [eval_s, film_s / eval_s]
    else:
        row += [float("nan"), float("nan")]
    return row


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenarios", nargs="+", default=["2v1", "8v3"])
    p.add_argument("--steps", type=int, default=400, help="decisions filmed (frames)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--eval-worlds", type=int, default=128, help="worlds of the evaluation timed (0: none)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(
        f"filming {args.steps} decisions of one world, {args.threads} thread(s), median of "
        f"{args.repeats} after a warm-up; film = render + mp4 + gif (TensorBoard)"
    )
    print(" | ".join(f"{c:>11}" for c in COLUMNS))
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in args.scenarios:
            row = bench(scenario, args.steps, args.repeats, args.eval_worlds, Path(tmp))
            cells = [c if isinstance(c, str | int) else f"{c:.2f}" for c in row]
            print(" | ".join(f"{c!s:>11}" for c in cells), flush=True)


if __name__ == "__main__":
    main()
