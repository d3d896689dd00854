"""The adaptation verdict on the curve shapes a study produces, and learning-curve fits that
say when the data do not determine them."""

import itertools
import math

import numpy as np
import pandas as pd
import pytest

from batak.analysis import tables as T
from batak.analysis.adaptation import VERDICTS, detect_adaptation, theil_sen
from batak.analysis.learning import fit_learning_curve
from batak.analysis.schema import conform

K = np.arange(1, 31, dtype=float)
SEEDS = range(5)


def noise(seed: int, sd: float, n: int = 30) -> np.ndarray:
    return np.random.default_rng(seed).normal(0, sd, n)


@pytest.mark.parametrize("seed", SEEDS)
def test_a_converging_curve_is_adapted(seed):
    ad = detect_adaptation(300 + 200 * np.exp(-0.3 * (K - 1)) + noise(seed, 6),
                           20 + 60 * np.exp(-0.2 * K) + noise(seed + 9, 2))
    assert ad.verdict == "adapted" and ad.adapted
    assert ad.means.high < 0 and ad.last10_cv < 0.05


@pytest.mark.parametrize("seed", SEEDS)
def test_a_flat_settled_curve_is_adapted_as_settled(seed):
    """Nothing to learn (a practised human section): flat from the start, not 'not adapted'."""
    ad = detect_adaptation(300 + noise(seed, 8), 30 + noise(seed + 9, 3))
    assert ad.verdict == "settled" and ad.adapted
    assert ad.means.low <= 0 <= ad.means.high


def test_a_curve_still_falling_is_not_adapted():
    ad = detect_adaptation(500 - 6 * K, np.full(30, 30.0))
    assert ad.verdict == "still_falling" and not ad.adapted
    assert ad.last10.value == pytest.approx(-6) and ad.last10_drift > 0.10


@pytest.mark.parametrize("seed", SEEDS)
def test_a_noisy_curve_has_not_converged(seed):
    ad = detect_adaptation(300 + noise(seed, 60), 30 + noise(seed + 9, 3))
    assert ad.verdict == "unsettled" and not ad.adapted and ad.last10_cv >= 0.10


def test_rising_sds_or_a_rising_tail_are_not_adapted():
    worse = detect_adaptation(np.full(30, 300.0) + np.tile([-3.0, 3.0], 15), 10 + 3 * K)
    assert worse.verdict == "worsened" and not worse.adapted
    rising = detect_adaptation(np.r_[np.full(20, 300.0), 300 + 8 * np.arange(1, 11)],
                               np.full(30, 30.0))
    assert rising.verdict == "rising"


def test_under_ten_trials_is_too_few_to_say():
    ad = detect_adaptation(400 - 10 * K[:9], np.full(9, 30.0))
    assert ad.verdict == "too_few" and not ad.adapted
    assert set(VERDICTS) >= {"adapted", "settled", "too_few"}


def test_theil_sen_interval_brackets_the_slope():
    s = theil_sen(2.0 * K + noise(1, 3))
    assert s.low < s.value < s.high and s.low < 2 < s.high
    assert math.isnan(theil_sen([1.0, np.nan, 2.0]).value)


# -- learning curves ------------------------------------------------------------------------


def test_a_clean_exponential_is_fitted_with_intervals_around_the_truth():
    fit = fit_learning_curve(K, 300 + 200 * np.exp(-0.3 * (K - 1)) + noise(2, 5))
    assert fit.determined and fit.model == "exp"
    assert fit.asymptote_low_ms < 300 < fit.asymptote_high_ms
    half = 1 + math.log(2) / 0.3
    assert fit.trials_to_half_low < half < fit.trials_to_half_high
    assert fit.asymptote_high_ms - fit.asymptote_low_ms < 20


def test_wald_intervals_cover_about_95_percent():
    hits = 0
    for seed in range(120):
        fit = fit_learning_curve(K, 300 + 200 * np.exp(-0.3 * (K - 1)) + noise(seed, 15))
        hits += fit.determined and fit.asymptote_low_ms < 300 < fit.asymptote_high_ms
    assert 0.85 <= hits / 120 <= 1.0


@pytest.mark.parametrize("y", [
    300 + noise(3, 8),  # flat: no learning to fit
    500 - 6 * K,  # still falling: the asymptote is past the data
    np.r_[np.full(15, 400.0), np.full(15, 300.0)],  # a step: no curve fits it
], ids=["flat", "still_falling", "step"])
def test_undetermined_fits_say_so(y):
    fit = fit_learning_curve(K, y)
    assert not fit.determined and fit.status.startswith("undetermined")
    assert math.isnan(fit.asymptote_low_ms) and math.isnan(fit.trials_to_half_high)


def test_the_adaptation_table_hides_undetermined_numbers():
    row = T.adaptation_columns(500 - 6 * K, np.full(30, 30.0))
    assert row["curve_status"].startswith("undetermined")
    assert math.isnan(row["curve_asymptote_ms"]) and math.isnan(row["curve_trials_to_half"])
    assert row["verdict"] == "still_falling" and row["adapted"] is False
    good = T.adaptation_columns(300 + 200 * np.exp(-0.3 * (K - 1)) + noise(2, 5),
                                20 + 60 * np.exp(-0.2 * K))
    assert good["curve_status"] == "fitted" and good["curve_asymptote_ms"] > 0


# -- windows --------------------------------------------------------------------------------


@pytest.mark.parametrize(("n", "expect"), [
    (5, {}),
    (10, {"last10": (0, 10)}),
    (15, {"last10": (5, 15)}),
    (25, {"first10": (0, 10), "last10": (15, 25)}),
    (30, {"first10": (0, 10), "second10": (10, 20), "last10": (20, 30)}),
    (34, {"first10": (0, 10), "second10": (10, 20), "last10": (24, 34)}),
])
def test_windows_are_whole_and_never_overlap(n, expect):
    got = {k: (s.start, s.stop) for k, s in T._window_slices(n).items()}
    assert got == expect
    spans = sorted(got.values())
    assert all(a[1] <= b[0] for a, b in itertools.pairwise(spans))
    assert all(b - a == 10 for a, b in spans)


def test_a_combination_without_a_window_keeps_its_verdict():
    rows = [{"subject": "S01", "section": "robot", "part": 1, "mapping": "A", "test": "Seq",
             "trial": k, "mean_ms": 300.0 + k, "sd_ms": 20.0, "complete": True,
             "excluded": False} for k in range(1, 6)]
    ad = T.adaptation_table(conform(pd.DataFrame(rows), "trials"))
    assert len(ad) == 1 and pd.isna(ad["window"].iloc[0])
    assert ad["verdict"].iloc[0] == "too_few" and ad["n_combination_trials"].iloc[0] == 5
