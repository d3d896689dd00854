"""Accuracy beside speed: wrong-target, anticipation and miss rates per testing combination.

A fast time bought with wrong strikes is not a fast time: the robot section's instructions put
accuracy before speed. Rates are over the same trials as the stable means (the last ten usable
trials of each combination) and per attempt: in a reaction test an attempt is a stimulus (each
ends in a valid hit, an anticipation, a wrong target or a miss); in Seq it is a strike (the
trial's first strike opens it without a time, so valid strikes = times + 1). Stray hits (outside
a stimulus) are not attempts.
"""

from __future__ import annotations

import pandas as pd

from batak.analysis.tables import COMBO_KEYS, usable_trials

RATES = {"wrong_target_rate": "n_errors", "anticipation_rate": "n_anticipations",
         "miss_rate": "n_misses"}


def error_rates(trials: pd.DataFrame, n_last: int = 10) -> pd.DataFrame:
    """Per subject x section x mapping x test: attempts and the three error rates (0-1)."""
    last = usable_trials(trials).groupby(COMBO_KEYS, sort=True).tail(n_last)
    if not len(last):
        return pd.DataFrame(columns=[*COMBO_KEYS, "n_trials", "n_attempts", *RATES])
    counts = last[["n_times", *RATES.values()]].astype(float)
    attempts = counts.sum(axis=1) + (last["test"] == "Seq").astype(float)
    work = last[COMBO_KEYS].copy()
    work["n_attempts"] = attempts
    for col in RATES.values():
        work[col] = counts[col]
    agg = work.groupby(COMBO_KEYS, sort=True).agg(
        n_trials=("n_attempts", "size"), n_attempts=("n_attempts", "sum"),
        **{c: (c, "sum") for c in RATES.values()}).reset_index()
    for rate, col in RATES.items():
        agg[rate] = agg[col] / agg["n_attempts"]
    return agg[[*COMBO_KEYS, "n_trials", "n_attempts", *RATES.values(), *RATES]]
