"""Learning curves and adaptation: how fast a testing combination improved, and whether it settled.

The paper calls a combination adapted when its per-trial means and SDs "decrease and converge".
We test that as: a negative robust (Theil-Sen) trend of the per-trial means and a non-positive
one of the per-trial SDs over the test (decrease), and, for the last ten per-trial means, a
coefficient of variation and a trend-driven drift both under a threshold (converge: a steady
decline with little scatter has not converged). Practice curves follow the exponential or the
power law (single learners often fit the exponential better), so both are fitted and the lower
AIC wins.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

CV_THRESHOLD = 0.10
"""Largest coefficient of variation of the last ten per-trial means that counts as converged."""


@dataclass(frozen=True)
class CurveFit:
    """T(k) = asymptote + amplitude * g(k), k = 1, 2, ... the trial's rank in its combination.

    exp: g = exp(-rate (k - 1)); power: g = k**-rate; loglinear (fallback): T = a - amplitude ln k,
    asymptote and rate NaN. ``trials_to_half``: k at which half of the initial excess is gone.
    """

    model: str  # exp, power, loglinear or none
    asymptote_ms: float
    amplitude_ms: float
    rate: float
    trials_to_half: float
    rmse_ms: float
    n_points: int


def _exp(k, a, b, r):
    return a + b * np.exp(-r * (k - 1.0))


def _power(k, a, b, r):
    return a + b * np.power(k, -r)


def _aic(rss: float, n: int, p: int) -> float:
    return n * math.log(max(rss, 1e-12) / n) + 2 * p


def fit_learning_curve(k, y) -> CurveFit:
    """Fit exponential and power-law practice curves to per-trial means; fall back robustly."""
    k = np.asarray(k, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(k) & np.isfinite(y)
    k, y = k[ok], y[ok]
    n = len(y)
    if n < 2:
        return CurveFit("none", math.nan, math.nan, math.nan, math.nan, math.nan, n)
    fits = []
    if n >= 5:
        lo, span = float(np.min(y)), float(np.ptp(y)) or 1.0
        for name, f in (("exp", _exp), ("power", _power)):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    p, _ = optimize.curve_fit(
                        f, k, y, p0=(lo, y[0] - lo, 0.3), maxfev=5000,
                        bounds=([0.0, -10 * span, 0.0], [np.inf, 10 * span, 10.0]))
            except (RuntimeError, ValueError, optimize.OptimizeWarning):
                continue
            rss = float(np.sum((y - f(k, *p)) ** 2))
            if np.all(np.isfinite(p)):
                fits.append((_aic(rss, n, 3), name, p, rss))
    if fits:
        _, name, (a, b, r), rss = min(fits, key=lambda item: item[0])
        if r <= 0:
            half = math.inf
        else:
            half = 1.0 + math.log(2) / r if name == "exp" else 2.0 ** (1.0 / r)
        return CurveFit(name, float(a), float(b), float(r), half, math.sqrt(rss / n), n)
    slope, intercept = np.polyfit(np.log(k), y, 1)
    rss = float(np.sum((y - (intercept + slope * np.log(k))) ** 2))
    return CurveFit("loglinear", math.nan, float(-slope), math.nan, math.nan,
                    math.sqrt(rss / n), n)


@dataclass(frozen=True)
class Adaptation:
    """Whether per-trial means and SDs decreased (robust slopes) and converged (last-ten CV)."""

    n_trials: int
    mean_slope_ms: float  # ms per trial, Theil-Sen
    sd_slope_ms: float
    last10_cv: float
    last10_drift: float  # |Theil-Sen slope of the last ten| x 9 / their mean
    decreasing: bool
    converged: bool

    @property
    def adapted(self) -> bool:
        return self.decreasing and self.converged


def _theil_sen(k: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(y)
    if ok.sum() < 3:
        return math.nan
    return float(stats.theilslopes(y[ok], k[ok]).slope)


def detect_adaptation(means, sds, cv_threshold: float = CV_THRESHOLD) -> Adaptation:
    """Per-trial means and SDs in trial order -> Adaptation (needs 3 trials for any verdict)."""
    means = np.asarray(means, dtype=float)
    sds = np.asarray(sds, dtype=float)
    k = np.arange(1, len(means) + 1, dtype=float)
    mean_slope = _theil_sen(k, means)
    sd_slope = _theil_sen(k, sds)
    last = means[-10:]
    last = last[np.isfinite(last)]
    cv = float(np.std(last, ddof=1) / np.mean(last)) if len(last) >= 2 else math.nan
    tail_slope = _theil_sen(np.arange(1, len(last) + 1, dtype=float), last)
    drift = abs(tail_slope) * (len(last) - 1) / float(np.mean(last)) if len(last) else math.nan
    decreasing = bool(mean_slope < 0 and (math.isnan(sd_slope) or sd_slope <= 0))
    return Adaptation(len(means), mean_slope, sd_slope, cv, drift, decreasing,
                      bool(cv < cv_threshold and drift < cv_threshold))
