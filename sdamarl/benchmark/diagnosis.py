"""The SDA-MARL factorial's table (``preset=diagnosis``, ``docs/sdamarl_diagnosis.md``): for each
arm, every seed's score, mean ± SD, P(arm better than the default) with its interval, the updates
made, the frames per second and the run-time diagnostics at the end of training.

    summary = train_summary(cell_folder)          # last logged scalars -> <cell>/train.json
    print(diagnosis_table(benchmark_folder, groups, "2v1"))
    print(curve_table(benchmark_folder, groups, "2v1"))   # accuracy at each evaluation, over seeds
    write_block("docs/x.md", "tables", diagnosis_section(benchmark_folder, groups, ["2v1", "4v2"]))

A cell's scalars are its CSV logs (``logs/<run>/scalars/**.csv``); :func:`train_summary` keeps the
end of each one in ``train.json`` (a few hundred bytes, kept in the results ledger), so the table
also builds where the logs are gone.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from sdamarl.benchmark.cells import read_json
from sdamarl.benchmark.curves import seed_mean_curve
from sdamarl.benchmark.stats import HIGHER_IS_BETTER, mean_sd, probability_of_improvement
from sdamarl.benchmark.tables import PERCENT_METRICS

__all__ = [
    "DIAGNOSTIC_COLUMNS",
    "KEPT_SCALARS",
    "TRAIN_FILE",
    "curve_table",
    "diagnosis_section",
    "diagnosis_table",
    "group_labels",
    "split_group",
    "train_summary",
    "write_block",
]

TRAIN_FILE = "train.json"
#: the scalars kept at the end of training: name in the logs → column title
DIAGNOSTIC_COLUMNS: dict[str, str] = {
    "diag/grad_cos_bc_q": "cos(g_BC, g_Q)",
    "diag/grad_ratio_bc_q": "‖g_BC‖/‖g_Q‖",
    "diag/q_prefers_target": "Q(a_tgt) > Q(π)",
    "diag/ema_online_distance": "EMA–online",
    "diag/online_resample_distance": "online–online",
    "diag/source1_share": "source-1 share",
    "harvest/tracking_accuracy": "harvest acc.",
    "harvest/label_share": "label share",
}
#: kept in ``train.json`` beside the columns, tabled on request (``norms``): the two norms behind
#: ``‖g_BC‖/‖g_Q‖`` (which of them moves between scenarios: docs/sdamarl_diagnosis.md, "The BC
#: term on 4v2") and the BC weight λ at the end (``algo.bc_ratio`` moves it). Cells run before
#: they were kept lack them: the column counts the seeds that have.
KEPT_SCALARS: dict[str, str] = {
    "diag/grad_norm_q": "‖g_Q‖",
    "diag/grad_norm_bc": "‖g_BC‖",
    "diag/bc_weight": "λ",
}
#: how many of the last logged points a scalar's end value averages (one batch is noisy)
LAST_POINTS = 5


def _read_csv(path: Path) -> list[tuple[float, float]]:
    with path.open() as f:
        return [(float(row[0]), float(row[1])) for row in csv.reader(f) if len(row) >= 2]


def train_summary(folder: str | Path, write: bool = True) -> dict[str, float]:
    """The end of a run's logged scalars: ``updates`` and ``frames`` (the last point), the mean
    ``frames_per_s`` over the run's last points and, for every :data:`DIAGNOSTIC_COLUMNS` and
    :data:`KEPT_SCALARS` scalar it logged, the mean of its last :data:`LAST_POINTS` points. Read
    from ``train.json`` when the logs are gone; written there (``write``) when read from the logs."""
    folder = Path(folder)
    saved = folder / TRAIN_FILE
    logs = sorted((folder / "logs").glob("*/scalars"))
    if not logs:
        if saved.exists():
            return json.loads(saved.read_text())
        raise FileNotFoundError(f"{folder} has neither CSV logs (logs/*/scalars) nor {TRAIN_FILE}")
    scalars = logs[-1]
    out: dict[str, float] = {}
    updates = _read_csv(scalars / "updates.csv")
    out["frames"], out["updates"] = updates[-1]
    for name in ("frames_per_s", *DIAGNOSTIC_COLUMNS, *KEPT_SCALARS):
        path = scalars / f"{name}.csv"
        if path.exists():
            points = [v for _, v in _read_csv(path)[-LAST_POINTS:] if not math.isnan(v)]
            out[name] = sum(points) / len(points) if points else math.nan
    if write:
        saved.write_text(json.dumps(out, indent=2))
    return out


def split_group(root: str | Path, group: str) -> tuple[Path, str]:
    """The folder and name of ``group``: a name of ``root``'s, or ``<other folder>:<name>``, a group
    of another benchmark folder or ledger (``results/bcweight:sdamarl_bc_ratio_rerun``)."""
    other, sep, name = group.rpartition(":")
    return (Path(other), name) if sep else (Path(root), group)


def _on_platform(folder: Path, platform: Mapping[str, str] | None) -> bool:
    """Whether the cell's ``cell.json`` platform record matches every ``key: value`` of ``platform``
    (``None``: every cell does; a cell without the record matches no filter)."""
    if not platform:
        return True
    have = read_json(folder / "cell.json").get("platform") or {}
    return all(str(have.get(k)) == v for k, v in platform.items())


def _where(root: Path, platform: Mapping[str, str] | None) -> str:
    """Where cells were looked for, for an error message."""
    return f"{root} on platform {dict(platform)}" if platform else str(root)


def _finished(
    root: Path, groups: Sequence[str], scenario: str, platform: Mapping[str, str] | None = None
) -> dict[str, dict[int, Path]]:
    """``{group: {seed: folder}}`` of the finished cells (those with ``metrics.json``), of the cells
    on ``platform`` only when given (:func:`_on_platform`); groups with none are left out. A group
    may live in another folder (:func:`split_group`)."""
    cells: dict[str, dict[int, Path]] = {}
    for group in groups:
        where, name = split_group(root, group)
        # a benchmark folder keeps its cells under cells/; the results ledger (results/<preset>/) at its top
        top = where / "cells" if (where / "cells").is_dir() else where
        done = {
            int(p.name[4:]): p
            for p in sorted((top / name / scenario).glob("seed*"))
            if (p / "metrics.json").exists() and _on_platform(p, platform)
        }
        if done:
            cells[group] = done
    return cells


def _score(folder: Path, metric: str) -> float:
    metrics = json.loads((folder / "metrics.json").read_text())
    return float(metrics["mean_last_3"][metric])


def _fmt(x: float, digits: int = 2) -> str:
    return "–" if x is None or math.isnan(x) else f"{x:.{digits}f}"


def diagnosis_table(
    root: str | Path,
    groups: Sequence[str],
    scenario: str = "2v1",
    reference: str = "sdamarl",
    metric: str = "tracking_accuracy",
    labels: Mapping[str, str] | None = None,
    norms: bool = False,
    platform: Mapping[str, str] | None = None,
) -> str:
    """A Markdown table of the finished cells of ``groups`` on ``scenario`` in the benchmark
    folder or results ledger ``root`` (a group may be another folder's, :func:`split_group`; with
    ``platform``, only the cells whose ``cell.json`` platform matches it, e.g. ``{"torch":
    "2.16.0+cu132"}``): per arm the seeds' ``mean_last_3`` scores (in %), mean ± SD,
    P(arm better than ``reference``) [95 % CI] (percentile bootstrap over seeds,
    :mod:`sdamarl.benchmark.stats`; better as :data:`~sdamarl.benchmark.stats.HIGHER_IS_BETTER`
    says for ``metric``), mean updates, frames/s and the diagnostics at the end (means over
    seeds); with ``norms`` also the two gradient norms of :data:`KEPT_SCALARS` (mean over the seeds
    that kept them, their number in brackets when not all did). Arms with no finished cell are left
    out; seeds are matched by number."""
    root = Path(root)
    labels = dict(labels or {})
    cells = _finished(root, groups, scenario, platform)
    if reference not in cells:
        raise ValueError(
            f"no finished cell of the reference group {reference!r} on {scenario} in {_where(root, platform)}"
        )
    scores = {g: {s: _score(p, metric) for s, p in c.items()} for g, c in cells.items()}
    scale, digits = (100, 1) if metric in PERCENT_METRICS else (1, 2)  # accuracy in %, a return as is
    train = {g: {s: train_summary(p) for s, p in c.items()} for g, c in cells.items()}
    seeds = sorted({s for c in cells.values() for s in c})
    head = [
        "arm",
        *(f"seed {s}" for s in seeds),
        "mean ± SD",
        f"P(better than {labels.get(reference, reference)})",
    ]
    head += ["updates", "frames/s", *DIAGNOSTIC_COLUMNS.values(), *(KEPT_SCALARS.values() if norms else ())]
    rows = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for g in cells:
        vals = [scores[g][s] for s in sorted(scores[g])]
        m, sd = mean_sd(vals)
        if g == reference:
            p = "–"
        else:
            point, lo, hi = probability_of_improvement(
                [[v] for v in vals], [[v] for v in scores[reference].values()], HIGHER_IS_BETTER[metric]
            )
            p = f"{point:.2f} [{_fmt(lo)}, {_fmt(hi)}]"
        per_seed = [f"{scale * scores[g][s]:.{digits}f}" if s in scores[g] else "–" for s in seeds]

        def kept(key: str, g: str = g) -> list[float]:
            return [t[key] for t in train[g].values() if key in t and not math.isnan(t[key])]

        def avg(key: str, g: str = g) -> float:
            xs = kept(key, g)
            return sum(xs) / len(xs) if xs else math.nan

        diag = [_fmt(avg(k)) for k in DIAGNOSTIC_COLUMNS]
        for k in KEPT_SCALARS if norms else ():
            n = len(kept(k))
            diag.append(_fmt(avg(k), 3) + (f" ({n})" if 0 < n < len(train[g]) else ""))
        row = [labels.get(g, g), *per_seed, f"{scale * m:.{digits}f} ± {_fmt(scale * sd, digits)}", p]
        row += [f"{avg('updates'):.0f}", f"{avg('frames_per_s'):.0f}", *diag]
        rows.append("| " + " | ".join(row) + " |")
    return "\n".join(rows)


def curve_table(
    root: str | Path,
    groups: Sequence[str],
    scenario: str = "2v1",
    metric: str = "tracking_accuracy",
    labels: Mapping[str, str] | None = None,
    platform: Mapping[str, str] | None = None,
) -> str:
    """A Markdown table of the finished cells' learning curves (the cells of :func:`diagnosis_table`,
    ``platform`` as there): per arm the mean over its seeds of
    ``metric`` (in %) at each evaluation (``curve.json``; columns at the first seed's frames, in
    thousands), then the number of seeds. Every cell of one benchmark evaluates at the same frames."""
    root = Path(root)
    labels = dict(labels or {})
    curves = {
        g: [json.loads((p / "curve.json").read_text()) for p in c.values()]
        for g, c in _finished(root, groups, scenario, platform).items()
    }
    if not curves:
        raise ValueError(f"no finished cell of {list(groups)} on {scenario} in {root}")
    points = min(len(c) for cs in curves.values() for c in cs)
    means = {g: seed_mean_curve([c[:points] for c in cs], metric) for g, cs in curves.items()}
    frames = next(iter(means.values()))[0]
    head = ["arm", *(f"{f / 1000:.0f} k" for f in frames), "seeds"]
    rows = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for g, (_, values) in means.items():
        cells = [labels.get(g, g), *(f"{100 * m:.1f}" for m in values), str(len(curves[g]))]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def group_labels(root: str | Path) -> dict[str, str]:
    """``{group: label}`` of a benchmark folder's saved ``benchmark.yaml``."""
    cfg: Any = OmegaConf.load(Path(root) / "benchmark.yaml")
    return {g: str(spec.get("label", g)) for g, spec in cfg.groups.items()}


def diagnosis_section(
    root: str | Path,
    groups: Sequence[str],
    scenarios: Sequence[str],
    reference: str = "sdamarl",
    labels: Mapping[str, str] | None = None,
    norms: bool = False,
    platform: Mapping[str, str] | None = None,
    metric: str = "tracking_accuracy",
) -> str:
    """Per scenario: a heading with each group's finished seeds, :func:`diagnosis_table` of
    ``metric`` and :func:`curve_table` of tracking accuracy (Markdown; ``platform`` as there). A
    scenario with no finished cell of ``groups`` is left out; none at all is a ``ValueError``."""
    root = Path(root)
    labels = dict(labels or {})
    parts = []
    for sc in scenarios:
        done = _finished(root, groups, sc, platform)
        if not done:
            continue
        counts = "; ".join(f"{labels.get(g, g)}: {len(seeds)}" for g, seeds in done.items())
        what = "" if metric == "tracking_accuracy" else f" (`{metric}`, the mean of the last 3 evaluations)"
        parts += [
            f"**{sc}**{what}, finished seeds per arm ({counts}):",
            diagnosis_table(
                root, groups, sc, reference, metric, labels=labels, norms=norms, platform=platform
            ),
            f"Learning curves, {sc} (tracking accuracy %, mean over each arm's seeds):",
            curve_table(root, groups, sc, labels=labels, platform=platform),
        ]
    if not parts:
        raise ValueError(
            f"no finished cell of {list(groups)} on {list(scenarios)} in {_where(root, platform)}"
        )
    return "\n\n".join(parts)


def write_block(path: str | Path, block: str, text: str) -> bool:
    """Replace what stands between ``<!-- block -->`` and ``<!-- /block -->`` in the file ``path``
    with ``text``; True if the file changed. Missing or repeated markers are a ``ValueError`` and the
    file is left as it was."""
    path = Path(path)
    if not re.fullmatch(r"[\w.-]+", block):
        raise ValueError(f"bad block name {block!r}: letters, digits, '_', '.', '-' only")
    old = path.read_text()
    start, end = f"<!-- {block} -->\n", f"\n<!-- /{block} -->"
    if old.count(start) != 1 or old.count(end) != 1 or old.index(start) > old.index(end):
        raise ValueError(
            f"{str(path)!r} needs one '<!-- {block} -->' line and one '<!-- /{block} -->' line after "
            f"it (found {old.count(start)} and {old.count(end)})"
        )
    a, b = old.index(start) + len(start), old.index(end)
    new = old[:a] + text.strip("\n") + old[b:]
    if new != old:
        path.write_text(new)
    return new != old


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m sdamarl.benchmark.diagnosis <benchmark folder | results/<preset>> [scenarios]
    [--groups a,b,...] [--reference g] [--platform K=V,...] [--into FILE --block NAME]``: per
    scenario (comma-separated, default 2v1) the table of every group of the folder's studies
    (``main`` first, then the others' groups not in it: ``preset=diagnosis``'s arms,
    ``preset=confirm``'s baselines and ablations) or of ``--groups`` in that order, against
    ``--reference`` (default the SDA-MARL group ``sdamarl``), then the groups' learning curves (mean
    over seeds). A group of ``--groups`` may be another folder's, ``<folder>:<group>`` (the default
    rerun in ``results/bcweight`` beside ``results/confirm``'s arms). ``--platform
    torch=2.16.0+cu132`` keeps only the cells whose ``cell.json`` platform matches (a cell repeats
    bit for bit only on one platform). With ``--into`` and ``--block`` the text replaces the file's
    ``<!-- NAME -->`` … ``<!-- /NAME -->`` block instead of being printed (how
    ``docs/sdamarl_diagnosis.md``'s tables are made from the ledger)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m sdamarl.benchmark.diagnosis")
    parser.add_argument("root", type=Path, help="a benchmark folder or results/<preset>")
    parser.add_argument("scenario", nargs="?", default="2v1", help="scenarios, comma-separated")
    parser.add_argument(
        "--groups",
        default=None,
        help="comma-separated groups (default: every study's); <folder>:<group> for another's",
    )
    parser.add_argument(
        "--platform", default=None, help="KEY=VALUE[,...]: only cells whose cell.json platform matches"
    )
    parser.add_argument("--reference", default="sdamarl", help="the group P(better) is against")
    parser.add_argument("--norms", action="store_true", help="also the gradient norms ‖g_Q‖, ‖g_BC‖")
    parser.add_argument(
        "--metric",
        default="tracking_accuracy",
        choices=sorted(HIGHER_IS_BETTER),
        help="the score tabled per seed (P(better) reads it in its own direction)",
    )
    parser.add_argument("--into", type=Path, default=None, help="a Markdown file holding the block")
    parser.add_argument("--block", default=None, help="the block of --into to replace")
    args = parser.parse_args(argv)
    if (args.into is None) != (args.block is None):
        raise SystemExit("--into and --block go together: the file and the name of its block")
    cfg: Any = OmegaConf.load(args.root / "benchmark.yaml")
    groups = list(dict.fromkeys(g for study in cfg.studies.values() for g in study or ()))
    labels = group_labels(args.root)
    if args.groups:
        wanted = [g.strip() for g in args.groups.split(",") if g.strip()]
        folders: dict[Path, dict[str, str]] = {args.root: dict(labels)}  # each folder's labels, read once
        for g in wanted:
            where, name = split_group(args.root, g)
            if where not in folders:
                if not (where / "benchmark.yaml").is_file():
                    raise SystemExit(f"bad value for --groups: {g!r}: {where} has no benchmark.yaml")
                folders[where] = group_labels(where)
            theirs = folders[where]
            if name not in theirs:
                raise SystemExit(
                    f"bad value for --groups: [{name!r}] not in {where}; allowed: {list(theirs)}"
                )
            labels.setdefault(g, theirs[name])
        groups = wanted
    platform = None
    if args.platform:
        pairs = [p.strip() for p in args.platform.split(",") if p.strip()]
        bad = [p for p in pairs if p.count("=") != 1 or not p.split("=")[0]]
        if bad or not pairs:
            raise SystemExit(
                f"bad value for --platform: {args.platform!r}; expected KEY=VALUE[,KEY=VALUE...], KEY one of "
                "cell.json's platform record (cpu, machine, python, torch, torchrl, tensordict)"
            )
        platform = dict(p.split("=") for p in pairs)
    scenarios = [sc.strip() for sc in args.scenario.split(",") if sc.strip()]
    try:
        text = diagnosis_section(
            args.root,
            groups,
            scenarios,
            args.reference,
            labels,
            norms=args.norms,
            platform=platform,
            metric=args.metric,
        )
    except ValueError as e:
        raise SystemExit(str(e)) from None
    if args.into is None:
        print(text)
        return
    try:
        changed = write_block(args.into, args.block, text)
    except ValueError as e:
        raise SystemExit(str(e)) from None
    print(f"{args.into}: block {args.block!r} {'rewritten' if changed else 'unchanged'}")


if __name__ == "__main__":
    main()
