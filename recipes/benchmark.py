"""The benchmark: the paper's tables and figures over seeds, from one resumable command.

    python recipes/benchmark.py [preset=standard|quick|smoke|paper|paper_literal]
        [out_dir=runs/benchmark-<preset>] [action=all|run|report|status|publish|adopt|freeze]
        [runner=local|ray] [runner.workers=2] [runner.address=auto] [seeds=[0,1,2]]
        [ledger=results] [commit=<sha>] [publish=true] [key=value ...]

    1  plan the cells: (group, scenario, seed) of every study       sdamarl.benchmark.cells.plan_cells
    2  reference rows: the scripted expert and a random policy     sdamarl.benchmark.reference
    3  train each missing cell as an ordinary run of its recipe   sdamarl.benchmark.runners.run_cells
       (in the ledger or done: skipped; checkpointed: resumed; failed: reported, retried next run)
    4  re-evaluate each trained policy on changed worlds          sdamarl.benchmark.robustness
    5  copy each finished cell into the results ledger            sdamarl.benchmark.ledger.publish
    6  tables, statistics, figures, the claims, from the ledger   sdamarl.benchmark.{tables,figures,claims}

The cells train in the benchmark folder ``out_dir`` (``benchmark.yaml``, ``cells/``, ``reference/``,
``results/``) and their small files go to the committed ledger ``<ledger>/<preset>/`` (the repo's
``results/``; ``ledger=null``: none, the report then reads the benchmark folder). ``action=report``
reads the ledger alone, so a fresh clone rebuilds every table and figure; ``publish=true`` also
writes ``docs/results.md`` and ``docs/figures/benchmark/``. ``action=publish`` copies the finished
cells of a benchmark folder into the ledger (``commit=<sha>``: the commit they ran on, for cells
made before cells recorded it); ``action=adopt adopt.source=results/<other>`` copies the cells of
another ledger that are the same runs (equal resolved configs), so that no cell is trained twice.
``action=freeze`` fixes a campaign: it writes ``frozen.json`` (the code fingerprint, commit and lock
of this clean tree, ``sdamarl.benchmark.provenance.freeze_record``) into the preset's ledger; from
then on ``action=run`` refuses any other code or lock, and the report scores only that code's and
lock's cells and lists any other apart. Rerunning the same command continues an interrupted
benchmark (Ctrl-C or SIGTERM: the running cells checkpoint first). The config is
``recipes/benchmark.yaml`` + ``benchmark_<preset>.yaml``; a preset ``<name>_<variant>`` is merged
over preset ``<name>``.
"""

from __future__ import annotations

import copy
import json
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envs import SCENARIOS
from sdamarl.benchmark.cells import REPO, Cell, cell_command, plan_cells, summarize_states
from sdamarl.benchmark.ledger import (
    MACHINE_KEYS,
    drift,
    group_cells,
    in_ledger,
    ledger_folder,
    ledger_run_config,
    load_ledger,
    merged_data,
    neutral,
    shown,
)
from sdamarl.benchmark.ledger import adopt as adopt_cells
from sdamarl.benchmark.ledger import publish as publish_ledger
from sdamarl.benchmark.ledger import write_config as write_ledger_config
from sdamarl.benchmark.provenance import (
    FROZEN_FILE,
    apart_reason,
    code_version,
    freeze_record,
    platform_info,
    read_frozen,
)
from sdamarl.benchmark.records import BenchmarkData, budget, group_scenarios, load_benchmark
from sdamarl.benchmark.reference import write_references
from sdamarl.benchmark.runners import RUNNERS, print_report, run_cells
from sdamarl.config import check_choices, load_config

HERE = Path(__file__).resolve().parent
ACTIONS = ("all", "run", "report", "status", "publish", "adopt", "freeze")
#: keys that fix what a cell is: a rerun into an existing benchmark folder or ledger may not change
#: them ("budgets": every scenario's budget, ``budgets[scenario]`` else ``total_frames``)
FROZEN = ("budgets", "evaluations", "checkpoints", "overrides", "algorithm_overrides")
#: the columns of the other studies' tables (the T sweep and the ablation plot the return, Figs. 4-5)
STUDY_METRICS = ("episode_reward", "tracking_accuracy")
OPEN = (
    "groups", "studies", "study_scenarios", "algorithm_overrides", "robustness", "phases", "budgets",
    "seeds_per_scenario",
)  # fmt: skip
#: arguments that say where and how this machine runs: left out of the command a report prints
MACHINE_ARGS = ("out_dir", "out", "runner", "commit", "adopt")
#: how ``action=status`` names the states of :func:`summarize_states`
STATE_NAMES = {"ledger": "in the ledger", "done": "done here", "resumable": "resumable", "failed": "failed",
               "new": "pending"}  # fmt: skip


def _renamed(argv: list[str]) -> list[str]:
    """``runner=ray`` is short for ``runner.kind=ray``; ``out=`` is the old name of ``out_dir=``."""
    out = []
    for a in argv:
        if a.startswith("runner="):
            a = f"runner.kind={a.split('=', 1)[1]}"
        elif a.startswith("out="):
            a = f"out_dir={a.split('=', 1)[1]}"
            print(f"out= is deprecated: use {a} (the output folder key of every recipe)", file=sys.stderr)
        out.append(a)
    return out


def _load(argv: list[str]) -> DictConfig:
    """``benchmark.yaml`` + the preset (``preset=`` or the file's default ``preset``); a preset
    ``<name>_<variant>`` (``paper_literal``) is merged over preset ``<name>``'s file first."""
    named = [a.split("=", 1)[1] for a in argv if a.startswith("preset=")]
    preset = named[-1] if named else str(OmegaConf.load(HERE / "benchmark.yaml").preset)
    rest = [a for a in argv if not a.startswith("preset=")]
    parent, _, variant = preset.partition("_")
    if (
        variant
        and (HERE / f"benchmark_{parent}.yaml").exists()
        and (HERE / f"benchmark_{preset}.yaml").exists()
    ):
        base = HERE / f"benchmark_{parent}.yaml"
        return load_config(base, [f"preset={variant}", *rest], open_sections=OPEN, defaults="benchmark.yaml")
    return load_config(HERE / "benchmark.yaml", [f"preset={preset}", *rest], open_sections=OPEN)


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _seed_list(value: Any) -> bool:
    seeds = list(value) if OmegaConf.is_list(value) or isinstance(value, list) else []
    return bool(seeds) and all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)


def _check_per_scenario(cfg: DictConfig) -> None:
    """``budgets`` ({scenario: frames}) and ``seeds_per_scenario`` ({scenario: [seeds]})."""
    for key, ok, allowed in (
        ("budgets", _positive_int, "an integer >= 1 (frames per cell)"),
        ("seeds_per_scenario", _seed_list, "a non-empty list of integer seeds"),
    ):
        for sc, value in (cfg.get(key) or {}).items():
            if sc not in SCENARIOS:
                raise ValueError(f"bad key '{key}.{sc}': not a scenario; allowed: {sorted(SCENARIOS)}")
            if not ok(value):
                raise ValueError(f"bad value for '{key}.{sc}': {value!r}; must be {allowed}")


def _registry_groups(cfg: DictConfig) -> None:
    """A study may name a registered algorithm (``sdamarl.algorithms.ALGORITHMS``) that has no
    ``groups`` entry: it gets the default group (its recipe, no overrides, the class's ``label``)."""
    from sdamarl.algorithms import ALGORITHMS

    for groups in cfg.studies.values():
        for g in groups or ():
            if g not in cfg.groups and g in ALGORITHMS:
                label = getattr(ALGORITHMS[g], "label", None) or g
                cfg.groups[g] = {"label": str(label), "algorithm": g}


def configure(argv: list[str]) -> DictConfig:
    cfg = _load(_renamed(list(argv)))
    check_choices(cfg, {"action": ACTIONS, "runner.kind": RUNNERS})
    for key in ("total_frames", "evaluations", "checkpoints"):
        if not _positive_int(cfg[key]):
            raise ValueError(f"bad value for {key!r}: {cfg[key]!r}; must be an integer >= 1")
    if not cfg.seeds or not cfg.scenarios:
        raise ValueError(f"'seeds' and 'scenarios' must be non-empty lists: {cfg.seeds}, {cfg.scenarios}")
    _check_per_scenario(cfg)
    if not any(cfg.studies.values()):  # an empty study (studies.ablation=[]) is left out; all of them
        raise ValueError(f"every study in 'studies' is empty: {OmegaConf.to_container(cfg.studies)}")
    if "reference" in cfg.groups:
        raise ValueError("bad group name 'reference': the ledger keeps the reference rows under that name")
    _registry_groups(cfg)
    group_scenarios(cfg)  # every study's groups exist
    return cfg


def frozen_changes(
    old: DictConfig, new: DictConfig, has_cells: Callable[[str], bool] = lambda group: True
) -> list[str]:
    """The :data:`FROZEN` keys and groups that differ between the config of existing cells
    (``old``) and ``new``; a budget counts on every scenario ``old`` plans (where its cells may be),
    as ``budgets.<scenario>``. A group whose definition differs but whose every cell resolves to
    the same run config under both (:func:`same_runs`: a new label, an override that pins what the
    recipe already does) is not a change, nor is one with no cell where ``old``'s cells are
    (``has_cells(group)`` false: ``old`` records every group of its preset, run or not, and
    nothing ran with the old definition)."""
    changed = [k for k in FROZEN if k != "budgets" and OmegaConf.select(old, k) != OmegaConf.select(new, k)]
    planned = dict.fromkeys([*old.scenarios, *(s for ss in group_scenarios(old).values() for s in ss)])
    changed += [f"budgets.{sc}" for sc in planned if budget(old, sc) != budget(new, sc)]
    changed += [
        f"groups.{g}"
        for g in old.groups
        if g in new.groups and old.groups[g] != new.groups[g] and has_cells(g) and not same_runs(old, new, g)
    ]
    return changed


def cells_under(folder: Path) -> Callable[[str], bool]:
    """``has_cells`` of :func:`frozen_changes` for a folder that keeps cells as
    ``<group>/<scenario>/seed<k>`` (a ledger; a benchmark folder's ``cells/``), finished or not."""
    return lambda group: any((folder / group).glob("*/seed*"))


def same_runs(old: DictConfig, new: DictConfig, group: str) -> bool:
    """Whether ``group`` defined as in ``old`` and as in ``new`` is the same runs: every cell of it
    that ``old`` or ``new`` plans (:func:`plan_cells`: where its cells are, and where they will be)
    resolves to the same run config (:func:`run_config`) with either definition. So a group can be
    relabelled, or pin a recipe default's value before that default changes
    (``algo.bc_ratio=null``), without starting its ledger anew; a change of what runs cannot. A
    group neither plans is not shown to be the same runs."""

    def runs(base: DictConfig, definition: Any) -> dict[str, dict[str, Any]]:
        mixed = copy.deepcopy(base)
        OmegaConf.update(mixed, f"groups.{group}", definition, merge=False)
        cells = [c for c in plan_cells(mixed) if c.group == group]
        return {c.name: ledger_run_config(run_config(c, mixed)) for c in cells}

    # old as saved lacks the machine's keys (a ledger's benchmark.yaml): new's resolve its cells
    machine = OmegaConf.create({k: new[k] for k in MACHINE_KEYS if k in new})
    planned = (OmegaConf.merge(old, machine), new)
    try:
        pairs = [(runs(base, old.groups[group]), runs(base, new.groups[group])) for base in planned]
    except (ValueError, KeyError, TypeError, OmegaConfBaseException):  # a definition no longer resolves
        return False
    return any(before for before, _ in pairs) and all(before == after for before, after in pairs)


def _check_same_cells(
    old: DictConfig,
    cfg: DictConfig,
    what: str,
    instead: str,
    has_cells: Callable[[str], bool] = lambda g: True,
) -> None:
    changed = frozen_changes(old, cfg, has_cells)
    if changed:
        raise ValueError(f"{what}; this run changes {changed}, so its cells would mix configs: {instead}")


def benchmark_folder(cfg: DictConfig) -> Path:
    """The benchmark folder (made, its ``benchmark.yaml`` written), once the cells ``cfg`` plans
    are checked to be those of its existing cells and of the ledger's: a folder's and a ledger's
    cells have one config (:func:`frozen_changes`), and the committed ledger (the default
    ``ledger``) holds the preset as committed, so an exploration names its own ledger."""
    root = Path(cfg.out_dir) if cfg.out_dir else REPO / "runs" / f"benchmark-{cfg.preset}"
    if (root / "benchmark.yaml").exists():
        old = OmegaConf.load(root / "benchmark.yaml")
        instead_here = "use another out_dir=... (or the saved values)"
        _check_same_cells(old, cfg, f"{root} holds cells", instead_here, cells_under(root / "cells"))
    ledger = ledger_folder(cfg)
    instead = "use ledger=null or a ledger of its own (ledger=runs/ledger-<name>)"
    if ledger is not None and (ledger / "benchmark.yaml").exists():
        saved = OmegaConf.load(ledger / "benchmark.yaml")
        _check_same_cells(saved, cfg, f"the ledger {shown(ledger)} holds cells", instead, cells_under(ledger))
        renewed = [g for g in cfg.groups if g in saved.groups and saved.groups[g] != cfg.groups[g]]
        if renewed:  # the same runs, or no runs yet, defined anew: the ledger records them, and only them
            for g in renewed:
                OmegaConf.update(saved, f"groups.{g}", cfg.groups[g], merge=False)
            write_ledger_config(ledger, saved)
    elif ledger is not None and cfg.ledger == OmegaConf.load(HERE / "benchmark.yaml").ledger:
        committed = configure([f"preset={cfg.preset}"])
        _check_same_cells(
            committed, cfg, f"the ledger {shown(ledger)} is preset={cfg.preset} as committed", instead
        )
    root.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, root / "benchmark.yaml", resolve=True)
    return root


def status(root: Path, cfg: DictConfig) -> dict[str, list[str]]:
    ledger = ledger_folder(cfg)
    states = summarize_states(root, plan_cells(cfg), ledger)
    if ledger is None:
        states.pop("ledger")
    where = shown(root) + (f" + ledger {shown(ledger)}" if ledger is not None else "")
    print(f"{where}: " + ", ".join(f"{len(v)} {STATE_NAMES[k]}" for k, v in states.items()))
    eta, left = merged_data(root, ledger, cfg).remaining_seconds(cfg.runner.workers)
    if left and eta == eta:  # not NaN
        print(
            f"  about {eta / 3600:.1f} h left for {left} cells with {cfg.runner.workers} workers (each "
            "cell's budget x the median wall time per frame of the finished cells of its group and scenario)"
        )
    for name in states["failed"]:
        print(f"  failed: {name} (see {shown(root)}/cells/{name}.log)")
    if ledger is not None and states["done"]:
        print(f"  {len(states['done'])} finished cells are not in the ledger yet: action=publish")
    if ledger is not None:
        print_drift(drift(ledger, plan_cells(cfg), lambda c: run_config(c, cfg)))
    return states


def print_drift(moved: dict[str, dict[str, Any]]) -> None:
    """What :func:`sdamarl.benchmark.ledger.drift` found: the ledger cells whose config differs from
    the one they resolve to now, then those that lack keys added since they ran, each with every
    key and value, and how many cells have it."""

    def kinds(part: str, fmt: Callable[[str, Any], str]) -> tuple[list[str], list[str]]:
        names = [n for n, d in moved.items() if d[part]]
        count: dict[str, int] = {}
        for n in names:
            for key, value in moved[n][part].items():
                count[fmt(key, value)] = count.get(fmt(key, value), 0) + 1
        return names, [f"    {k} ({count[k]} cells)" for k in sorted(count, key=lambda k: (-count[k], k))]

    names, what = kinds("changed", lambda k, v: f"{k}: {v[0]!r} there, {v[1]!r} now")
    if names:
        print(
            f"  {len(names)} ledger cells ran another config than they resolve to now, and still count as "
            f"done (e.g. {names[0]}); to measure the config of now, run them into a ledger of their own "
            "or remove them from this one:",
            *what,
            sep="\n",
        )
    names, what = kinds("added", lambda k, v: f"{k}={v}")
    if names:
        print(
            f"  {len(names)} ledger cells ran before keys that their config sets now; they measure the "
            "config of now only where each of these keeps the run as it was:",
            *what,
            sep="\n",
        )


def freeze(cfg: DictConfig) -> dict[str, Any]:
    """``action=freeze``: the preset's ledger records the code and lock of this tree as its
    campaign's (:func:`~sdamarl.benchmark.provenance.freeze_record`); refused when the ledger is
    already frozen at another code or lock (delete its ``frozen.json`` by hand to start anew)."""
    ledger = ledger_folder(cfg)
    if ledger is None:
        raise ValueError("bad value for 'ledger': null; action=freeze writes into a ledger (ledger=results)")
    record, old = freeze_record(REPO), read_frozen(ledger)
    if old is not None and (old["code"], old["lock"]) != (record["code"], record["lock"]):
        raise ValueError(
            f"the ledger {shown(ledger)} is frozen at code {old['code']}, lock {old['lock']}; this tree is "
            f"code {record['code']}, lock {record['lock']}: a campaign has one code and one lock"
        )
    if old is None:
        ledger.mkdir(parents=True, exist_ok=True)
        (ledger / FROZEN_FILE).write_text(json.dumps(record, indent=2) + "\n")
    at = f"code {record['code']} (commit {record['commit'][:10]}), lock {record['lock']}"
    print(f"ledger {shown(ledger)}: frozen at {at}")
    return record


def check_frozen(ledger: Path | None) -> None:
    """Refuse to train cells of a frozen campaign on code or a platform other than its own."""
    frozen = read_frozen(ledger)
    if frozen is None:
        return
    here = code_version(REPO)
    why = apart_reason(here and {**here, "earlier": None}, platform_info(REPO), frozen)
    if why:
        raise ValueError(
            f"the ledger {shown(ledger)} is a campaign frozen at code {frozen['code']}, lock "
            f"{frozen['lock']}; this tree has {why}: run it from the frozen commit "
            f"{frozen['commit'][:10]} with the lock installed"
        )


def run(root: Path, cfg: DictConfig) -> list[dict]:
    ledger = ledger_folder(cfg)
    check_frozen(ledger)
    planned = plan_cells(cfg)
    cells = [c for c in planned if ledger is None or not in_ledger(ledger, c)]
    if len(cells) < len(planned):
        print(f"{len(planned) - len(cells)} cells are done in the ledger {shown(ledger)}: skipped")
    if ledger is not None and cells:
        refuse_mixed_groups(ledger, cells, cfg)
    if cfg.runner.threads:
        torch.set_num_threads(cfg.runner.threads)
    scenarios = list(dict.fromkeys(c.scenario for c in cells))
    new = write_references(root, scenarios, list(cfg.overrides))
    if new:
        print(f"reference rows (expert, random) written for {new}")
    by_name = {c.name: c for c in cells}

    def report(result: dict[str, Any], done: int, total: int) -> None:
        print_report(result, done, total)
        if ledger is not None and result["status"] == "done":
            _publish(root, ledger, cfg, [by_name[result["cell"]]])

    t0 = time.perf_counter()
    results = run_cells(cells, root, cfg, report)
    failed = [r["cell"] for r in results if r["status"] == "failed"]
    print(f"{len(results)} cells in {(time.perf_counter() - t0) / 60:.1f} min; failed: {failed or 'none'}")
    return results


def refuse_mixed_groups(ledger: Path, cells: list[Cell], cfg: DictConfig) -> None:
    """A ledger group holds one config. Before ``cells`` run into ``ledger``, compare every cell
    the ledger holds of their groups (any scenario, any seed) with the config it resolves to now:
    if one ran another value of a key (a recipe default changed since), the new cells would sit
    beside it in one table row, so the run is refused, naming each key. Keys added since the
    ledger's cells ran are said, not refused: most keep the run as it was (a new switch whose
    default is the old behaviour), and only the reader knows which do not."""
    moved = drift(ledger, group_cells(ledger, cells), lambda c: run_config(c, cfg))
    changed = {name: d["changed"] for name, d in moved.items() if d["changed"]}
    if changed:
        groups = sorted({name.split("/")[0] for name in changed})
        keys = sorted({f"{k}: {v[0]!r} there, {v[1]!r} now" for d in changed.values() for k, v in d.items()})
        raise ValueError(
            f"the ledger {shown(ledger)} holds {len(changed)} cells of {groups} that ran another config "
            f"than their cells resolve to now ({'; '.join(keys)}; e.g. {sorted(changed)[0]}), so this "
            f"run's {len(cells)} cells would mix configs in those groups: run into a ledger of its own "
            "(ledger=runs/ledger-<name>), or remove those cells from the ledger (git rm -r "
            f"{shown(ledger)}/<group>) and run the group again"
        )
    print_drift({name: d for name, d in moved.items() if d["added"]})


def _publish(root: Path, ledger: Path, cfg: DictConfig, cells: list[Cell]) -> dict[str, list[str]]:
    """Publish ``cells`` into the ledger; a cell that cannot be (no recorded commit) is reported."""
    try:
        return publish_ledger(root, ledger, cfg, cells, commit=cfg.commit)
    except ValueError as e:
        print(f"  not published: {e}", flush=True)
        return {"published": [], "in ledger": [], "not done": [c.name for c in cells]}


def publish(root: Path, cfg: DictConfig) -> dict[str, list[str]]:
    """``action=publish``: every finished cell of the benchmark folder into the ledger."""
    ledger = ledger_folder(cfg)
    if ledger is None:
        raise ValueError(
            "bad value for 'ledger': null; action=publish needs a ledger folder (ledger=results)"
        )
    out = publish_ledger(root, ledger, cfg, plan_cells(cfg), commit=cfg.commit)
    print(f"ledger {shown(ledger)}: " + ", ".join(f"{len(v)} {k}" for k, v in out.items()))
    return out


def run_config(cell: Cell, cfg: DictConfig) -> DictConfig:
    """The run config ``cell``'s command resolves to in its recipe (what its ``config.yaml`` holds)."""
    from sdamarl.loop import configure as configure_run

    command = cell_command(cell, Path("<cell>"), cfg, resume=False)
    return configure_run(REPO / "recipes" / f"{cell.algorithm}.yaml", command[2:])


def adopt(cfg: DictConfig) -> dict[str, list[str]]:
    """``action=adopt``: the cells of the ledger ``adopt.source`` that are the same runs as cells
    of this preset (``adopt.groups``: ``here:there`` or a name for both; none: every group of the
    preset), copied into this preset's ledger."""
    ledger = ledger_folder(cfg)
    if ledger is None or not cfg.adopt.source:
        raise ValueError(
            "action=adopt needs a ledger and adopt.source (a results ledger, e.g. results/diagnosis); "
            f"got ledger={cfg.ledger!r}, adopt.source={cfg.adopt.source!r}"
        )
    source = Path(str(cfg.adopt.source))
    source = source if source.is_absolute() else REPO / source
    pairs = [str(g).split(":", 1) for g in cfg.adopt.groups] or [[g] for g in cfg.groups]
    groups = {p[0]: p[-1] for p in pairs}
    unknown = sorted(set(groups) - set(cfg.groups))
    if unknown:
        raise ValueError(f"bad value for 'adopt.groups': {unknown} are not groups of preset={cfg.preset}")
    out = adopt_cells(
        source, ledger, plan_cells(cfg), groups, lambda c: run_config(c, cfg), list(cfg.adopt.new_keys)
    )
    if out["adopted"]:  # a ledger of adopted cells only is still one the report can read
        write_ledger_config(ledger, cfg)
    print(f"ledger {shown(ledger)}: " + ", ".join(f"{len(v)} {k}" for k, v in out.items()))
    return out


def report_command(argv: list[str]) -> str:
    """The command a report names: ``argv`` without :data:`MACHINE_ARGS`, machine paths removed."""
    kept = [a for a in argv if a.split("=", 1)[0].split(".")[0] not in MACHINE_ARGS]
    return " ".join(["python recipes/benchmark.py", *neutral(kept)])


def report(root: Path, cfg: DictConfig, argv: list[str], docs: Path = REPO / "docs") -> Path:
    """Tables (Markdown, CSV, marl-eval JSON), figures and results.md: from the ledger alone when
    there is one, else from the benchmark folder's finished cells."""
    from sdamarl.benchmark import claims, figures, tables

    ledger = ledger_folder(cfg)
    if ledger is None:
        data = load_benchmark(root)
    else:
        data = load_ledger(ledger, cfg)
        local = summarize_states(root, plan_cells(cfg), ledger)["done"]
        if local:
            print(f"report: {len(local)} cells done here are not in the ledger (action=publish adds them)")
    out = root / "results"
    out.mkdir(exist_ok=True)
    for study in data.studies:  # the paper's tables for the main study; return and accuracy else
        metrics = tables.TABLE_METRICS if study == "main" else STUDY_METRICS
        rows = tables.study_table(data, study, metrics=metrics)
        (out / f"tables_{study}.md").write_text(tables.to_markdown(rows))
        tables.to_csv(rows, out / f"tables_{study}.csv")
    tables.to_marl_eval_json(data, out / "marl_eval.json")
    episodes, note = _phases(data, cfg)
    made = figures.make_all_figures(data, out / "figures", phases_episodes=episodes, phases_note=note)
    command = report_command(argv)
    local_figures = {k: f"figures/{Path(v).name}" for k, v in made.items()}
    claims.write_results_md(data, out / "results.md", figures=local_figures, command=command)
    if cfg.publish:
        publish_docs(data, made, docs, command)
    print(f"results: {shown(out / 'results.md')}")
    return out / "results.md"


def _phases(data: BenchmarkData, cfg: DictConfig) -> tuple[dict[str, dict], str]:
    """Fig. 7's episode: that of the first finished seed of ``phases.group`` on ``phases.scenario``
    with one (``phases.json``, made from a run folder's checkpoint when absent)."""
    from sdamarl.benchmark.figures import phases_episode

    ph = cfg.get("phases")
    if not ph:
        return {}, ""
    for cell in data.cells(ph.group, ph.scenario) if ph.group in data.groups else []:
        episode = phases_episode(cell.folder)
        if episode is not None:
            return {
                ph.scenario: episode
            }, f"{data.label(ph.group)}, seed {cell.seed}, {episode['frames']:,} frames"
    print(f"figures: skipped phases_{ph.scenario}.png: no finished {ph.group!r} cell on {ph.scenario}")
    return {}, ""


def publish_docs(data: BenchmarkData, made: dict[str, str], docs: Path, command: str) -> Path:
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
    if cfg.action == "publish":
        publish(root, cfg)
    if cfg.action == "adopt":
        adopt(cfg)
    if cfg.action == "freeze":
        freeze(cfg)
        return
    if cfg.action in ("all", "run"):
        run(root, cfg)
    if cfg.action in ("all", "report"):
        report(root, cfg, argv)
    status(root, cfg)


if __name__ == "__main__":
    main(sys.argv[1:])
