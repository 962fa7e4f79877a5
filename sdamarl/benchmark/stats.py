"""Aggregate scores and their uncertainty: thin, tested wrappers over rliable (Agarwal et al. 2021).

    >>> iqm([1, 2, 3, 4, 5, 6, 7, 8])  # 25 % trimmed mean: mean of 3, 4, 5, 6
    4.5
    >>> probability_of_improvement([1, 2, 3], [0, 2, 4], reps=200)[0]  # ties count 1/2
    0.5

Scores come as ``[runs, tasks]`` arrays (tasks = scenarios, runs = seeds); a 1-D array is one task.
Intervals are rliable's percentile bootstrap over seeds (``rly.get_interval_estimates``): runs are
resampled with replacement, and with several tasks within each task. rliable needs a rectangular
array, so every task must have the same number of runs: the tables and claims call these per
scenario (one task), where unequal seed counts across scenarios do not matter; a NaN in the array
is refused.

With one run a bootstrap has nothing to resample: the point is returned with a NaN interval (a
zero-width interval would claim certainty it does not have).

At 3–5 seeds a side the percentile bootstrap is too optimistic to decide alone (under no
difference its interval of P(X better) lies above 0.5 in 2 of the 20 rank arrangements of 3 vs 3
seeds and 11 of the 252 of 5 vs 5, against a nominal 2.5 %), so the claims also ask an exact
test, :func:`exact_p_better`, corrected over a claim's pairs with :func:`holm`:

    >>> exact_p_better([3, 4, 5], [0, 1, 2])  # 1 of the C(6, 3) = 20 relabellings is as extreme
    0.05
    >>> holm([0.01, 0.04])  # 2 x 0.01, then max(0.02, 1 x 0.04)
    [0.02, 0.04]
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from itertools import chain, combinations

import numpy as np
from rliable import library as rly
from rliable import metrics

__all__ = [
    "HIGHER_IS_BETTER",
    "MAX_RELABELLINGS",
    "bootstrap_ci",
    "exact_p_better",
    "frames_to_threshold",
    "holm",
    "iqm",
    "mean_sd",
    "probability_of_improvement",
]

#: metric key (``sdamarl.evaluation.METRIC_KEYS``) -> whether a higher value is better
HIGHER_IS_BETTER: dict[str, bool] = {
    "tracking_accuracy": True,
    "mean_distance": False,
    "final_distance": False,
    "velocity_difference_mean": False,
    "velocity_difference_std": False,
    "path_length": False,
    "relative_path_length": False,  # 1 = a straight intercept
    "capture_rate": True,
    "episode_reward": True,
    "obstacle_violation_rate": False,
    "velocity_difference_tracking_mean": False,
    "velocity_difference_tracking_std": False,
    "team_path_length": False,
    "path_length_radii": False,
    "team_path_length_radii": False,
}

_STATISTICS = {"iqm": metrics.aggregate_iqm, "mean": metrics.aggregate_mean}


def _iqm_fast(x: np.ndarray) -> float:
    """rliable's ``aggregate_iqm`` (``scipy.stats.trim_mean(x, 0.25, axis=None)``) without SciPy's
    per-call argument checks, which cost ~0.5 ms per bootstrap replicate."""
    a = np.sort(x, axis=None)
    cut = int(0.25 * a.size)
    return float(a[cut : a.size - cut].mean())


_FAST = {"iqm": _iqm_fast, "mean": metrics.aggregate_mean}  # the bootstrap's copies of _STATISTICS


def _runs_by_task(scores: Sequence[float] | np.ndarray, name: str = "scores") -> np.ndarray:
    """``scores`` as a float ``[runs, tasks]`` array (1-D -> one task); NaN and empty refused."""
    a = np.asarray(scores, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"{name} must be a non-empty [runs] or [runs, tasks] array, got shape {a.shape}")
    if np.isnan(a).any():
        raise ValueError(
            f"{name} holds NaN (shape {a.shape}): rliable needs a rectangular [runs, tasks] array of "
            "numbers; drop the NaN runs and compute per task (scenario) instead"
        )
    return a


@contextmanager
def _seeded(seed: int) -> Iterator[None]:
    """rliable draws its bootstrap indices from NumPy's global generator (not from its
    ``random_state`` argument, which arch 7 also deprecates): seed that, then restore it."""
    state = np.random.get_state()  # noqa: NPY002 (rliable uses the global generator)
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def iqm(scores: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean over all runs and tasks: rliable's ``aggregate_iqm``, i.e.
    ``scipy.stats.trim_mean(scores, 0.25)`` (cuts ``int(0.25 n)`` values at each end).

    >>> iqm([1, 2, 3, 4, 100])  # cuts 1 and 100
    3.0
    """
    return float(metrics.aggregate_iqm(_runs_by_task(scores)))


def mean_sd(values: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """Mean and sample SD (``ddof=1``); SD NaN for one value, both NaN for none.

    >>> mean_sd([1.0, 2.0, 3.0])
    (2.0, 1.0)
    """
    a = np.asarray(values, dtype=float).reshape(-1)
    if a.size == 0:
        return math.nan, math.nan
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else math.nan


def bootstrap_ci(
    scores_by_task: Sequence[float] | np.ndarray,
    statistic: str = "iqm",
    reps: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> tuple[float, float, float]:
    """``(point, low, high)`` of ``statistic`` ("iqm" or "mean" of per-task means) with rliable's
    percentile bootstrap interval over runs (seeds; with several tasks, resampled within each).

    One run: ``(point, nan, nan)``.

    >>> point, low, high = bootstrap_ci([[0.1], [0.2], [0.3], [0.4]], "mean", reps=200)
    >>> round(point, 2), low <= point <= high
    (0.25, True)
    """
    if statistic not in _STATISTICS:
        raise ValueError(f"unknown statistic {statistic!r}; allowed: {sorted(_STATISTICS)}")
    _check_bootstrap(reps, confidence)
    a = _runs_by_task(scores_by_task, "scores_by_task")
    point = float(_STATISTICS[statistic](a))
    if a.shape[0] < 2:
        return point, math.nan, math.nan
    fast = _FAST[statistic]
    with _seeded(seed):
        _, ci = rly.get_interval_estimates(
            {"x": a}, lambda x: np.array([fast(x)]), reps=reps, confidence_interval_size=confidence
        )
    low, high = np.asarray(ci["x"], dtype=float).reshape(-1)
    return point, float(low), float(high)


def _p_greater(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """rliable's ``probability_of_improvement`` (Mann-Whitney U / (n m), ties 1/2, mean over tasks)
    as array comparisons: the same number, without a SciPy call per bootstrap replicate."""
    gt = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    eq = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return np.array([float(np.mean(gt + 0.5 * eq))])


def probability_of_improvement(
    x: Sequence[float] | np.ndarray,
    y: Sequence[float] | np.ndarray,
    higher_is_better: bool = True,
    reps: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> tuple[float, float, float]:
    """``(point, low, high)`` of P(X better than Y): the chance that a random run of X beats a
    random run of Y on the same task (ties 1/2), averaged over tasks, with rliable's percentile
    bootstrap over runs (X and Y resampled independently; with several tasks, within each task).
    Lower-is-better scores are negated first.

    Scores may be ``inf`` (a censored "never reached", ranked after every finite value).
    Fewer than two runs on either side: ``(point, nan, nan)``.

    >>> probability_of_improvement([3, 4, 5], [0, 1, 2], reps=200)
    (1.0, 1.0, 1.0)
    >>> probability_of_improvement([3, 4, 5], [0, 1, 2], higher_is_better=False, reps=200)[0]
    0.0
    """
    _check_bootstrap(reps, confidence)
    a, b = _runs_by_task(x, "x"), _runs_by_task(y, "y")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"x and y must have the same tasks, got shapes {a.shape} and {b.shape}")
    if not higher_is_better:
        a, b = -a, -b
    point = float(metrics.probability_of_improvement(a, b))
    if min(a.shape[0], b.shape[0]) < 2:
        return point, math.nan, math.nan
    # The bootstrap resamples its first array first, so (x, y) and (y, x) would draw different
    # replicates. Resample the pair in one canonical order instead: then every replicate of
    # P(Y > X) is 1 - its P(X > Y), and the two intervals mirror exactly.
    swap = _order_key(b) < _order_key(a)
    first, second = (b, a) if swap else (a, b)
    with _seeded(seed):
        _, ci = rly.get_interval_estimates(
            {"xy": [first, second]}, _p_greater, reps=reps, confidence_interval_size=confidence
        )
    low, high = np.asarray(ci["xy"], dtype=float).reshape(-1)
    if swap:
        low, high = 1.0 - high, 1.0 - low
    return point, float(low), float(high)


def _order_key(a: np.ndarray) -> tuple[tuple[int, ...], bytes]:
    """A total order on score arrays (shape, then bytes) that does not depend on argument order."""
    return a.shape, np.ascontiguousarray(a).tobytes()


#: the most relabellings :func:`exact_p_better` enumerates: C(22, 11) = 705 432 (11 vs 11 seeds)
#: takes about a second; beyond, it refuses rather than run for minutes
MAX_RELABELLINGS = 1_000_000


def exact_p_better(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray, higher_is_better: bool = True
) -> float:
    """One-sided exact p-value that X is better than Y: a permutation test of the probability of
    improvement. The statistic is U = (pairs with x better than y) + ½ · (tied pairs), counted on
    the actual values; the p-value is the share of all C(n_x + n_y, n_x) relabellings of the pooled
    scores (which n_x of them are X's) whose U is at least the observed one.

    Why this test: its statistic is the one the claims' interval is about (U / (n_x n_y) is
    P(X better), ties ½), so test and interval read the same number; U with ties ½ is the
    Mann–Whitney statistic on mid-ranks, and enumerating the relabellings of the observed values
    makes the test exact with ties (tabled exact Mann–Whitney distributions assume none). It needs
    nothing but exchangeability of the seeds under "no difference", and is exact at 3–5 seeds,
    where the bootstrap is not. Its smallest p-value is 1 / C(n_x + n_y, n_x): 1/20 for 3 vs 3, 1/70
    for 4 vs 4, 1/252 for 5 vs 5. The other direction is ``exact_p_better(y, x)``.

    ``x`` and ``y`` are 1-D (one task); ``inf`` is allowed (a censored "never reached": it loses to
    every finite value and ties another ``inf``; negated when lower is better). NaN, empty or 2-D
    input, and more than :data:`MAX_RELABELLINGS` relabellings, are a ``ValueError``.

    >>> exact_p_better([3, 4, 5], [0, 1, 2]), exact_p_better([0, 1, 2], [3, 4, 5])  # 1/20, 20/20
    (0.05, 1.0)
    >>> exact_p_better([2, 3, 3], [1, 2, 3])  # ties: mid-ranks (hand count in the tests): 7/20
    0.35
    >>> exact_p_better([5, 6, 7], [1, 2, 3], higher_is_better=False)  # lower is better: X is worse
    1.0
    """
    a, b = _one_task(x, "x"), _one_task(y, "y")
    if not higher_is_better:
        a, b = -a, -b
    n_x, n = a.size, a.size + b.size
    count = math.comb(n, n_x)
    if count > MAX_RELABELLINGS:
        raise ValueError(
            f"exact test of {n_x} vs {b.size} seeds: C({n}, {n_x}) = {count:,} relabellings, more than "
            f"MAX_RELABELLINGS = {MAX_RELABELLINGS:,}; use fewer seeds or a sampled permutation test"
        )
    pooled = np.concatenate([a, b])
    # twice a value's score against every pooled value (2 better, 1 tied, itself included, 0 worse):
    # 2U of a relabelling A is the sum of its values' scores minus n_x^2 (the pairs within A), so
    # the sum over A orders the relabellings as U does, in exact integers
    score = (2 * (pooled[:, None] > pooled[None, :]) + (pooled[:, None] == pooled[None, :])).sum(axis=1)
    observed = int(score[:n_x].sum())
    picks = np.fromiter(chain.from_iterable(combinations(range(n), n_x)), dtype=np.intp, count=count * n_x)
    sums = score[picks.reshape(count, n_x)].sum(axis=1)
    return float(np.count_nonzero(sums >= observed) / count)


def _one_task(scores: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    """``scores`` as a non-empty 1-D float array without NaN (one task's runs)."""
    a = np.asarray(scores, dtype=float)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array of one task's runs, got shape {a.shape}")
    if np.isnan(a).any():
        raise ValueError(f"{name} holds NaN: drop the NaN runs first")
    return a


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values, in the input order: the i-th smallest of m is multiplied by
    m − i + 1, each is raised to the largest adjusted value before it (so the order of the p-values
    is kept) and capped at 1. Rejecting every hypothesis whose adjusted p is ≤ α keeps the chance
    of any false rejection in the family ≤ α (Holm 1979), under any dependence.

    >>> holm([0.01, 0.04, 0.03, 0.005])  # 4 x 0.005; 3 x 0.01; 2 x 0.03; max(0.06, 1 x 0.04)
    [0.03, 0.06, 0.06, 0.02]
    >>> holm([0.25, 0.5, 0.125]), holm([])  # 3 x 0.125 = 0.375; 2 x 0.25 = 0.5; 1 x 0.5
    ([0.5, 0.5, 0.375], [])
    >>> holm([0.6, 0.9])  # 2 x 0.6 = 1.2, capped
    [1.0, 1.0]
    """
    p = [float(v) for v in p_values]
    bad = [v for v in p if not 0.0 <= v <= 1.0]  # NaN fails both comparisons
    if bad:
        raise ValueError(f"p-values must lie in [0, 1], got {bad}")
    m, out, running = len(p), [0.0] * len(p), 0.0
    for rank, i in enumerate(sorted(range(m), key=p.__getitem__)):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out


def frames_to_threshold(
    curve: Sequence[Mapping[str, float]] | None,
    metric: str,
    threshold: float,
    higher_is_better: bool = True,
) -> float:
    """Frames of the first evaluation of ``curve`` whose ``metric`` reaches ``threshold`` (``>=``,
    or ``<=`` when lower is better); ``math.inf`` if none does (censored at the run's budget).

    >>> curve = [{"frames": 1000, "acc": 0.1}, {"frames": 2000, "acc": 0.4}, {"frames": 3000, "acc": 0.6}]
    >>> frames_to_threshold(curve, "acc", 0.35), frames_to_threshold(curve, "acc", 0.9)
    (2000.0, inf)
    """
    for point in curve or ():
        if metric not in point or "frames" not in point:
            raise ValueError(f"curve entry lacks {metric!r} or 'frames'; it has {sorted(point)}")
        value = float(point[metric])
        if math.isnan(value):
            continue
        if (value >= threshold) if higher_is_better else (value <= threshold):
            return float(point["frames"])
    return math.inf


def _check_bootstrap(reps: int, confidence: float) -> None:
    if int(reps) < 1:
        raise ValueError(f"reps must be a positive number of bootstrap replicates, got {reps}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
