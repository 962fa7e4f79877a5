"""The paper's claims (§6.2) checked against a benchmark folder, and the generated ``results.md``.

    data = load_benchmark("runs/benchmark-quick")
    for claim in evaluate_claims(data):
        print(claim.id, claim.verdict)
    write_results_md(data, "runs/benchmark-quick/results.md", command="python recipes/benchmark.py ...")

Each claim is checked per (scenario, comparison) pair with the probability of improvement P(X
better than Y), its 95 % percentile-bootstrap interval over seeds, and the exact one-sided
permutation test of the same statistic in each direction (:func:`~sdamarl.benchmark.stats.exact_p_better`),
Holm-adjusted (:func:`~sdamarl.benchmark.stats.holm`) over the claim's pairs with data, each
direction on its own (:func:`judge_family`):

- **supported**: the interval lies above 0.5 *and* the Holm-adjusted exact p that X is better is
  ≤ :data:`ALPHA` (0.025, one-sided: the side of the two-sided 95 % interval); **refuted**: the
  interval lies below 0.5 and the Holm-adjusted exact p that Y is better is ≤ :data:`ALPHA`;
  **inconclusive**: otherwise; **no data**: fewer than :data:`MIN_SEEDS` finished seeds on either
  side. The bootstrap alone says "supported" too often at 3–5 seeds (2 of the 20 rank arrangements
  of 3 vs 3 under no difference, 11 of 252 of 5 vs 5); the exact test holds its level at any size.
  Its smallest p is 1 / C(n_x + n_y, n_x), so 3 vs 3 seeds (1/20) can never decide a pair, 4 vs 4
  (1/70) one pair alone, 5 vs 5 (1/252) a family of up to 6 pairs.

A claim's overall verdict (:func:`overall_verdict`) reads it as the universal statement the paper
makes: refuted if any pair is refuted, supported if every pair is supported, no data if no pair
has data, inconclusive otherwise. C5's "similar" part (:func:`similar_verdict`) and its shape
tests have their own pair rules, and each of its parts is its own Holm family
(``docs/statistics.md``).
"""

from __future__ import annotations

import math
import os
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sdamarl.benchmark.cells import REPO
from sdamarl.benchmark.provenance import CODE_PATHS
from sdamarl.benchmark.records import BenchmarkData, CellRecord
from sdamarl.benchmark.stats import (
    HIGHER_IS_BETTER,
    exact_p_better,
    frames_to_threshold,
    holm,
    probability_of_improvement,
)
from sdamarl.benchmark.tables import (
    TABLE_METRICS,
    all_scenarios,
    format_value,
    robustness_table,
    seed_table,
    study_table,
    to_markdown,
)

__all__ = [
    "ALPHA",
    "C4_EXPERT_FRACTION",
    "C5_RETURN_FRACTION",
    "FLOOR_EXPERT_FRACTION",
    "MIN_SEEDS",
    "OVERALL_RULE",
    "Claim",
    "c5_threshold",
    "evaluate_claims",
    "floor_scenarios",
    "judge_family",
    "learning_floor",
    "overall_verdict",
    "pair_verdict",
    "similar_verdict",
    "wall_per_frame",
    "write_results_md",
]

VERDICTS = ("supported", "refuted", "inconclusive", "no data")
#: fewest finished seeds on each side of a comparison
MIN_SEEDS = 3
#: level of the exact one-sided test in each direction, after Holm's correction over a claim's
#: pairs: 0.025, the side of the two-sided 95 % bootstrap interval the verdict also asks
ALPHA = 0.025
#: C4's accuracy threshold: this fraction of the scripted expert's accuracy on the scenario
C4_EXPERT_FRACTION = 0.5
#: C5's return threshold: this fraction of the way from the random policy's return to the expert's
#: (Fig. 4 plots the average return, so its convergence speed is read on the return)
C5_RETURN_FRACTION = 0.5
#: the learning floor: below this fraction of the scripted expert's accuracy a policy has not learned
#: the scenario, and a comparison of two such policies is about untrained behaviour
FLOOR_EXPERT_FRACTION = 0.1
OVERALL_RULE = (
    "refuted if any pair is refuted; supported if every pair is supported; no data if no pair has "
    f"{MIN_SEEDS}+ finished seeds on both sides; inconclusive otherwise"
)


@dataclass
class Claim:
    """One claim of the paper with its evidence rows (one per scenario × comparison) and verdict."""

    id: str
    statement: str
    verdict: str
    rule: str = OVERALL_RULE
    evidence: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def counts(self) -> dict[str, int]:
        """How many evidence rows have each verdict."""
        return {v: sum(r["verdict"] == v for r in self.evidence) for v in VERDICTS}

    def at_floor(self) -> list[dict[str, Any]]:
        """The evidence rows at the learning floor (``row["floor"]``, :func:`learning_floor`)."""
        return [r for r in self.evidence if r.get("floor")]


def pair_verdict(low: float, high: float, n_x: int, n_y: int, p_better: float, p_worse: float) -> str:
    """The verdict of one comparison from the interval ``[low, high]`` of P(X better than Y) and the
    Holm-adjusted exact one-sided p-values that X is better (``p_better``) and that Y is better
    (``p_worse``): supported when the interval lies above 0.5 and ``p_better`` ≤ :data:`ALPHA`,
    refuted when it lies below 0.5 and ``p_worse`` ≤ :data:`ALPHA`, else inconclusive; no data
    below :data:`MIN_SEEDS` seeds on a side.

    >>> pair_verdict(0.6, 0.9, 5, 5, 0.004, 1.0), pair_verdict(0.1, 0.4, 5, 5, 1.0, 0.004)
    ('supported', 'refuted')
    >>> pair_verdict(0.6, 0.9, 5, 5, 0.05, 1.0), pair_verdict(0.3, 0.8, 5, 5, 0.004, 1.0)  # one is not enough
    ('inconclusive', 'inconclusive')
    >>> pair_verdict(1.0, 1.0, 1, 3, 0.25, 1.0)
    'no data'
    """
    if min(n_x, n_y) < MIN_SEEDS:
        return "no data"
    if low > 0.5 and p_better <= ALPHA:
        return "supported"
    if high < 0.5 and p_worse <= ALPHA:
        return "refuted"
    return "inconclusive"


def similar_verdict(low: float, high: float, n_x: int, n_y: int, p_better: float, p_worse: float) -> str:
    """C5's "similar" verdict of one pair (arguments as :func:`pair_verdict`): refuted when the pair
    differs by :func:`pair_verdict`'s rule (interval beyond 0.5 on a side and that side's
    Holm-adjusted exact p ≤ :data:`ALPHA`); supported when the interval holds 0.5 and neither exact
    p is ≤ :data:`ALPHA`; inconclusive when the interval and the exact test disagree. Supported
    means no difference detected, not equality shown.

    >>> similar_verdict(0.3, 0.8, 5, 5, 0.4, 0.7), similar_verdict(0.6, 1.0, 5, 5, 0.004, 1.0)
    ('supported', 'refuted')
    >>> similar_verdict(0.6, 1.0, 5, 5, 0.2, 1.0)  # the interval excludes 0.5, the exact test does not
    'inconclusive'
    """
    differ = pair_verdict(low, high, n_x, n_y, p_better, p_worse)
    if differ == "no data":
        return "no data"
    if differ in ("supported", "refuted"):
        return "refuted"
    if low <= 0.5 <= high and min(p_better, p_worse) > ALPHA:
        return "supported"
    return "inconclusive"


def judge_family(rows: list[dict[str, Any]], similar: bool = False) -> list[dict[str, Any]]:
    """Set the verdict of each of ``rows`` (one claim's family of comparisons, from ``_compare``):
    the exact p-values of the rows with data (``p_better``, ``p_worse``) are Holm-adjusted over the
    family, each direction on its own (``holm_better``, ``holm_worse``), then :func:`pair_verdict`
    (:func:`similar_verdict` with ``similar``). Returns ``rows``."""
    tested = [r for r in rows if r.get("p_better") is not None]
    for key in ("better", "worse"):
        for r, q in zip(tested, holm([r[f"p_{key}"] for r in tested])):
            r[f"holm_{key}"] = q
    rule = similar_verdict if similar else pair_verdict
    for r in rows:
        if r.get("p_better") is None:
            r["verdict"] = "no data"
        else:
            r["verdict"] = rule(r["low"], r["high"], r["n_x"], r["n_y"], r["holm_better"], r["holm_worse"])
    return rows


def overall_verdict(verdicts: Sequence[str]) -> str:
    """:data:`OVERALL_RULE` over the pair verdicts.

    >>> overall_verdict(["supported", "supported"]), overall_verdict(["supported", "no data"])
    ('supported', 'inconclusive')
    >>> overall_verdict(["supported", "refuted", "inconclusive"]), overall_verdict(["no data"])
    ('refuted', 'no data')
    """
    bad = [v for v in verdicts if v not in VERDICTS]
    if bad:
        raise ValueError(f"unknown verdict(s) {bad}; allowed: {VERDICTS}")
    if not verdicts or all(v == "no data" for v in verdicts):
        return "no data"
    if "refuted" in verdicts:
        return "refuted"
    if all(v == "supported" for v in verdicts):
        return "supported"
    return "inconclusive"


def _family_note(rows: Sequence[dict[str, Any]], what: str = "of this claim") -> str:
    """The note that says which pairs a claim's Holm correction runs over ("" when none has data)."""
    k = sum(r.get("p_better") is not None for r in rows)
    if not k:
        return ""
    return (
        f"Exact p: the one-sided exact permutation test that X is better / that Y is better; Holm p: "
        f"adjusted over the {k} pair{'s' * (k != 1)} with data {what}, each direction on its own."
    )


# ------------------------------------------------------------------------------------- comparisons


def _summary(values: Sequence[float], metric: str | None) -> str:
    """ "mean" of scores (a metric) or "median" of frames / seconds (metric None), for the tables."""
    if not values:
        return "—"
    if metric is None:
        v = statistics.median(values)
        text = "∞" if math.isinf(v) else f"{v:,.0f}" if abs(v) >= 100 else f"{v:.3g}"
        censored = sum(math.isinf(x) for x in values)
        return f"{text} ({censored} never)" if censored else text
    unit = " %" if metric in ("tracking_accuracy", "capture_rate") else ""
    return format_value(statistics.fmean(values), metric) + unit


def _compare(
    scenario: str,
    comparison: str,
    xs: Sequence[float],
    ys: Sequence[float],
    higher_is_better: bool,
    metric: str | None,
    reps: int,
    seed: int,
    part: str | None = None,
) -> dict[str, Any]:
    """One evidence row: P(X better than Y) with its CI and, with :data:`MIN_SEEDS` seeds a side,
    the exact one-sided p-values of both directions; :func:`judge_family` sets its verdict."""
    row: dict[str, Any] = dict(
        part=part, scenario=scenario, comparison=comparison, n_x=len(xs), n_y=len(ys),
        values=f"{_summary(xs, metric)} vs {_summary(ys, metric)}", poi=None, low=None, high=None,
        p_better=None, p_worse=None, holm_better=None, holm_worse=None, verdict="no data", detail="",
    )  # fmt: skip
    if xs and ys:
        row["poi"], row["low"], row["high"] = probability_of_improvement(xs, ys, higher_is_better, reps, seed)
    if min(len(xs), len(ys)) >= MIN_SEEDS:
        row["p_better"] = exact_p_better(xs, ys, higher_is_better)
        row["p_worse"] = exact_p_better(ys, xs, higher_is_better)
    return row


def _finite_scores(data: BenchmarkData, group: str, scenario: str, metric: str) -> list[float]:
    return [v for v in data.scores(group, scenario, metric) if not math.isnan(v)]


def _configured(data: BenchmarkData, groups: Sequence[str], scenario: str) -> bool:
    return all(data.cells(g, scenario, done_only=False) for g in groups)


def expert_accuracy(data: BenchmarkData, scenario: str) -> float | None:
    """The scripted expert's tracking accuracy on ``scenario`` (``reference/``), None if unknown."""
    return data.reference(scenario, "expert", "tracking_accuracy")


def learning_floor(data: BenchmarkData, scenario: str) -> float | None:
    """The learning floor on ``scenario``: :data:`FLOOR_EXPERT_FRACTION` × the expert's accuracy
    (None without an expert reference)."""
    acc = expert_accuracy(data, scenario)
    return None if acc is None else FLOOR_EXPERT_FRACTION * acc


def _mean_accuracy(data: BenchmarkData, group: str, scenario: str) -> float | None:
    values = _finite_scores(data, group, scenario, "tracking_accuracy")
    return statistics.fmean(values) if values else None


def _mark_floor(data: BenchmarkData, row: dict[str, Any], groups: Sequence[str], scenario: str) -> dict:
    """Flag ``row`` (``row["floor"]``) when every one of ``groups`` has a mean tracking accuracy
    below the learning floor on ``scenario``; its detail says so."""
    floor = learning_floor(data, scenario)
    means = [_mean_accuracy(data, g, scenario) for g in groups]
    row["floor"] = floor is not None and all(m is not None and m < floor for m in means)
    if row["floor"]:
        note = f"all below the learning floor ({100 * floor:.1f} %)"
        row["detail"] = f"{row['detail']}; {note}" if row.get("detail") else note
    return row


def floor_scenarios(data: BenchmarkData) -> dict[str, dict[str, Any]]:
    """The scenarios where no finished group of any study reaches the learning floor:
    ``{scenario: {"floor", "expert", "best_group", "best"}}`` (best = the highest mean accuracy)."""
    out = {}
    for sc in dict.fromkeys(s for st in data.studies for s in data.study_scenarios(st)):
        floor = learning_floor(data, sc)
        groups = dict.fromkeys(
            g for st in data.studies if sc in data.study_scenarios(st) for g in data.studies[st]
        )
        means = {g: m for g in groups if (m := _mean_accuracy(data, g, sc)) is not None}
        if floor is None or not means:
            continue
        best = max(means, key=means.get)
        if means[best] < floor:
            expert = expert_accuracy(data, sc)
            out[sc] = {"floor": floor, "expert": expert, "best_group": best, "best": means[best]}
    return out


def _missing_study(claim_id: str, statement: str, study: str) -> Claim:
    return Claim(claim_id, statement, "no data", notes=[f"The benchmark has no `{study}` study."])


def _beats_baselines(
    data: BenchmarkData, claim_id: str, statement: str, metric: str, reps: int, seed: int
) -> Claim:
    """C1–C3: the main study's first group against each other group, per scenario, on ``metric``."""
    if "main" not in data.studies:
        return _missing_study(claim_id, statement, "main")
    first, *baselines = data.studies["main"]
    rows = []
    for sc in data.study_scenarios("main"):
        for b in baselines:
            if _configured(data, (first, b), sc):
                xs, ys = _finite_scores(data, first, sc, metric), _finite_scores(data, b, sc, metric)
                row = _compare(sc, data.label(b), xs, ys, HIGHER_IS_BETTER[metric], metric, reps, seed)
                rows.append(_mark_floor(data, row, (first, b), sc))
    judge_family(rows)
    better = "higher" if HIGHER_IS_BETTER[metric] else "lower"
    notes = [f"Metric `{metric}` ({better} is better); P = P({data.label(first)} better than the baseline)."]
    if family := _family_note(rows):
        notes.append(family)
    if claim_id == "C1":
        notes.append(DIAGNOSIS_NOTE)
    return Claim(
        claim_id, statement, overall_verdict([r["verdict"] for r in rows]), evidence=rows, notes=notes
    )


# ------------------------------------------------------------------------------------ convergence


def c4_threshold(data: BenchmarkData, scenario: str) -> float | None:
    """C4's accuracy threshold on ``scenario``: :data:`C4_EXPERT_FRACTION` × the expert's accuracy."""
    acc = expert_accuracy(data, scenario)
    return None if acc is None else C4_EXPERT_FRACTION * acc


def c5_threshold(data: BenchmarkData, scenario: str) -> float | None:
    """C5's return threshold on ``scenario``: random + :data:`C5_RETURN_FRACTION` × (expert − random)
    final ``episode_reward`` of the reference rows; None when either is missing."""
    low, high = (data.reference(scenario, who, "episode_reward") for who in ("random", "expert"))
    return None if low is None or high is None else low + C5_RETURN_FRACTION * (high - low)


def _frames(cells: Sequence[CellRecord], threshold: float, metric: str = "tracking_accuracy") -> list[float]:
    """Frames to ``threshold`` of ``metric`` of each finished cell with a curve (inf: never, censored)."""
    return [frames_to_threshold(c.curve, metric, threshold) for c in cells if c.curve]


def _converges_faster(data: BenchmarkData, statement: str, reps: int, seed: int) -> Claim:
    if "main" not in data.studies:
        return _missing_study("C4", statement, "main")
    first, *baselines = data.studies["main"]
    rows, notes = [], []
    for sc in data.study_scenarios("main"):
        thr = c4_threshold(data, sc)
        if thr is None:
            notes.append(f"{sc}: no scripted-expert accuracy in `reference/`: no threshold, no data.")
        for b in baselines:
            if not _configured(data, (first, b), sc):
                continue
            if thr is None:
                rows.append(_compare(sc, data.label(b), [], [], False, None, reps, seed))
                continue
            xs, ys = _frames(data.cells(first, sc), thr), _frames(data.cells(b, sc), thr)
            row = _compare(sc, data.label(b), xs, ys, False, None, reps, seed)
            row["detail"] = f"threshold {100 * thr:.1f} %"
            rows.append(_mark_floor(data, row, (first, b), sc))
    notes.insert(
        0,
        f"Frames to the first evaluation with tracking accuracy ≥ {C4_EXPERT_FRACTION:g} × the scripted "
        "expert's accuracy on the scenario (median over seeds shown); a seed that never reaches it is "
        "censored (∞) and ranks after every seed that does. P = P(SDA-MARL needs fewer frames).",
    )
    judge_family(rows)
    if family := _family_note(rows):
        notes.insert(1, family)
    return Claim("C4", statement, overall_verdict([r["verdict"] for r in rows]), evidence=rows, notes=notes)


def wall_per_frame(cell: CellRecord, total_frames: int | None = None) -> float | None:
    """Training wall seconds per frame of a cell (:meth:`CellRecord.seconds_per_frame`)."""
    return cell.seconds_per_frame(total_frames)


def _step_tests(values: Sequence[list[float]], reps: int, seed: int) -> dict[tuple[int, int], dict | None]:
    """For every pair i < j of the ordered settings' ``values`` (lower is faster): P(j needs less
    than i) with its interval and the exact p-values of both directions (``_compare``'s row, the
    verdict still unset), None without :data:`MIN_SEEDS` values on both sides."""
    out: dict[tuple[int, int], dict | None] = {}
    for i in range(len(values)):
        for j in range(i + 1, len(values)):
            later, earlier = values[j], values[i]
            enough = min(len(later), len(earlier)) >= MIN_SEEDS
            out[(i, j)] = _compare("", "", later, earlier, False, None, reps, seed) if enough else None
    return out


def _direction(test: dict[str, Any] | None) -> int | None:
    """+1 if the later setting is significantly faster (:func:`pair_verdict` "supported" after
    :func:`judge_family`), -1 slower ("refuted"), 0 neither, None no data."""
    if test is None:
        return None
    return {"supported": 1, "refuted": -1}.get(test["verdict"], 0)


def shape_verdict(directions: Mapping[tuple[int, int], int | None], k: int) -> str:
    """Non-monotonicity of a quantity over ``k`` ordered settings from the pairwise ``directions``
    ``{(i, j): +1 | -1 | 0 | None}`` (i < j: +1 = j significantly better than i).

    Supported if some a < b < c change direction significantly (``d(a,b) = -d(b,c) ≠ 0``); refuted
    (monotone) if every consecutive step is significant and in the same direction; no data if fewer
    than 3 settings take part in any comparison with data; inconclusive otherwise.

    >>> shape_verdict({(0, 1): 1, (1, 2): -1, (0, 2): 0}, 3), shape_verdict({(0, 1): 1, (1, 2): 1}, 3)
    ('supported', 'refuted')
    """
    with_data = {i for pair, d in directions.items() if d is not None for i in pair}
    if len(with_data) < 3:
        return "no data"
    for a in range(k):
        for b in range(a + 1, k):
            for c in range(b + 1, k):
                d1, d2 = directions.get((a, b)), directions.get((b, c))
                if d1 and d2 and d1 == -d2:
                    return "supported"
    steps = [directions.get((i, i + 1)) for i in range(k - 1)]
    if all(steps) and len(set(steps)) == 1:
        return "refuted"
    return "inconclusive"


def _shape_rows(
    part: str, entries: Sequence[tuple[str, Sequence[str], Sequence[list[float]]]], reps: int, seed: int
) -> tuple[list[dict[str, Any]], int]:
    """One evidence row per ``(scenario, names, values)`` of ``entries``: is ``values`` (lower is
    faster) non-monotonic over the ordered settings? The pairwise tests of every entry are one Holm
    family (the part's); returns the rows and the family's size."""
    tests = [_step_tests(values, reps, seed) for _, _, values in entries]
    family = [t for ts in tests for t in ts.values() if t is not None]
    judge_family(family)
    rows = [_shape_row(sc, part, names, values, ts) for (sc, names, values), ts in zip(entries, tests)]
    return rows, len(family)


def _shape_row(
    scenario: str,
    part: str,
    names: Sequence[str],
    values: Sequence[list[float]],
    tests: Mapping[tuple[int, int], dict[str, Any] | None],
) -> dict[str, Any]:
    """One evidence row from the judged pairwise ``tests`` of :func:`_step_tests`."""
    k = len(values)
    directions = {pair: _direction(t) for pair, t in tests.items()}
    steps = []
    for i in range(k - 1):
        t, sym = tests[(i, i + 1)], {1: "faster", -1: "slower", 0: "similar", None: "no data"}
        ci = "" if t is None else (
            f" (P {t['poi']:.2f} [{t['low']:.2f}, {t['high']:.2f}], Holm p "
            f"{_p(t['holm_better'])} / {_p(t['holm_worse'])})"
        )  # fmt: skip
        steps.append(f"{names[i]}→{names[i + 1]}: {sym[directions[(i, i + 1)]]}{ci}")
    n = " / ".join(str(len(v)) for v in values)
    medians = ", ".join(_summary(v, None) for v in values)
    return dict(
        part=part, scenario=scenario, comparison=" → ".join(names), n=n, values=medians, poi=None,
        low=None, high=None, verdict=shape_verdict(directions, k), detail="; ".join(steps),
    )  # fmt: skip


def _diffusion_steps(data: BenchmarkData, statement: str, reps: int, seed: int) -> Claim:
    if "diffusion_steps" not in data.studies:
        return _missing_study("C5", statement, "diffusion_steps")
    groups = data.studies["diffusion_steps"]
    if all("diffusion_steps" in data.groups[g].params for g in groups):  # else: the study's order
        groups = sorted(groups, key=lambda g: data.groups[g].params["diffusion_steps"])
    names = [
        f"T={data.groups[g].params['diffusion_steps']}"
        if "diffusion_steps" in data.groups[g].params
        else data.label(g)
        for g in groups
    ]
    similar, speed_in, wall_in, missing = [], [], [], []
    for sc in data.study_scenarios("diffusion_steps"):
        present = [i for i, g in enumerate(groups) if data.cells(g, sc, done_only=False)]
        if len(present) < 2:
            continue
        for a in present:
            for b in present:
                if a < b:
                    xs = _finite_scores(data, groups[a], sc, "episode_reward")
                    ys = _finite_scores(data, groups[b], sc, "episode_reward")
                    row = _compare(
                        sc, f"{names[a]} vs {names[b]}", xs, ys, True, "episode_reward", reps, seed, "a"
                    )
                    similar.append(_mark_floor(data, row, (groups[a], groups[b]), sc))
        sub, subnames = [groups[i] for i in present], [names[i] for i in present]
        thr = c5_threshold(data, sc)
        frames = [_frames(data.cells(g, sc), thr, "episode_reward") if thr is not None else [] for g in sub]
        if thr is None:
            missing.append(sc)
        speed_in.append((sc, subnames, frames, sub))
        walls = [
            [w for c in data.cells(g, sc) if (w := wall_per_frame(c, data.frames(sc))) is not None]
            for g in sub
        ]
        wall_in.append((sc, subnames, walls))
    judge_family(similar, similar=True)
    speed, n_speed = _shape_rows("b", [e[:3] for e in speed_in], reps, seed)
    speed = [_mark_floor(data, row, e[3], e[0]) for row, e in zip(speed, speed_in)]
    wall, n_wall = _shape_rows("c", wall_in, reps, seed)
    family_a = _family_note(similar, "of part a")
    parts = [overall_verdict([r["verdict"] for r in rows]) for rows in (similar, speed)]
    notes = [
        "a: final `episode_reward` of every pair of T; a pair is *refuted* (not similar) when it "
        "differs by the pair rule (CI of P(improvement) beyond 0.5 on a side and that side's "
        f"Holm-adjusted exact p ≤ {ALPHA:g}), *supported* (similar) when the CI holds 0.5 and neither "
        f"exact p is ≤ {ALPHA:g}, *inconclusive* when the CI and the exact test disagree (no "
        f"detected difference is not proof of equality). {family_a + ' ' if family_a else ''}Part "
        f"verdict: {overall_verdict([r['verdict'] for r in similar])}.",
        f"b: frames to the first evaluation whose `episode_reward` is {C5_RETURN_FRACTION:g} of the way "
        "from the random policy's return to the scripted expert's (Fig. 4 plots the return; never: "
        "censored, as C4) over T; *supported* when the "
        "speed changes direction significantly (a < b < c with b faster than a and c slower than b, or "
        "the reverse), *refuted* when every step is significant in one direction (monotonic). A step is "
        "significant by the pair rule (CI of P(faster) beyond 0.5 and the Holm-adjusted exact p of "
        f"that direction ≤ {ALPHA:g}; the detail gives Holm p faster / slower), Holm over the {n_speed} "
        "pairs of T with data of part b, each direction on its own. Part "
        f"verdict: {overall_verdict([r['verdict'] for r in speed])}.",
        "c (context, not in the overall verdict): training wall seconds per frame over T, same rule "
        f"(Holm over the {n_wall} pairs of part c). "
        f"Part verdict: {overall_verdict([r['verdict'] for r in wall])}; cells that ran side by side "
        "on one machine share its cores, so wall times are noisy.",
        "Overall: the rule over the verdicts of parts a and b; each part is its own Holm family (a "
        "rejection in part a counts against the claim, in part b for it).",
    ]
    if missing:
        notes.append(f"{', '.join(missing)}: no expert or random return in `reference/`: part b has no data.")
    return Claim("C5", statement, overall_verdict(parts), evidence=similar + speed + wall, notes=notes)


def _ablation(data: BenchmarkData, statement: str, reps: int, seed: int) -> Claim:
    if "ablation" not in data.studies:
        return _missing_study("C6", statement, "ablation")
    full, *variants = data.studies["ablation"]
    by_variant: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
    for v in variants:
        for sc in data.study_scenarios("ablation"):
            if _configured(data, (full, v), sc):
                xs = _finite_scores(data, full, sc, "episode_reward")
                ys = _finite_scores(data, v, sc, "episode_reward")
                row = _compare(sc, data.label(v), xs, ys, True, "episode_reward", reps, seed)
                by_variant[v].append(_mark_floor(data, row, (full, v), sc))
    rows = [r for v in variants for r in by_variant[v]]
    judge_family(rows)  # one family: the claim's verdict is made from every variant's pairs
    notes = [f"{data.label(v)}: {overall_verdict([r['verdict'] for r in by_variant[v]])}." for v in variants]
    notes.insert(0, f"Final `episode_reward`; P = P({data.label(full)} better than the ablated variant).")
    if family := _family_note(rows):
        notes.insert(1, f"{family} The verdict per variant reads the same Holm values.")
    notes.append(DIAGNOSIS_NOTE)
    return Claim("C6", statement, overall_verdict([r["verdict"] for r in rows]), evidence=rows, notes=notes)


#: C1 and C6: where the measurements of what costs SDA-MARL on this world are
DIAGNOSIS_NOTE = (
    "What costs SDA-MARL on this world, measured (the BC term against the critic, the EMA, the base, "
    "the harvest): `docs/sdamarl_diagnosis.md`."
)
#: the figures (names of ``figures.make_all_figures``) linked from each claim's section
CLAIM_FIGURES = {"C4": ("convergence",), "C5": ("diffusion_steps",), "C6": ("ablation",)}

STATEMENTS = {
    "C1": "SDA-MARL's tracking accuracy is higher than every baseline's in every scenario (Table 2).",
    "C2": "SDA-MARL has the lowest mean velocity difference in every scenario (Table 3).",
    "C3": "SDA-MARL has the shortest path length in every scenario (Table 5).",
    "C4": "SDA-MARL converges faster than the seven baselines (Fig. 6).",
    "C5": "T = 5…50 diffusion steps give similar convergence trends, and the convergence speed is "
    "non-monotonic in T (Fig. 4).",
    "C6": "Removing the diffusion model, the supervision or the behaviour-cloning loss lowers the "
    "average return (Fig. 5).",
}


def evaluate_claims(data: BenchmarkData, reps: int = 2000, seed: int = 0) -> list[Claim]:
    """C1–C6 of the paper's §6.2 on ``data`` (see the module docstring for the verdict rules)."""
    claims = [
        _beats_baselines(data, "C1", STATEMENTS["C1"], "tracking_accuracy", reps, seed),
        _beats_baselines(data, "C2", STATEMENTS["C2"], "velocity_difference_tracking_mean", reps, seed),
        _beats_baselines(data, "C3", STATEMENTS["C3"], "team_path_length_radii", reps, seed),
        _converges_faster(data, STATEMENTS["C4"], reps, seed),
        _diffusion_steps(data, STATEMENTS["C5"], reps, seed),
        _ablation(data, STATEMENTS["C6"], reps, seed),
    ]
    for c in claims:
        low = c.at_floor()
        if low:
            where = ", ".join(dict.fromkeys(r["scenario"] for r in low))
            c.notes.append(
                f"{len(low)} of {len(c.evidence)} rows ({where}) compare groups that are all below the "
                f"learning floor ({FLOOR_EXPERT_FRACTION:g} × the scripted expert's tracking accuracy): "
                "neither side has learned the task at this budget, so those verdicts describe untrained "
                "behaviour, not the algorithms' ability."
            )
    return claims


# ------------------------------------------------------------------------------------- results.md

HOW_TO_READ = (
    "Each seed's score is the mean of its run's last three evaluations. **mean ± SD (n)**: over the n "
    "finished seeds (sample SD). **IQM**: the interquartile mean, the mean of the middle 50 % of seed "
    "scores (25 % trimmed mean), robust to one outlying seed yet less noisy than the median. **[95 % "
    "CI]**: a percentile bootstrap interval over seeds: a scenario's seeds are resampled with "
    "replacement (replicates: see above). **P(X better)**: the probability of improvement, the chance "
    "that a random seed of X scores better than a random seed of the other algorithm on the same "
    "scenario (ties count ½), with its bootstrap CI; 0.5 means no difference. **exact p (better / "
    "worse)**: the one-sided exact permutation test of P(X better) in each direction, the share of all "
    "C(n_x + n_y, n_x) ways to relabel the pair's pooled seed scores as X's and Y's whose P(X better) "
    "is at least (better) or at most (worse) the observed one, ties counted on the actual values. "
    "**Holm p**: the same p-values Holm–Bonferroni adjusted over the claim's pairs with data, each "
    "direction on its own (each claim's notes give the family). A pair is *supported* when its CI lies "
    f"above 0.5 **and** its Holm p (better) is ≤ {ALPHA:g}, *refuted* when its CI lies below 0.5 and its "
    f"Holm p (worse) is ≤ {ALPHA:g}, *inconclusive* otherwise, *no data* below {MIN_SEEDS} finished "
    f"seeds on a side; {ALPHA:g} one-sided is the side of the two-sided 95 % interval. The bootstrap "
    "alone is optimistic at these sizes: with no difference its CI lies above 0.5 in 2 of the 20 rank "
    "arrangements of 3 vs 3 seeds and 11 of the 252 of 5 vs 5, against a nominal 2.5 %. The exact test "
    "holds its level at any size, and Holm holds it over a claim's pairs: the chance that a claim calls "
    f"any pair supported (or any refuted) whose two sides do not differ is at most {ALPHA:g}. The "
    "smallest exact p is 1/C(n_x + n_y, n_x), every seed of X beating every seed of Y: 1/20 for 3 vs 3 "
    "seeds, so 3 seeds a side never decide a pair; 1/70 for 4 vs 4; 1/252 for 5 vs 5, where a claim "
    "of up to 6 pairs can decide its most separated pair. An inconclusive verdict says the benchmark "
    "cannot tell, not that the algorithms are equal. Methods after Agarwal et al. (2021), *Deep "
    "Reinforcement Learning at the Edge of the Statistical Precipice* (NeurIPS), computed with their "
    "`rliable` library; the exact test and Holm's correction (Holm 1979) are ours "
    "(`sdamarl.benchmark.stats`); the tables' layout follows the paper's Tables 2–5."
)


def _pct(x: float | None) -> str:
    return "—" if x is None or math.isnan(x) else f"{x:.2f}"


def _p(x: float | None) -> str:
    """A p-value for the tables: 4 decimals (so ≤ 0.025 reads off them), "—" for none."""
    if x is None or math.isnan(x):
        return "—"
    return f"{x:.4f}" if x >= 1e-4 else f"{x:.1e}"


def _evidence_table(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return ["_No comparison: the groups are not configured in this benchmark._"]
    with_part = any(r.get("part") for r in rows)
    with_detail = any(r.get("detail") for r in rows)
    head = ["part"] * with_part + ["scenario", "comparison", "n", "values", "P(better) [95 % CI]"]
    head += ["exact p (better / worse)", "Holm p (better / worse)", "verdict"] + ["detail"] * with_detail
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        n = r.get("n") or f"{r['n_x']} / {r['n_y']}"
        p = "—" if r["poi"] is None else _pct(r["poi"])
        if r["poi"] is not None and r["low"] is not None and not math.isnan(r["low"]):
            p += f" [{_pct(r['low'])}, {_pct(r['high'])}]"
        exact, adjusted = "—", "—"
        if r.get("p_better") is not None:
            exact = f"{_p(r['p_better'])} / {_p(r['p_worse'])}"
            adjusted = f"{_p(r['holm_better'])} / {_p(r['holm_worse'])}"
        cells = [r.get("part") or ""] * with_part + [r["scenario"], r["comparison"], n, r["values"], p]
        cells += [exact, adjusted, f"**{r['verdict']}**"] + [r.get("detail", "")] * with_detail
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _display_path(path: Path) -> str:
    """``path`` relative to the repository (links kept), else its name: no machine paths, and the
    same text from any working directory."""
    try:
        return str(Path(os.path.abspath(path)).relative_to(REPO))
    except ValueError:
        return Path(path).name


def _campaign_lines(data: BenchmarkData) -> list[str]:
    """A frozen campaign's header (``action=freeze``): the code, lock and platform every scored cell
    ran on, and the finished cells of other code or platform, listed apart with their reason."""
    f = data.frozen
    if not f:
        return []
    p = f.get("platform", {})
    builds = ", ".join(f"{k} {p[k]}" for k in ("python", "torch", "torchrl", "tensordict") if k in p)
    lines = [
        f"- **Campaign, frozen**: every cell scored here ran on code `{f['code']}` (commit "
        f"`{f['commit'][:10]}`, {(f.get('commit_time') or '')[:10]}) with lock `{f['lock']}` "
        f"({builds}; frozen on {p.get('cpu', 'an unrecorded CPU')}); a cell of other code or lock is "
        "listed apart, never scored."
    ]
    apart = [r for r in data.records if r.status == "apart"]
    if apart:
        names = "; ".join(f"{r.group}/{r.scenario}/seed{r.seed} ({r.apart})" for r in apart)
        lines.append(f"- {len(apart)} finished cells are apart: {names}.")
    return lines


def _code_lines(data: BenchmarkData) -> list[str]:
    """Provenance: the newest code the finished cells ran on, and the cells run on older code,
    with uncommitted changes, or with no recorded commit (``sdamarl.benchmark.provenance``)."""
    done = [r for r in data.records if r.done]
    newest = data.newest_code
    if not done:
        return []
    if newest is None:
        return [f"- Code: none of the {len(done)} finished cells records the commit it ran on."]
    when = (newest.get("commit_time") or "")[:10]
    lines = [
        f"- Code: the newest that finished cells ran on is `{newest['code']}` (the trees of "
        f"{', '.join(f'`{p}/`' for p in CODE_PATHS)} at commit `{newest['commit'][:10]}`, {when})."
    ]
    for what, rows in (
        ("ran on older code (marked † in the per-seed tables)", [r for r in done if data.older(r)]),
        ("ran with uncommitted changes to that code", [r for r in done if (r.code or {}).get("dirty")]),
        ("record no commit", [r for r in done if not r.code]),
    ):
        if rows:
            names = ", ".join(
                f"{r.group}/{r.scenario}/seed{r.seed}" + (f" (`{r.code['commit'][:10]}`)" if r.code else "")
                for r in rows
            )
            lines.append(f"- {len(rows)} of {len(done)} finished cells {what}: {names}.")
    return lines


def _floor_lines(data: BenchmarkData) -> list[str]:
    """A warning per scenario where no group reaches the learning floor (:func:`floor_scenarios`)."""
    lines = []
    for sc, f in floor_scenarios(data).items():
        lines.append(
            f"- **Learning floor not reached on {sc}**: no group reaches {FLOOR_EXPERT_FRACTION:g} × the "
            f"scripted expert's tracking accuracy ({100 * f['floor']:.1f} % of its "
            f"{100 * f['expert']:.1f} %) within {data.frames(sc):,} frames; the best is "
            f"{data.label(f['best_group'])} at "
            f"{100 * f['best']:.2f} %. Every comparison on {sc} is between policies that have not "
            "learned the task: its verdicts say nothing about the algorithms there. A larger "
            f"budget (`budgets.{sc}`, in a new benchmark folder and ledger) is needed to test the "
            "claims on it."
        )
    return lines


def write_results_md(
    data: BenchmarkData,
    path: str | Path,
    figures: Mapping[str, str] | None = None,
    command: str = "",
    reps: int = 2000,
    seed: int = 0,
) -> Path:
    """Write ``results.md``: provenance, the claims' verdicts and evidence, figures, the main study's
    tables, the sweep and ablation tables, the robustness table and how to read them.

    ``figures`` maps a name to a path (relative to ``path``'s folder, as the link is written); a
    claim's own figure (:data:`CLAIM_FIGURES`, or a name that is its id, "C4") is also linked
    from its section."""
    path = Path(path)
    figures = dict(figures or {})
    claims = evaluate_claims(data, reps, seed)
    status = ["done" if r.done else r.status for r in data.records]
    lines = [
        "# Benchmark results: the paper's claims (§6.2)",
        "",
        f"_Generated by `{command or 'sdamarl.benchmark.claims.write_results_md'}` from the benchmark "
        f"folder `{_display_path(data.root)}`: regenerate it rather than edit it._",
        "",
        f"- Frame budget: {data.budget_text(all_scenarios(data))}; seeds: {data.seeds_text()}; "
        f"scenarios: {', '.join(data.scenarios)}"
        + "".join(f"; `{st}`: {', '.join(data.study_scenarios(st))}" for st in data.studies if st != "main")
        + ".",
        *_campaign_lines(data),
        f"- Cells: {status.count('done')} finished, {status.count('pending')} pending, "
        f"{status.count('failed')} failed"
        + (f", {status.count('apart')} apart (not of the campaign)" if data.frozen else "")
        + f" (of {len(status)}); reference rows for "
        f"{', '.join(sorted(data.references)) or 'no scenario'}.",
        f"- Bootstrap: {reps} replicates, seed {seed}, 95 % intervals; exact permutation tests, one-sided "
        f"at {ALPHA:g} after Holm's correction over each claim's pairs.",
        *_code_lines(data),
        *_floor_lines(data),
        "",
        "## Summary",
        "",
        "| claim | the paper says | verdict | pairs supported / refuted / inconclusive / no data | "
        "at the learning floor |",
        "| --- | --- | --- | --- | --- |",
    ]
    for c in claims:
        k = c.counts()
        lines.append(
            f"| {c.id} | {c.statement} | **{c.verdict}** | {' / '.join(str(k[v]) for v in VERDICTS)} | "
            f"{len(c.at_floor())} |"
        )
    lines += ["", f"Overall rule for every claim: {OVERALL_RULE} (C5: see its section).", ""]
    lines += ["## How to read", "", HOW_TO_READ, ""]
    for c in claims:
        lines += [f"## {c.id}: {c.verdict}", "", f"_{c.statement}_", "", f"Rule: {c.rule}.", ""]
        lines += [*_evidence_table(c.evidence), ""]
        lines += [f"- {n}" for n in c.notes] + [""]
        linked = [n for n in (c.id, *CLAIM_FIGURES.get(c.id, ())) if n in figures]
        lines += [f"Figure: [{n}]({figures[n]})" for n in linked] + [""] * bool(linked)
    if figures:
        lines += ["## Figures", ""]
        lines += [f"![{name}]({p})\n\n_{name}_\n" for name, p in figures.items()]
    if "main" in data.studies:
        lines += ["## Main study (Tables 2–5)", ""]
        lines += [to_markdown(study_table(data, "main", TABLE_METRICS, reps=reps, seed=seed)), ""]
        lines += [seed_table(data, "main", "tracking_accuracy"), ""]
    for study in ("diffusion_steps", "ablation"):
        if study in data.studies:
            rows = study_table(data, study, ("episode_reward", "tracking_accuracy"), reps=reps, seed=seed)
            lines += [f"## Study `{study}`", "", to_markdown(rows), ""]
            lines += [seed_table(data, study, "episode_reward"), ""]
    lines += ["## Robustness", "", robustness_table(data)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path
