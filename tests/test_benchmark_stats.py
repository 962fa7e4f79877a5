"""Statistics, tables and claims of the benchmark (sdamarl.benchmark.stats / tables / claims)."""

from __future__ import annotations

import csv
import itertools
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from sdamarl.benchmark.claims import (
    ALPHA,
    _compare,
    c5_threshold,
    evaluate_claims,
    floor_scenarios,
    judge_family,
    learning_floor,
    overall_verdict,
    pair_verdict,
    shape_verdict,
    similar_verdict,
    write_results_md,
)
from sdamarl.benchmark.paper_numbers import PAPER_GROUPS, PAPER_SCENARIOS, PAPER_TABLE_INFO, PAPER_TABLES
from sdamarl.benchmark.records import BenchmarkData, CellRecord, GroupSpec, load_benchmark
from sdamarl.benchmark.stats import (
    HIGHER_IS_BETTER,
    bootstrap_ci,
    exact_p_better,
    frames_to_threshold,
    holm,
    iqm,
    mean_sd,
    probability_of_improvement,
)
from sdamarl.benchmark.tables import (
    robustness_table,
    seed_table,
    study_table,
    to_csv,
    to_markdown,
    to_marl_eval_json,
)

REPS = 200

# --------------------------------------------------------------------------------------------- stats


def test_iqm_is_the_25_percent_trimmed_mean():
    assert iqm(np.arange(1, 9)) == pytest.approx(4.5)  # cuts 1, 2 and 7, 8: mean of 3..6
    assert iqm([1, 2, 3, 4, 100]) == pytest.approx(3.0)  # int(0.25 * 5) = 1 cut each end
    assert iqm([5, 1, 3]) == pytest.approx(3.0)  # int(0.75) = 0: plain mean
    # over runs and tasks together: 1..8 as [4 runs, 2 tasks]
    assert iqm(np.arange(1, 9).reshape(4, 2)) == pytest.approx(4.5)


def test_bootstrap_copies_equal_rliable():
    """The bootstrap runs numpy copies of rliable's IQM and P(X > Y): the same numbers."""
    from rliable import metrics

    from sdamarl.benchmark.stats import _iqm_fast, _p_greater

    rng = np.random.default_rng(0)
    for n, m in [(1, 1), (2, 1), (5, 1), (7, 3), (12, 2)]:
        a, b = rng.integers(0, 4, (n, m)).astype(float), rng.integers(0, 4, (n + 1, m)).astype(float)
        assert _iqm_fast(a) == pytest.approx(metrics.aggregate_iqm(a))
        assert _p_greater(a, b)[0] == pytest.approx(metrics.probability_of_improvement(a, b))


def test_probability_of_improvement_hand_counts():
    # x=[1,2,3] vs y=[0,2,4]: 1>0; 2>0, 2=2 (1/2); 3>0, 3>2 -> 4.5 of 9 pairs
    assert probability_of_improvement([1, 2, 3], [0, 2, 4], reps=REPS)[0] == pytest.approx(0.5)
    # x=[2,3,5] vs y=[1,3,4]: 2>1; 3>1, 3=3; 5>1,3,4 -> 5.5 / 9
    assert probability_of_improvement([2, 3, 5], [1, 3, 4], reps=REPS)[0] == pytest.approx(5.5 / 9)
    # lower is better: the sign flips, ties still 1/2 -> 1 - 5.5/9
    p = probability_of_improvement([2, 3, 5], [1, 3, 4], higher_is_better=False, reps=REPS)[0]
    assert p == pytest.approx(3.5 / 9)
    # two tasks: the mean of the per-task probabilities (1 and 0)
    x, y = np.array([[3.0, 0.0], [4.0, 1.0]]), np.array([[1.0, 5.0], [2.0, 6.0]])
    assert probability_of_improvement(x, y, reps=REPS)[0] == pytest.approx(0.5)
    # censored (inf, lower is better): a finite value beats inf, inf vs inf is a tie
    p = probability_of_improvement([1.0, math.inf], [math.inf, math.inf], higher_is_better=False, reps=REPS)
    assert p[0] == pytest.approx((1 + 1 + 0.5 + 0.5) / 4)


def test_probability_of_improvement_interval():
    p, lo, hi = probability_of_improvement([5, 6, 7], [1, 2, 3], reps=REPS)
    assert (p, lo, hi) == (1.0, 1.0, 1.0)  # every resample keeps X above Y
    x, y = [0.1, 0.5, 0.9, 1.3], [0.0, 0.4, 0.8, 1.2]  # interleaved: 1 + 2 + 3 + 4 of 16 pairs
    p, lo, hi = probability_of_improvement(x, y, reps=REPS, seed=3)
    assert p == pytest.approx(10 / 16) and lo < 0.5 < hi
    assert probability_of_improvement(x, y, reps=REPS, seed=3) == (p, lo, hi)
    assert math.isnan(probability_of_improvement([1.0], [0.0, 0.5], reps=REPS)[1])  # one run: no CI


@pytest.mark.parametrize(
    ("x", "y", "higher_is_better"),
    [
        ([0.55, 0.48, 0.60], [0.62, 0.59, 0.59, 0.64, 0.58], True),  # 3 against 5 seeds
        ([0.61, 0.64, 0.59, 0.66, 0.60], [0.62, 0.57, 0.66, 0.65, 0.60], True),
        ([1e5, 2e5, math.inf], [1.5e5, math.inf, math.inf, 3e5], False),  # censored frames
        ([[0.4, 0.6], [0.5, 0.7], [0.3, 0.9]], [[0.5, 0.5], [0.6, 0.6]], True),  # two tasks
    ],
)
def test_probability_of_improvement_mirrors_when_the_arguments_swap(x, y, higher_is_better):
    """P(Y better than X) is 1 - P(X better than Y), interval included: both orders resample one
    canonical order, so the tables that compare an arm with the default and the default with an
    arm print one comparison, not two bootstrap draws of it."""
    p, lo, hi = probability_of_improvement(x, y, higher_is_better, reps=REPS, seed=5)
    q, qlo, qhi = probability_of_improvement(y, x, higher_is_better, reps=REPS, seed=5)
    assert p == pytest.approx(1.0 - q, abs=1e-12)
    assert (lo, hi) == pytest.approx((1.0 - qhi, 1.0 - qlo), abs=1e-12)
    assert lo < hi  # a real interval, so the mirror is not a 0-width coincidence


def test_bootstrap_ci_contains_point_narrows_and_is_seeded():
    rng = np.random.default_rng(1)
    few, many = rng.normal(0, 1, 5), rng.normal(0, 1, 80)
    p, lo, hi = bootstrap_ci(few, "iqm", reps=REPS, seed=0)
    assert lo <= p <= hi and p == pytest.approx(iqm(few))
    p2, lo2, hi2 = bootstrap_ci(many, "iqm", reps=REPS, seed=0)
    assert lo2 <= p2 <= hi2 and (hi2 - lo2) < (hi - lo) / 2
    state = np.random.get_state()[1].copy()  # noqa: NPY002 (rliable seeds the global one)
    assert bootstrap_ci(few, "mean", reps=REPS, seed=7) == bootstrap_ci(few, "mean", reps=REPS, seed=7)
    assert bootstrap_ci(few, "mean", reps=REPS, seed=7) != bootstrap_ci(few, "mean", reps=REPS, seed=8)
    assert (np.random.get_state()[1] == state).all()  # noqa: NPY002 (left as it was)
    # "mean" is the mean of per-task means: tasks 1..3 and 10..30
    assert bootstrap_ci([[1, 10], [2, 20], [3, 30]], "mean", reps=REPS)[0] == pytest.approx(11.0)


def test_bootstraps_resample_seeds_within_each_scenario():
    """Stratified: each replicate resamples a scenario's own seeds. Every seed scores 0 on one
    scenario and 100 on the other, so every replicate's mean is 50 (pooling the seeds across
    scenarios would draw 0s and 100s freely and widen the interval)."""
    assert bootstrap_ci([[0, 100]] * 3, "mean", reps=REPS) == (50.0, 50.0, 50.0)
    # X wins scenario 0 and loses scenario 1 in every resample: exactly 1/2, a zero-width interval
    assert probability_of_improvement([[1, 0]] * 3, [[0, 1]] * 3, reps=REPS) == (0.5, 0.5, 0.5)


def test_bootstrap_ci_single_run_and_bad_input():
    p, lo, hi = bootstrap_ci([0.4], reps=REPS)
    assert p == 0.4 and math.isnan(lo) and math.isnan(hi)
    with pytest.raises(ValueError, match="NaN"):
        bootstrap_ci([[1.0, 2.0], [np.nan, 3.0]])  # ragged seeds per task
    with pytest.raises(ValueError, match="statistic"):
        bootstrap_ci([1.0, 2.0], statistic="median")
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(np.ones((2, 2)), np.ones((2, 3)))


def test_mean_sd_and_frames_to_threshold():
    assert mean_sd([1.0, 2.0, 3.0]) == (2.0, 1.0)
    m, s = mean_sd([4.0])
    assert m == 4.0 and math.isnan(s)
    curve = [{"frames": 100, "d": 5.0}, {"frames": 200, "d": 2.0}, {"frames": 300, "d": 1.0}]
    assert frames_to_threshold(curve, "d", 2.0, higher_is_better=False) == 200
    assert frames_to_threshold(curve, "d", 1.5, higher_is_better=True) == 100
    assert frames_to_threshold(curve, "d", 0.5, higher_is_better=False) == math.inf
    assert frames_to_threshold([], "d", 0.5) == math.inf
    with pytest.raises(ValueError, match="lacks"):
        frames_to_threshold(curve, "accuracy", 0.5)


def test_exact_p_better_hand_enumeration():
    # no ties: the 20 = C(6, 3) ways to split ranks 1..6 into X's three and Y's three; U = X's rank
    # sum - 6. x=[3,4,5] vs y=[0,1,2] is the one split with U = 9: p = 1/20, the other way 20/20
    assert exact_p_better([3, 4, 5], [0, 1, 2]) == pytest.approx(1 / 20)
    assert exact_p_better([0, 1, 2], [3, 4, 5]) == 1.0
    # x=[1,4,5] vs y=[0,2,3]: ranks 2, 5, 6, sum 13 (U = 7); rank sums >= 13: {4,5,6} 15, {3,5,6} 14,
    # {2,5,6} 13, {3,4,6} 13 -> 4/20
    assert exact_p_better([1, 4, 5], [0, 2, 3]) == pytest.approx(4 / 20)
    # ties: x=[2,3,3] vs y=[1,2,3]; mid-ranks of the pooled 1, 2, 2, 3, 3, 3 are 1, 2.5, 2.5, 5, 5, 5,
    # X's sum 12.5 (U = 6.5: 2 > 1, 2 = 2, each 3 > 1, 2 and = 3). Splits with X's sum >= 12.5:
    # {5,5,5} (1 way) and {5,5,2.5} (3 x 2 ways) -> 7/20. The other way, Y's U = 9 - 6.5 = 2.5 is
    # reached or beaten unless X takes {5,5,5}: 19/20
    assert exact_p_better([2, 3, 3], [1, 2, 3]) == pytest.approx(7 / 20)
    assert exact_p_better([1, 2, 3], [2, 3, 3]) == pytest.approx(19 / 20)
    assert exact_p_better([1, 1, 1], [1, 1, 1]) == 1.0  # every split ties
    # censored frames, lower is better: negated, the four inf share mid-rank 2.5, -2000 is 5, -1000 6;
    # X's 13.5 is reached only by {6, 5, one inf}: 4/20
    p = exact_p_better([1000, 2000, math.inf], [math.inf] * 3, higher_is_better=False)
    assert p == pytest.approx(4 / 20)
    assert exact_p_better([5, 6, 7], [1, 2, 3], higher_is_better=False) == 1.0


@pytest.mark.parametrize("seed", range(4))
def test_exact_p_better_equals_scipys_exact_permutation_test(seed):
    """SciPy's exhaustive permutation test of the same statistic (P(X better), ties 1/2) agrees, ties
    and unequal sizes included; without ties it is also the exact Mann–Whitney test."""
    from scipy import stats as sps

    rng = np.random.default_rng(seed)
    x, y = rng.integers(0, 4, 4 + seed % 2).astype(float), rng.integers(0, 4, 3 + seed).astype(float)

    def u(a, b, axis=-1):
        a, b = np.moveaxis(a, axis, -1), np.moveaxis(b, axis, -1)
        d = a[..., :, None] - b[..., None, :]
        return (d > 0).sum(axis=(-2, -1)) + 0.5 * (d == 0).sum(axis=(-2, -1))

    want = sps.permutation_test((x, y), u, permutation_type="independent", alternative="greater",
                                n_resamples=np.inf, vectorized=True).pvalue  # fmt: skip
    assert exact_p_better(x, y) == pytest.approx(want)
    distinct = rng.permutation(12)[: 5 + 4].astype(float)  # no ties
    mw = sps.mannwhitneyu(distinct[:5], distinct[5:], alternative="greater", method="exact").pvalue
    assert exact_p_better(distinct[:5], distinct[5:]) == pytest.approx(mw)


def test_exact_p_better_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        exact_p_better([1.0, math.nan, 2.0], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="1-D"):
        exact_p_better([[1.0], [2.0]], [0.0, 1.0])
    with pytest.raises(ValueError, match="non-empty"):
        exact_p_better([], [0.0, 1.0])
    with pytest.raises(ValueError, match=r"12 vs 12 seeds: C\(24, 12\) = 2,704,156 relabellings"):
        exact_p_better(range(12), range(12))
    p = exact_p_better(range(10), range(10))  # C(20, 10) = 184,756: under the cap; the same sample
    assert 0.5 < p <= 1 and p == exact_p_better(range(10), range(10))


def test_holm_hand_computed():
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1: 0.02, 0.03, 0.06, 0.04 -> raised to 0.06 (monotone)
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.6, 0.9, 0.01]) == pytest.approx([1.0, 1.0, 0.03])  # 2 x 0.6 capped at 1
    assert holm([0.02]) == [0.02] and holm([]) == []
    assert holm([0.01, 0.01]) == pytest.approx([0.02, 0.02])  # equal p-values, either order
    raw = np.random.default_rng(0).uniform(0, 0.2, 12)
    adj = np.array(holm(raw))
    assert (adj >= raw).all() and (adj <= 1).all()
    assert (np.diff(adj[np.argsort(raw)]) >= 0).all()  # the order of the raw p-values is kept
    for bad in ([1.2], [-0.1], [math.nan]):
        with pytest.raises(ValueError, match=r"\[0, 1\]"):
            holm(bad)


def test_higher_is_better_covers_the_metric_keys():
    from sdamarl.evaluation import METRIC_KEYS

    assert set(HIGHER_IS_BETTER) == set(METRIC_KEYS)
    assert [k for k, v in HIGHER_IS_BETTER.items() if v] == [
        "tracking_accuracy",
        "capture_rate",
        "episode_reward",
    ]


# ------------------------------------------------------------------------------------- paper numbers


def _paper_tex() -> Path | None:
    root = Path(__file__).resolve().parents[1]
    for p in (root / "shared" / "paper" / "sda-marl.tex", root.parent / "shared" / "paper" / "sda-marl.tex"):
        if p.exists():
            return p
    return None


def test_paper_numbers_spot_values():
    assert PAPER_TABLES["tracking_accuracy"]["sdamarl"]["2v1"] == (0.6644, 0.0006)
    assert PAPER_TABLES["tracking_accuracy"]["dsbm"]["8v3"] == (0.1269, 0.0177)  # the paper's "DBSM"
    assert PAPER_TABLES["velocity_difference_tracking_mean"]["maddpg"]["6v2"] == (0.046056, None)
    assert PAPER_TABLES["velocity_difference_tracking_std"]["matd3"]["6v2"] == (0.000006, None)
    assert PAPER_TABLES["team_path_length_radii"]["mappo"]["8v3"] == (13.09, 0.0997)
    for table in PAPER_TABLES.values():
        assert list(table) == list(PAPER_GROUPS)
        assert all(list(row) == list(PAPER_SCENARIOS) for row in table.values())


@pytest.mark.skipif(_paper_tex() is None, reason="paper/sda-marl.tex not beside the checkout")
def test_paper_numbers_match_the_tex():
    tex = _paper_tex().read_text()
    names = {"SDA-MARL": "sdamarl", "DBSM": "dsbm", "MA-A3C": "ma_a3c", "MAPPO": "mappo", "MASAC": "masac"}
    names |= {"MAAC": "maac", "MATD3": "matd3", "MADDPG": "maddpg"}
    for metric, info in PAPER_TABLE_INFO.items():
        body = tex[tex.index(f"\\label{{{info['label']}}}") :]
        body = body[: body.index("\\end{tabular}")]
        assert (
            f"\\caption{{{info['caption']}}}"
            in tex[tex.rindex("\\begin{table", 0, tex.index(info["label"])) :]
        )
        seen = 0
        for line in body.splitlines():
            cells = [c.strip() for c in line.rstrip("\\ ").split("&")]
            if cells[0] not in names:
                continue
            seen += 1
            for sc, cell in zip(PAPER_SCENARIOS, cells[1:]):
                nums = [float(x) for x in re.findall(r"[0-9]+\.[0-9]+", cell)]
                scale = 100 if metric == "tracking_accuracy" else 1
                want = PAPER_TABLES[metric][names[cells[0]]][sc]
                got = [v for v in want if v is not None]
                assert [round(v * scale, 6) for v in got] == nums, (metric, cells[0], sc)
        assert seen == 8


# ----------------------------------------------------------------------------------- synthetic data

LABELS = {"sdamarl": "SDA-MARL", "maddpg": "MADDPG", "matd3": "MATD3", "mappo": "MAPPO", "masac": "MASAC"}


def _cell(group, scenario, seed, scores=None, curve=None, robustness=None, status="done", wall_s=None):
    metrics = {**scores, "mean_last_3": dict(scores)} if status == "done" else None
    return CellRecord(
        group, scenario, seed, Path("cells") / group, status, metrics, curve, robustness, wall_s
    )


def _data(records, studies, groups, scenarios=("2v1",), references=None) -> BenchmarkData:
    specs = {g: GroupSpec(g, LABELS.get(g, g), g, params=p) for g, p in groups.items()}
    seeds = sorted({r.seed for r in records})
    return BenchmarkData(
        Path("bench"), specs, studies, list(scenarios), seeds, 3000, records, references or {}
    )


def _scores(acc, vdiff=0.2, path=3.0, reward=0.0):
    return {
        "tracking_accuracy": acc,
        "velocity_difference_tracking_mean": vdiff,
        "velocity_difference_tracking_std": 0.01,
        "team_path_length_radii": path,
        "episode_reward": reward,
    }


def _curve(frames_at_threshold: float | None, acc: float = 0.5, wall_per_frame: float = 1e-3):
    """Accuracy 0 (return -100) until ``frames_at_threshold`` (None: never), ``acc`` (return 10)
    from there; 1000-frame evaluations."""
    out = []
    for f in (1000, 2000, 3000, 4000):
        hit = frames_at_threshold is not None and f >= frames_at_threshold
        reward = 10.0 if hit else -100.0  # the return curve jumps with the accuracy one
        point = {"frames": f, "wall_s": f * wall_per_frame, "tracking_accuracy": acc if hit else 0.0}
        out.append({**point, "episode_reward": reward})
    return out


@pytest.fixture(scope="module")
def main_data() -> BenchmarkData:
    """SDA-MARL clearly beats MADDPG, clearly loses to MATD3, ties MAPPO; MASAC has one seed."""
    acc = {
        "sdamarl": [0.70, 0.72, 0.74, 0.76, 0.78],
        "maddpg": [0.20, 0.22, 0.24, 0.26, 0.28],
        "matd3": [0.90, 0.91, 0.92, 0.93, 0.94],
        "mappo": [0.71, 0.73, 0.75, 0.77, 0.69],
        "masac": [0.10],
    }
    vdiff = {"sdamarl": 0.1, "maddpg": 0.5, "matd3": 0.3, "mappo": 0.2, "masac": 0.4}
    first_hit = {"sdamarl": 1000, "maddpg": None, "matd3": 3000, "mappo": 1000, "masac": 1000}
    records = []
    for g, values in acc.items():
        for seed, a in enumerate(values):
            rob = {"current_x0": {"tracking_accuracy": a + 0.1}, "current_x2": {"tracking_accuracy": a - 0.1}}
            records.append(
                _cell(g, "2v1", seed, _scores(a, vdiff[g] + 0.01 * seed), _curve(first_hit[g]), rob)
            )
    records += [_cell("masac", "2v1", 1, status="pending"), _cell("masac", "2v1", 2, status="failed")]
    refs = {
        "2v1": {
            "expert": {**_scores(0.8), "tracking_accuracy_sd": 0.01, "episodes": 64},
            "random": _scores(0.01),
        }
    }
    return _data(records, {"main": list(acc)}, {g: {} for g in acc}, references=refs)


def _evidence(claim, comparison):
    return next(r for r in claim.evidence if r["comparison"] == comparison)


def test_claims_supported_refuted_inconclusive_and_no_data(main_data):
    claims = {c.id: c for c in evaluate_claims(main_data, reps=REPS)}
    c1 = claims["C1"]
    assert _evidence(c1, "MADDPG")["verdict"] == "supported"
    assert _evidence(c1, "MATD3")["verdict"] == "refuted"
    assert _evidence(c1, "MAPPO")["verdict"] == "inconclusive"
    assert _evidence(c1, "MASAC")["verdict"] == "no data"  # one finished seed
    assert _evidence(c1, "MADDPG")["poi"] == 1.0 and _evidence(c1, "MATD3")["poi"] == 0.0
    assert c1.verdict == "refuted"  # one counterexample refutes "beats every baseline"
    # C2, lower is better: SDA-MARL's 0.10.. beats 0.50.. (MADDPG), 0.30.. (MATD3), ties nobody
    assert _evidence(claims["C2"], "MADDPG")["verdict"] == "supported"
    assert _evidence(claims["C2"], "MATD3")["verdict"] == "supported"
    assert claims["C2"].verdict == "inconclusive"  # MASAC has no data
    # ablation and diffusion-step studies absent
    assert claims["C5"].verdict == claims["C6"].verdict == "no data"


def test_c4_censoring_and_threshold(main_data):
    c4 = next(c for c in evaluate_claims(main_data, reps=REPS) if c.id == "C4")
    maddpg = _evidence(c4, "MADDPG")  # never reaches 0.5 x 0.8 = 40 %: censored, ranks last
    assert maddpg["verdict"] == "supported" and maddpg["poi"] == 1.0
    assert "5 never" in maddpg["values"] and "40.0 %" in maddpg["detail"]
    assert _evidence(c4, "MATD3")["verdict"] == "supported"  # 1000 vs 3000 frames
    assert _evidence(c4, "MAPPO")["verdict"] == "inconclusive"  # both at 1000: ties
    # threshold is inclusive: a curve at exactly 40 % counts, 39.9 % does not
    curve = [{"frames": 1000, "tracking_accuracy": 0.399}, {"frames": 2000, "tracking_accuracy": 0.4}]
    assert frames_to_threshold(curve, "tracking_accuracy", 0.5 * 0.8) == 2000
    # both censored everywhere: ties only, P = 0.5 -> inconclusive
    recs = [_cell(g, "2v1", s, _scores(0.1), _curve(None)) for g in ("sdamarl", "maddpg") for s in range(3)]
    refs = {"2v1": {"expert": _scores(0.8)}}
    data = _data(recs, {"main": ["sdamarl", "maddpg"]}, {"sdamarl": {}, "maddpg": {}}, references=refs)
    row = _evidence(next(c for c in evaluate_claims(data, reps=REPS) if c.id == "C4"), "MADDPG")
    assert row["poi"] == 0.5 and row["verdict"] == "inconclusive"
    # no expert reference: no threshold, no data
    data.references = {}
    c4 = next(c for c in evaluate_claims(data, reps=REPS) if c.id == "C4")
    assert c4.verdict == "no data" and any("no threshold" in n for n in c4.notes)


def _sweep(wall_ms: dict[int, float], frames: dict[int, int]) -> BenchmarkData:
    groups = {"sdamarl": {"diffusion_steps": 5}, "sdamarl_T10": {"diffusion_steps": 10}}
    groups |= {"sdamarl_T20": {"diffusion_steps": 20}, "sdamarl_T50": {"diffusion_steps": 50}}
    records = []
    for g, p in groups.items():
        t = p["diffusion_steps"]
        for seed in range(5):  # 5 a side: 3 can never pass the exact test (its smallest p is 1/20)
            curve = _curve(frames[t], wall_per_frame=(wall_ms[t] + 0.1 * seed) * 1e-3)
            records.append(_cell(g, "2v1", seed, _scores(0.5, reward=10.0 + 0.5 * seed), curve))
    # C5's return threshold: halfway from random (-100) to expert (0): -50, crossed where the curve jumps
    refs = {"2v1": {"expert": _scores(0.8, reward=0.0), "random": _scores(0.0, reward=-100.0)}}
    return _data(records, {"diffusion_steps": list(reversed(groups))}, groups, references=refs)


def test_c5_similar_and_non_monotonic_speed():
    # frames to threshold 2000, 1000, 3000, 3000 (faster, then slower); wall ms/frame 1, 2, 0.5, 3
    data = _sweep({5: 1.0, 10: 2.0, 20: 0.5, 50: 3.0}, {5: 2000, 10: 1000, 20: 3000, 50: 3000})
    c5 = next(c for c in evaluate_claims(data, reps=REPS) if c.id == "C5")
    a = [r for r in c5.evidence if r["part"] == "a"]
    assert len(a) == 6 and all(r["verdict"] == "supported" for r in a)  # same rewards for every T
    (b,) = [r for r in c5.evidence if r["part"] == "b"]
    (c,) = [r for r in c5.evidence if r["part"] == "c"]
    assert b["comparison"] == "T=5 → T=10 → T=20 → T=50"  # sorted by T, not by study order
    assert b["verdict"] == "supported" and "T=5→T=10: faster" in b["detail"]
    assert c["verdict"] == "supported" and "T=10→T=20: faster" in c["detail"]
    assert c5.verdict == "supported"
    assert b["values"] == "2,000, 1,000, 3,000, 3,000"  # median frames per T
    # a group without the swept value: the study's own order (here T=50 first)
    data.groups["sdamarl"] = GroupSpec("sdamarl", "SDA-MARL", "sdamarl")
    c5 = next(c for c in evaluate_claims(data, reps=REPS) if c.id == "C5")
    assert next(r for r in c5.evidence if r["part"] == "b")["comparison"] == "T=50 → T=20 → T=10 → SDA-MARL"
    # monotonic: wall time grows with T, frames fall with T
    data = _sweep({5: 1.0, 10: 2.0, 20: 3.0, 50: 4.0}, {5: 4000, 10: 3000, 20: 2000, 50: 1000})
    c5 = next(c for c in evaluate_claims(data, reps=REPS) if c.id == "C5")
    assert [r["verdict"] for r in c5.evidence if r["part"] in ("b", "c")] == ["refuted", "refuted"]
    assert c5.verdict == "refuted"
    assert c5_threshold(data, "2v1") == pytest.approx(-50.0)
    # part b is read on the return: an expert 10 x better moves the threshold (-100 + 0.5 x 1100 = 450)
    # above every curve, so every T is censored and nothing changes direction
    data.references["2v1"]["expert"] = _scores(0.8, reward=1000.0)
    (b,) = [
        r
        for r in next(c for c in evaluate_claims(data, reps=REPS) if c.id == "C5").evidence
        if r["part"] == "b"
    ]
    assert b["values"] == ", ".join(["∞ (5 never)"] * 4) and b["verdict"] == "inconclusive"
    # no random reference: no return threshold, part b has no data
    del data.references["2v1"]["random"]
    c5 = next(c for c in evaluate_claims(data, reps=REPS) if c.id == "C5")
    assert next(r for r in c5.evidence if r["part"] == "b")["verdict"] == "no data"
    assert any("part b has no data" in n for n in c5.notes)


@pytest.mark.parametrize(("n", "bootstrap_alone", "exact_alone"), [(3, 2, 0), (5, 11, 4)])
def test_false_supported_rate_under_the_null_is_at_most_the_nominal_level(n, bootstrap_alone, exact_alone):
    """No difference: every split of the ranks 0..2n-1 into X's n and Y's n is equally likely, so the
    share of the C(2n, n) splits (20 for 3 vs 3, 252 for 5 vs 5) that the verdict calls supported is
    its false-supported rate. The bootstrap interval alone lies above 0.5 in 2/20 = 10 % and 11/252 =
    4.4 % of them; the exact test alone (p <= 0.025) in 0/20 (its smallest p is 1/20) and 4/252 (U >= 23
    of 25: 1 + 1 + 2 splits); the verdict, which needs both, in at most 2.5 %, either way."""
    supported = refuted = ci_above = exact_below = 0
    splits = list(itertools.combinations(range(2 * n), n))
    for xs in splits:
        ys = [v for v in range(2 * n) if v not in xs]
        (row,) = judge_family([_compare("2v1", "B", list(xs), ys, True, "tracking_accuracy", REPS, 0)])
        supported += row["verdict"] == "supported"
        refuted += row["verdict"] == "refuted"
        ci_above += row["low"] > 0.5
        exact_below += row["p_better"] <= ALPHA
    assert len(splits) == math.comb(2 * n, n)
    assert (ci_above, exact_below) == (bootstrap_alone, exact_alone)
    assert supported / len(splits) <= 0.025 and refuted / len(splits) <= 0.025
    assert supported == refuted == min(bootstrap_alone, exact_alone)  # the two directions mirror


def test_pair_and_similar_verdict_need_the_interval_and_the_exact_test():
    assert pair_verdict(0.6, 0.9, 5, 5, 0.01, 1.0) == "supported"
    assert pair_verdict(0.6, 0.9, 5, 5, 0.03, 1.0) == "inconclusive"  # interval alone
    assert pair_verdict(0.4, 0.9, 5, 5, 0.01, 1.0) == "inconclusive"  # exact test alone
    assert pair_verdict(0.1, 0.4, 5, 5, 1.0, 0.025) == "refuted"  # <= ALPHA
    assert pair_verdict(0.1, 0.4, 5, 5, 0.01, 1.0) == "inconclusive"  # the test in the wrong direction
    assert similar_verdict(0.3, 0.8, 5, 5, 0.5, 0.6) == "supported"
    assert similar_verdict(0.0, 0.4, 5, 5, 1.0, 0.004) == "refuted"
    assert similar_verdict(0.0, 0.4, 5, 5, 1.0, 0.1) == "inconclusive"  # CI excludes 0.5, test does not
    assert similar_verdict(0.3, 0.8, 2, 5, 0.5, 0.6) == "no data"


def _two_baselines(n_baselines: int) -> BenchmarkData:
    """SDA-MARL's 5 seeds rank 4, 7, 8, 9, 10 of 10 against each baseline's 1, 2, 3, 5, 6: U = 23 of
    25, exact p = (1 + 1 + 2)/252 = 0.0159 <= 0.025 for each pair alone."""
    acc = {"sdamarl": [0.4, 0.7, 0.8, 0.9, 1.0], "maddpg": [0.1, 0.2, 0.3, 0.5, 0.6]}
    acc |= {"matd3": acc["maddpg"]}
    groups = list(acc)[: 1 + n_baselines]
    records = [_cell(g, "2v1", s, _scores(a)) for g in groups for s, a in enumerate(acc[g])]
    return _data(records, {"main": groups}, {g: {} for g in groups})


def test_holm_turns_pairs_significant_alone_into_inconclusive():
    (row,) = next(c for c in evaluate_claims(_two_baselines(1), reps=REPS) if c.id == "C1").evidence
    assert row["p_better"] == pytest.approx(4 / 252) and row["holm_better"] == pytest.approx(4 / 252)
    assert row["low"] > 0.5 and row["verdict"] == "supported"  # one pair: significant
    c1 = next(c for c in evaluate_claims(_two_baselines(2), reps=REPS) if c.id == "C1")
    for r in c1.evidence:  # the same pair twice: each alone significant, Holm 2 x 4/252 = 0.032 is not
        assert r["p_better"] == pytest.approx(4 / 252) and r["p_better"] <= ALPHA and r["low"] > 0.5
        assert r["holm_better"] == pytest.approx(8 / 252) and r["holm_better"] > ALPHA
        assert r["verdict"] == "inconclusive"
    assert c1.verdict == "inconclusive"
    assert any("Holm p: adjusted over the 2 pairs with data of this claim" in n for n in c1.notes)


def test_c5_similar_part_is_refuted_only_by_a_significant_difference():
    """T=50's return is below every other T's on all 5 seeds (exact p 1/252 per pair, Holm over part
    a's 6 pairs at most 6/252 = 0.024): its three pairs differ, the other three stay similar."""
    data = _sweep({5: 1.0, 10: 2.0, 20: 0.5, 50: 3.0}, {5: 2000, 10: 1000, 20: 3000, 50: 3000})
    data.records = [
        _cell(r.group, r.scenario, r.seed, _scores(0.5, reward=-5.0 - r.seed), r.curve, wall_s=r.wall_s)
        if r.group == "sdamarl_T50" else r
        for r in data.records
    ]  # fmt: skip
    c5 = next(c for c in evaluate_claims(data, reps=REPS) if c.id == "C5")
    a = {r["comparison"]: r for r in c5.evidence if r["part"] == "a"}
    assert {k: r["verdict"] for k, r in a.items() if "T=50" in k} == dict.fromkeys(
        ("T=5 vs T=50", "T=10 vs T=50", "T=20 vs T=50"), "refuted"
    )
    assert all(r["verdict"] == "supported" for k, r in a.items() if "T=50" not in k)
    assert max(r["holm_better"] for k, r in a.items() if "T=50" in k) == pytest.approx(6 / 252)
    assert c5.verdict == "refuted"


def test_shape_verdict_rules():
    assert shape_verdict({(0, 1): -1, (1, 2): 1}, 3) == "supported"  # a valley counts too
    assert shape_verdict({(0, 1): 1, (1, 2): 0, (2, 3): 1}, 4) == "inconclusive"
    assert shape_verdict({(0, 1): 1, (1, 2): None}, 3) == "no data"
    assert overall_verdict([]) == "no data"
    with pytest.raises(ValueError, match="unknown verdict"):
        overall_verdict(["maybe"])


def test_c6_per_variant():
    rewards = {
        "sdamarl": [10, 11, 12, 13, 14],
        "sdamarl_no_diffusion": [1, 2, 3, 4, 5],
        "sdamarl_no_supervision": [20, 21, 22, 23, 24],
        "sdamarl_no_bc": [10.5, 11.5, 11, 12.5, 13.5],
    }
    recs = [_cell(g, "2v1", s, _scores(0.5, reward=r)) for g, rs in rewards.items() for s, r in enumerate(rs)]
    data = _data(recs, {"ablation": list(rewards)}, {g: {} for g in rewards})
    c6 = next(c for c in evaluate_claims(data, reps=REPS) if c.id == "C6")
    verdicts = {r["comparison"]: r["verdict"] for r in c6.evidence}
    assert verdicts == {
        "sdamarl_no_diffusion": "supported",
        "sdamarl_no_supervision": "refuted",
        "sdamarl_no_bc": "inconclusive",
    }
    assert c6.verdict == "refuted"
    assert "sdamarl_no_bc: inconclusive." in c6.notes


# ---------------------------------------------------------------------------------------------- tables


def test_study_table_rows(main_data):
    rows = study_table(main_data, "main", reps=REPS)
    sda = next(r for r in rows if r["group"] == "sdamarl" and r["metric"] == "tracking_accuracy")
    assert sda["n"] == 5 and sda["mean"] == pytest.approx(0.74)
    assert sda["sd"] == pytest.approx(np.std([0.70, 0.72, 0.74, 0.76, 0.78], ddof=1))
    assert sda["iqm"] == pytest.approx(0.74) and sda["iqm_low"] <= 0.74 <= sda["iqm_high"]
    assert sda["poi"] is None and (sda["paper_mean"], sda["paper_sd"]) == (0.6644, 0.0006)
    maddpg = next(r for r in rows if r["group"] == "maddpg" and r["metric"] == "team_path_length_radii")
    assert maddpg["poi"] == 0.5 and maddpg["paper_mean"] == 3.38  # equal path lengths: ties
    masac = next(r for r in rows if r["group"] == "masac" and r["metric"] == "tracking_accuracy")
    assert (masac["n"], masac["pending"], masac["failed"]) == (1, 1, 1) and math.isnan(masac["sd"])
    expert = next(r for r in rows if r["group"] == "expert" and r["metric"] == "tracking_accuracy")
    assert (expert["kind"], expert["n"], expert["mean"], expert["sd"]) == ("reference", 64, 0.8, 0.01)
    assert len(rows) == (5 + 2) * 4
    with pytest.raises(ValueError, match="unknown study"):
        study_table(main_data, "nope")
    with pytest.raises(ValueError, match="unknown metric"):
        study_table(main_data, "main", metrics=("accuracy",))


def test_probability_of_improvement_in_the_tables_reads_lower_as_better():
    """Velocity difference: lower is better. SDA-MARL at 0.10 against a baseline at 0.50 on every
    seed: P(SDA-MARL better) = 1 (0 if the direction were ignored), a zero-width interval."""
    records = [
        _cell(g, "2v1", seed, _scores(0.5, vdiff=v))
        for g, v in (("sdamarl", 0.10), ("maddpg", 0.50))
        for seed in range(3)
    ]
    data = _data(records, {"main": ["sdamarl", "maddpg"]}, {"sdamarl": {}, "maddpg": {}})
    rows = study_table(data, "main", metrics=("velocity_difference_tracking_mean",), reps=REPS)
    row = next(r for r in rows if r["group"] == "maddpg")
    assert (row["poi"], row["poi_low"], row["poi_high"]) == (1.0, 1.0, 1.0)


def test_to_markdown_layout(main_data):
    md = to_markdown(study_table(main_data, "main", reps=REPS))
    assert md.count("### Table") == 4 and "### Table 2 — Tracking accuracy comparison" in md
    acc = md.split("### Table 3")[0]
    lines = [ln for ln in acc.splitlines() if ln.startswith("| ") and not ln.startswith("| ---")]
    assert lines[0].startswith("| Algorithm | 2v1 mean ± SD (n) | 2v1 IQM [95 % CI] | 2v1 P(SDA-MARL better)")
    order = [ln.split(" | ")[0][2:] for ln in lines[1:]]
    assert order == ["SDA-MARL", "MAPPO", "MASAC", "MATD3", "MADDPG", "Expert (scripted)", "Random policy"]
    sda = lines[1]
    assert "74.00 ± 3.16 % (5)" in sda and "66.44 ± 0.06 %" in sda  # ours and the paper's
    assert "| MADDPG | 24.00 ± 3.16 % (5) |" in acc and "1.00 [1.00, 1.00]" in acc
    assert "Seeds not finished: MASAC 2v1: pending 1, failed 1." in acc
    assert "| Expert (scripted) | 80.00 ± 1.00 % (64 ep.) | — | — | — |" in acc


def test_to_csv_and_marl_eval_json(main_data, tmp_path):
    rows = study_table(main_data, "main", metrics=("tracking_accuracy",), reps=REPS)
    path = to_csv(rows, tmp_path / "main.csv")
    back = list(csv.DictReader(path.open()))
    assert len(back) == len(rows)
    sda = next(r for r in back if r["group"] == "sdamarl")
    assert [float(v) for v in sda["scores"].split(";")] == [0.70, 0.72, 0.74, 0.76, 0.78]
    assert sda["poi"] == "" and float(sda["paper_mean"]) == 0.6644
    out = to_marl_eval_json(main_data, tmp_path / "raw.json")
    assert json.loads((tmp_path / "raw.json").read_text()) == out
    run = out["auv_tracking"]["2v1"]["maddpg"]["run_2"]
    assert sorted(run) == ["absolute_metrics", "step_0", "step_1", "step_2", "step_3"]
    assert run["step_1"]["step_count"] == 2000 and run["step_1"]["tracking_accuracy"] == [0.0]
    assert run["absolute_metrics"]["tracking_accuracy"] == [0.24]
    assert sorted(out["auv_tracking"]["2v1"]["masac"]) == ["run_0"]  # finished cells only


def test_robustness_table(main_data):
    md = robustness_table(main_data)
    header = next(ln for ln in md.splitlines() if ln.startswith("| Algorithm"))
    assert header == "| Algorithm | current_x0 | current_x2 |"
    assert "| SDA-MARL | 84.00 ± 3.16 % (5) | 64.00 ± 3.16 % (5) |" in md
    empty = _data([_cell("sdamarl", "2v1", 0, _scores(0.5))], {"main": ["sdamarl"]}, {"sdamarl": {}})
    assert robustness_table(empty) == "_No robustness results yet._\n"


def test_seed_table_lists_every_seed(main_data):
    md = seed_table(main_data, "main", "tracking_accuracy")
    lines = md.splitlines()
    assert lines[0] == "### Per-seed scores: `tracking_accuracy` (%)"
    assert lines[2] == "| Algorithm | 2v1 seed 0 | 2v1 seed 1 | 2v1 seed 2 | 2v1 seed 3 | 2v1 seed 4 |"
    assert "| SDA-MARL | 70.00 | 72.00 | 74.00 | 76.00 | 78.00 |" in lines
    assert "| MASAC | 10.00 | · | · | · | · |" in lines  # seed 1 pending, seed 2 failed, 3-4 absent
    with pytest.raises(ValueError, match="unknown study 'nope'"):
        seed_table(main_data, "nope", "tracking_accuracy")


def test_write_results_md(main_data, tmp_path):
    path = write_results_md(
        main_data,
        tmp_path / "results.md",
        figures={"convergence": "figures/convergence.png", "C1": "figures/c1.png"},
        command="bench cmd",
        reps=REPS,
    )
    text = path.read_text()
    assert "Generated by `bench cmd`" in text and "Cells: 21 finished, 1 pending, 1 failed (of 23)" in text
    for cid, verdict in [("C1", "refuted"), ("C2", "inconclusive"), ("C5", "no data"), ("C6", "no data")]:
        assert f"## {cid}: {verdict}" in text
    assert (
        "## C3: " in text and "## C4: " in text and "Figure: [convergence](figures/convergence.png)" in text
    )
    assert "Figure: [C1](figures/c1.png)" in text and "![convergence](figures/convergence.png)" in text
    assert "Statistical Precipice" in text and "### Table 5 — Path length comparison" in text
    assert "stratified" not in text
    assert "| P(better) [95 % CI] | exact p (better / worse) | Holm p (better / worse) | verdict |" in text
    # C1 against MADDPG: complete separation, 1/252; Holm over C1's 3 pairs with data (MASAC has 1 seed)
    row = "| 2v1 | MADDPG | 5 / 5 | 74.00 % vs 24.00 % | 1.00 [1.00, 1.00] | 0.0040 / 1.0000 | 0.0119 / "
    assert row + "1.0000 | **supported** |" in text
    assert "## Robustness" in text and "### Per-seed scores: `tracking_accuracy` (%)" in text


def _floor_data(matd3_4v2: float) -> BenchmarkData:
    """2v1: everyone learns; 4v2 (expert 80 %, floor 8 %): SDA-MARL 0.5-0.7 %, MADDPG just above the
    floor on average (9 %), MATD3 at ``matd3_4v2``."""
    acc = {
        ("2v1", "sdamarl"): [0.5, 0.6, 0.7, 0.55, 0.65], ("2v1", "maddpg"): [0.4, 0.5, 0.6, 0.45, 0.55],
        ("2v1", "matd3"): [0.3] * 5,
        ("4v2", "sdamarl"): [0.005, 0.006, 0.007, 0.0055, 0.0065],
        ("4v2", "maddpg"): [0.07, 0.08, 0.09, 0.10, 0.11],
        ("4v2", "matd3"): [matd3_4v2] * 5,
    }  # fmt: skip
    records = [
        _cell(g, sc, s, _scores(a), _curve(None)) for (sc, g), v in acc.items() for s, a in enumerate(v)
    ]
    refs = {sc: {"expert": _scores(0.8)} for sc in ("2v1", "4v2")}
    groups = {"sdamarl": {}, "maddpg": {}, "matd3": {}}
    return _data(records, {"main": list(groups)}, groups, ("2v1", "4v2"), refs)


def test_learning_floor_flags_rows_and_scenarios(tmp_path):
    data = _floor_data(matd3_4v2=0.02)
    assert learning_floor(data, "4v2") == pytest.approx(0.08) and learning_floor(data, "6v2") is None
    c1 = next(c for c in evaluate_claims(data, reps=REPS) if c.id == "C1")
    flags = {(r["scenario"], r["comparison"]): r["floor"] for r in c1.evidence}
    # one side above the floor (MADDPG's 7-11 %, mean 9 %) is enough to unflag a row
    assert flags == {("2v1", "MADDPG"): False, ("2v1", "MATD3"): False, ("4v2", "MADDPG"): False,
                     ("4v2", "MATD3"): True}  # fmt: skip
    row = next(r for r in c1.evidence if r["scenario"] == "4v2" and r["comparison"] == "MATD3")
    assert row["detail"] == "all below the learning floor (8.0 %)"
    assert row["verdict"] == "refuted"  # the verdict stands; the flag says what it is about
    assert any(n.startswith("1 of 4 rows (4v2)") for n in c1.notes)
    assert floor_scenarios(data) == {}  # MADDPG reaches the floor on 4v2
    text = write_results_md(data, tmp_path / "a.md", reps=REPS).read_text()
    assert "Learning floor not reached" not in text
    # nobody reaches it on 4v2: the scenario is named, with its best group
    data = _floor_data(matd3_4v2=0.05)
    data.records = [r for r in data.records if not (r.group == "maddpg" and r.scenario == "4v2")]
    data.records += [_cell("maddpg", "4v2", s, _scores(0.06), _curve(None)) for s in range(5)]
    found = floor_scenarios(data)
    assert list(found) == ["4v2"] and found["4v2"]["best_group"] == "maddpg"
    assert found["4v2"]["best"] == pytest.approx(0.06) and found["4v2"]["expert"] == pytest.approx(0.8)
    text = write_results_md(data, tmp_path / "b.md", reps=REPS).read_text()
    assert "**Learning floor not reached on 4v2**" in text and "the best is MADDPG at 6.00 %" in text
    assert "| C1 | " in text and text.split("| C1 | ")[1].split("\n")[0].endswith("| 2 |")


def test_load_benchmark_folder(tmp_path):
    """The tables read a real folder layout (records.py) the same way."""
    (tmp_path / "benchmark.yaml").write_text(
        "groups:\n  sdamarl: {label: SDA-MARL}\n  maddpg: {label: MADDPG}\n"
        "studies:\n  main: [sdamarl, maddpg]\n  ablation: []\nscenarios: [2v1]\nseeds: [0, 1]\n"
        "total_frames: 3000\n"
    )
    for g, accs in {"sdamarl": (0.6, 0.7), "maddpg": (0.1, 0.2)}.items():
        for seed, a in enumerate(accs):
            folder = tmp_path / "cells" / g / "2v1" / f"seed{seed}"
            folder.mkdir(parents=True)
            (folder / "cell.json").write_text(json.dumps({"status": "done", "wall_s": 3.0}))
            (folder / "metrics.json").write_text(json.dumps({"mean_last_3": _scores(a)}))
            (folder / "curve.json").write_text(json.dumps(_curve(1000)))
    data = load_benchmark(tmp_path)
    assert list(data.studies) == ["main"]  # an empty study is left out, so the report skips it
    rows = study_table(data, "main", metrics=("tracking_accuracy",), reps=REPS)
    assert [(r["group"], r["n"], r["poi"]) for r in rows] == [("sdamarl", 2, None), ("maddpg", 2, 1.0)]
