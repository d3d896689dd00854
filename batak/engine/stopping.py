"""Stop rules: a fixed number of trials, or until the per-trial means are stable.

"Stable" is the paper's idea of adaptation made testable: the last ``window``
per-trial means vary little (coefficient of variation under ``max_cv``) and show no
trend (the least-squares line changes by less than ``max_trend`` of the mean over
the window).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from batak.engine.protocol import StopRule


def is_stable(means: Sequence[float], window: int, max_cv: float, max_trend: float) -> bool:
    if len(means) < window:
        return False
    return bool(stable_windows(np.asarray(means[-window:], float)[None], max_cv, max_trend)[0])


def stable_windows(y: np.ndarray, max_cv: float, max_trend: float) -> np.ndarray:
    """``is_stable`` for many windows at once: rows of ``y`` (k, window) -> (k,) bools (the
    power surrogate checks every simulated subject's last trials in one call)."""
    w = y.shape[-1]
    mu = y.mean(axis=-1)
    x = np.arange(w) - (w - 1) / 2.0
    slope = (y * x).sum(axis=-1) / (x * x).sum()  # the least-squares line's slope
    with np.errstate(divide="ignore", invalid="ignore"):
        cv = y.std(axis=-1, ddof=1) / mu
        return (mu > 0) & (cv < max_cv) & (np.abs(slope * (w - 1)) < max_trend * mu)


def should_stop(rule: StopRule, means: Sequence[float]) -> bool:
    """True once a test has run enough complete trials (``means``: one per trial)."""
    n = len(means)
    if rule.rule == "fixed":
        return n >= rule.trials
    if n >= rule.max_trials:
        return True
    return n >= rule.min_trials and is_stable(means, rule.window, rule.max_cv, rule.max_trend)
