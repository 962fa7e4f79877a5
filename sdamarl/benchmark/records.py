"""What a benchmark folder holds, read back as plain data for the statistics, tables and figures.

    data = load_benchmark("runs/benchmark-quick")
    [r for r in data.records if r.group == "sdamarl" and r.scenario == "2v1" and r.done]

A benchmark folder (written by ``recipes/benchmark.py``)::

    benchmark.yaml                               the resolved benchmark config (groups, studies, ...)
    cells/<group>/<scenario>/seed<k>/            an ordinary run folder of the group's recipe
    cells/<group>/<scenario>/seed<k>.log         its console output (training and robustness)
        cell.json                                {"status": "done" | "failed", "wall_s", "command",
                                                  "code": what it ran on (provenance.py), ...}
        robustness.json                          {condition: tracking metrics} of the trained policy
    reference/<scenario>/metrics.json            {"expert": metrics, "random": metrics} on the eval worlds

The results ledger (:mod:`sdamarl.benchmark.ledger`) holds the same small files of the finished
cells without the ``cells/`` level; :func:`benchmark_data` reads either layout.

A cell is one (group, scenario, seed); a *group* is one configuration (an algorithm and its
overrides: ``sdamarl``, ``maddpg``, ``sdamarl_T10``, ``sdamarl_no_bc``, ...) and a *study* an
ordered list of groups compared together (``main``, ``diffusion_steps``, ``ablation``): a group can
be in several studies (the default SDA-MARL is T = 5 of the sweep and the full model of the
ablation), and its cells are trained once.

A seed's score on a metric is :meth:`CellRecord.score`: the mean of the run's last three
evaluations (``metrics.json``'s ``mean_last_3``), not one noisy point. A cell's frame budget is
:func:`budget` (``budgets[scenario]``, else ``total_frames``), its scenario's seeds
:func:`scenario_seeds` (``seeds_per_scenario[scenario]``, else ``seeds``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from sdamarl.benchmark.provenance import apart_reason, is_older, newest

__all__ = [
    "BenchmarkData",
    "CellRecord",
    "GroupSpec",
    "benchmark_data",
    "budget",
    "load_benchmark",
    "read_cell",
    "scenario_seeds",
]

#: metrics.json's key of the seed score (the mean of the last 3 evaluations)
SCORE_KEY = "mean_last_3"


@dataclass(frozen=True)
class GroupSpec:
    """One configuration of the benchmark: ``algorithm``'s recipe with ``overrides``.

    ``params`` are the swept values a figure needs (``{"diffusion_steps": 10}``)."""

    name: str
    label: str
    algorithm: str
    overrides: tuple[str, ...] = ()
    params: dict[str, Any] = field(default_factory=dict)


@dataclass
class CellRecord:
    """One (group, scenario, seed) cell and what its run folder holds (None where absent)."""

    group: str
    scenario: str
    seed: int
    folder: Path
    status: str  # "done" | "failed" | "pending" (not run, or interrupted: resumable) | "apart"
    metrics: dict[str, Any] | None = None  # metrics.json: last evaluation (flat) + mean_last_3
    curve: list[dict[str, float]] | None = None  # curve.json: every evaluation, with frames, wall_s
    robustness: dict[str, dict[str, float]] | None = None  # robustness.json
    wall_s: float | None = None  # wall time of the cell's training process (cell.json)
    code: dict[str, Any] | None = None  # cell.json's "code": what it ran on (provenance.code_version)
    platform: dict[str, Any] | None = None  # cell.json's "platform" (provenance.platform_info)
    apart: str | None = None  # why a finished cell is not of its frozen campaign (status "apart")

    @property
    def done(self) -> bool:
        return self.status == "done" and self.metrics is not None

    def seconds_per_frame(self, total_frames: int | None = None) -> float | None:
        """Training wall seconds per frame: ``wall_s / frames`` at the last evaluation with a
        ``wall_s`` (the loop's own clock, summed over resumed pieces), else the cell's process time
        over its last frames (or ``total_frames``); None when neither is known."""
        timed = [e for e in self.curve or () if e.get("wall_s") is not None and e.get("frames", 0) > 0]
        if timed:
            return float(timed[-1]["wall_s"]) / float(timed[-1]["frames"])
        frames = float(self.curve[-1]["frames"]) if self.curve else total_frames
        if self.wall_s is None or not frames:
            return None
        return self.wall_s / float(frames)

    def score(self, metric: str) -> float:
        """The seed's value of ``metric``: the mean over its last evaluations."""
        if not self.done:
            raise ValueError(f"cell {self.group}/{self.scenario}/seed{self.seed} is {self.status}: no score")
        scores = self.metrics[SCORE_KEY]
        if metric not in scores:
            raise ValueError(f"unknown metric {metric!r}; allowed: {sorted(scores)}")
        return float(scores[metric])


@dataclass
class BenchmarkData:
    root: Path
    groups: dict[str, GroupSpec]
    studies: dict[str, list[str]]  # study -> group names, in order (the first is the reference one)
    scenarios: list[str]
    seeds: list[int]
    total_frames: int
    records: list[CellRecord]
    references: dict[str, dict[str, dict[str, float]]]  # scenario -> {"expert"|"random": metrics}
    scenarios_of: dict[str, list[str]] = field(default_factory=dict)  # study -> its scenarios
    budgets: dict[str, int] = field(default_factory=dict)  # scenario -> frames per cell (else total_frames)
    seeds_of: dict[str, list[int]] = field(default_factory=dict)  # scenario -> its seeds (else seeds)
    newest_code: dict[str, Any] | None = None  # the newest code of its cells (provenance.newest)
    frozen: dict[str, Any] | None = None  # the campaign's code and lock (provenance.freeze_record)

    def frames(self, scenario: str) -> int:
        """The frame budget of a cell on ``scenario``."""
        return int(self.budgets.get(scenario, self.total_frames))

    def scenario_seeds(self, scenario: str) -> list[int]:
        """The seeds planned on ``scenario``."""
        return list(self.seeds_of.get(scenario, self.seeds))

    def budget_text(self, scenarios: Sequence[str] | None = None) -> str:
        """``"160,000 frames per cell"``, or per scenario where the budgets of ``scenarios``
        (default: the main ones) differ: ``"2v1 1,024,000 / 4v2 1,536,000 frames per cell"``."""
        frames = {sc: self.frames(sc) for sc in (self.scenarios if scenarios is None else scenarios)}
        if len(set(frames.values())) <= 1:
            return f"{next(iter(frames.values()), self.total_frames):,} frames per cell"
        return " / ".join(f"{sc} {f:,}" for sc, f in frames.items()) + " frames per cell"

    def seeds_text(self) -> str:
        """``"0, 1, 2, 3, 4"``, with the scenarios that have their own seeds: ``"...; 8v3: 0, 1, 2"``."""
        own = [
            f"{sc}: {', '.join(map(str, s))}"
            for sc, s in self.seeds_of.items()
            if list(s) != list(self.seeds)
        ]
        return "; ".join([", ".join(map(str, self.seeds)), *own])

    def older(self, record: CellRecord) -> bool:
        """Whether ``record`` ran on older code than the newest of this data (:mod:`provenance`)."""
        return is_older(record.code, self.newest_code)

    def cells(self, group: str, scenario: str, done_only: bool = True) -> list[CellRecord]:
        """The records of ``group`` on ``scenario``, by seed."""
        out = [r for r in self.records if r.group == group and r.scenario == scenario]
        return sorted((r for r in out if r.done or not done_only), key=lambda r: r.seed)

    def scores(self, group: str, scenario: str, metric: str) -> list[float]:
        """Per-seed scores (finished cells only), by seed."""
        return [r.score(metric) for r in self.cells(group, scenario)]

    def label(self, group: str) -> str:
        return self.groups[group].label

    def reference(self, scenario: str, who: str, metric: str) -> float | None:
        """``metric`` of reference row ``who`` ("expert" | "random") on ``scenario``; None when it is
        missing or not finite."""
        value = (self.references.get(scenario, {}).get(who) or {}).get(metric)
        return float(value) if value is not None and math.isfinite(float(value)) else None

    def remaining_seconds(self, workers: int = 1) -> tuple[float, int]:
        """(estimated wall seconds, cells) left: each unfinished cell costs its frame budget times
        the median wall seconds per budget frame of the finished cells of its group and scenario,
        else of its scenario, else of all; the sum is shared by ``workers``. NaN while no cell has
        finished."""
        done = [(r, r.wall_s / self.frames(r.scenario)) for r in self.records if r.done and r.wall_s]
        left = [r for r in self.records if not r.done]
        if not done:
            return math.nan, len(left)

        def median(xs: list[float]) -> float:
            xs = sorted(xs)
            return (xs[(len(xs) - 1) // 2] + xs[len(xs) // 2]) / 2

        everything = median([rate for _, rate in done])
        total = 0.0
        for r in left:
            same = [rate for d, rate in done if d.group == r.group and d.scenario == r.scenario]
            scen = [rate for d, rate in done if d.scenario == r.scenario]
            total += (median(same) if same else median(scen) if scen else everything) * self.frames(
                r.scenario
            )
        return total / max(1, workers), len(left)

    def study_scenarios(self, study: str) -> list[str]:
        """The scenarios ``study`` runs on (the main ``scenarios`` unless it has its own)."""
        return self.scenarios_of.get(study, self.scenarios)


def cell_folder(root: str | Path, group: str, scenario: str, seed: int) -> Path:
    return Path(root) / "cells" / group / scenario / f"seed{seed}"


def _json(path: Path) -> Any:
    return json.loads(path.read_text()) if path.exists() else None


def read_cell(folder: Path, group: str, scenario: str, seed: int) -> CellRecord:
    """The record of the cell whose files are in ``folder`` (a run folder or a ledger cell)."""
    cell = _json(folder / "cell.json") or {}
    metrics = _json(folder / "metrics.json")
    status = cell.get("status", "pending")
    if status == "interrupted":  # checkpointed on a signal: resumed by the next run
        status = "pending"
    if status == "done" and metrics is None:
        status = "failed"  # the process ended without its metrics: report, do not score
    wall = cell.get("wall_s")
    return CellRecord(
        group=group,
        scenario=scenario,
        seed=seed,
        folder=folder,
        status=status,
        metrics=metrics,
        curve=_json(folder / "curve.json"),
        robustness=_json(folder / "robustness.json"),
        wall_s=None if wall is None or (isinstance(wall, float) and math.isnan(wall)) else float(wall),
        code=cell.get("code"),
        platform=cell.get("platform"),
    )


def groups_from_config(cfg: Any) -> dict[str, GroupSpec]:
    out = {}
    for name, g in cfg.groups.items():
        g = OmegaConf.to_container(g, resolve=True) if not isinstance(g, dict) else g
        out[name] = GroupSpec(
            name=name,
            label=g.get("label", name),
            algorithm=g.get("algorithm", name),
            overrides=tuple(g.get("overrides", ())),
            params=dict(g.get("params", {})),
        )
    return out


def load_benchmark(root: str | Path) -> BenchmarkData:
    """Read ``root`` (a folder written by ``recipes/benchmark.py``): every cell of its config,
    finished or not, and the reference rows."""
    root = Path(root)
    if not (root / "benchmark.yaml").exists():
        raise ValueError(f"{str(root)!r} is not a benchmark folder (no benchmark.yaml)")
    cfg = OmegaConf.load(root / "benchmark.yaml")
    return benchmark_data(cfg, root, lambda g, sc, seed: cell_folder(root, g, sc, seed), root / "reference")


def benchmark_data(
    cfg: Any,
    root: Path,
    folder_of: Callable[[str, str, int], Path],
    reference: Path,
    codes: Iterable[dict[str, Any] | None] | None = None,
    frozen: dict[str, Any] | None = None,
) -> BenchmarkData:
    """Every cell that ``cfg`` (a benchmark config) plans, read from ``folder_of(group, scenario,
    seed)``, and the reference rows in ``reference/<scenario>/metrics.json``. The newest code (what
    marks a cell older) is the newest of ``codes`` (default: of these finished cells'). With
    ``frozen`` (a campaign's :func:`~sdamarl.benchmark.provenance.freeze_record`), a finished cell
    of other code or lock is ``"apart"`` (its reason in ``apart``): listed, never scored."""
    groups = groups_from_config(cfg)
    studies = {s: list(g) for s, g in cfg.studies.items() if g}  # an empty study is left out
    scenarios, seeds = list(cfg.scenarios), [int(s) for s in cfg.seeds]
    records = [
        read_cell(folder_of(g, sc, seed), g, sc, seed)
        for g, scs in group_scenarios(cfg).items()
        for sc in scs
        for seed in scenario_seeds(cfg, sc)
    ]
    for r in records if frozen else ():
        r.apart = apart_reason(r.code, r.platform, frozen) if r.done else None
        if r.apart:
            r.status = "apart"
    per_study = {s: study_scenarios(cfg, s) for s in studies}
    every = list(dict.fromkeys([*scenarios, *(s for ss in per_study.values() for s in ss)]))
    refs = {}
    for sc in every:
        m = _json(reference / sc / "metrics.json")
        if m is not None:
            refs[sc] = m
    own_seeds = cfg.get("seeds_per_scenario") or {}
    return BenchmarkData(
        root, groups, studies, scenarios, seeds, int(cfg.total_frames), records, refs, per_study,
        budgets={sc: budget(cfg, sc) for sc in every},
        seeds_of={sc: scenario_seeds(cfg, sc) for sc in own_seeds},
        newest_code=newest(r.code for r in records if r.done) if codes is None else newest(codes),
        frozen=frozen,
    )  # fmt: skip


def budget(cfg: Any, scenario: str) -> int:
    """Frames per cell on ``scenario``: ``budgets[scenario]``, else ``total_frames``."""
    own = cfg.get("budgets") or {}
    return int(own[scenario]) if scenario in own else int(cfg.total_frames)


def scenario_seeds(cfg: Any, scenario: str) -> list[int]:
    """The seeds of the cells on ``scenario``: ``seeds_per_scenario[scenario]``, else ``seeds``."""
    own = cfg.get("seeds_per_scenario") or {}
    return [int(s) for s in (own[scenario] if scenario in own else cfg.seeds)]


def study_scenarios(cfg: Any, study: str) -> list[str]:
    """The scenarios of ``study``: its ``study_scenarios`` entry, else the main ``scenarios``."""
    own = (cfg.get("study_scenarios") or {}).get(study)
    return list(own) if own else list(cfg.scenarios)


def group_scenarios(cfg: Any) -> dict[str, list[str]]:
    """Every group of a study and the union of its studies' scenarios (in the main order first)."""
    out: dict[str, list[str]] = {}
    for study, groups in cfg.studies.items():
        for g in groups:
            if g not in cfg.groups:
                raise ValueError(f"study {study!r} names unknown group {g!r}; groups: {sorted(cfg.groups)}")
            have = out.setdefault(g, [])
            have.extend(s for s in study_scenarios(cfg, study) if s not in have)
    return out
