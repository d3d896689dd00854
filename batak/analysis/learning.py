"""Learning curves: how fast a testing combination improved, and where it was heading.

Practice curves follow the exponential or the power law (single learners often fit the
exponential better), so both are fitted by bounded least squares and the lower AIC wins. A fit
is only reported where the data determine it: a parameter at a bound of the search box, a
half-way point past the last trial or a rate whose confidence interval reaches 0 make the fit
"undetermined" (its numbers are least-squares artefacts, e.g. an asymptote of 0 ms or 1.8e5
trials to half). Determined fits carry 95 % Wald intervals from the Gauss-Newton covariance
s^2 (J'J)^-1 (t with n - 3 df); the trials-to-half interval is the rate's interval mapped
through the (monotone) trials-to-half formula. Whether a combination adapted is
``adaptation``'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

LEVEL = 0.95
"""Confidence level of every interval in the learning-curve fits."""


@dataclass(frozen=True)
class CurveFit:
    """T(k) = asymptote + amplitude * g(k), k = 1, 2, ... the trial's rank in its combination.

    exp: g = exp(-rate (k - 1)); power: g = k**-rate; loglinear (fallback): T = a - amplitude ln k,
    asymptote and rate NaN. ``trials_to_half``: k at which half of the initial excess is gone.
    ``status``: "fitted", or "undetermined: <why>" (then the numbers are the least-squares
    optimum but say nothing; reports show them as undetermined), or "too few trials".
    """

    model: str  # exp, power, loglinear or none
    asymptote_ms: float
    amplitude_ms: float
    rate: float
    trials_to_half: float
    rmse_ms: float
    n_points: int
    status: str = "fitted"
    asymptote_low_ms: float = math.nan
    asymptote_high_ms: float = math.nan
    trials_to_half_low: float = math.nan
    trials_to_half_high: float = math.nan

    @property
    def determined(self) -> bool:
        return self.status == "fitted"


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


def _half(name: str, r: float) -> float:
    """Trials to half of the initial excess at rate ``r`` (inf at rate 0)."""
    if not r > 0:
        return math.inf
    return 1.0 + math.log(2) / r if name == "exp" else 2.0 ** (1.0 / r)


def _jacobian(name: str, k: np.ndarray, b: float, r: float) -> np.ndarray:
    """d T(k) / d (asymptote, amplitude, rate) at the fit, one row per trial."""
    g = _basis(name, k, r)
    dg = -(k - 1.0) * g if name == "exp" else -np.log(k) * g
    return np.column_stack([np.ones_like(k), g, b * dg])


def _undetermined(name, k, y, a, b, r, rss, b_max) -> tuple[str, tuple[float, ...]]:
    """The fit's status and its intervals (asymptote low/high, trials-to-half low/high)."""
    nan4 = (math.nan,) * 4
    n = len(y)
    scale = max(float(np.max(np.abs(y))), 1.0)
    if a <= 1e-9 * scale:
        return "undetermined: asymptote at its bound 0 ms", nan4
    if abs(b) >= b_max * (1 - 1e-9):
        return "undetermined: amplitude at its bound", nan4
    if r <= 1e-9 or r >= RATE_MAX * (1 - 1e-9):
        return "undetermined: rate at its bound", nan4
    if _half(name, r) > k[-1]:
        return "undetermined: half of the excess is not gone by the last trial", nan4
    jac = _jacobian(name, k, b, r)
    try:
        cov = rss / (n - 3) * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return "undetermined: parameters not separable", nan4
    se = np.sqrt(np.diag(cov))
    if not np.all(np.isfinite(se)):
        return "undetermined: parameters not separable", nan4
    q = float(stats.t.ppf(0.5 + LEVEL / 2, n - 3))
    r_lo, r_hi = r - q * se[2], r + q * se[2]
    if r_lo <= 0:
        return "undetermined: rate's interval reaches 0 (no learning shown)", nan4
    return "fitted", (a - q * se[0], a + q * se[0], _half(name, r_hi), _half(name, r_lo))


def fit_learning_curve(k, y) -> CurveFit:
    """Fit exponential and power-law practice curves to per-trial means; fall back robustly.

    Bounds: asymptote >= 0, |amplitude| <= 10 x the range of the means, 0 <= rate <= 10.
    Needs 5 trials for a fit (3 parameters and 2 df for the error), 2 for the fallback.
    """
    k = np.asarray(k, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(k) & np.isfinite(y)
    k, y = k[ok], y[ok]
    n = len(y)
    if n < 2:
        return CurveFit("none", math.nan, math.nan, math.nan, math.nan, math.nan, n,
                        "too few trials")
    fits = []
    b_max = AMPLITUDE_SPAN * (float(np.ptp(y)) or 1.0)
    if n >= 5 and np.all(k > 0):
        for name in ("exp", "power"):
            a, b, r, rss = _fit_model(name, k, y, b_max)
            if math.isfinite(rss):
                fits.append((_aic(rss, n, 3), name, (a, b, r), rss))
    if fits:
        _, name, (a, b, r), rss = min(fits, key=lambda item: item[0])
        status, ci = _undetermined(name, k, y, a, b, r, rss, b_max)
        return CurveFit(name, float(a), float(b), float(r), _half(name, r),
                        math.sqrt(rss / n), n, status, *map(float, ci))
    slope, intercept = np.polyfit(np.log(k), y, 1)
    rss = float(np.sum((y - (intercept + slope * np.log(k))) ** 2))
    return CurveFit("loglinear", math.nan, float(-slope), math.nan, math.nan,
                    math.sqrt(rss / n), n, "too few trials for a curve (log-linear trend only)")
