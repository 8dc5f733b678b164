"""Bootstrap CIs, log-log slope fits and paired comparisons on synthetic data with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from auvjax.study import stats


def test_median_ci_covers_known_median_at_nominal_rate() -> None:
    rng = np.random.default_rng(1)
    true_median = np.exp(0.3)  # lognormal(0.3, 0.5): median exp(0.3)
    hits = 0
    n_exp = 200
    for j in range(n_exp):
        x = rng.lognormal(0.3, 0.5, size=100)
        est = stats.median_ci(x, n_boot=500, seed=j)
        assert est.lo <= est.value <= est.hi
        hits += est.lo <= true_median <= est.hi
    # 95 % nominal; binomial sd at n=200 is 1.5 %; percentile bootstrap of a median runs slightly wide or narrow.
    assert 0.88 <= hits / n_exp <= 0.995


def test_q95_ci_known_quantile() -> None:
    rng = np.random.default_rng(2)
    x = rng.exponential(1.0, size=2000)
    est = stats.q95_ci(x, n_boot=1000)
    true = -np.log(0.05)
    assert est.lo <= true <= est.hi
    assert est.hi - est.lo < 0.5
    assert est.value == pytest.approx(np.quantile(x, 0.95))


def test_nan_counts_as_worse_than_any_value() -> None:
    x = np.array([1.0, 2.0, 3.0, np.nan, np.nan])
    assert stats.median_ci(x, n_boot=100).value == 3.0
    assert stats.q95_ci(x, n_boot=100).value == np.inf


def test_bootstrap_is_deterministic_for_a_seed() -> None:
    x = np.random.default_rng(3).normal(size=50)
    assert stats.median_ci(x, seed=7) == stats.median_ci(x, seed=7)
    # Bootstrap medians of 50 values are tied, so two seeds may pick the same order statistics;
    # over ten seeds they do not all agree, and for the mean (no ties) two seeds differ.
    assert len({stats.median_ci(x, seed=s) for s in range(10)}) > 1
    mean = lambda v: np.mean(v, axis=-1)
    assert stats.bootstrap(x, mean, seed=7) != stats.bootstrap(x, mean, seed=8)


def test_bca_covers_a_skewed_quantile_at_nominal_rate() -> None:
    # The 95 % quantile of Exp(1) from 100 samples: a skewed statistic, where the percentile
    # interval covers about 89 % of the time and BCa (its bias and skewness corrections) about 94 %.
    rng = np.random.default_rng(12)
    true = -np.log(0.05)
    n_exp = 300
    hits = 0
    for j in range(n_exp):
        est = stats.q95_ci(rng.exponential(1.0, size=100), n_boot=1000, seed=j)
        hits += est.lo <= true <= est.hi
    assert 0.91 <= hits / n_exp <= 0.98  # binomial sd at n = 300: 1.3 %


def test_bca_matches_the_t_interval_for_normal_means() -> None:
    x = np.random.default_rng(13).normal(2.0, 1.0, size=400)
    est = stats.bootstrap(x, lambda v: np.mean(v, axis=-1), n_boot=4000)
    half = 1.966 * np.std(x, ddof=1) / np.sqrt(x.size)  # t(399) 97.5 % point
    assert est.value == pytest.approx(np.mean(x))
    assert est.lo == pytest.approx(np.mean(x) - half, abs=0.1 * half)
    assert est.hi == pytest.approx(np.mean(x) + half, abs=0.1 * half)


def test_degenerate_and_diverged_samples_fall_back_to_the_percentile_interval() -> None:
    # Every seed alike: BCa is undefined (no jackknife spread); the interval is the point.
    assert stats.median_ci(np.full(20, 3.0), n_boot=200) == stats.Estimate(3.0, 3.0, 3.0)
    # Many diverged runs: the median is finite, the upper end of its interval is not.
    x = np.r_[np.linspace(1.0, 2.0, 11), np.full(9, np.nan)]
    est = stats.median_ci(x, n_boot=500)
    assert np.isfinite(est.value) and np.isfinite(est.lo) and est.hi == np.inf


def test_loglog_fit_exact_power_law() -> None:
    x = np.array([1.0, 2.0, 4.0, 8.0])
    slope, intercept, ci, r2 = stats.loglog_fit(x, 3.0 * x**-1.5)
    assert slope == pytest.approx(-1.5, abs=1e-12)
    assert intercept == pytest.approx(np.log(3.0), abs=1e-12)
    assert ci[0] == pytest.approx(-1.5, abs=1e-9) and ci[1] == pytest.approx(-1.5, abs=1e-9)
    assert r2 == pytest.approx(1.0)


def test_scaling_fit_recovers_slope_with_noise() -> None:
    rng = np.random.default_rng(4)
    x = np.array([2.0, 3.0, 5.0, 8.0, 13.0])
    hits = 0
    n_exp = 60
    for j in range(n_exp):
        samples = 0.5 * x[:, None] ** -1.0 * rng.lognormal(0.0, 0.3, size=(5, 100))  # median 0.5/x
        fit = stats.scaling_fit(x, samples, n_boot=300, seed=j)
        assert fit.ci_boot[0] < fit.slope < fit.ci_boot[1]
        assert fit.n_points == 5
        hits += fit.ci_boot[0] <= -1.0 <= fit.ci_boot[1]
    assert hits / n_exp >= 0.85
    # A flat law gives a slope near 0 whose CI excludes -1.
    flat = stats.scaling_fit(x, rng.lognormal(0.0, 0.3, size=(5, 100)), n_boot=300)
    assert flat.ci_boot[0] < 0 < flat.ci_boot[1] or abs(flat.slope) < 0.1
    assert flat.ci_boot[0] > -1.0


def test_scaling_fit_drops_points_with_diverged_median() -> None:
    x = np.array([1.0, 2.0, 4.0])
    s = np.vstack([np.full(10, 1.0), np.full(10, 0.5), np.full(10, np.nan)])
    s[:2] *= np.random.default_rng(5).lognormal(0, 0.01, size=(2, 10))
    fit = stats.scaling_fit(x, s, n_boot=100)
    assert fit.n_points == 2
    assert fit.slope == pytest.approx(-1.0, abs=0.05)


def test_paired_comparison_known_ratio_and_difference() -> None:
    rng = np.random.default_rng(6)
    a = rng.lognormal(0.0, 1.0, size=100)
    b = 10.0 * a  # every seed exactly 10x worse
    c = stats.paired_comparison(a, b, n_boot=500)
    assert (
        c.ratio.value == pytest.approx(10.0) and c.ratio.lo == pytest.approx(10.0) and c.ratio.hi == pytest.approx(10.0)
    )
    assert c.frac_b_greater == 1.0
    assert c.sign_p < 1e-20
    assert c.mean_diff.value == pytest.approx(np.mean(9 * a))
    assert c.mean_diff.lo < c.mean_diff.value < c.mean_diff.hi
    # Pure noise: the CI of the mean difference covers 0 and the sign test does not reject.
    d = stats.paired_comparison(a, a + rng.normal(0, 0.1, size=100), n_boot=500)
    assert d.mean_diff.lo < 0 < d.mean_diff.hi
    assert d.sign_p > 0.01
    assert abs(d.effect_size) < 0.5


def test_paired_comparison_drops_diverged_pairs() -> None:
    a = np.array([1.0, 2.0, 3.0, np.nan])
    b = np.array([2.0, 4.0, np.nan, 1.0])
    c = stats.paired_comparison(a, b, n_boot=50)
    assert c.n == 2
    assert c.ratio.value == pytest.approx(2.0)
