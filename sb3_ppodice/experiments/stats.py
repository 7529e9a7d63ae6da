"""
Across-seed statistics: pure functions over arrays, randomness from an explicit seeded :class:`numpy.random.Generator`
(``rng=None``: ``np.random.default_rng(0)``).
Interval estimates return ``(point, (low, high))``; the order of reporting is in docs/experiments.md.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats as sp_stats

__all__ = [
    "Comparison",
    "bootstrap_ci",
    "censored_median",
    "cohens_d",
    "compare",
    "cv",
    "difference_ci",
    "hedges_g",
    "holm",
    "iqm",
    "mann_whitney",
    "probability_of_improvement",
    "probability_of_improvement_ci",
    "seed_summary",
    "smallest_p_value",
    "stratified_bootstrap_ci",
    "welch_t",
]

Interval = tuple[float, tuple[float, float]]
Statistic = Callable[[NDArray[np.float64]], float]
#: A seeded generator; None means ``np.random.default_rng(0)``
Rng = np.random.Generator | None
_NO_INTERVAL: Interval = (float("nan"), (float("nan"), float("nan")))
#: Up to this many samples in all, Mann-Whitney p-values are exact (complete enumeration of the permutations).
EXACT_MAX_N = 20


def _array(x: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64).ravel()
    return a[np.isfinite(a)]


def _resample(a: NDArray[np.float64], n_resamples: int, rng: np.random.Generator) -> NDArray[np.float64]:
    return a[rng.integers(0, a.size, (n_resamples, a.size))]


def _percentile_interval(samples: NDArray[np.float64], confidence: float) -> tuple[float, float]:
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(samples, [alpha, 1.0 - alpha])
    return float(low), float(high)


def cv(x: ArrayLike, small: float = 1e-3, scale: float | None = None) -> tuple[float, bool]:
    """
    Coefficient of variation ``std(ddof=1) / |mean|``.

    :param x: Values across seeds
    :param small: Flag when ``|mean| < small * scale``
    :param scale: Scale of the returns (default: ``max |x|``; pass e.g. the env's reference - random)
    :return: ``(cv, flagged)``; flagged means the mean is near 0 and the CV is unreliable (CV is inf if mean = 0)
    """
    a = _array(x)
    if a.size < 2:
        return float("nan"), True
    mean = float(np.mean(a))
    std = float(np.std(a, ddof=1))
    scale = float(np.max(np.abs(a))) if scale is None else float(scale)
    flagged = abs(mean) < small * max(scale, 1e-12)
    return (std / abs(mean) if mean != 0 else float("inf")), flagged


def seed_summary(x: ArrayLike) -> dict[str, float]:
    """
    :param x: Values across seeds
    :return: n, mean, std (ddof=1), sem, cv, cv_flag (1.0 if flagged), median, min, max
    """
    a = _array(x)
    n = a.size
    std = float(np.std(a, ddof=1)) if n > 1 else float("nan")
    value, flagged = cv(a)
    return {
        "n": float(n),
        "mean": float(np.mean(a)) if n else float("nan"),
        "std": std,
        "sem": std / math.sqrt(n) if n > 1 else float("nan"),
        "cv": value,
        "cv_flag": float(flagged),
        "median": float(np.median(a)) if n else float("nan"),
        "min": float(np.min(a)) if n else float("nan"),
        "max": float(np.max(a)) if n else float("nan"),
    }


def iqm(x: ArrayLike) -> float:
    """
    Interquartile mean (``scipy.stats.trim_mean(x, 0.25)``, as rliable).

    :param x: Values
    :return: The IQM (NaN if empty)
    """
    a = _array(x)
    return float(sp_stats.trim_mean(a, 0.25)) if a.size else float("nan")


def bootstrap_ci(
    x: ArrayLike, statistic: Statistic = np.mean, n_resamples: int = 2000, confidence: float = 0.95, rng: Rng = None
) -> Interval:
    """
    Percentile bootstrap interval of ``statistic``.

    :param x: Values
    :param statistic: Function of a 1-d array
    :param n_resamples: Bootstrap resamples
    :param confidence: Interval coverage
    :param rng: Seeded generator
    :return: ``(statistic(x), (low, high))``
    """
    return stratified_bootstrap_ci([x], statistic, n_resamples, confidence, rng)


def stratified_bootstrap_ci(
    strata: Sequence[ArrayLike], statistic: Statistic = iqm, n_resamples: int = 2000, confidence: float = 0.95, rng: Rng = None
) -> Interval:
    """
    Stratified percentile bootstrap (rliable's): resample within each stratum, concatenate, apply ``statistic``.

    :param strata: One array per stratum (e.g. the seeds of each env)
    :param statistic: Function of a 1-d array (default: IQM); the mean and the IQM are vectorised
    :param n_resamples: Bootstrap resamples
    :param confidence: Interval coverage
    :param rng: Seeded generator
    :return: ``(statistic(all values), (low, high))``; NaNs if a stratum is empty; a NaN interval if no stratum
        has two values (one seed has no spread to resample: the interval would be the point, not a 95 % CI)
    """
    rng = np.random.default_rng(0) if rng is None else rng
    arrays = [_array(stratum) for stratum in strata]
    if not arrays or any(a.size == 0 for a in arrays):
        return _NO_INTERVAL
    if all(a.size < 2 for a in arrays):
        return float(statistic(np.concatenate(arrays))), (float("nan"), float("nan"))
    resamples = np.concatenate([_resample(a, n_resamples, rng) for a in arrays], axis=1)
    if statistic is np.mean:
        samples = resamples.mean(axis=1)
    elif statistic is iqm:
        samples = np.asarray(sp_stats.trim_mean(resamples, 0.25, axis=1), dtype=np.float64)
    else:
        samples = np.array([statistic(row) for row in resamples], dtype=np.float64)
    return float(statistic(np.concatenate(arrays))), _percentile_interval(samples, confidence)


def difference_ci(a: ArrayLike, b: ArrayLike, n_resamples: int = 2000, confidence: float = 0.95, rng: Rng = None) -> Interval:
    """
    ``mean(a) - mean(b)`` with a percentile bootstrap interval (groups resampled independently).

    :param a: First group
    :param b: Second group
    :param n_resamples: Bootstrap resamples
    :param confidence: Interval coverage
    :param rng: Seeded generator
    :return: ``(difference, (low, high))``
    """
    rng = np.random.default_rng(0) if rng is None else rng
    x, y = _array(a), _array(b)
    if x.size == 0 or y.size == 0:
        return _NO_INTERVAL
    samples = _resample(x, n_resamples, rng).mean(axis=1) - _resample(y, n_resamples, rng).mean(axis=1)
    return float(x.mean() - y.mean()), _percentile_interval(samples, confidence)


def cohens_d(a: ArrayLike, b: ArrayLike) -> float:
    """
    Cohen's d with the pooled standard deviation (ddof=1).

    :param a: First group
    :param b: Second group
    :return: d (NaN if fewer than 2 per group; +-inf if both groups are constant and differ)
    """
    x, y = _array(a), _array(b)
    if x.size < 2 or y.size < 2:
        return float("nan")
    pooled = ((x.size - 1) * np.var(x, ddof=1) + (y.size - 1) * np.var(y, ddof=1)) / (x.size + y.size - 2)
    diff = float(x.mean() - y.mean())
    if pooled == 0:
        return 0.0 if diff == 0 else math.copysign(float("inf"), diff)
    return diff / math.sqrt(pooled)


def hedges_g(a: ArrayLike, b: ArrayLike) -> float:
    """
    Hedges' g: Cohen's d times the exact small-sample correction ``J(n_a + n_b - 2)`` (Gamma functions).

    :param a: First group
    :param b: Second group
    :return: g
    """
    d = cohens_d(a, b)
    df = _array(a).size + _array(b).size - 2
    if not math.isfinite(d) or df < 2:
        return d
    correction = math.exp(math.lgamma(df / 2) - math.lgamma((df - 1) / 2)) / math.sqrt(df / 2)
    return d * correction


def _u(x: NDArray[np.float64], y: NDArray[np.float64]) -> float:
    """Mann-Whitney U of ``x``: pairs with x > y, plus half the ties."""
    return float((x[:, None] > y[None, :]).sum() + 0.5 * (x[:, None] == y[None, :]).sum())


def probability_of_improvement(a: ArrayLike, b: ArrayLike) -> float:
    """
    ``P(X > Y) + P(X = Y) / 2`` over all pairs, ``= U_a / (n_a n_b)``.

    :param a: First group
    :param b: Second group
    :return: The probability (NaN if a group is empty)
    """
    x, y = _array(a), _array(b)
    return _u(x, y) / (x.size * y.size) if x.size and y.size else float("nan")


def mann_whitney(a: ArrayLike, b: ArrayLike) -> tuple[float, float]:
    """
    Two-sided Mann-Whitney U test (``scipy.stats.mannwhitneyu``), exact with ties up to ``EXACT_MAX_N`` samples in
    all (scipy's ``"auto"`` uses the normal approximation under ties, which can go below the smallest possible p),
    ``"auto"`` above.

    :param a: First group
    :param b: Second group
    :return: ``(U of a, p)``; NaNs if a group is empty
    """
    x, y = _array(a), _array(b)
    if x.size == 0 or y.size == 0:
        return float("nan"), float("nan")
    # exact: every pooled sample equally likely to be the single one (scipy needs two); the single sample's U is
    # its average rank among the pooled samples minus 1
    if min(x.size, y.size) == 1:
        observed, center = _u(x, y), x.size * y.size / 2.0
        spread = np.abs(sp_stats.rankdata(np.concatenate([x, y])) - 1.0 - center)
        return observed, float(np.mean(spread >= abs(observed - center) - 1e-12))
    method: Any = sp_stats.PermutationMethod(n_resamples=np.inf) if x.size + y.size <= EXACT_MAX_N else "auto"
    result = sp_stats.mannwhitneyu(x, y, alternative="two-sided", method=method)
    return float(result.statistic), float(result.pvalue)


def welch_t(a: ArrayLike, b: ArrayLike) -> tuple[float, float]:
    """
    Welch's two-sided t test (``scipy.stats.ttest_ind(equal_var=False)``).

    :param a: First group
    :param b: Second group
    :return: ``(t, p)``; NaNs with fewer than 2 per group or zero variance in both
    """
    x, y = _array(a), _array(b)
    if x.size < 2 or y.size < 2 or (np.var(x) == 0 and np.var(y) == 0):
        return float("nan"), float("nan")
    with warnings.catch_warnings():  # near-identical returns (e.g. every seed at the cap): scipy warns, the result stands
        warnings.simplefilter("ignore", RuntimeWarning)
        result = sp_stats.ttest_ind(x, y, equal_var=False)
    return float(result.statistic), float(result.pvalue)


def holm(p_values: ArrayLike) -> NDArray[np.float64]:
    """
    Holm's step-down adjustment within one family; NaNs are left out of the family and stay NaN.

    :param p_values: The family's p-values
    :return: Adjusted p-values
    """
    p = np.asarray(p_values, dtype=np.float64)
    out = np.full(p.shape, np.nan)
    valid = np.flatnonzero(np.isfinite(p))
    order = valid[np.argsort(p[valid], kind="stable")]
    out[order] = np.minimum(1.0, np.maximum.accumulate(p[order] * (valid.size - np.arange(valid.size))))
    return out


class Comparison(NamedTuple):
    """Effect sizes first, then tests (p-values unadjusted; Holm is applied over the family by the caller)."""

    difference: float
    difference_low: float
    difference_high: float
    cohens_d: float
    hedges_g: float
    probability_of_improvement: float
    mann_whitney_u: float
    mann_whitney_p: float
    welch_t: float
    welch_p: float
    n_a: int
    n_b: int


def compare(a: ArrayLike, b: ArrayLike, n_resamples: int = 2000, rng: Rng = None) -> Comparison:
    """
    Everything reported for one comparison of ``a`` (e.g. an algorithm's best configuration) against ``b``.

    :param a: First group (across seeds)
    :param b: Second group
    :param n_resamples: Bootstrap resamples for the difference's interval
    :param rng: Seeded generator
    :return: :class:`Comparison`
    """
    diff, (low, high) = difference_ci(a, b, n_resamples=n_resamples, rng=rng)
    effects = (cohens_d(a, b), hedges_g(a, b), probability_of_improvement(a, b))
    return Comparison(diff, low, high, *effects, *mann_whitney(a, b), *welch_t(a, b), _array(a).size, _array(b).size)


def probability_of_improvement_ci(
    a: ArrayLike, b: ArrayLike, n_resamples: int = 2000, confidence: float = 0.95, rng: Rng = None
) -> Interval:
    """
    :func:`probability_of_improvement` with a percentile bootstrap interval (groups resampled independently).

    :param a: First group
    :param b: Second group
    :param n_resamples: Bootstrap resamples
    :param confidence: Interval coverage
    :param rng: Seeded generator
    :return: ``(P(a > b), (low, high))``
    """
    rng = np.random.default_rng(0) if rng is None else rng
    x, y = _array(a), _array(b)
    if x.size == 0 or y.size == 0:
        return _NO_INTERVAL
    xs = _resample(x, n_resamples, rng)[:, :, None]
    ys = _resample(y, n_resamples, rng)[:, None, :]
    samples = (xs > ys).mean(axis=(1, 2)) + 0.5 * (xs == ys).mean(axis=(1, 2))
    return probability_of_improvement(x, y), _percentile_interval(samples, confidence)


def censored_median(times: ArrayLike, observed: ArrayLike) -> tuple[float, bool]:
    """
    Median of time-to-event values, a censored one counting as later than any observed time.

    :param times: Event or censoring times
    :param observed: Whether each event happened
    :return: ``(median, defined)``; not defined (NaN) when half or more of the values are censored
    """
    t = np.asarray(times, dtype=np.float64)
    if t.size == 0:
        return float("nan"), False
    median = float(np.median(np.where(np.asarray(observed, dtype=bool), t, np.inf)))
    return (median, True) if math.isfinite(median) else (float("nan"), False)


def smallest_p_value(n1: int, n2: int) -> float:
    """
    Smallest two-sided p-value of an exact Mann-Whitney U test (complete separation): ``2 / C(n1 + n2, n1)``, at most 1.

    :param n1: Samples in the first group
    :param n2: Samples in the second group
    :return: The p-value
    """
    return min(1.0, 2.0 / math.comb(n1 + n2, n1))
