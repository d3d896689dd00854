"""Every column of every tidy table against the known study (see known.py)."""

import math

import numpy as np
import pandas as pd
import pytest

from batak.analysis import tables as T
from batak.analysis.load import load_samples, load_study
from batak.analysis.samples_table import samples_table
from batak.analysis.schema import COLUMNS
from tests.analysis.known import ANGLE_DEG, L_H, L_R

SD5 = math.sqrt(250.0)  # SD of m + (-20, -10, 0, 10, 20)


@pytest.fixture(scope="module")
def data(known):
    return load_study(known[0])


@pytest.fixture(scope="module")
def trials(data):
    return T.trials_table(data)


def test_every_table_has_its_schema_columns(data, trials, known):
    frames = {"hits": T.hits_table(data), "trials": trials, "stable": T.stable_table(trials),
              "adaptation": T.adaptation_table(trials),
              "samples": samples_table(load_samples(known[0], data), data, L_R)}
    for name, df in frames.items():
        assert list(df.columns) == [c for c, _, _ in COLUMNS[name]], name
        assert len(df) > 0


def test_hits_seq_first_trial(data):
    h = T.hits_table(data)
    t1 = h[(h.subject == "S01") & (h.section == "human") & (h.test == "Seq") & (h.trial == 1)]
    assert t1["hit"].tolist() == [1, 2, 3, 4, 5, 6]
    assert t1["target"].tolist() == ["TL", "TM", "TR", "BR", "BM", "BL"]
    assert t1["rt_ms"].isna().tolist() == [True] + [False] * 5
    assert t1["rt_ms"].iloc[1:].tolist() == [270.0, 280.0, 290.0, 300.0, 310.0]
    assert t1["delay_ms"].isna().all()
    assert set(t1["part"]) == {1} and set(t1["mapping"]) == {"none"}
    assert t1["valid"].all() and t1["flag"].isna().all() and t1["trial_complete"].all()
    assert t1["source"].tolist() == ["button", "button", "proximity", "button", "proximity",
                                     "button"]
    assert t1["board_us"].diff().iloc[1:].tolist() == [270_000, 280_000, 290_000, 300_000,
                                                       310_000]
    assert t1["onset_board_us"].isna().all() and not t1["excluded"].any()


def test_hits_flags_and_reaction_columns(data):
    h = T.hits_table(data)
    s01 = h[h.subject == "S01"]
    rx = s01[(s01.section == "human") & (s01.test == "RxnS") & (s01.trial == 1)]
    assert rx["flag"].fillna("").tolist() == ["", "anticipation", "", ""]
    assert rx["rt_ms"].tolist()[0] == 250.0 and math.isnan(rx["rt_ms"].tolist()[1])
    assert rx["delay_ms"].tolist() == [600.0, 700.0, 700.0, 800.0]
    assert rx["valid"].tolist() == [True, False, True, True]
    assert (rx["board_us"] - rx["onset_board_us"]).dropna().tolist() == [250_000, 260_000,
                                                                         270_000]
    miss = s01[(s01.section == "human") & (s01.test == "RxnS") & (s01.trial == 2)]
    assert miss["flag"].fillna("").tolist() == ["", "miss", "", ""]
    assert miss["source"].isna().tolist() == [False, True, False, False]
    incomplete = s01[(s01.section == "human") & (s01.test == "Seq") & (s01.trial == 4)]
    assert incomplete["flag"].tolist() == ["incomplete_trial", "incomplete_trial", "miss"]
    assert incomplete["valid"].tolist() == [True, True, False]
    wrong = s01[(s01.mapping == "A") & (s01.test == "Seq") & (s01.trial == 5)]
    assert wrong["flag"].fillna("").tolist() == ["", "", "wrong_target", "", "", "", ""]
    excluded = h[(h.subject == "S02") & (h.mapping == "A") & (h.test == "Seq") & (h.trial == 12)]
    assert excluded["excluded"].all() and (excluded["flag"] == "excluded").all()
    assert not excluded["valid"].any()


def test_trials(trials):
    seq = trials[(trials.subject == "S01") & (trials.mapping == "A") & (trials.test == "Seq")]
    assert seq["trial"].tolist() == list(range(1, 13))
    assert seq["part"].unique().tolist() == [1]
    assert seq["mean_ms"].tolist() == [400.0 - 10 * k for k in range(1, 13)]
    assert np.allclose(seq["sd_ms"], SD5)
    assert (seq["n_times"] == 5).all() and seq["complete"].all()
    assert seq["n_errors"].tolist() == [0, 0, 0, 0, 1] + [0] * 7
    assert (seq["n_anticipations"] == 0).all() and (seq["n_misses"] == 0).all()
    b = trials[(trials.subject == "S01") & (trials.mapping == "B")]
    assert b["part"].unique().tolist() == [2]
    human = trials[(trials.subject == "S01") & (trials.section == "human")]
    t4 = human[(human.test == "Seq") & (human.trial == 4)].iloc[0]
    assert not t4["complete"] and t4["reason"] == "timeout" and t4["n_misses"] == 1
    assert t4["n_times"] == 1 and t4["mean_ms"] == 240.0 and math.isnan(t4["sd_ms"])
    rx = human[human.test == "RxnS"]
    assert rx["n_anticipations"].tolist() == [1, 0] and rx["n_misses"].tolist() == [0, 1]
    assert rx["mean_ms"].tolist() == [260.0, 260.0] and np.allclose(rx["sd_ms"], 10.0)
    ex = trials[(trials.subject == "S02") & (trials.mapping == "A") & (trials.trial == 12)
                & (trials.test == "Seq")]
    assert ex["excluded"].tolist() == [True]


def test_stable_means(trials):
    st = T.stable_table(trials).set_index(["subject", "section", "mapping", "test"])
    expect = {("S01", "human", "none", "Seq"): (3, 280.0, 10.0, 1, 3),
              ("S01", "robot", "A", "Seq"): (10, 325.0, 30.276503540974915, 3, 12),
              ("S01", "robot", "B", "Seq"): (10, 285.0, 30.276503540974915, 3, 12),
              ("S02", "robot", "A", "Seq"): (10, 355.0, 30.276503540974915, 2, 11),
              ("S02", "robot", "B", "Seq"): (10, 305.0, 30.276503540974915, 3, 12),
              ("S01", "human", "none", "RxnS"): (2, 260.0, 0.0, 1, 2),
              ("S02", "robot", "A", "RxnS"): (2, 310.0, 0.0, 1, 2)}
    for key, (n, mean, sd, first, last) in expect.items():
        row = st.loc[key]
        assert (row.n_trials, row.first_trial, row.last_trial) == (n, first, last), key
        assert row.stable_mean_ms == pytest.approx(mean) and row.stable_sd_ms == pytest.approx(sd)
    assert st.loc[("S01", "robot", "A", "Seq")].mean_trial_sd_ms == pytest.approx(SD5)
    assert len(st) == 12


def test_adaptation_windows_and_curve(trials):
    """S01 robot A Seq: 12 usable trials, 400 - 10 k: only the last ten form a window (a
    first ten would share eight of its trials); the decline goes on, so not adapted."""
    ad = T.adaptation_table(trials)
    g = ad[(ad.subject == "S01") & (ad.mapping == "A") & (ad.test == "Seq")].set_index("window")
    assert g.index.tolist() == ["last10"]
    last = g.loc["last10"]
    assert last.mean_ms == 325.0 and (last.first_trial, last.last_trial) == (3, 12)
    assert last.n_trials == 10 and last.n_combination_trials == 12
    assert last.mean_trial_sd_ms == pytest.approx(SD5)
    assert last.sd_of_means_ms == pytest.approx(30.276503540974915)
    assert last.mean_slope_ms_per_trial == pytest.approx(-10.0)
    assert last.mean_slope_low_ms_per_trial == pytest.approx(-10.0)  # exact line: a point interval
    assert last.sd_slope_ms_per_trial == pytest.approx(0.0, abs=1e-9)
    assert last.last10_slope_ms_per_trial == pytest.approx(-10.0)
    assert last.last10_cv == pytest.approx(30.276503540974915 / 325.0)
    assert last.last10_drift == pytest.approx(10.0 * 9 / 325.0)
    assert last.verdict == "still_falling" and not last.adapted  # CV 9.3 % but drift 28 %
    human = ad[(ad.subject == "S01") & (ad.section == "human") & (ad.test == "Seq")]
    assert len(human) == 1 and pd.isna(human["window"].iloc[0])  # 3 trials: no window
    assert human["verdict"].iloc[0] == "too_few"


def test_samples_nondimensional_and_trials(data, known):
    s = samples_table(load_samples(known[0], data), data, L_R)
    assert len(s) == 105
    outside = s[s["trial"].isna()]
    assert len(outside) == 5 and outside["test"].isna().all()
    inside = s[s["trial"].notna()]
    assert sorted(inside["trial"].unique()) == [7, 12] and set(inside["test"]) == {"Seq"}
    assert set(s["mapping"]) == {"A"} and set(s["part"]) == {1} and set(s["section"]) == {"robot"}
    assert np.allclose(s["human_ee_x_ndl"], s["human_ee_x"] / L_H["S01"])
    assert np.allclose(s["human_ee_y_ndl"], s["human_ee_y"] / L_H["S01"])
    assert np.allclose(s["robot_ee_z_ndl"], s["robot_ee_z"] / L_R)
    assert inside["robot_ee_z_ndl"].max() == pytest.approx(0.05 / L_R, rel=1e-6)
    assert ANGLE_DEG == 30.0
