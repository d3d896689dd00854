"""Statistics against hand-computed numbers and against the known study."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from batak.analysis import stats as S
from batak.analysis import tables as T
from batak.analysis.load import load_study


def test_paired_comparison_hand_numbers():
    a = [10, 12, 14, 16, 18, 20]
    b = [9, 10, 11, 12, 13, 14]  # d = 1..6
    r = S.paired_comparison(a, b)
    sd = math.sqrt(17.5 / 5)  # SD of 1..6
    assert r["n"] == 6 and r["mean_diff_ms"] == 3.5 and r["sd_diff_ms"] == pytest.approx(sd)
    assert r["t"] == pytest.approx(3.5 / (sd / math.sqrt(6)))
    assert r["df"] == 5 and r["p_t"] == pytest.approx(0.005934, abs=2e-6)
    assert r["w"] == 0 and r["p_wilcoxon"] == pytest.approx(2 / 64)  # exact: all six positive
    assert r["dz"] == pytest.approx(3.5 / sd)
    g_av = 3.5 / ((2 * sd + sd) / 2) * (1 - 3 / 19)
    assert r["g_av"] == pytest.approx(g_av)
    half = 2.5705818356363146 * sd / math.sqrt(6)
    assert (r["ci_low_ms"], r["ci_high_ms"]) == pytest.approx((3.5 - half, 3.5 + half))
    assert 1 <= r["boot_low_ms"] < 3.5 < r["boot_high_ms"] <= 6


def test_welch_hand_numbers():
    t, df, p = S.welch([1, 2, 3, 4], [2, 4, 6, 8, 10])
    va, vb = (5 / 3) / 4, 10 / 5
    assert t == pytest.approx((2.5 - 6) / math.sqrt(va + vb))
    assert df == pytest.approx((va + vb) ** 2 / (va ** 2 / 3 + vb ** 2 / 4))
    ref = stats.ttest_ind([1, 2, 3, 4], [2, 4, 6, 8, 10], equal_var=False)
    assert (t, p) == pytest.approx((ref.statistic, ref.pvalue))
    assert all(math.isnan(x) for x in S.welch([1], [1, 2]))


def test_learning_curve_recovers_exponential_and_power():
    k = np.arange(1, 31)
    fit = S.fit_learning_curve(k, 300 + 200 * np.exp(-0.3 * (k - 1)))
    assert fit.model == "exp" and fit.asymptote_ms == pytest.approx(300, rel=1e-3)
    assert fit.rate == pytest.approx(0.3, rel=1e-3)
    assert fit.trials_to_half == pytest.approx(1 + math.log(2) / 0.3, rel=1e-3)
    pw = S.fit_learning_curve(k, 250 + 300 * k ** -0.8)
    assert pw.model == "power" and pw.rate == pytest.approx(0.8, rel=1e-2)
    assert S.fit_learning_curve([1, 2, 3], [300, 290, 285]).model == "loglinear"
    assert S.fit_learning_curve([1], [300]).model == "none"


def test_mappings_across_subjects_pairs_by_subject():
    stable = pd.DataFrame({
        "subject": [f"S{i}" for i in range(6)] * 2, "section": "robot", "test": "Seq",
        "mapping": ["A"] * 6 + ["B"] * 6,
        "stable_mean_ms": [10, 12, 14, 16, 18, 20, 9, 10, 11, 12, 13, 14]})
    r = S.mappings_across_subjects(stable).iloc[0]
    assert (r.mapping_a, r.mapping_b, r.n, r.mean_diff_ms) == ("A", "B", 6, 3.5)
    assert r.p_wilcoxon == pytest.approx(2 / 64)


@pytest.fixture(scope="module")
def trials(known):
    return T.trials_table(load_study(known[0]))


def test_robot_vs_human_and_within_subject(trials):
    rv = S.robot_vs_human(trials).set_index(["subject", "test", "mapping"])
    row = rv.loc[("S01", "Seq", "A")]
    assert row.human_mean_ms == 280.0 and row.robot_mean_ms == 325.0 and row.diff_ms == 45.0
    assert row.ratio == pytest.approx(325 / 280)
    t, df, p = S.welch([400 - 10 * k for k in range(3, 13)], [290, 280, 270])
    assert (row.t, row.df, row.p) == pytest.approx((t, df, p))
    ws = S.mappings_within_subject(trials).set_index(["subject", "test"])
    seq = ws.loc[("S01", "Seq")]
    assert (seq.mapping_a, seq.mapping_b, seq.diff_ms) == ("A", "B", 40.0)
    assert seq.t == pytest.approx(40 / math.sqrt(2 * 30.276503540974915 ** 2 / 10))
    assert seq.df == pytest.approx(18.0)
    rx = ws.loc[("S02", "RxnS")]
    assert rx.diff_ms == 10.0 and math.isnan(rx.t)  # zero variance: no test
    for table in (S.robot_vs_human(trials), S.mappings_within_subject(trials)):
        np.testing.assert_allclose(table["p_holm"], S.holm(table["p"]))
        ok = table["p"].notna()
        assert (table["p_holm"][ok] >= table["p"][ok]).all()


def test_holm_hand_numbers():
    np.testing.assert_allclose(S.holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    got = S.holm([0.5, np.nan, 0.01])
    assert math.isnan(got[1]) and got[2] == pytest.approx(0.02) and got[0] == 0.5


def test_robot_vs_human_across_subjects_pairs_by_subject():
    subjects = [f"S{i}" for i in range(6)]
    stable = pd.DataFrame({
        "subject": subjects * 3, "section": ["human"] * 6 + ["robot"] * 12, "test": "RxnS",
        "mapping": ["none"] * 6 + ["A"] * 6 + ["B"] * 6,
        "stable_mean_ms": [9, 10, 11, 12, 13, 14, 10, 12, 14, 16, 18, 20,
                           9, 10, 11, 12, 13, 14]})
    r = S.robot_vs_human_across_subjects(stable).set_index("mapping")
    assert r.loc["A"].n == 6 and r.loc["A"].mean_diff_ms == 3.5
    assert r.loc["A"].p_wilcoxon == pytest.approx(2 / 64)
    assert r.loc["B"].mean_diff_ms == 0 and math.isnan(r.loc["B"].t)  # identical: no test
    pct = S.paired_comparison([1, 2, 4], [0, 0, 1], unit="pct")
    assert pct["mean_diff_pct"] == 2.0 and "ci_low_pct" in pct and "mean_diff_ms" not in pct


@pytest.mark.parametrize("seed", range(6))
def test_learning_curve_is_the_bounded_least_squares_optimum(seed):
    """No local solver started anywhere in the box finds a lower error than the fit."""
    from scipy import optimize

    rng = np.random.default_rng(seed)
    k = np.arange(1, 41, dtype=float)
    y = 350 + rng.uniform(-50, 300) * np.exp(-rng.uniform(0.01, 1.0) * (k - 1))
    y = y + rng.normal(0, 25, size=len(k))
    fit = S.fit_learning_curve(k, y)
    span = np.ptp(y)
    assert fit.asymptote_ms >= 0 and abs(fit.amplitude_ms) <= 10 * span and 0 <= fit.rate <= 10
    model = {"exp": lambda k, a, b, r: a + b * np.exp(-r * (k - 1)),
             "power": lambda k, a, b, r: a + b * k ** -r}[fit.model]
    rss = fit.rmse_ms ** 2 * len(k)
    for r0 in (0.01, 0.1, 0.5, 2.0):
        p, _ = optimize.curve_fit(model, k, y, p0=(y.min(), y[0] - y.min(), r0), maxfev=5000,
                                  bounds=([0, -10 * span, 0], [np.inf, 10 * span, 10]))
        assert rss <= np.sum((y - model(k, *p)) ** 2) * (1 + 1e-7)
