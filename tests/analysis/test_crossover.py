"""The 2x2 crossover model against the classical analysis of period differences, and the
error rates against hand counts."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from batak.analysis import accuracy as A
from batak.analysis import crossover as C
from batak.analysis import stats as S
from batak.analysis.schema import conform

SUBJECTS = [f"S0{i}" for i in range(1, 7)]
FIRST = dict(zip(SUBJECTS, "AAABBB", strict=True))  # S01-S03: A then B


def crossover_study(mapping_ms=50.0, period_ms=20.0, seed=0):
    """Stable means (robot section) and the trials that give each mapping its period."""
    rng = np.random.default_rng(seed)
    stable, trials = [], []
    for s in SUBJECTS:
        level = rng.normal(400, 60)
        order = "AB" if FIRST[s] == "A" else "BA"
        for period, m in enumerate(order, start=1):
            y = level + mapping_ms * (m == "B") + period_ms * (period == 2) + rng.normal(0, 10)
            stable.append({"subject": s, "section": "robot", "mapping": m, "test": "Seq",
                           "stable_mean_ms": y})
            trials.append({"subject": s, "section": "robot", "part": period, "mapping": m,
                           "test": "Seq", "trial": 1, "mean_ms": y, "sd_ms": 10.0,
                           "complete": True, "excluded": False})
    return pd.DataFrame(stable), conform(pd.DataFrame(trials), "trials")


def test_periods_and_sequences_come_from_the_order_used():
    _, trials = crossover_study()
    per = C.periods(trials).set_index(["subject", "mapping"])
    assert per.loc[("S01", "A")].period == 1 and per.loc[("S01", "B")].period == 2
    assert per.loc[("S04", "B")].period == 1 and per.loc[("S04", "A")].sequence == "B-A"


def test_mixed_model_matches_the_two_by_two_analysis_of_period_differences():
    stable, trials = crossover_study()
    model = C.crossover_model(stable, trials).set_index("term")
    wide = stable.pivot_table(index="subject", columns="mapping", values="stable_mean_ms")
    d = {s: (wide.loc[s, "B"] - wide.loc[s, "A"]) if FIRST[s] == "A"
         else (wide.loc[s, "A"] - wide.loc[s, "B"]) for s in SUBJECTS}  # period 2 - period 1
    ab = np.array([d[s] for s in SUBJECTS[:3]])
    ba = np.array([d[s] for s in SUBJECTS[3:]])
    mapping = (ab.mean() - ba.mean()) / 2  # Hills and Armitage: B - A
    period = (ab.mean() + ba.mean()) / 2
    assert model.loc["mapping"].estimate_ms == pytest.approx(mapping, rel=1e-5)
    assert model.loc["period"].estimate_ms == pytest.approx(period, rel=1e-5)
    pooled = ((ab.var(ddof=1) + ba.var(ddof=1)) / 2) * (1 / 3 + 1 / 3) / 4
    assert model.loc["mapping"].se_ms == pytest.approx(math.sqrt(pooled), rel=1e-3)
    t = mapping / math.sqrt(pooled)
    assert model.loc["mapping"].df == 4
    assert model.loc["mapping"].p == pytest.approx(2 * stats.t.sf(abs(t), 4), rel=1e-2)
    assert model.loc["mapping"].contrast == "B - A"
    assert model.loc["sequence"].contrast == "B-A - A-B"


def test_mixed_model_recovers_a_known_mapping_effect_not_the_order():
    stable, trials = crossover_study(mapping_ms=-80.0, period_ms=0.0, seed=3)
    model = C.crossover_model(stable, trials).set_index("term")
    m = model.loc["mapping"]
    assert m.ci_low_ms < -80 < m.ci_high_ms and m.p < 0.05
    assert model.loc["period"].ci_low_ms < 0 < model.loc["period"].ci_high_ms


def test_one_sequence_group_is_not_a_crossover():
    stable, trials = crossover_study()
    keep = trials["subject"].isin(SUBJECTS[:3])
    assert C.crossover_model(stable, trials[keep]).empty
    assert "one sequence group" in C.what_it_can_show(trials[keep])[0].lower()


def test_what_three_against_three_can_show():
    _, trials = crossover_study()
    text = " ".join(C.what_it_can_show(trials))
    assert "3 and 3" in text and "0.1 " in text and "20 splits" in text and "0.0312" in text


def test_order_effect_and_transfer_are_gone():
    assert not hasattr(S, "order_effect") and not hasattr(S, "order_table")


def test_second_mapping_gap_compares_the_sequence_groups_by_two_groups():
    rows, gaps = [], {}
    for i, s in enumerate(SUBJECTS):
        order = "AB" if FIRST[s] == "A" else "BA"
        gaps[s] = 0.1 * (i + 1) + (0.5 if FIRST[s] == "B" else 0.0)  # B-A: more left to learn
        for part, m in enumerate(order, start=1):
            means = [400.0 * (1 + gaps[s])] * 10 + [400.0] * 12 if part == 2 else [400.0] * 15
            rows += [{"subject": s, "section": "robot", "part": part, "mapping": m,
                      "test": "Seq", "trial": k, "mean_ms": y, "sd_ms": 10.0, "complete": True,
                      "excluded": False} for k, y in enumerate(means, start=1)]
    table = C.second_mapping_gap(conform(pd.DataFrame(rows), "trials")).set_index("test")
    a, b = [gaps[s] for s in SUBJECTS[:3]], [gaps[s] for s in SUBJECTS[3:]]
    row = table.loc["Seq"]
    assert row.contrast == "A-B - B-A" and (row.n_a, row.n_b) == (3, 3)
    assert row.mean_gap_a == pytest.approx(np.mean(a)) and row.p_t == pytest.approx(
        S.two_groups(a, b)["p_t"])
    assert row.mean_diff_gap == pytest.approx(-0.8)


# -- error rates ------------------------------------------------------------------------------


def test_error_rates_are_per_attempt_over_the_last_ten_trials():
    rows = []
    for k in range(1, 13):  # 12 RxnM trials: the first two are outside the last ten
        rows.append({"subject": "S01", "section": "robot", "part": 1, "mapping": "A",
                     "test": "RxnM", "trial": k, "mean_ms": 800.0, "sd_ms": 50.0,
                     "n_times": 10, "n_errors": 5 if k <= 2 else 2, "n_anticipations": 1,
                     "n_misses": 1 if k == 12 else 0, "complete": True, "excluded": False})
    rows.append({"subject": "S01", "section": "human", "part": 1, "mapping": "none",
                 "test": "Seq", "trial": 1, "mean_ms": 300.0, "sd_ms": 10.0, "n_times": 5,
                 "n_errors": 1, "n_anticipations": 0, "n_misses": 0, "complete": True,
                 "excluded": False})
    er = A.error_rates(conform(pd.DataFrame(rows), "trials")).set_index("test")
    rx = er.loc["RxnM"]
    assert rx.n_trials == 10 and rx.n_attempts == 10 * 13 + 1
    assert rx.wrong_target_rate == pytest.approx(20 / 131)
    assert rx.anticipation_rate == pytest.approx(10 / 131)
    assert rx.miss_rate == pytest.approx(1 / 131)
    seq = er.loc["Seq"]
    assert seq.n_attempts == 7 and seq.wrong_target_rate == pytest.approx(1 / 7)  # 6 strikes
