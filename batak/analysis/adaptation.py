"""Whether a testing combination adapted: the paper's words made testable.

The paper calls a combination adapted when "a subject's per-trial mean reaction times and
standard deviations decrease and converge as the number of trials increases", and measures the
extent "by the trend of ten consecutive per-trial means". Read as:

- decrease: the Theil-Sen trend of all per-trial means is negative with its 95 % interval below
  0, and that of the per-trial SDs is not positive with its interval above 0 (SDs of a few
  strikes are noisy, so "SDs decrease" is read as "SDs do not rise");
- converge: the last ten per-trial means vary little (coefficient of variation under 10 %)
  and have no trend left: a last-ten Theil-Sen trend whose interval excludes 0 and that moves
  the mean by 10 % or more over those ten trials means the curve is still moving.

Verdicts (``VERDICTS``): ``adapted`` (decreased, then converged), ``settled`` (converged with no
decrease: flat from the first trials, nothing left to learn, as in a practised human section),
``still_falling``, ``rising`` (last ten trend up), ``worsened`` (converged, but means or SDs
rose over the test), ``unsettled`` (no trend in the last ten, but scattered beyond the CV
threshold: noise), ``too_few`` (under ten usable trials). ``adapted`` and ``settled`` both count
as adapted: the last ten are a stable performance, as the stable means assume.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

CV_THRESHOLD = 0.10
"""Largest coefficient of variation of the last ten per-trial means that counts as converged."""
DRIFT_THRESHOLD = 0.10
"""Largest change over the last ten trials by their (significant) trend, over their mean."""
LEVEL = 0.95
"""Confidence level of the Theil-Sen slope intervals."""
TAIL = 10
"""The ten consecutive per-trial means whose trend measures convergence (the paper's)."""
VERDICTS = ("adapted", "settled", "still_falling", "rising", "worsened", "unsettled", "too_few")
ADAPTED = frozenset({"adapted", "settled"})


@dataclass(frozen=True)
class Slope:
    """A Theil-Sen slope (y units per trial) and its interval (Sen 1968, scipy.stats)."""

    value: float
    low: float
    high: float

    @property
    def falls(self) -> bool:
        return self.high < 0

    @property
    def rises(self) -> bool:
        return self.low > 0


NO_SLOPE = Slope(math.nan, math.nan, math.nan)


def theil_sen(y) -> Slope:
    """Theil-Sen slope of ``y`` against its rank 1..n, NaN left out (needs 3 values)."""
    y = np.asarray(y, dtype=float)
    k = np.arange(1, len(y) + 1, dtype=float)
    ok = np.isfinite(y)
    if ok.sum() < 3:
        return NO_SLOPE
    res = stats.theilslopes(y[ok], k[ok], alpha=LEVEL)
    return Slope(float(res.slope), float(res.low_slope), float(res.high_slope))


@dataclass(frozen=True)
class Adaptation:
    """The adaptation verdict of one combination and the numbers it rests on."""

    n_trials: int
    means: Slope  # all per-trial means, ms per trial
    sds: Slope  # all per-trial SDs, ms per trial
    last10: Slope  # the last ten per-trial means, ms per trial
    last10_cv: float
    last10_drift: float  # |last-ten slope| x 9 / their mean
    verdict: str

    @property
    def adapted(self) -> bool:
        return self.verdict in ADAPTED


def detect_adaptation(means, sds, cv_threshold: float = CV_THRESHOLD,
                      drift_threshold: float = DRIFT_THRESHOLD) -> Adaptation:
    """Per-trial means and SDs in trial order -> Adaptation (see the module's criterion)."""
    means = np.asarray(means, dtype=float)
    sds = np.asarray(sds, dtype=float)
    last = means[-TAIL:]
    last = last[np.isfinite(last)]
    all_, sd, tail = theil_sen(means), theil_sen(sds), theil_sen(last)
    cv = float(np.std(last, ddof=1) / np.mean(last)) if len(last) >= 2 else math.nan
    drift = abs(tail.value) * (len(last) - 1) / float(np.mean(last)) if len(last) else math.nan
    if np.isfinite(means).sum() < TAIL:
        verdict = "too_few"
    else:
        moving = (tail.falls or tail.rises) and drift >= drift_threshold
        if cv < cv_threshold and not moving:
            if all_.rises or sd.rises:
                verdict = "worsened"
            else:
                verdict = "adapted" if all_.falls else "settled"
        elif moving:
            verdict = "still_falling" if tail.falls else "rising"
        else:
            verdict = "unsettled"
    return Adaptation(len(means), all_, sd, tail, cv, drift, verdict)
