"""The results ledger: every finished cell's small files, committed, so that any clone rebuilds the
report and a benchmark continues on another machine from what is committed.

    <ledger>/<preset>/benchmark.yaml                      what a cell is (budgets, overrides, groups)
    <ledger>/<preset>/<group>/<scenario>/seed<k>/
        metrics.json  curve.json  robustness.json         copied from the cell's run folder
        config.yaml                                       its resolved config, machine paths removed
        cell.json                                         status, wall time, frames, command, code
        phases.json                                       Fig. 7's episode (cells of ``phases`` only)
        train.json                                        the end of its logged scalars (diagnosis.py)
    <ledger>/<preset>/reference/<scenario>/metrics.json   the expert and random reference rows

Kilobytes per cell: never a checkpoint or a log. ``<ledger>`` is the config's ``ledger`` (the
repository's ``results/`` by default). In ``cell.json`` and ``config.yaml`` the cell's own folder
reads ``<cell>``, paths inside the repository are relative to it and any other absolute path reads
``<path>``: the ledger holds no path of any machine.

    ledger = ledger_folder(cfg)               # None when cfg.ledger is null
    publish(root, ledger, cfg, cells)         # copy the finished cells of the benchmark folder root
    adopt(source, ledger, cells, groups, resolve)   # copy another ledger's cells that are the same runs
    drift(ledger, cells, resolve)             # ledger cells that ran another config than they resolve to now
    group_cells(ledger, cells)                # the ledger's cells of the groups of cells, every seed
    data = load_ledger(ledger, cfg)           # BenchmarkData of cfg's cells, from the ledger alone
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from sdamarl.benchmark.cells import REPO, Cell, cell_state, read_json
from sdamarl.benchmark.diagnosis import TRAIN_FILE, train_summary
from sdamarl.benchmark.provenance import code_version, read_frozen
from sdamarl.benchmark.records import BenchmarkData, benchmark_data, budget, cell_folder
from sdamarl.config import BEFORE_IT_EXISTED
from sdamarl.loggers import flat_hparams

__all__ = [
    "CELL_FILES",
    "MACHINE_KEYS",
    "SELECTION_KEYS",
    "adopt",
    "config_changes",
    "drift",
    "group_cells",
    "in_ledger",
    "ledger_cell",
    "ledger_config",
    "ledger_folder",
    "ledger_run_config",
    "load_ledger",
    "merged_data",
    "neutral",
    "publish",
    "shown",
]

#: the files of a finished cell that the ledger keeps (those that exist)
CELL_FILES = ("metrics.json", "curve.json", "robustness.json", "phases.json", TRAIN_FILE)
#: benchmark config keys that say where and how this machine runs, not what a cell is
MACHINE_KEYS = ("out_dir", "ledger", "action", "publish", "runner", "commit", "adopt")
#: what a run selects of a preset: a ledger's ``benchmark.yaml`` holds the union over its runs
SELECTION_KEYS = (
    "scenarios",
    "seeds",
    "seeds_per_scenario",
    "studies",
    "study_scenarios",
    "groups",
    "budgets",  # per scenario: a run of one scenario keeps the others' budgets
)
#: the cell.json keys the ledger keeps (plus "frames", "command" and "code")
CELL_KEYS = ("status", "returncode", "wall_s", "resumed", "finished", "platform")
_ABSOLUTE = re.compile(r"(?<![\w.<>-])/[^\s,;:'\"\]]+")


def ledger_folder(cfg: DictConfig) -> Path | None:
    """``<ledger>/<preset>`` (a relative ``ledger`` is under the repository), None without a ledger."""
    where = cfg.get("ledger")
    if not where:
        return None
    base = Path(str(where))
    return (base if base.is_absolute() else REPO / base) / str(cfg.preset)


def ledger_cell(ledger: str | Path, group: str, scenario: str, seed: int) -> Path:
    return Path(ledger) / group / scenario / f"seed{seed}"


def in_ledger(ledger: str | Path, cell: Cell) -> bool:
    """Whether ``cell`` is done in the ledger (its metrics and a done ``cell.json``)."""
    folder = ledger_cell(ledger, cell.group, cell.scenario, cell.seed)
    return cell_state(folder) == "done"


def group_cells(ledger: str | Path, cells: Sequence[Cell]) -> list[Cell]:
    """Every cell done in ``ledger`` of the groups of ``cells``, whatever its scenario and seed,
    with its group's algorithm and overrides (which depend on neither): the cells a new cell of
    that group joins in the tables.

    >>> group_cells("no-such-ledger", [Cell("maddpg", "maddpg", "2v1", 0, ())])
    []
    """
    out: dict[str, Cell] = {}
    for c in cells:
        for folder in sorted(Path(ledger, c.group).glob("*/seed*")):
            seed = re.fullmatch(r"seed(\d+)", folder.name)
            if seed is None:
                continue
            kin = Cell(c.group, c.algorithm, folder.parent.name, int(seed.group(1)), c.overrides)
            if kin.name not in out and in_ledger(ledger, kin):
                out[kin.name] = kin
    return list(out.values())


def ledger_config(cfg: DictConfig, saved: DictConfig | None = None) -> DictConfig:
    """``cfg`` without :data:`MACHINE_KEYS`: what the ledger's ``benchmark.yaml`` holds.

    With ``saved`` (the ledger's current ``benchmark.yaml``), the selection is the union of the
    saved one and ``cfg``'s (:data:`SELECTION_KEYS`, the saved items first): a run of a few studies,
    groups, seeds or scenarios into a ledger never shrinks what it says the ledger holds, and the
    budgets of scenarios ``cfg`` does not name are kept. The cell definitions (a group's
    overrides, a scenario's budget...) are ``cfg``'s where both name them; the caller has checked
    that they are the saved ones (``frozen_changes``)."""
    plain = OmegaConf.to_container(cfg, resolve=True)
    out = {k: v for k, v in plain.items() if k not in MACHINE_KEYS}
    if saved is not None:
        old = OmegaConf.to_container(saved, resolve=True)
        for key in SELECTION_KEYS:
            if key == "groups":  # a group's definition is one piece: cfg's where both name it
                out[key] = {**(old.get(key) or {}), **(out.get(key) or {})}
            elif key in old or key in out:
                out[key] = _union(old.get(key), out.get(key))
    return OmegaConf.create(out)


def _union(old: Any, new: Any) -> Any:
    """Lists: ``old``'s items, then ``new``'s that it lacks; mappings: per key, recursively (a
    non-list, non-mapping value is ``new``'s where it has one)."""
    if old is None:
        return new
    if new is None:
        return old
    if isinstance(old, list) and isinstance(new, list):
        return [*old, *(x for x in new if x not in old)]
    if isinstance(old, dict) and isinstance(new, dict):
        return {k: _union(old.get(k), new.get(k)) for k in dict.fromkeys([*old, *new])}
    return new


def neutral(value: Any, folder: Path | None = None) -> Any:
    """``value`` (a string, or lists and dicts of them) without machine paths: the cell ``folder``
    reads ``<cell>``, a path in the repository is relative to it, any other absolute path ``<path>``."""
    if isinstance(value, dict):
        return {k: neutral(v, folder) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [neutral(v, folder) for v in value]
    if not isinstance(value, str):
        return value
    for f in {str(folder), str(folder.resolve())} if folder is not None else ():
        value = value.replace(f, "<cell>")
    for repo in {str(REPO), str(REPO.resolve())}:
        value = re.sub(re.escape(repo + os.sep), "", value)
        value = re.sub(re.escape(repo) + r"(?![\w.-])", ".", value)
    return _ABSOLUTE.sub("<path>", value)


def shown(path: str | Path) -> str:
    """``path`` for this machine's console: relative to the repository when inside it."""
    try:
        return str(Path(os.path.abspath(path)).relative_to(REPO))
    except ValueError:
        return str(path)


def _write_if_changed(path: Path, text: str) -> None:
    if not path.exists() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def publish(
    root: str | Path,
    ledger: str | Path,
    cfg: DictConfig,
    cells: Sequence[Cell],
    commit: str | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, list[str]]:
    """Copy each of ``cells`` that is done in the benchmark folder ``root`` and not yet in the
    ledger into it, with the reference rows the ledger lacks; write the ledger's
    ``benchmark.yaml`` (the union of its saved selection and ``cfg``'s: :func:`ledger_config`).
    Returns ``{"published": [...], "in ledger": [...], "not done": [...]}``.

    A cell records the code it ran on (``cell.json``'s ``code``); for a folder made before that,
    ``commit`` (a sha) is the commit its cells ran on. Without either, nothing is published and a
    ``ValueError`` names the cells. The caller checks that ``cfg`` is the ledger's own config."""
    root, ledger = Path(root), Path(ledger)
    out: dict[str, list[str]] = {"published": [], "in ledger": [], "not done": []}
    todo = []
    for c in cells:
        if in_ledger(ledger, c):
            out["in ledger"].append(c.name)
        elif cell_state(cell_folder(root, c.group, c.scenario, c.seed)) == "done":
            todo.append(c)
        else:
            out["not done"].append(c.name)
    given = None
    if commit:
        given = code_version(REPO, str(commit))
        if given is None:
            raise ValueError(
                f"bad value for 'commit': {commit!r} is not a commit of this repository ({REPO.name})"
            )
    unknown = [
        c.name
        for c in todo
        if not read_json(cell_folder(root, c.group, c.scenario, c.seed) / "cell.json").get("code")
    ]
    if unknown and given is None:
        raise ValueError(
            f"{len(unknown)} finished cells record no commit (they ran before cells recorded one), e.g. "
            f"{unknown[:3]}: give the commit they ran on, commit=<sha>"
        )
    write_config(ledger, cfg)
    for c in todo:
        _publish_cell(root, ledger, cfg, c, given)
        out["published"].append(c.name)
    for ref in sorted((root / "reference").glob("*/metrics.json")):
        target = ledger / "reference" / ref.parent.name / "metrics.json"
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(ref, target)
    if out["published"]:
        log(f"ledger {shown(ledger)}: published {len(out['published'])} cells")
    return out


def _publish_cell(root: Path, ledger: Path, cfg: DictConfig, cell: Cell, given: dict | None) -> None:
    from sdamarl.benchmark.figures import phases_episode

    folder = cell_folder(root, cell.group, cell.scenario, cell.seed)
    ph = cfg.get("phases")
    if ph and (cell.group, cell.scenario) == (ph.group, ph.scenario):
        phases_episode(folder)  # Fig. 7's episode, from the checkpoint the ledger does not keep
    try:
        train_summary(folder)  # the end of the logs the ledger does not keep
    except (FileNotFoundError, ValueError):  # no CSV logs (logger.backend without csv), or unreadable
        pass
    target = ledger_cell(ledger, cell.group, cell.scenario, cell.seed)
    if target.exists():  # a half-written cell of an interrupted publish
        shutil.rmtree(target)
    target.mkdir(parents=True)
    for name in CELL_FILES:
        if (folder / name).exists():
            shutil.copyfile(folder / name, target / name)
    run_cfg = ledger_run_config(OmegaConf.to_container(OmegaConf.load(folder / "config.yaml")), folder)
    (target / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(run_cfg)))
    info = read_json(folder / "cell.json")
    kept = {k: info[k] for k in CELL_KEYS if k in info}
    command = list(info.get("command") or ())
    if command and (command[0] == sys.executable or Path(command[0]).name.startswith("python")):
        command[0] = "python"
    kept.update(
        frames=budget(cfg, cell.scenario), command=neutral(command, folder), code=info.get("code") or given
    )
    (target / "cell.json").write_text(json.dumps(kept, indent=2) + "\n")  # last: the cell is done now


def ledger_run_config(run_cfg: Any, folder: Path | None = None) -> dict[str, Any]:
    """A resolved run config as the ledger keeps it (``config.yaml``): ``out_dir`` and ``resume``
    null, no machine path."""
    plain = OmegaConf.to_container(run_cfg, resolve=True) if not isinstance(run_cfg, dict) else dict(run_cfg)
    for key in ("out_dir", "resume"):  # where this machine kept it
        if key in plain:
            plain[key] = None
    return neutral(plain, folder)


def write_config(ledger: str | Path, cfg: DictConfig) -> None:
    """Write the ledger's ``benchmark.yaml``: the union of its saved selection and ``cfg``'s
    (:func:`ledger_config`); what every reader of the ledger (the report, the diagnosis tables)
    takes the preset from."""
    ledger = Path(ledger)
    saved = OmegaConf.load(ledger / "benchmark.yaml") if (ledger / "benchmark.yaml").exists() else None
    _write_if_changed(ledger / "benchmark.yaml", OmegaConf.to_yaml(ledger_config(cfg, saved)))


#: how :func:`config_changes` shows a key one of the two configs lacks
ABSENT = "(absent)"


def config_changes(old: Any, new: Any) -> tuple[dict[str, tuple[Any, Any]], dict[str, Any]]:
    """How the run config ``new`` differs from ``old`` (configs or nested dicts), key by flat key
    (``algo.lr``): ``changed`` maps a key whose value differs, or that ``new`` lacks, to ``(old
    value, new value)`` (:data:`ABSENT` for the missing one); ``added`` maps a key that only ``new``
    has (one the code of ``old`` did not have yet) to its value. A key of
    :data:`sdamarl.config.BEFORE_IT_EXISTED` that ``old`` lacks had that value there: the same run if ``new``
    keeps it, ``changed`` if not.

    >>> config_changes({"algo": {"lr": 0.1, "tau": 0.01}}, {"algo": {"lr": 0.2, "bc": None}})
    ({'algo.lr': (0.1, 0.2), 'algo.tau': (0.01, '(absent)')}, {'algo.bc': 'None'})
    >>> config_changes({"algo": {"lr": 0.1}}, {"algo": {"lr": 0.1, "bc_ratio": 0.33, "lr_scale": 1.0}})
    ({'algo.bc_ratio': ('None', 0.33)}, {})
    """
    before, after = flat_hparams(old), flat_hparams(new)
    implied = flat_hparams(BEFORE_IT_EXISTED)  # stringified as the two configs are
    before.update({k: v for k, v in implied.items() if k in after and k not in before})
    changed = {k: (v, after.get(k, ABSENT)) for k, v in before.items() if after.get(k, ABSENT) != v}
    added = {k: v for k, v in after.items() if k not in before}
    return dict(sorted(changed.items())), dict(sorted(added.items()))


def drift(
    ledger: str | Path, cells: Sequence[Cell], resolve: Callable[[Cell], Any]
) -> dict[str, dict[str, Any]]:
    """The cells of ``cells`` done in ``ledger`` whose ``config.yaml`` is not the run config they
    resolve to now (``resolve(cell)``: a recipe default changed since they ran, or a key was added):
    ``{cell name: {"changed": ..., "added": ...}}`` of :func:`config_changes`, only cells with
    either. A ledger cell counts as done whatever its config, so this is how a changed default
    shows which cells no longer measure it."""
    out: dict[str, dict[str, Any]] = {}
    for c in cells:
        if not in_ledger(ledger, c):
            continue
        saved = ledger_cell(ledger, c.group, c.scenario, c.seed) / "config.yaml"
        if not saved.exists():  # a cell published before the ledger kept configs
            continue
        changed, added = config_changes(OmegaConf.load(saved), ledger_run_config(resolve(c)))
        if changed or added:
            out[c.name] = {"changed": changed, "added": added}
    return out


def adopt(
    source: str | Path,
    ledger: str | Path,
    cells: Sequence[Cell],
    groups: Mapping[str, str],
    resolve: Callable[[Cell], Any],
    new_keys: Sequence[str] = (),
    log: Callable[[str], None] = print,
) -> dict[str, list[str]]:
    """Copy into ``ledger`` each of ``cells`` whose group ``groups`` maps to a group of the ledger
    ``source`` (``{group here: group there}``) that has the same scenario and seed done, when the
    two are the same run: the source cell's ``config.yaml`` equals the config this cell resolves to
    (``resolve(cell)``, a run config), key by key. ``new_keys`` are keys the source's code did not
    have yet, accepted at this cell's value (the caller has checked that they keep its behaviour);
    any other difference refuses the cell and names the keys. An adopted ``cell.json`` keeps the
    source's code and says where it came from (``adopted_from``). Returns ``{"adopted": [...],
    "in ledger": [...], "not in source": [...], "differ": [...]}``."""
    source, ledger = Path(source), Path(ledger)
    if not (source / "benchmark.yaml").exists():
        raise ValueError(
            f"bad value for 'adopt.source': {shown(source)} is not a results ledger (no benchmark.yaml)"
        )
    out: dict[str, list[str]] = {"adopted": [], "in ledger": [], "not in source": [], "differ": []}
    for c in cells:
        if c.group not in groups:
            continue
        if in_ledger(ledger, c):
            out["in ledger"].append(c.name)
            continue
        there = ledger_cell(source, groups[c.group], c.scenario, c.seed)
        if cell_state(there) != "done":
            out["not in source"].append(c.name)
            continue
        changed, added = config_changes(OmegaConf.load(there / "config.yaml"), ledger_run_config(resolve(c)))
        changed.update({k: (ABSENT, v) for k, v in added.items() if k not in new_keys})
        if changed:
            where = f"{groups[c.group]}/{c.scenario}/seed{c.seed}"
            keys = ", ".join(f"{k}: {o!r} there, {n!r} here" for k, (o, n) in sorted(changed.items())[:6])
            log(f"  not adopted: {c.name} differs from {where} in {keys}")
            out["differ"].append(c.name)
            continue
        target = ledger_cell(ledger, c.group, c.scenario, c.seed)
        if target.exists():  # a half-written cell of an interrupted adoption
            shutil.rmtree(target)
        target.mkdir(parents=True)
        for name in (*CELL_FILES, "config.yaml"):
            if (there / name).exists():
                shutil.copyfile(there / name, target / name)
        info = read_json(there / "cell.json")
        info["adopted_from"] = f"{source.name}/{groups[c.group]}/{c.scenario}/seed{c.seed}"
        (target / "cell.json").write_text(json.dumps(info, indent=2) + "\n")  # last: the cell is done now
        ref = source / "reference" / c.scenario / "metrics.json"
        if ref.exists() and not (ledger / "reference" / c.scenario / "metrics.json").exists():
            (ledger / "reference" / c.scenario).mkdir(parents=True, exist_ok=True)
            shutil.copyfile(ref, ledger / "reference" / c.scenario / "metrics.json")
        out["adopted"].append(c.name)
    log(f"ledger {shown(ledger)}: adopted {len(out['adopted'])} cells from {shown(source)}")
    return out


def load_ledger(ledger: str | Path, cfg: DictConfig) -> BenchmarkData:
    """Every cell ``cfg`` plans, read from the ledger alone (a cell not in it is pending), and its
    reference rows. The newest code is the newest of every cell of the ledger (``provenance``)."""
    ledger = Path(ledger)
    codes = [read_json(p).get("code") for p in sorted(ledger.glob("*/*/seed*/cell.json"))]
    return benchmark_data(
        cfg,
        ledger,
        lambda g, sc, s: ledger_cell(ledger, g, sc, s),
        ledger / "reference",
        codes,
        frozen=read_frozen(ledger),
    )


def merged_data(root: str | Path, ledger: str | Path | None, cfg: DictConfig) -> BenchmarkData:
    """Every cell ``cfg`` plans: from the ledger where it is done there, else from the benchmark
    folder ``root`` (for the time left: a ledger cell's wall time counts as any other's)."""
    root = Path(root)

    def folder_of(group: str, scenario: str, seed: int) -> Path:
        if ledger is not None:
            own = ledger_cell(ledger, group, scenario, seed)
            if cell_state(own) == "done":
                return own
        return cell_folder(root, group, scenario, seed)

    return benchmark_data(cfg, root, folder_of, root / "reference", frozen=read_frozen(ledger))
