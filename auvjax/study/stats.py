"""Statistics of a study: bootstrap confidence intervals and log-log scaling fits.

All functions are host-side NumPy, deterministic for a given ``seed``. Samples are 1-D
arrays over disturbance seeds (or ``(P, S)`` arrays: P sweep points by S seeds). A run that
diverged carries NaN metrics; for error metrics a diverged run is *worse than any finite
value*, so :func:`as_errors` maps NaN to ``+inf`` before quantiles are taken (a median is
then finite as long as fewer than half of the runs diverged).

Bootstrap intervals are BCa, bias-corrected and accelerated (Efron & Tibshirani 1993, ch. 14),
by :func:`scipy.stats.bootstrap`: resample the seeds with replacement ``n_boot`` times,
recompute the statistic, and take the quantiles of the replicates that the bias correction
(the share of replicates below the estimate) and the acceleration (the jackknife skewness of
the statistic) move away from ``(1 - level)/2`` and ``(1 + level)/2``. The resamples come from
``numpy.random.default_rng(seed)``, so an interval is the same on every call. Where BCa is
undefined, the percentile interval of the same replicates is given (Efron & Tibshirani ch. 13):
when the statistic does not vary over the jackknife (every seed gives the same value), when a
replicate is NaN (a slope with a diverged point), or when the jackknife reaches diverged
(``+inf``) values. An interval end beyond every finite replicate is ``+inf``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

#: Default bootstrap replicates and confidence level.
N_BOOT = 2000
LEVEL = 0.95


class Estimate(NamedTuple):
    """A point estimate with a confidence interval ``[lo, hi]`` at ``level``."""

    value: float
    lo: float
    hi: float
    level: float = LEVEL

    def __str__(self) -> str:
        return f"{self.value:.4g} [{self.lo:.4g}, {self.hi:.4g}]"


def as_errors(samples: np.ndarray) -> np.ndarray:
    """Float copy with NaN (a diverged run) replaced by ``+inf``."""
    x = np.array(samples, dtype=float)
    x[np.isnan(x)] = np.inf
    return x


_BIG = 1e300


def quantile(x: np.ndarray, q: float, axis: int = -1) -> np.ndarray:
    """``np.quantile`` (linear) that treats ``+inf`` as larger than every finite value."""
    x = np.asarray(x, float)
    out = np.quantile(np.where(np.isposinf(x), _BIG, x), q, axis=axis, method="linear")
    return np.where(out >= _BIG / 2, np.inf, out)


def _rng(seed: int | np.random.Generator) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def _interval(replicates: np.ndarray, level: float) -> tuple[float, float]:
    """Percentile interval of the finite (non-NaN) replicates."""
    reps = replicates[~np.isnan(replicates)]
    if not reps.size:
        return float("nan"), float("nan")
    lo, hi = (quantile(reps, p, axis=0) for p in ((1 - level) / 2, (1 + level) / 2))
    return float(lo), float(hi)


def _bounded(statistic: Callable[..., np.ndarray]) -> Callable[..., np.ndarray]:
    """``statistic`` with ``+inf`` as the finite stand-in ``_BIG`` (the interval arithmetic needs it)."""

    def bounded(*data: np.ndarray, axis: int = -1) -> np.ndarray:
        out = np.asarray(statistic(*data), float)
        return np.where(np.isposinf(out), _BIG, out)

    return bounded


def _ci(
    data: Sequence[np.ndarray],
    statistic: Callable[..., np.ndarray],
    *,
    n_boot: int,
    level: float,
    seed: int | np.random.Generator,
) -> tuple[float, float]:
    """BCa interval of ``statistic(*data)`` over resamples of the seeds (module docstring).

    ``data``: arrays over the same seeds (last axis), resampled together; ``statistic`` reduces
    the last axis of each.
    """
    from scipy import stats as _scipy_stats  # on first use: every command's parser loads this module

    with warnings.catch_warnings():  # BCa undefined: NaN, handled below; overflow in the jackknife
        warnings.simplefilter("ignore", _scipy_stats.DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        res = _scipy_stats.bootstrap(
            tuple(data),
            _bounded(statistic),
            n_resamples=n_boot,
            confidence_level=level,
            method="BCa",
            vectorized=True,
            paired=True,
            axis=-1,
            rng=_rng(seed),
        )
    reps = np.asarray(res.bootstrap_distribution, float)
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if math.isnan(lo) or math.isnan(hi) or np.isnan(reps).any():
        lo, hi = _interval(reps, level)
    finite = reps[reps < _BIG / 2]
    top = float(finite.max()) if finite.size else -np.inf
    lo, hi = (np.inf if v > top else v for v in (lo, hi))
    return lo, hi


def bootstrap(
    samples: np.ndarray,
    statistic: Callable[[np.ndarray], np.ndarray],
    *,
    n_boot: int = N_BOOT,
    level: float = LEVEL,
    seed: int | np.random.Generator = 0,
) -> Estimate:
    """BCa bootstrap CI of ``statistic`` of 1-D ``samples`` (module docstring).

    ``statistic(x)`` must reduce the last axis: it is called on ``samples`` ``(S,)``, on
    stacks of resamples ``(n_boot, S)`` and on the jackknife stack ``(S, S - 1)``.
    """
    x = np.asarray(samples, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"bootstrap takes 1-D samples, got shape {x.shape}")
    n = x.shape[0]
    if n < 2:
        raise ValueError(f"bootstrap needs at least 2 samples, got {n}")
    lo, hi = _ci((x,), statistic, n_boot=n_boot, level=level, seed=seed)
    return Estimate(float(statistic(x)), lo, hi, level)


def quantile_ci(
    samples: np.ndarray, q: float, *, n_boot: int = N_BOOT, level: float = LEVEL, seed: int | np.random.Generator = 0
) -> Estimate:
    """The ``q``-quantile of the samples (NaN counted as ``+inf``) with its bootstrap CI."""
    x = as_errors(np.ravel(samples))
    return bootstrap(x, lambda v: quantile(v, q), n_boot=n_boot, level=level, seed=seed)


def median_ci(samples: np.ndarray, **kw) -> Estimate:
    """Median with its BCa bootstrap CI (see :func:`quantile_ci`)."""
    return quantile_ci(samples, 0.5, **kw)


def q95_ci(samples: np.ndarray, **kw) -> Estimate:
    """95 % quantile with its BCa bootstrap CI (see :func:`quantile_ci`)."""
    return quantile_ci(samples, 0.95, **kw)


class SlopeFit(NamedTuple):
    """``log y = intercept + slope log x``, fitted to per-point statistics.

    Attributes:
      slope: least-squares slope of the point statistics.
      ci_boot: slope CI from resampling the seeds (the disturbance noise), jointly over
        points (the points share their seeds, common random numbers).
      ci_ols: slope CI from the least-squares residuals (t distribution, ``P - 2`` dof);
        it also covers curvature the power law misses. NaN with fewer than 3 points.
      intercept: ``log y`` at ``x = 1``.
      r2: coefficient of determination of the log-log fit.
      n_points: points used (finite statistic, positive x and y).
    """

    slope: float
    ci_boot: tuple[float, float]
    ci_ols: tuple[float, float]
    intercept: float
    r2: float
    n_points: int
    level: float = LEVEL

    def __str__(self) -> str:
        b, o = self.ci_boot, self.ci_ols
        return f"{self.slope:.3f} (bootstrap [{b[0]:.3f}, {b[1]:.3f}], OLS [{o[0]:.3f}, {o[1]:.3f}], R² {self.r2:.3f})"


def _ols(lx: np.ndarray, ly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slopes and intercepts of least squares along the last axis (``lx`` shared)."""
    xc = lx - lx.mean()
    sxx = np.sum(xc * xc)
    slope = np.sum(xc * (ly - ly.mean(-1, keepdims=True)), -1) / sxx
    return slope, ly.mean(-1) - slope * lx.mean()


def loglog_fit(
    x: np.ndarray, y: np.ndarray, *, level: float = LEVEL
) -> tuple[float, float, tuple[float, float], float]:
    """Least-squares ``log y = a + b log x``: ``(b, a, OLS CI of b, R²)``."""
    from scipy import stats as _scipy_stats  # on first use: every command's parser loads this module

    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    n = lx.size
    if n < 2:
        raise ValueError(f"a slope needs at least 2 points, got {n}")
    b, a = _ols(lx, ly)
    resid = ly - (a + b * lx)
    ss_tot = np.sum((ly - ly.mean()) ** 2)
    r2 = float(1 - np.sum(resid**2) / ss_tot) if ss_tot > 0 else 1.0
    if n < 3:
        return float(b), float(a), (float("nan"), float("nan")), r2
    se = np.sqrt(np.sum(resid**2) / (n - 2) / np.sum((lx - lx.mean()) ** 2))
    t = _scipy_stats.t.ppf((1 + level) / 2, n - 2)
    return float(b), float(a), (float(b - t * se), float(b + t * se)), r2


def scaling_fit(
    x: np.ndarray,
    samples: np.ndarray,
    q: float = 0.5,
    *,
    n_boot: int = N_BOOT,
    level: float = LEVEL,
    seed: int | np.random.Generator = 0,
) -> SlopeFit:
    """Log-log slope of the ``q``-quantile over seeds against ``x``, with two CIs.

    Args:
      x: ``(P,)`` swept values (> 0).
      samples: ``(P, S)`` metric per point and seed (NaN = diverged, counted as ``+inf``).
      q: the quantile fitted (0.5: the median bound).
    """
    x = np.asarray(x, float)
    s = as_errors(samples)
    stat = quantile(s, q)
    keep = np.isfinite(stat) & (stat > 0) & (x > 0)
    x, s, stat = x[keep], s[keep], stat[keep]
    slope, intercept, ci_ols, r2 = loglog_fit(x, stat, level=level)
    lx = np.log(x)

    def slope_of(*rows: np.ndarray) -> np.ndarray:
        """Slope of the points' quantiles; NaN where one is not finite and > 0 (a diverged point)."""
        y = np.stack([quantile(r, q) for r in rows], -1)
        return _ols(lx, np.log(np.where(np.isfinite(y) & (y > 0), y, np.nan)))[0]

    ci_boot = _ci(tuple(s), slope_of, n_boot=n_boot, level=level, seed=seed)
    return SlopeFit(slope, ci_boot, ci_ols, intercept, r2, int(x.size), level)


class PairedComparison(NamedTuple):
    """``b`` against ``a`` on the same seeds (``a`` the reference, e.g. PNDSC).

    Attributes:
      mean_diff: mean of ``b - a`` with its bootstrap CI.
      median_diff: median of ``b - a`` with its bootstrap CI.
      ratio: geometric-mean ratio ``b / a`` (``exp`` of the mean log ratio) with its CI;
        the natural effect size for metrics spanning orders of magnitude.
      effect_size: ``d_z = mean(b - a) / sd(b - a)`` (standardised paired difference).
      frac_b_greater: fraction of seeds with ``b > a``.
      sign_p: two-sided exact sign-test p-value for ``P(b > a) = 1/2``.
      n: seeds used (both finite).
    """

    mean_diff: Estimate
    median_diff: Estimate
    ratio: Estimate
    effect_size: float
    frac_b_greater: float
    sign_p: float
    n: int


def paired_comparison(
    a: np.ndarray, b: np.ndarray, *, n_boot: int = N_BOOT, level: float = LEVEL, seed: int | np.random.Generator = 0
) -> PairedComparison:
    """Paired differences of one metric under two laws over the same seeds.

    Seeds where either run diverged are dropped (their count is ``len(a) - n``); the
    ratio uses only seeds where both values are positive.
    """
    from scipy import stats as _scipy_stats  # on first use: every command's parser loads this module

    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired samples differ in length: {a.shape} vs {b.shape}")
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    d = b - a
    rng = _rng(seed)
    mean_diff = bootstrap(d, lambda v: np.mean(v, axis=-1), n_boot=n_boot, level=level, seed=rng)
    median_diff = bootstrap(d, lambda v: np.median(v, axis=-1), n_boot=n_boot, level=level, seed=rng)
    pos = (a > 0) & (b > 0)
    if pos.sum() >= 2:
        lr = bootstrap(np.log(b[pos] / a[pos]), lambda v: np.mean(v, axis=-1), n_boot=n_boot, level=level, seed=rng)
        ratio = Estimate(float(np.exp(lr.value)), float(np.exp(lr.lo)), float(np.exp(lr.hi)), level)
    else:
        ratio = Estimate(float("nan"), float("nan"), float("nan"), level)
    sd = np.std(d, ddof=1)
    effect = float(np.mean(d) / sd) if sd > 0 else (0.0 if np.all(d == 0) else float(np.sign(np.mean(d)) * np.inf))
    n_gt, n_ne = int(np.sum(d > 0)), int(np.sum(d != 0))
    sign_p = float(_scipy_stats.binomtest(n_gt, n_ne, 0.5).pvalue) if n_ne else 1.0
    return PairedComparison(mean_diff, median_diff, ratio, effect, float(np.mean(d > 0)), sign_p, int(a.size))
