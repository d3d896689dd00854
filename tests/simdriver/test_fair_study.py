"""A simulated study is fair (issue 14, parts 1 and 2): RxnM's valid hits keep the planned
target mix in both sections, and the error rates are the subject model's own, not artefacts
of the robot's path or of the home check."""

from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from batak.sim.demo import SUBJECTS_DIR, run_demo
from batak.sim.subject_file import load_subjects
from batak.store import open_store

PROTOCOL = str(Path(__file__).with_name("fair.toml"))
Z_MAX = 3.5
"""Observed counts within 3.5 standard deviations of the model's expectation."""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    db = str(tmp_path_factory.mktemp("fair") / "study.sqlite")
    run_demo(db, protocol=PROTOCOL, n_subjects=3, seed=11, workers=2)
    store = open_store(db)
    yield store.stimuli(), store.hits()
    store.close()


def _responses(stimuli, hits):
    """One row per presentation: its target and the flag of the response it got."""
    answered = hits[hits["stimulus_id"].notna()][["stimulus_id", "flag", "target"]]
    out = stimuli.merge(answered.rename(columns={"target": "struck"}), on="stimulus_id",
                        how="left", validate="one_to_one")
    assert (out["struck"].notna() | (out["flag"] == "miss")).all()  # each has its response
    return out


def test_valid_rxnm_hits_are_even_over_the_six_targets_in_both_sections(study):
    stimuli, hits = study
    valid = hits[hits["flag"].isna()]
    assert set(valid[valid["test"] == "RxnS"]["target"]) == {"TM"}
    for section in ("human", "robot"):
        v = valid[(valid["test"] == "RxnM") & (valid["section"] == section)]
        counts = v["target"].value_counts().reindex(["TL", "TM", "TR", "BL", "BM", "BR"],
                                                    fill_value=0)
        assert counts.sum() == 3 * 8 * 10 * (1 if section == "human" else 2)
        assert stats.chisquare(counts.to_numpy()).pvalue > 0.01, (section, counts.to_dict())


def test_an_invalid_response_is_followed_by_the_same_target(study):
    stimuli, hits = study
    r = _responses(stimuli, hits).sort_values(["trial_id", "stimulus_index"])
    r = r[r["test"] == "RxnM"]
    same = r.groupby("trial_id")["target"].shift(-1) == r["target"]
    following = r.groupby("trial_id")["target"].shift(-1).notna()
    invalid = r["flag"].notna() & following
    assert invalid.sum() > 10
    assert same[invalid].all()


@pytest.mark.parametrize("section", ["human", "robot"])
def test_error_rates_follow_the_subject_model(study, section):
    """Anticipations (RxnS, RxnM) and wrong targets (RxnM) per presentation against the
    subjects' anticipation_p and wrong_target_p (a Poisson-binomial's mean and sd)."""
    stimuli, hits = study
    params = {p.code: p.reaction for p in load_subjects(SUBJECTS_DIR)}
    r = _responses(stimuli, hits)
    r = r[r["section"] == section]
    for test, flag, key in (("RxnS", "anticipation", "anticipation_p"),
                            ("RxnM", "anticipation", "anticipation_p"),
                            ("RxnM", "wrong_target", "wrong_target_p")):
        rt = r[r["test"] == test]
        n = rt.groupby("subject").size()
        p = np.array([getattr(params[s], key) for s in n.index])
        expected = float((n.to_numpy() * p).sum())
        sd = float(np.sqrt((n.to_numpy() * p * (1 - p)).sum()))
        observed = int((rt["flag"] == flag).sum())
        assert abs(observed - expected) <= Z_MAX * sd, (test, flag, observed, expected, sd)
    assert (r["flag"] == "miss").mean() < 0.01


def test_hits_are_stamped_when_the_switch_closes_not_on_the_millisecond(study):
    _, hits = study
    us = hits["board_us"].dropna().astype(np.int64)
    assert len(us) > 1000
    assert (us % 1000 == 0).mean() < 0.01
