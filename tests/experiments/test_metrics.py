"""Per-run metrics and across-seed statistics against hand-computed values and against scipy."""

import math

import numpy as np
import pytest
from scipy import stats as sp_stats

from sb3_ppodice.experiments import metrics, stats
from sb3_ppodice.experiments.plots import mean_and_standard_error


def test_moving_average_is_trailing():
    np.testing.assert_allclose(metrics.moving_average([1, 2, 3, 4], 2), [1, 1.5, 2.5, 3.5])
    np.testing.assert_allclose(metrics.moving_average([1, 2, 3], 10), [1, 1.5, 2])


def test_t80_hand_computed():
    x = [10, 20, 30, 40, 50, 60]
    y = [0, 0, 10, 20, 20, 20]
    assert metrics.t80(x, y, window=1) == 40  # target 0 + 0.8 * 20 = 16, first point >= 16
    assert metrics.t80(x, y, window=2) == 50  # smoothed [0, 0, 5, 15, 20, 20]
    # negative returns: measured above the initial return
    assert metrics.t80([1, 2, 3, 4, 5], [-100, -100, -60, -20, -20], window=1) == 4  # target -36
    assert math.isnan(metrics.t80([1, 2, 3], [5, 4, 3], window=1))  # no improvement: undefined


def test_time_to_threshold_is_censored_when_never_reached():
    assert metrics.time_to_threshold([1, 2, 3], [1, 6, 2], threshold=5, window=1) == metrics.Censored(2.0, True)
    assert metrics.time_to_threshold([1, 2, 3], [1, 2, 3], threshold=5, window=1, horizon=100) == metrics.Censored(
        100.0, False
    )


def test_smoothness_and_auc_hand_computed():
    std, detrended = metrics.smoothness([0, 1, 2, 3, 4], [9, 9, 1, 2, 3])  # second half: [1, 2, 3]
    assert std == pytest.approx(1.0) and detrended == pytest.approx(0.0, abs=1e-12)
    assert metrics.area_under_curve([0, 10], [0, 10], normalize=False) == pytest.approx(50.0)
    assert metrics.area_under_curve([0, 10, 20], [0, 10, 10]) == pytest.approx(150.0 / 20)


def test_final_rewards_and_normalized_score():
    assert metrics.final_train_reward(np.arange(20.0)) == pytest.approx(np.mean(np.arange(10.0, 20.0)))
    assert metrics.final_eval_return([1.0, 3.0]) == 3.0
    random_score, reference = metrics.REFERENCE_SCORES["CartPole-v1"]
    assert metrics.normalized_score(reference, "CartPole-v1") == pytest.approx(1.0)
    assert metrics.normalized_score(random_score, "CartPole-v1") == pytest.approx(0.0)
    assert math.isnan(metrics.normalized_score(1.0, "NoSuchEnv-v0"))


def test_cv_and_its_flag():
    value, flagged = stats.cv([1.0, 2.0, 3.0])
    assert value == pytest.approx(0.5) and not flagged
    _, flagged = stats.cv([-1.0, 1.0, 1e-6])
    assert flagged
    summary = stats.seed_summary([1.0, 2.0, 3.0])
    assert summary["std"] == pytest.approx(1.0) and summary["sem"] == pytest.approx(1 / math.sqrt(3))


def test_iqm_hand_and_scipy():
    assert stats.iqm(np.arange(1.0, 9.0)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    x = np.random.default_rng(0).normal(size=40)
    assert stats.iqm(x) == pytest.approx(sp_stats.trim_mean(x, 0.25))


def test_bootstrap_is_seeded_and_agrees_with_scipy():
    x = np.random.default_rng(1).normal(10.0, 2.0, size=30)
    ours = stats.bootstrap_ci(x, np.mean, n_resamples=4000, rng=np.random.default_rng(7))
    assert ours == stats.bootstrap_ci(x, np.mean, n_resamples=4000, rng=np.random.default_rng(7))
    assert ours != stats.bootstrap_ci(x, np.mean, n_resamples=4000, rng=np.random.default_rng(8))
    reference = sp_stats.bootstrap((x,), np.mean, n_resamples=4000, method="percentile", rng=np.random.default_rng(7))
    assert ours[0] == pytest.approx(x.mean())
    assert ours[1][0] == pytest.approx(reference.confidence_interval.low, abs=0.1)
    assert ours[1][1] == pytest.approx(reference.confidence_interval.high, abs=0.1)


def test_stratified_bootstrap_resamples_within_strata():
    # constant strata: every resample is the same, so the interval collapses onto the point
    point, (low, high) = stats.stratified_bootstrap_ci([[1.0, 1.0], [3.0, 3.0, 3.0]], np.mean, n_resamples=200)
    assert point == low == high == pytest.approx(2.2)
    # a plain bootstrap of the pooled values would vary
    _, (low, high) = stats.bootstrap_ci([1.0, 1.0, 3.0, 3.0, 3.0], np.mean, n_resamples=200)
    assert low < high


def test_one_seed_has_no_interval():
    # resampling a single value always gives it back: a zero-width "95 % CI" would claim a certainty one seed lacks
    point, (low, high) = stats.bootstrap_ci([267.5], np.mean)
    assert point == 267.5 and math.isnan(low) and math.isnan(high)
    point, (low, high) = stats.stratified_bootstrap_ci([[1.0], [3.0]])  # one seed per env
    assert point == 2.0 and math.isnan(low) and math.isnan(high)
    _, (low, high) = stats.stratified_bootstrap_ci([[1.0], [3.0, 5.0]], np.mean, n_resamples=200)  # one stratum varies
    assert low < high


def test_effect_sizes_hand_computed():
    a, b = [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]
    assert stats.cohens_d(a, b) == pytest.approx(-3.0)
    correction = math.gamma(2) / (math.sqrt(2) * math.gamma(1.5))  # df = 4
    assert stats.hedges_g(a, b) == pytest.approx(-3.0 * correction)
    assert stats.hedges_g(a, b) == pytest.approx(-3.0 * (1 - 3 / (4 * 6 - 9)), rel=0.01)  # the usual approximation
    difference, (low, high) = stats.difference_ci(a, b, n_resamples=500)
    assert difference == pytest.approx(-3.0) and low <= -3.0 <= high


def test_probability_of_improvement_and_mann_whitney_vs_scipy():
    a, b = [1.0, 2.0, 3.0], [2.0, 2.0, 0.0]
    assert stats.probability_of_improvement(a, b) == pytest.approx(6 / 9)  # 5 wins, 2 ties
    u, p = stats.mann_whitney(a, b)
    exact = sp_stats.PermutationMethod(n_resamples=np.inf)
    reference = sp_stats.mannwhitneyu(a, b, alternative="two-sided", method=exact)
    assert u == pytest.approx(reference.statistic) == pytest.approx(6.0) and p == pytest.approx(reference.pvalue)
    big_a, big_b = np.arange(15.0), np.arange(15.0) + 3.5  # 30 samples: scipy's own method
    assert stats.mann_whitney(big_a, big_b)[1] == pytest.approx(sp_stats.mannwhitneyu(big_a, big_b).pvalue)
    assert stats.probability_of_improvement(a, b) == pytest.approx(u / 9)
    u, p = stats.mann_whitney([10.0, 11.0, 12.0], [1.0, 2.0, 3.0])
    assert u == 9.0 and p == pytest.approx(0.1)  # complete separation, exact: 2 / C(6, 3)
    # ties (every seed at the env's cap): still exact, never below the floor (scipy's "auto" gives 0.064 here)
    u, p = stats.mann_whitney([500.0, 500.0, 500.0], [20.0, 400.0, 391.0])
    assert u == 9.0 and p == pytest.approx(0.1)
    assert sp_stats.mannwhitneyu([500.0, 500.0, 500.0], [20.0, 400.0, 391.0], alternative="two-sided").pvalue < 0.1


def test_welch_t_hand_and_scipy():
    t, p = stats.welch_t([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    assert t == pytest.approx(-3.0 / math.sqrt(2 / 3))
    assert p == pytest.approx(sp_stats.ttest_ind([1, 2, 3], [4, 5, 6], equal_var=False).pvalue)


def test_holm_hand_computed():
    np.testing.assert_allclose(stats.holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    np.testing.assert_allclose(stats.holm([0.5, 0.9]), [1.0, 1.0])
    adjusted = stats.holm([0.02, np.nan, 0.01])
    assert math.isnan(adjusted[1]) and adjusted[0] == pytest.approx(0.02) and adjusted[2] == pytest.approx(0.02)


def test_censored_median():
    assert stats.censored_median([10, 20, 30], [True, True, False]) == (20.0, True)
    median, defined = stats.censored_median([10, 20], [True, False])
    assert math.isnan(median) and not defined


def test_mean_and_standard_error_on_a_common_grid():
    curves = [([0.0, 10.0], [0.0, 10.0]), ([0.0, 10.0], [2.0, 12.0]), ([0.0, 5.0], [100.0, 100.0])]
    mean, sem, count = mean_and_standard_error(curves[:2], [0.0, 5.0, 10.0])
    np.testing.assert_allclose(mean, [1.0, 6.0, 11.0])
    np.testing.assert_allclose(sem, [1.0, 1.0, 1.0])  # std(ddof=1) of (x, x + 2) = sqrt(2), / sqrt(2)
    _, _, count = mean_and_standard_error(curves, [0.0, 5.0, 10.0])
    np.testing.assert_array_equal(count, [3, 3, 2])  # the short curve is not extrapolated


def test_mann_whitney_with_a_single_sample_per_group():
    """One seed per configuration (e.g. a step-size study): defined, exact, and p = 1 for 1 vs 1."""
    from sb3_ppodice.experiments.stats import mann_whitney

    assert mann_whitney([1.0], [2.0]) == (0.0, 1.0)
    u, p = mann_whitney([10.0], [1.0, 2.0, 3.0])
    assert u == 3.0 and p == pytest.approx(0.5)  # as extreme as observed (largest or smallest of 4) in 2 of 4 arrangements


def _loop_reference(strata, statistic, n_resamples, seed):
    """The former implementation: one resample at a time in Python."""
    rng = np.random.default_rng(seed)
    arrays = [np.asarray(s, dtype=float) for s in strata]
    samples = [statistic(np.concatenate([a[rng.integers(0, a.size, a.size)] for a in arrays])) for _ in range(n_resamples)]
    return np.quantile(samples, [0.025, 0.975])


def test_vectorised_bootstrap_matches_the_former_loops_within_bootstrap_noise():
    rng = np.random.default_rng(3)
    strata = [rng.normal(1000, 300, 5), rng.normal(2500, 800, 5)]
    for statistic in (np.mean, stats.iqm):
        _, (low, high) = stats.stratified_bootstrap_ci(strata, statistic, n_resamples=20000, rng=np.random.default_rng(1))
        ref_low, ref_high = _loop_reference(strata, statistic, 20000, 2)
        width = ref_high - ref_low
        assert abs(low - ref_low) < 0.03 * width and abs(high - ref_high) < 0.03 * width, (
            statistic,
            low,
            ref_low,
            high,
            ref_high,
        )
    # a statistic without a vectorised form goes row by row, with the same draws
    median = stats.bootstrap_ci(strata[0], np.median, n_resamples=500, rng=np.random.default_rng(4))
    assert strata[0].min() <= median[1][0] <= median[1][1] <= strata[0].max()
    a, b = rng.normal(1.0, 1.0, 6), rng.normal(0.0, 1.0, 5)
    _, (low, high) = stats.difference_ci(a, b, n_resamples=20000, rng=np.random.default_rng(5))
    ref = np.random.default_rng(6)
    loop = [ref.choice(a, a.size).mean() - ref.choice(b, b.size).mean() for _ in range(20000)]
    ref_low, ref_high = np.quantile(loop, [0.025, 0.975])
    assert abs(low - ref_low) < 0.03 * (ref_high - ref_low) and abs(high - ref_high) < 0.03 * (ref_high - ref_low)
    point, (low, high) = stats.probability_of_improvement_ci(a, b, n_resamples=20000, rng=np.random.default_rng(7))
    ref = np.random.default_rng(8)
    loop = [stats.probability_of_improvement(ref.choice(a, a.size), ref.choice(b, b.size)) for _ in range(20000)]
    ref_low, ref_high = np.quantile(loop, [0.025, 0.975])
    assert point == stats.probability_of_improvement(a, b)
    assert abs(low - ref_low) <= 0.04 and abs(high - ref_high) <= 0.04
