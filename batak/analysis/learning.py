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
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import optimize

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


RATE_MAX = 10.0
AMPLITUDE_SPAN = 10.0  # |amplitude| at most this many times the range of the means
RATE_GRID = np.concatenate(([0.0], np.geomspace(1e-3, RATE_MAX, 240)))
"""Rates tried before the bracketed refinement: dense enough that no second valley hides
between two neighbours for the ~10-60 points of a practice curve."""


def _basis(name: str, k: np.ndarray, r: np.ndarray) -> np.ndarray:
    """g(k) for each rate in ``r`` (rows) and trial rank in ``k`` (columns)."""
    r = np.asarray(r, dtype=float)[..., None]
    return np.exp(-r * (k - 1.0)) if name == "exp" else np.power(k, -r)


def _linear_part(g: np.ndarray, y: np.ndarray, b_max: float):
    """Best asymptote a >= 0 and amplitude |b| <= b_max for each row of ``g``, and the RSS.

    For a fixed rate the model is linear in (a, b), a convex problem on a box: its minimum
    is the unconstrained one when feasible, else on an edge (a = 0, or b = +-b_max), each
    edge's minimum in closed form. All candidates are scored and the best feasible kept.
    """
    n = y.shape[-1]
    gm = g.mean(axis=-1)
    ym = y.mean()
    gc = g - gm[..., None]
    sgg = np.einsum("...i,...i->...", gc, gc)
    sgy = gc @ (y - ym)
    flat = sgg <= 1e-12 * n
    b0 = np.where(flat, 0.0, sgy / np.where(flat, 1.0, sgg))
    gg = np.einsum("...i,...i->...", g, g)
    cands = [
        (ym - b0 * gm, b0),
        (np.zeros_like(gm), np.clip((g @ y) / np.maximum(gg, 1e-300), -b_max, b_max)),
        (np.maximum(0.0, ym - b_max * gm), np.full_like(gm, b_max)),
        (np.maximum(0.0, ym + b_max * gm), np.full_like(gm, -b_max)),
    ]
    best_a = best_b = best_rss = None
    for a, b in cands:
        resid = y - a[..., None] - b[..., None] * g
        rss = np.einsum("...i,...i->...", resid, resid)
        rss = np.where((a >= 0) & (np.abs(b) <= b_max), rss, np.inf)
        if best_rss is None:
            best_a, best_b, best_rss = a, b, rss
        else:
            take = rss < best_rss
            best_a = np.where(take, a, best_a)
            best_b = np.where(take, b, best_b)
            best_rss = np.where(take, rss, best_rss)
    return best_a, best_b, best_rss


_DOT = "...i,...i->..."


def _linear_at(g: np.ndarray, y: np.ndarray, b_max: float) -> tuple[float, float, float]:
    """``_linear_part`` for one rate (``g`` 1-D): the same floating-point steps in the same
    order, on Python floats where it has 0-d arrays, so the same bits at a fraction of the
    cost (the bounded search calls it about 14 times a fit). The four candidates' residuals
    are one (4, n) array, each row reduced as a 1-D one is."""
    n = y.shape[-1]
    gm = float(np.add.reduce(g)) / n  # g.mean(): the pairwise sum, then / n
    ym = float(np.add.reduce(y)) / n
    gc = g - gm
    sgg = float(np.einsum(_DOT, gc, gc))
    sgy = float(gc @ (y - ym))
    b0 = 0.0 if sgg <= 1e-12 * n else sgy / sgg
    gg = float(np.einsum(_DOT, g, g))
    a = [ym - b0 * gm, 0.0, _maximum(0.0, ym - b_max * gm), _maximum(0.0, ym + b_max * gm)]
    b = [b0, _clip(float(g @ y) / _maximum(gg, 1e-300), -b_max, b_max), b_max, -b_max]
    resid = y - np.array(a)[:, None] - np.array(b)[:, None] * g
    best = None
    for ai, bi, rss in zip(a, b, np.einsum(_DOT, resid, resid).tolist(), strict=True):
        rss = rss if ai >= 0 and abs(bi) <= b_max else math.inf  # outside the box
        if best is None or rss < best[2]:
            best = (ai, bi, rss)
    return best


def _maximum(a: float, b: float) -> float:
    """``np.maximum(a, b)`` on floats: NaN wins, and so does ``b`` a tie (-0.0 against 0.0)."""
    return a if a > b or math.isnan(a) else b


def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` on floats: NaN stays NaN."""
    if math.isnan(x):
        return x
    x = x if x >= lo else lo
    return x if x <= hi else hi


def _fit_model(name: str, k: np.ndarray, y: np.ndarray, b_max: float):
    """Least squares of a + b g_rate(k) over the bounded (a, b, rate) box, by variable projection.

    The linear pair is solved exactly for each rate (``_linear_part``), which leaves a 1-D
    problem in the rate: a grid finds its valley and a bounded Brent search refines it. This
    finds the global bounded minimum that a local solver from a starting guess may miss, at
    a fraction of its cost.
    """
    _, _, rss = _linear_part(_basis(name, k, RATE_GRID), y, b_max)
    i = int(np.argmin(rss))
    lo, hi = RATE_GRID[max(i - 1, 0)], RATE_GRID[min(i + 1, len(RATE_GRID) - 1)]

    def cost(r: float) -> float:
        return _linear_at(_basis(name, k, r), y, b_max)[2]

    best_r, best = float(RATE_GRID[i]), float(rss[i])
    if hi > lo:
        res = optimize.minimize_scalar(cost, bounds=(lo, hi), method="bounded",
                                       options={"xatol": 1e-9 * max(hi, 1e-3)})
        if res.fun < best:
            best_r, best = float(res.x), float(res.fun)
    a, b, rss = _linear_at(_basis(name, k, best_r), y, b_max)
    return a, b, best_r, rss


def _aic(rss: float, n: int, p: int) -> float:
    return n * math.log(max(rss, 1e-12) / n) + 2 * p


def fit_learning_curve(k, y) -> CurveFit:
    """Fit exponential and power-law practice curves to per-trial means; fall back robustly.

    Bounds: asymptote >= 0, |amplitude| <= 10 x the range of the means, 0 <= rate <= 10.
    """
    k = np.asarray(k, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(k) & np.isfinite(y)
    k, y = k[ok], y[ok]
    n = len(y)
    if n < 2:
        return CurveFit("none", math.nan, math.nan, math.nan, math.nan, math.nan, n)
    fits = []
    if n >= 5 and np.all(k > 0):
        b_max = AMPLITUDE_SPAN * (float(np.ptp(y)) or 1.0)
        for name in ("exp", "power"):
            a, b, r, rss = _fit_model(name, k, y, b_max)
            if math.isfinite(rss):
                fits.append((_aic(rss, n, 3), name, (a, b, r), rss))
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


@lru_cache(maxsize=64)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(n, 1)``, read-only: every combination of a size asks for the same."""
    i, j = np.triu_indices(n, 1)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def _theil_sen(k: np.ndarray, y: np.ndarray) -> float:
    """Theil-Sen slope: the median of the slopes between all pairs of points (distinct k)."""
    ok = np.isfinite(y)
    if ok.sum() < 3:
        return math.nan
    k, y = k[ok], y[ok]
    i, j = _pairs(len(k))
    dk = k[j] - k[i]
    distinct = dk != 0
    if not distinct.any():
        return math.nan
    return float(np.median((y[j] - y[i])[distinct] / dk[distinct]))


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
