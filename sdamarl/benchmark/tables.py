"""The benchmark's tables: per-seed scores -> rows with mean ± SD, IQM [95 % CI] and P(improvement).

    data = load_benchmark("runs/benchmark-quick")
    rows = study_table(data, "main")           # one row per group × scenario × metric (+ expert, random)
    print(to_markdown(rows))                   # the layout of the paper's Tables 2–5
    to_csv(rows, "runs/benchmark-quick/main.csv")
    to_marl_eval_json(data, "runs/benchmark-quick/marl_eval.json")
    print(robustness_table(data))

A seed's score is :meth:`CellRecord.score` (mean of its last three evaluations); intervals and
probabilities of improvement are per scenario (``docs/statistics.md``).
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sdamarl.benchmark.paper_numbers import PAPER_GROUPS, PAPER_TABLE_INFO, PAPER_TABLES
from sdamarl.benchmark.records import BenchmarkData
from sdamarl.benchmark.stats import HIGHER_IS_BETTER, bootstrap_ci, mean_sd, probability_of_improvement

__all__ = [
    "REFERENCE_LABELS",
    "TABLE_METRICS",
    "all_scenarios",
    "format_value",
    "robustness_table",
    "study_table",
    "to_csv",
    "to_markdown",
    "to_marl_eval_json",
]

#: the metrics of the paper's Tables 2–5, in order
TABLE_METRICS = tuple(PAPER_TABLE_INFO)
#: reference rows (``BenchmarkData.references[scenario]``) and their labels
REFERENCE_LABELS = {"expert": "Expert (scripted)", "random": "Random policy"}
#: metrics printed in percent
PERCENT_METRICS = ("tracking_accuracy", "capture_rate", "obstacle_violation_rate")
#: environment name of the marl-eval export
MARL_EVAL_ENV = "auv_tracking"

CSV_COLUMNS = (
    "group", "label", "kind", "scenario", "metric", "n", "n_nan", "pending", "failed", "older", "scores",
    "mean", "sd", "iqm", "iqm_low", "iqm_high", "versus", "poi", "poi_low", "poi_high",
    "paper_mean", "paper_sd",
)  # fmt: skip
#: after a seed's score in the per-seed tables: the cell ran on older code (provenance.py)
OLDER_MARK = "†"
NONE = "—"


def _check_metrics(metrics: Sequence[str]) -> None:
    bad = [m for m in metrics if m not in HIGHER_IS_BETTER]
    if bad:
        raise ValueError(f"unknown metric(s) {bad}; allowed: {sorted(HIGHER_IS_BETTER)}")


def _finite(values: Sequence[float]) -> list[float]:
    return [v for v in values if not math.isnan(v)]


def _status_counts(data: BenchmarkData, group: str, scenario: str) -> tuple[int, int]:
    cells = data.cells(group, scenario, done_only=False)
    failed = sum(c.status == "failed" for c in cells)
    return sum(not c.done for c in cells) - failed, failed


def study_table(
    data: BenchmarkData,
    study: str,
    metrics: Sequence[str] = TABLE_METRICS,
    scenarios: Sequence[str] | None = None,
    reps: int = 2000,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Rows (dicts, keys :data:`CSV_COLUMNS`) for every group of ``study`` × scenario × metric, then
    the expert and random reference rows of each scenario × metric.

    ``n`` counts finished seeds; NaN seed scores (e.g. a tracking-phase metric with no capture) are
    kept in ``scores`` and left out of the statistics (``n_nan``); ``older`` counts the finished
    seeds that ran on older code than the newest (:meth:`BenchmarkData.older`). ``poi`` is P(the study's first
    group better than this one) with its CI (None for the first group and reference rows); ``paper_*``
    are filled for the main study only. Reference rows have ``kind="reference"``, their ``n`` is the
    number of pooled evaluation episodes where the reference metrics say it (``episodes``).
    """
    if study not in data.studies:
        raise ValueError(f"unknown study {study!r}; allowed: {sorted(data.studies)}")
    _check_metrics(metrics)
    allowed = data.study_scenarios(study)
    scenarios = list(allowed if scenarios is None else scenarios)
    bad = [s for s in scenarios if s not in allowed]
    if bad:
        raise ValueError(f"unknown scenario(s) {bad} for study {study!r}; allowed: {allowed}")
    groups = data.studies[study]
    first = groups[0]
    rows = []
    for group in groups:
        for sc in scenarios:
            if not data.cells(group, sc, done_only=False):
                continue  # the group is not run on this scenario
            pending, failed = _status_counts(data, group, sc)
            older = sum(data.older(c) for c in data.cells(group, sc))
            for metric in metrics:
                scores = data.scores(group, sc, metric)
                finite = _finite(scores)
                row = _stat_row(finite, reps, seed)
                row.update(
                    group=group, label=data.label(group), kind="trained", scenario=sc, metric=metric,
                    n=len(scores), n_nan=len(scores) - len(finite), pending=pending, failed=failed,
                    older=older, scores=scores, versus=data.label(first),
                )  # fmt: skip
                if group != first:
                    ref = _finite(data.scores(first, sc, metric))
                    if ref and finite:
                        p, lo, hi = probability_of_improvement(
                            ref, finite, HIGHER_IS_BETTER[metric], reps, seed
                        )
                        row.update(poi=p, poi_low=lo, poi_high=hi)
                paper = PAPER_TABLES.get(metric, {}).get(group, {}).get(sc) if study == "main" else None
                if paper is not None:
                    row.update(paper_mean=paper[0], paper_sd=paper[1])
                rows.append(row)
    for sc in scenarios:
        for name, label in REFERENCE_LABELS.items():
            ref = data.references.get(sc, {}).get(name)
            if ref is None:
                continue
            for metric in metrics:
                row = dict.fromkeys(CSV_COLUMNS)
                value, sd = ref.get(metric), ref.get(f"{metric}_sd")
                row.update(
                    group=name, label=label, kind="reference", scenario=sc, metric=metric,
                    n=ref.get("episodes"), n_nan=0, pending=0, failed=0, older=0,
                    scores=[] if value is None else [float(value)],
                    mean=None if value is None else float(value), sd=None if sd is None else float(sd),
                )  # fmt: skip
                rows.append(row)
    return rows


def _stat_row(finite: list[float], reps: int, seed: int) -> dict[str, Any]:
    row = dict.fromkeys(CSV_COLUMNS)
    if finite:
        row["mean"], row["sd"] = mean_sd(finite)
        row["iqm"], row["iqm_low"], row["iqm_high"] = bootstrap_ci(finite, "iqm", reps, seed)
    return row


def format_value(value: float | None, metric: str, sd: bool = False) -> str:
    """One number as the tables print it: percent with 2 decimals for shares (accuracy), else 4
    significant digits (2 for an SD); None and NaN as "—".

    >>> format_value(0.6644, "tracking_accuracy"), format_value(0.0154771, "velocity_difference_mean")
    ('66.44', '0.01548')
    """
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return NONE
    if math.isinf(value):
        return "∞" if value > 0 else "−∞"
    if metric in PERCENT_METRICS:
        return f"{100 * value:.2f}"
    if abs(value) >= 1e4:
        return f"{value:.0f}"
    return f"{value:.2g}" if sd else f"{value:.4g}"


def _mean_sd_cell(mean: float | None, sd: float | None, metric: str, n: int | None = None) -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return NONE
    out = format_value(mean, metric)
    if sd is not None and not (isinstance(sd, float) and math.isnan(sd)):
        out += f" ± {format_value(sd, metric, sd=True)}"
    if metric in PERCENT_METRICS:
        out += " %"
    return out if n is None else f"{out} ({n})"


def _ci_cell(point: float | None, low: float | None, high: float | None, metric: str) -> str:
    if point is None or (isinstance(point, float) and math.isnan(point)):
        return NONE
    if low is None or math.isnan(low):
        return format_value(point, metric)
    return f"{format_value(point, metric)} [{format_value(low, metric)}, {format_value(high, metric)}]"


def _poi_cell(row: dict[str, Any]) -> str:
    if row.get("poi") is None:
        return NONE
    if row["poi_low"] is None or math.isnan(row["poi_low"]):
        return f"{row['poi']:.2f}"
    return f"{row['poi']:.2f} [{row['poi_low']:.2f}, {row['poi_high']:.2f}]"


def _row_order(rows: list[dict[str, Any]]) -> list[str]:
    groups = list(dict.fromkeys(r["group"] for r in rows if r["kind"] == "trained"))
    paper = [g for g in PAPER_GROUPS if g in groups]
    refs = [g for g in REFERENCE_LABELS if any(r["group"] == g for r in rows)]
    return paper + [g for g in groups if g not in paper] + refs


def _metric_title(metric: str) -> str:
    better = "higher" if HIGHER_IS_BETTER[metric] else "lower"
    unit = ", %" if metric in PERCENT_METRICS else ""
    info = PAPER_TABLE_INFO.get(metric)
    name = f"Table {info['table']} — {info['caption']}" if info else metric
    return f"{name} (`{metric}`{unit}; {better} is better)"


def to_markdown(
    rows: list[dict[str, Any]], metrics: Sequence[str] | None = None, heading: str = "###"
) -> str:
    """One markdown table per metric: rows = algorithms (paper order, then others, then expert and
    random), per scenario the columns "mean ± SD (n)", "IQM [95 % CI]", "P(<first> better) [CI]"
    and "paper" (only where some row has a paper value). Missing cells print "—"; pending and failed
    seeds and NaN scores are listed under each table."""
    metrics = list(dict.fromkeys(r["metric"] for r in rows)) if metrics is None else list(metrics)
    _check_metrics(metrics)
    order = _row_order(rows)
    out = []
    for metric in metrics:
        mrows = [r for r in rows if r["metric"] == metric]
        if not mrows:
            continue
        scenarios = list(dict.fromkeys(r["scenario"] for r in mrows))
        versus = next((r["versus"] for r in mrows if r.get("versus")), "first")
        with_paper = any(r.get("paper_mean") is not None for r in mrows)
        cols = ["mean ± SD (n)", "IQM [95 % CI]", f"P({versus} better) [CI]"] + (
            ["paper"] if with_paper else []
        )
        header = ["Algorithm"] + [f"{sc} {c}" for sc in scenarios for c in cols]
        lines = [f"{heading} {_metric_title(metric)}", "", "| " + " | ".join(header) + " |"]
        lines.append("|" + " --- |" * len(header))
        by_key = {(r["group"], r["scenario"]): r for r in mrows}
        for group in order:
            grows = [by_key.get((group, sc)) for sc in scenarios]
            if not any(grows):
                continue
            label = next(r["label"] for r in grows if r)
            cells = [label]
            for r in grows:
                if r is None:
                    cells += [NONE] * len(cols)
                    continue
                n = r["n"] if r["kind"] == "trained" else (f"{r['n']} ep." if r["n"] else "pooled")
                cells.append(_mean_sd_cell(r["mean"], r["sd"], metric, n))
                cells.append(_ci_cell(r["iqm"], r["iqm_low"], r["iqm_high"], metric))
                cells.append(_poi_cell(r))
                if with_paper:
                    cells.append(_mean_sd_cell(r.get("paper_mean"), r.get("paper_sd"), metric))
            lines.append("| " + " | ".join(cells) + " |")
        lines += _notes(mrows)
        out.append("\n".join(lines))
    return "\n\n".join(out) + "\n"


def seed_table(data: BenchmarkData, study: str, metric: str, heading: str = "###") -> str:
    """Every seed's score of ``metric`` (the mean of its last evaluations), one row per group of
    ``study`` in the tables' order and one column per seed and scenario: the numbers behind each
    mean ± SD. Unfinished seeds print "·", a seed run on older code than the newest gets
    :data:`OLDER_MARK`."""
    if study not in data.studies:
        raise ValueError(f"unknown study {study!r}; allowed: {sorted(data.studies)}")
    _check_metrics([metric])
    scenarios = data.study_scenarios(study)
    order = _row_order([{"group": g, "kind": "trained"} for g in data.studies[study]])
    unit = " (%)" if metric in PERCENT_METRICS else ""
    header = ["Algorithm"] + [f"{sc} seed {k}" for sc in scenarios for k in data.scenario_seeds(sc)]
    lines = [
        f"{heading} Per-seed scores: `{metric}`{unit}",
        "",
        "| " + " | ".join(header) + " |",
        "|" + " --- |" * len(header),
    ]
    for group in order:
        cells = [data.label(group)]
        for sc in scenarios:
            done = {
                r.seed: format_value(r.score(metric), metric) + OLDER_MARK * data.older(r)
                for r in data.cells(group, sc)
            }
            cells += [done.get(k, "·") for k in data.scenario_seeds(sc)]
        lines.append("| " + " | ".join(cells) + " |")
    if any(data.older(r) for g in data.studies[study] for sc in scenarios for r in data.cells(g, sc)):
        lines += ["", f"{OLDER_MARK}: the cell ran on older code than the newest of the benchmark's cells."]
    return "\n".join(lines) + "\n"


def _notes(mrows: list[dict[str, Any]]) -> list[str]:
    notes = []
    unfinished = [
        f"{r['label']} {r['scenario']}: " + ", ".join(
            f"{k} {r[k]}" for k in ("pending", "failed") if r[k]
        )
        for r in mrows
        if r["kind"] == "trained" and (r["pending"] or r["failed"])
    ]  # fmt: skip
    if unfinished:
        notes.append("Seeds not finished: " + "; ".join(unfinished) + ".")
    older = [f"{r['label']} {r['scenario']} ({r['older']})" for r in mrows if r.get("older")]
    if older:
        notes.append(
            "Seeds run on older code than the newest of the benchmark's cells: " + ", ".join(older) + "."
        )
    nans = [f"{r['label']} {r['scenario']} ({r['n_nan']})" for r in mrows if r.get("n_nan")]
    if nans:
        notes.append("Seeds with a NaN score, left out of the statistics: " + ", ".join(nans) + ".")
    notes.append(
        "n = finished seeds (reference rows: evaluation episodes pooled, no CI); IQM and P(improvement) "
        "intervals: percentile bootstrap over seeds, 95 %."
    )
    return ["", *notes]


def to_csv(rows: list[dict[str, Any]], path: str | Path) -> Path:
    """Write ``rows`` (one per group × scenario × metric) to ``path``; ``scores`` is ';'-joined."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for r in rows:
            out = {k: ("" if r.get(k) is None else r.get(k)) for k in CSV_COLUMNS}
            out["scores"] = ";".join(repr(float(v)) for v in r.get("scores") or ())
            writer.writerow(out)
    return path


def to_marl_eval_json(data: BenchmarkData, path: str | Path, groups: Sequence[str] | None = None) -> dict:
    """Write every finished cell in marl-eval's raw-data layout (instadeepai/marl-eval README,
    "Data Structure for Raw Experiment data") and return the dict::

        {"auv_tracking": {scenario: {group: {"run_<seed>": {
            "step_<k>": {"step_count": frames, metric: [value], ...},   # k = 0, 1, ... per evaluation
            "absolute_metrics": {metric: [seed score]}}}}}}

    Each evaluation is one pooled value, so every list has one element; ``absolute_metrics`` holds
    the seed's score (mean of its last three evaluations). NaN stays NaN (Python's json reads it).
    marl-eval needs equal runs and steps everywhere: export a finished benchmark.
    """
    groups = list(dict.fromkeys(g for gs in data.studies.values() for g in gs)) if groups is None else groups
    bad = [g for g in groups if g not in data.groups]
    if bad:
        raise ValueError(f"unknown group(s) {bad}; allowed: {sorted(data.groups)}")
    out: dict[str, dict] = {MARL_EVAL_ENV: {}}
    for sc in all_scenarios(data):
        task = {}
        for group in groups:
            runs = {}
            for cell in data.cells(group, sc):
                run = {}
                for k, point in enumerate(cell.curve or ()):
                    step = {"step_count": int(point["frames"])}
                    step.update({m: [float(v)] for m, v in point.items() if m in HIGHER_IS_BETTER})
                    run[f"step_{k}"] = step
                scores = cell.metrics.get("mean_last_3", {})
                run["absolute_metrics"] = {m: [float(v)] for m, v in scores.items() if m in HIGHER_IS_BETTER}
                runs[f"run_{cell.seed}"] = run
            if runs:
                task[group] = runs
        if task:
            out[MARL_EVAL_ENV][sc] = task
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1))
    return out


def all_scenarios(data: BenchmarkData) -> list[str]:
    """Every scenario of any study, the main ``scenarios`` first."""
    return list(
        dict.fromkeys([*data.scenarios, *(s for st in data.studies for s in data.study_scenarios(st))])
    )


def _condition_key(name: str) -> tuple[str, float, str]:
    """Sort "current_x0.5" before "current_x1" before "sonar_noise_x2"."""
    m = re.fullmatch(r"(.*)_x([0-9.]+)", name)
    return (m.group(1), float(m.group(2)), name) if m else (name, 0.0, name)


#: under the robustness tables: what the training condition's column is, and why it is not Table 2's
ROBUSTNESS_NOTE = (
    "mean ± SD (n seeds) of each trained policy at its last frame, evaluated once per condition. "
    "The training condition (`current_x1.0`) thus scores the final policy, like the run's last "
    "evaluation, not Table 2's score (the mean of the last three evaluations): where the policies "
    "still improve at the end of the budget, it is the higher of the two."
)


def robustness_table(
    data: BenchmarkData,
    group_order: Sequence[str] | None = None,
    metric: str = "tracking_accuracy",
    heading: str = "###",
) -> str:
    """Markdown: per scenario, ``metric`` of each trained group (rows) under each robustness condition
    (columns, the keys of ``CellRecord.robustness``) as mean ± SD (n) over finished seeds."""
    _check_metrics([metric])
    if group_order is None:
        group_order = list(dict.fromkeys(g for gs in data.studies.values() for g in gs))
    bad = [g for g in group_order if g not in data.groups]
    if bad:
        raise ValueError(f"unknown group(s) {bad}; allowed: {sorted(data.groups)}")
    out = []
    for sc in all_scenarios(data):
        cells = {g: [c for c in data.cells(g, sc) if c.robustness] for g in group_order}
        conditions = sorted(
            {k for cs in cells.values() for c in cs for k in c.robustness}, key=_condition_key
        )
        if not conditions:
            continue
        lines = [
            f"{heading} Robustness, {sc} (`{metric}`)",
            "",
            "| Algorithm | " + " | ".join(conditions) + " |",
        ]
        lines.append("|" + " --- |" * (len(conditions) + 1))
        for g, cs in cells.items():
            if not cs:
                continue
            row = [data.label(g)]
            for cond in conditions:
                vals = _finite(
                    [float(c.robustness[cond].get(metric, math.nan)) for c in cs if cond in c.robustness]
                )
                m, s = mean_sd(vals)
                row.append(_mean_sd_cell(m, s, metric, len(vals)) if vals else NONE)
            lines.append("| " + " | ".join(row) + " |")
        out.append("\n".join(lines))
    if not out:
        return "_No robustness results yet._\n"
    return "\n\n".join(out) + "\n\n" + ROBUSTNESS_NOTE + "\n"
