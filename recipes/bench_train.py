"""Training throughput of every algorithm in the registry, and SDA-MARL's diffusion-step sweep, in one run.

    python recipes/bench_train.py                                # every algorithm + the T sweep
    python recipes/bench_train.py --algorithms maddpg sdamarl --steps 5 --frames 4096 env.scenario=8v3
    python recipes/bench_train.py --profile maddpg               # where one update's time goes
    python recipes/bench_train.py --compile eager                # skip the compiled rows

For each variant: env-frames/s and updates/s of the recipe's own collect-store-update round (its
default schedule; harvest rounds included for SDA-MARL), the median time of one update and, for
SDA-MARL, of one diffusion action sample (a DDPM chain of T steps for all worlds). The T sweep runs
SDA-MARL at T = 5, 10, 20, 50 with the diffusion agents updated at every update as in the paper
(``algo.diffusion_interval=1``), beside the default recipe. Each algorithm runs eager and with
``compile=true`` (each update step's loss under ``torch.compile``; ``vs eager``: updates/s of the
compiled row over the eager one). The frames/s of MADDPG is the peer (``vs MADDPG``). Run it on
an idle machine: anything running beside it changes every figure.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.algorithms import ALGORITHMS
from sdamarl.loop import Run, configure

HERE = Path(__file__).resolve().parent


def _median_time(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


class Round:
    """A recipe's pieces and its round, as :func:`sdamarl.loop.train` runs them
    (:class:`sdamarl.loop.Run`), without evaluation, logging or checkpoints."""

    def __init__(self, name: str, overrides: list[str]) -> None:
        cfg = configure(name, overrides)
        self.run = Run(cfg, evaluation=False)
        self.c, self.algo, self.rb = cfg.collector, self.run.algo, self.run.rb
        self.learner, self.collector = self.run.learner, self.run.collector

    def update(self) -> None:
        self.learner.update(self.run.sources)

    def __call__(self) -> tuple[int, float, int]:
        """One round: ``(frames, seconds spent in updates, updates)``."""
        frames, spent, updates = self.run.counters["frames"], self.run.update_s, self.learner.updates
        self.run.round()
        return (
            self.run.counters["frames"] - frames,
            self.run.update_s - spent,
            self.learner.updates - updates,
        )


def bench_variant(name: str, overrides: list[str], frames: int, repeats: int) -> dict[str, float]:
    """Run ``name``'s round until ``frames`` frames after its first update, timing the rounds and
    the updates within them."""
    torch._dynamo.reset()  # each variant compiles afresh (dynamo's cache is per code object)
    run = Round(name, overrides)
    try:
        while run.learner.updates == 0:  # fill the buffer to S_min / compile (not timed)
            run()
        t0, done, updates, update_time = time.perf_counter(), 0, 0, 0.0
        while done < frames:
            f, spent, n = run()
            done, update_time, updates = done + f, update_time + spent, updates + n
        wall = time.perf_counter() - t0
        out = {
            "frames_per_s": done / wall,
            "updates_per_s": updates / update_time if updates else math.nan,
            "update_ms": math.nan,
            "sample_ms": math.nan,
        }
        if not run.algo.on_policy:  # an on-policy source is a finite set of minibatches per batch
            out["update_ms"] = 1e3 * _median_time(run.update, repeats)
        policy = getattr(run.algo, "policy", None)
        if policy is not None and run.rb is not None:
            obs = run.rb.sample(run.c.num_envs)["agents", "observation"]
            with torch.no_grad():
                out["sample_ms"] = 1e3 * _median_time(lambda: policy.sample(obs), repeats)
    finally:
        run.collector.shutdown()
    return out


def profile_updates(name: str, overrides: list[str], updates: int = 50) -> None:
    """Top operators by self CPU time over ``updates`` updates of ``name`` (after filling its
    buffer and a few warm-up updates)."""
    from torch.profiler import ProfilerActivity, profile

    run = Round(name, overrides)
    try:
        if run.algo.on_policy:
            raise SystemExit("--profile times replay updates; on-policy sources are finite per batch")
        while run.learner.updates < 5:
            run()
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            t0 = time.perf_counter()
            for _ in range(updates):
                run.update()
            wall = time.perf_counter() - t0
    finally:
        run.collector.shutdown()
    print(
        f"{name}: {1e3 * wall / updates:.2f} ms per update under the profiler "
        f"({torch.get_num_threads()} threads)"
    )
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=25))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--algorithms", nargs="+", default=sorted(ALGORITHMS), help="registry names")
    p.add_argument("--steps", nargs="*", type=int, default=[5, 10, 20, 50], help="SDA-MARL sweep: T")
    p.add_argument("--frames", type=int, default=8192, help="timed frames per variant")
    p.add_argument("--repeats", type=int, default=10, help="repeats of the single-call timings")
    p.add_argument("--profile", metavar="ALGORITHM", help="profile 50 updates of one algorithm instead")
    p.add_argument(
        "--compile",
        choices=("eager", "compiled", "both"),
        default="both",
        help="algorithm rows eager (compile=false), compiled (compile=true) or both (the T sweep: eager)",
    )
    p.add_argument("overrides", nargs="*", help="config overrides for every variant, e.g. env.scenario=4v2")
    args = p.parse_args(argv)
    extra = [*args.overrides, "logger.progress=false"]
    if args.profile:
        profile_updates(args.profile, extra)
        return
    names = sorted(args.algorithms, key=lambda n: n != "maddpg")  # the peer first
    modes = {"eager": [False], "compiled": [True], "both": [False, True]}[args.compile]
    variants = [
        (f"{name} compiled" if c else name, name, ["compile=true"] if c else [])
        for name in names
        for c in modes
    ]
    variants += [
        (
            f"sdamarl T={t} diffusion_interval=1",
            "sdamarl",
            [f"algo.diffusion_steps={t}", "algo.diffusion_interval=1"],
        )
        for t in args.steps
    ]
    threads = next((o.split("=", 1)[1] for o in reversed(extra) if o.startswith("threads=")), None)
    threads = threads or torch.get_num_threads()  # a threads= override applies when each variant's run starts
    print(f"{threads} threads, {args.frames} timed frames per variant, overrides: {extra}")
    cols = (
        "variant",
        "frames/s",
        "updates/s",
        "1 update (ms)",
        "1 sample (ms)",
        "frames/s vs MADDPG",
        "updates/s vs eager",
    )
    print(" | ".join(f"{c:>18}" for c in cols))
    peer, eager = None, {}
    for label, name, o in variants:
        r = bench_variant(name, [*extra, *o], args.frames, args.repeats)
        if name == "maddpg" and not o:
            peer = r["frames_per_s"]
        if not o:
            eager[name] = r["updates_per_s"]
        compiled = o == ["compile=true"] and name in eager
        cells = [
            label,
            f"{r['frames_per_s']:.0f}",
            f"{r['updates_per_s']:.1f}",
            f"{r['update_ms']:.1f}",
            f"{r['sample_ms']:.2f}",
            f"{r['frames_per_s'] / peer:.2f}" if peer else "–",
            f"{r['updates_per_s'] / eager[name]:.2f}" if compiled else "–",
        ]
        print(" | ".join(f"{c:>18}" for c in cells), flush=True)


if __name__ == "__main__":
    main()
