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
    y = np.asarray(means[-window:], float)
    mu = float(y.mean())
    if mu <= 0:
        return False
    cv = float(y.std(ddof=1)) / mu
    slope = float(np.polyfit(np.arange(window), y, 1)[0])
    return cv < max_cv and abs(slope * (window - 1)) < max_trend * mu


def should_stop(rule: StopRule, means: Sequence[float]) -> bool:
    """True once a test has run enough complete trials (``means``: one per trial)."""
    n = len(means)
    if rule.rule == "fixed":
        return n >= rule.trials
    if n >= rule.max_trials:
        return True
    return n >= rule.min_trials and is_stable(means, rule.window, rule.max_cv, rule.max_trend)
