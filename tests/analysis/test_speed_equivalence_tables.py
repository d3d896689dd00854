"""The fast hits/trials/stable/adaptation code gives the same bits as the code it replaced.

The references below are the former per-group pandas versions (kept here, trimmed, only to
compare against): learning-curve fits through ``_linear_part`` at every rate, one pandas
group per testing combination.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import optimize

from batak.analysis import learning as L
from batak.analysis import tables as T
from batak.analysis.load import load_study
from batak.analysis.schema import conform


def bits(v) -> bytes:
    """A float's bytes (all NaNs alike), anything else as its repr: equal means identical."""
    if isinstance(v, float | np.floating):
        return b"nan" if math.isnan(v) else np.float64(v).tobytes()
    return repr(v).encode()


def assert_frames_identical(new: pd.DataFrame, old: pd.DataFrame) -> None:
    assert list(new.columns) == list(old.columns)
    assert new.dtypes.equals(old.dtypes)
    for c in old.columns:
        if old[c].dtype == np.float64:
            a, b = new[c].to_numpy(), old[c].to_numpy()
            assert [bits(x) for x in a] == [bits(x) for x in b], c
        else:
            assert new[c].equals(old[c]), c


# -- references: the former code --------------------------------------------------------


def old_fit_model(name, k, y, b_max):
    _, _, rss = L._linear_part(L._basis(name, k, L.RATE_GRID), y, b_max)
    i = int(np.argmin(rss))
    lo, hi = L.RATE_GRID[max(i - 1, 0)], L.RATE_GRID[min(i + 1, len(L.RATE_GRID) - 1)]

    def cost(r):
        return float(L._linear_part(L._basis(name, k, r), y, b_max)[2])

    best_r, best = float(L.RATE_GRID[i]), float(rss[i])
    if hi > lo:
        res = optimize.minimize_scalar(cost, bounds=(lo, hi), method="bounded",
                                       options={"xatol": 1e-9 * max(hi, 1e-3)})
        if res.fun < best:
            best_r, best = float(res.x), float(res.fun)
    a, b, rss = L._linear_part(L._basis(name, k, best_r), y, b_max)
    return float(a), float(b), best_r, float(rss)


def old_summary(g: pd.DataFrame) -> dict:
    return {
        "n_trials": len(g),
        "mean": g["mean_ms"].mean(),
        "sd_of_means": g["mean_ms"].std(ddof=1) if len(g) > 1 else math.nan,
        "mean_sd": g["sd_ms"].mean(),
        "first_trial": int(g["trial"].iloc[0]),
        "last_trial": int(g["trial"].iloc[-1]),
    }


def old_stable(trials: pd.DataFrame, n_last: int = 10) -> pd.DataFrame:
    rows = []
    for key, g in T.usable_trials(trials).groupby(T.COMBO_KEYS, sort=True):
        s = old_summary(g.tail(n_last))
        rows.append(dict(zip(T.COMBO_KEYS, key, strict=True), n_trials=s["n_trials"],
                         stable_mean_ms=s["mean"], stable_sd_ms=s["sd_of_means"],
                         mean_trial_sd_ms=s["mean_sd"], first_trial=s["first_trial"],
                         last_trial=s["last_trial"]))
    return conform(T._frame(rows), "stable")


def old_adaptation(trials: pd.DataFrame) -> pd.DataFrame:
    """The adaptation table by a groupby per combination (the per-combination columns are
    ``T.adaptation_columns``, one implementation, so only the grouping is compared)."""
    rows = []
    for key, g in T.usable_trials(trials).groupby(T.COMBO_KEYS, sort=True):
        common = dict(zip(T.COMBO_KEYS, key, strict=True),
                      **T.adaptation_columns(g["mean_ms"].to_numpy(float),
                                             g["sd_ms"].to_numpy(float)))
        wins = T.windows(g)
        if not wins:
            rows.append(dict(common, window=None, n_trials=0))
        for name, w in wins.items():
            s = old_summary(w)
            rows.append(dict(common, window=name, mean_ms=s["mean"],
                             mean_trial_sd_ms=s["mean_sd"],
                             n_trials=s["n_trials"], first_trial=s["first_trial"],
                             last_trial=s["last_trial"], sd_of_means_ms=s["sd_of_means"]))
    return conform(T._frame(rows), "adaptation")


def test_numpy_maximum_and_clip_on_floats():
    special = [0.0, -0.0, 1e-300, 5e-324, -1.0, 1.0, 2.5, -2.5, math.nan, math.inf, -math.inf]
    for a in special:
        for b in special:
            assert bits(L._maximum(a, b)) == bits(np.maximum(np.float64(a), np.float64(b)))
            if not (math.isnan(a) or math.isnan(b)) and a <= b:
                for x in special:
                    assert bits(L._clip(x, a, b)) == bits(np.clip(np.float64(x), a, b))


def random_problems(n_problems: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    for _ in range(n_problems):
        n = int(rng.integers(5, 70))
        k = np.arange(1.0, n + 1)
        shape = rng.choice(["exp", "power", "rising", "flat", "negative"])
        if shape == "exp":
            y = 300 + 400 * np.exp(-rng.uniform(0.01, 2) * (k - 1))
        elif shape == "power":
            y = 250 + 300 * k ** -rng.uniform(0.05, 3)
        elif shape == "rising":
            y = 300 + 5 * k
        elif shape == "flat":
            y = np.full(n, 420.0)
        else:
            y = -50 + 10 * np.exp(-0.3 * (k - 1))
        y = y + rng.normal(0, rng.choice([0.0, 1.0, 30.0]), n)
        yield k, y, L.AMPLITUDE_SPAN * (float(np.ptp(y)) or 1.0) * rng.choice([1.0, 0.01])


def test_linear_at_is_linear_part_at_one_rate():
    rates = [0.0, 1e-3, 0.05, 0.3, 1.0, 4.0, L.RATE_MAX]
    for k, y, b_max in random_problems(150):
        for name in ("exp", "power"):
            for r in rates:
                g = L._basis(name, k, r)
                want = tuple(float(v) for v in L._linear_part(g, y, b_max))
                assert [bits(v) for v in L._linear_at(g, y, b_max)] == [bits(v) for v in want]


def test_fits_are_the_former_fits():
    for k, y, b_max in random_problems(60, seed=11):
        for name in ("exp", "power"):
            got = L._fit_model(name, k, y, b_max)
            assert [bits(v) for v in got] == [bits(v) for v in old_fit_model(name, k, y, b_max)]


# -- stable and adaptation --------------------------------------------------------------


def test_nan_mean_and_sd_are_pandas():
    rng = np.random.default_rng(3)
    base = rng.normal(500, 80, 200)
    base[rng.random(200) < 0.2] = np.nan
    for lo in range(0, 40, 3):
        for n in (0, 1, 2, 3, 7, 8, 9, 10, 17, 33, 64, 130):
            x = base[lo:lo + n]
            assert bits(T._nanmean(x)) == bits(pd.Series(x).mean())
            assert bits(T._nanstd(x)) == bits(pd.Series(x).std(ddof=1))


def synthetic_trials(seed: int = 5) -> pd.DataFrame:
    """Combinations of 1 to 45 usable trials, some trial SDs missing, unusable trials mixed in,
    a combination with a missing test (groupby leaves it out)."""
    rng = np.random.default_rng(seed)
    rows = []
    for s, subject in enumerate(["S01", "S02", "S10"]):
        for section, mappings in (("human", ["none"]), ("robot", ["A", "B"])):
            for mapping in mappings:
                for test in ("Seq", "RxnS", None):
                    n = int(rng.integers(1, 46))
                    for trial in range(1, n + 1):
                        rows.append({
                            "subject": subject, "section": section, "part": 1 + s % 2,
                            "mapping": mapping, "test": test, "trial": trial,
                            "mean_ms": 400 + 300 * np.exp(-0.2 * trial) + rng.normal(0, 20),
                            "sd_ms": np.nan if rng.random() < 0.15 else rng.uniform(10, 60),
                            "complete": bool(rng.random() > 0.1),
                            "excluded": bool(rng.random() < 0.05),
                        })
    df = pd.DataFrame(rows).sample(frac=1.0, random_state=seed).reset_index(drop=True)
    return conform(df, "trials")


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_stable_and_adaptation_are_the_former_tables(seed):
    trials = synthetic_trials(seed)
    assert_frames_identical(T.stable_table(trials), old_stable(trials))
    assert_frames_identical(T.stable_table(trials, n_last=4), old_stable(trials, n_last=4))
    assert_frames_identical(T.adaptation_table(trials), old_adaptation(trials))


def test_tables_of_no_trials_are_the_former_ones():
    empty = synthetic_trials().iloc[:0]
    assert_frames_identical(T.stable_table(empty), old_stable(empty))
    assert_frames_identical(T.adaptation_table(empty), old_adaptation(empty))


def test_known_study_tables_are_the_former_ones(known):
    trials = T.trials_table(load_study(known[0]))
    assert_frames_identical(T.stable_table(trials), old_stable(trials))
    assert_frames_identical(T.adaptation_table(trials), old_adaptation(trials))


# -- BIDS -------------------------------------------------------------------------------
