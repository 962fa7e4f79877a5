"""The benchmark: the paper's tables and figures over seeds, from one resumable command.

    python recipes/benchmark.py [preset=smoke|quick|paper] [out=runs/benchmark-quick]
        [action=all|run|report|status] [runner=local|ray] [runner.workers=2]
        [runner.address=auto] [seeds=[0,1,2]] [publish=true] [key=value ...]

    1  plan the cells: (group, scenario, seed) of every study       sdamarl.benchmark.cells.plan_cells
    2  reference rows: the scripted expert and a random policy     sdamarl.benchmark.reference
    3  train each missing cell as an ordinary run of its recipe   sdamarl.benchmark.runners.run_cells
       (done: skipped; checkpointed: resumed; failed: reported, retried on the next run)
    4  re-evaluate each trained policy on changed worlds          sdamarl.benchmark.robustness
    5  tables, statistics, figures, the claims                   sdamarl.benchmark.{tables,figures,claims}

Everything lands in the benchmark folder (``benchmark.yaml``, ``cells/``, ``reference/``,
``results/``); ``publish=true`` also writes ``docs/results.md`` and ``docs/figures/benchmark/``.
Rerunning the same command continues an interrupted benchmark (Ctrl-C or SIGTERM: the running
cells checkpoint first). The config is ``recipes/benchmark.yaml`` + ``benchmark_<preset>.yaml``.
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdamarl.benchmark.cells import REPO, plan_cells, summarize_states
from sdamarl.benchmark.records import group_scenarios, load_benchmark
from sdamarl.benchmark.reference import write_references
from sdamarl.benchmark.runners import RUNNERS, run_cells
from sdamarl.config import check_choices, load_config

HERE = Path(__file__).resolve().parent
ACTIONS = ("all", "run", "report", "status")
#: keys that fix what a cell is: a rerun into an existing benchmark folder may not change them
FROZEN = ("total_frames", "evaluations", "checkpoints", "overrides", "algorithm_overrides")
#: the columns of the other studies' tables (the T sweep and the ablation plot the return, Figs. 4-5)
STUDY_METRICS = ("episode_reward", "tracking_accuracy")
OPEN = ("groups", "studies", "study_scenarios", "algorithm_overrides", "robustness", "phases")


def configure(argv: list[str]) -> DictConfig:
    # runner=ray is short for runner.kind=ray
    argv = [f"runner.kind={a.split('=', 1)[1]}" if a.startswith("runner=") else a for a in argv]
    cfg = load_config(HERE / "benchmark.yaml", argv, open_sections=OPEN)
    check_choices(cfg, {"action": ACTIONS, "runner.kind": RUNNERS})
    for key in ("total_frames", "evaluations", "checkpoints"):
        v = cfg[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"bad value for {key!r}: {v!r}; must be an integer >= 1")
    if not cfg.seeds or not cfg.scenarios:
        raise ValueError(f"'seeds' and 'scenarios' must be non-empty lists: {cfg.seeds}, {cfg.scenarios}")
    if not any(cfg.studies.values()):  # an empty study (studies.ablation=[]) is left out; all of them
        raise ValueError(f"every study in 'studies' is empty: {OmegaConf.to_container(cfg.studies)}")
    group_scenarios(cfg)  # every study's groups exist
    return cfg


def benchmark_folder(cfg: DictConfig) -> Path:
    root = Path(cfg.out) if cfg.out else REPO / "runs" / f"benchmark-{cfg.preset}"
    saved = root / "benchmark.yaml"
    if saved.exists():  # a rerun: the cells must stay what they were
        old = OmegaConf.load(saved)
        changed = [k for k in FROZEN if OmegaConf.select(old, k) != OmegaConf.select(cfg, k)]
        changed += [f"groups.{g}" for g in old.groups if g in cfg.groups and old.groups[g] != cfg.groups[g]]
        if changed:
            raise ValueError(
                f"{root} holds a benchmark with other {changed}: its cells would mix configs; "
                "use another out=... (or the saved values)"
            )
    root.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, saved, resolve=True)
    return root


def status(root: Path, cfg: DictConfig) -> dict[str, list[str]]:
    states = summarize_states(root, plan_cells(cfg))
    print(f"{root}: " + ", ".join(f"{len(v)} {k}" for k, v in states.items()))
    eta, left = load_benchmark(root).remaining_seconds(cfg.runner.workers)
    if left and eta == eta:  # not NaN
        print(
            f"  about {eta / 3600:.1f} h left for {left} cells with {cfg.runner.workers} workers "
            "(median wall time of the finished cells of each group and scenario)"
        )
    for name in states["failed"]:
        print(f"  failed: {name} (see {root}/cells/{name}.log)")
    return states


def run(root: Path, cfg: DictConfig) -> list[dict]:
    cells = plan_cells(cfg)
    scenarios = list(dict.fromkeys(c.scenario for c in cells))
    if cfg.runner.threads:
        torch.set_num_threads(cfg.runner.threads)
    new = write_references(root, scenarios, list(cfg.overrides))
    if new:
        print(f"reference rows (expert, random) written for {new}")
    t0 = time.perf_counter()
    results = run_cells(cells, root, cfg)
    failed = [r["cell"] for r in results if r["status"] == "failed"]
    print(f"{len(results)} cells in {(time.perf_counter() - t0) / 60:.1f} min; failed: {failed or 'none'}")
    return results


def report(root: Path, cfg: DictConfig, argv: list[str]) -> Path:
    """Tables (Markdown, CSV, marl-eval JSON), figures and results.md from whatever has finished."""
    from sdamarl.benchmark import claims, figures, tables
    from sdamarl.runs import load_run

    data = load_benchmark(root)
    out = root / "results"
    out.mkdir(exist_ok=True)
    for study in data.studies:  # the paper's tables for the main study; return and accuracy else
        metrics = tables.TABLE_METRICS if study == "main" else STUDY_METRICS
        rows = tables.study_table(data, study, metrics=metrics)
        (out / f"tables_{study}.md").write_text(tables.to_markdown(rows))
        tables.to_csv(rows, out / f"tables_{study}.csv")
    tables.to_marl_eval_json(data, out / "marl_eval.json")
    phases, note = None, ""
    ph = cfg.get("phases")
    if ph:
        cells = data.cells(ph.group, ph.scenario) if ph.group in data.groups else []
        if cells:  # one evaluation episode of the first finished seed
            run = load_run(cells[0].folder, episodes=8)
            phases = run.rollout()
            note = f"{data.label(ph.group)}, seed {cells[0].seed}, {run.frames:,} frames"
        else:
            sc = ph.scenario
            print(f"figures: skipped phases_{sc}.png: no finished {ph.group!r} cell on {sc}")
    made = figures.make_all_figures(data, out / "figures", phases_rollout=phases, phases_note=note)
    command = "python recipes/benchmark.py " + " ".join(argv)
    local = {k: f"figures/{Path(v).name}" for k, v in made.items()}
    claims.write_results_md(data, out / "results.md", figures=local, command=command)
    if cfg.publish:
        publish(data, made, REPO / "docs", command)
    print(f"results: {out / 'results.md'}")
    return out / "results.md"


def publish(data, made: dict[str, str], docs: Path, command: str) -> Path:
    """``docs/results.md`` and ``docs/figures/benchmark/``: this report's figures copied there, and
    the figures of an earlier report that this one did not make removed (the folder is the
    benchmark's own), so that the docs show one report."""
    from sdamarl.benchmark import claims

    docs_fig = docs / "figures" / "benchmark"
    docs_fig.mkdir(parents=True, exist_ok=True)
    names = {Path(path).name for path in made.values()}
    for stale in docs_fig.glob("*.png"):
        if stale.name not in names:
            stale.unlink()
    for path in made.values():
        shutil.copy(path, docs_fig / Path(path).name)
    rel = {k: f"figures/benchmark/{Path(v).name}" for k, v in made.items()}
    return claims.write_results_md(data, docs / "results.md", figures=rel, command=command)


def main(argv: list[str]) -> None:
    cfg = configure(argv)
    root = benchmark_folder(cfg)
    if cfg.action == "status":
        status(root, cfg)
        return
    if cfg.action in ("all", "run"):
        run(root, cfg)
    if cfg.action in ("all", "report"):
        report(root, cfg, argv)
    status(root, cfg)


if __name__ == "__main__":
    main(sys.argv[1:])
