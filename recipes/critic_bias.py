"""How far a trained run's critic is from the returns its own policy earns.

    python recipes/critic_bias.py runs=<folder>[,<folder>...] [episodes=32] [seed=...] [tol=0.01]

Each run's deterministic policy drives ``episodes`` worlds for one episode (its evaluation worlds,
as ``recipes/evaluate.py``); along those rollouts the critic its critic step trains gives
Q_k(s_t, π(s_t)) for every head k, and the rewards give the discounted return G_t with the run's
``algo.gamma``. Over the steps at least H before the episode's end (γ^H ≤ ``tol``, so the cut
return misses at most ``tol`` × max|r| / (1 − γ)), it prints one row per run: mean Q, mean min_k Q,
mean G, the bias mean(min_k Q − G) (> 0: overestimation), relative to mean|G|, and the correlation
of min_k Q with G (:func:`sdamarl.diagnostics.critic_return_bias`); then per arm (a benchmark
cell ``.../<group>/<scenario>/seed<k>`` is an arm's run) the mean ± SD over its runs.

Why: the w/o-BC-term arm of the SDA-MARL ablation keeps the labelled source-1 rows in the normal
agents' critic batches, the approaching steps of the harvest only, a selection on the outcome;
this asks whether that leaves the critic overestimating (docs/sdamarl_diagnosis.md). Works for any
run whose critic step trains a Q(s, a): SDA-MARL, MADDPG, MATD3, MASAC, DSBM. Each item of
``runs`` may be a glob (``runs='cells/sdamarl/2v1/seed*'``).
"""

from __future__ import annotations

import glob
import json
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.diagnostics import critic_return_bias
from sdamarl.networks import ACTION_KEY, OBS_KEY, trained_q_values
from sdamarl.runs import LoadedRun, load_run, parse_tool_args

DEFAULTS = {
    "runs": None,
    "episodes": 32,
    "seed": None,
    "tol": 0.01,
    "device": None,
    "threads": None,
    "out": None,
}
COLUMNS = ("q_mean", "q_min_mean", "return_mean", "bias", "relative_bias", "corr", "rows")


def critic_loss(model) -> torch.nn.Module:
    """The loss module of a run's (normal agents') critic step: SDA-MARL's ``critic_loss``, the
    one ``loss`` of the baselines."""
    for name in ("critic_loss", "loss"):
        loss = getattr(model, name, None)
        if loss is not None and any(
            hasattr(loss, k) for k in ("qvalue_network_params", "value_network_params")
        ):
            return loss
    raise ValueError(f"{type(model).__name__} has no Q critic loss (critic_loss or loss with a Q network)")


def run_bias(run: LoadedRun, tol: float) -> dict[str, float]:
    """:func:`critic_return_bias` of ``run``'s critic on one deterministic episode per world."""
    rollout = run.rollout()
    obs, action = rollout.get(OBS_KEY), rollout.get(ACTION_KEY)
    key = run.env.reward_key
    reward = rollout.get(("next", *key) if isinstance(key, tuple) else ("next", key))  # [B, T, N, 1]
    with torch.no_grad():
        q = trained_q_values(critic_loss(run.model), obs, action)
    return critic_return_bias(q, reward, float(run.cfg.algo.gamma), tol)


def expand(runs: str) -> list[Path]:
    """``runs=a,b,...`` with each item a folder or a glob of folders (sorted); none found raises."""
    out: list[Path] = []
    for item in str(runs).split(","):
        item = item.strip()
        out += (
            sorted(Path(h) for h in glob.glob(item) if Path(h).is_dir())
            if glob.has_magic(item)
            else [Path(item)]
        )
    if not out:
        raise ValueError(f"bad value for 'runs': {runs!r} names no run folder")
    return out


def format_rows(rows: dict[str, dict[str, float]]) -> str:
    head = "| run | " + " | ".join(COLUMNS) + " |"
    lines = [head, "|" + " --- |" * (len(COLUMNS) + 1)]
    for name, r in rows.items():
        cells = [str(r[c]) if c == "rows" else f"{r[c]:.3f}" for c in COLUMNS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def arm_of(folder: str) -> str:
    """A benchmark cell ``.../<group>/<scenario>/seed<k>`` belongs to ``<group>/<scenario>``; any
    other run folder is an arm of its own."""
    path = Path(folder)
    return f"{path.parent.parent.name}/{path.parent.name}" if path.name.startswith("seed") else str(path)


def format_arms(rows: dict[str, dict[str, float]]) -> str:
    """Per arm (:func:`arm_of`) the mean ± SD over its runs of the bias, the relative bias and the
    correlation (SD ``–`` for one run)."""
    arms: dict[str, list[dict[str, float]]] = {}
    for folder, r in rows.items():
        arms.setdefault(arm_of(folder), []).append(r)

    def mean_sd(vals: list[float]) -> str:
        sd = f"{statistics.stdev(vals):.3f}" if len(vals) > 1 else "–"
        return f"{statistics.fmean(vals):.3f} ± {sd}"

    lines = ["| arm | runs | bias | relative_bias | corr |", "| --- | --- | --- | --- | --- |"]
    for arm, rs in arms.items():
        cells = [mean_sd([r[k] for r in rs]) for k in ("bias", "relative_bias", "corr")]
        lines.append(f"| {arm} | {len(rs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str]) -> dict[str, dict[str, float]]:
    args, env_over = parse_tool_args(argv, DEFAULTS, text_keys=("runs", "out"))
    if not args["runs"]:
        raise ValueError("missing runs=<run folder>[,<run folder>...] (folders with a checkpoint.pt)")
    if args["threads"]:
        torch.set_num_threads(int(args["threads"]))
    rows = {}
    for folder in expand(args["runs"]):
        run = load_run(folder, args["episodes"], args["seed"], env_over, args["device"])
        rows[str(folder)] = {**run_bias(run, float(args["tol"])), "frames": run.frames}
    print(format_rows(rows))
    print()
    print(format_arms(rows))
    if args["out"]:
        Path(args["out"]).write_text(json.dumps(rows, indent=2))
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
