"""Whole sessions on virtual time: virtual board, real codec, real store."""

import pytest
from scipy import stats

from batak.board.virtual import LinkModel
from tests.engine.rig import make_rig, run_section

MAPPING_NAMES = ("joint", "task", "task3d")


@pytest.fixture(scope="module")
def wang_study(new_db):
    """Two subjects through both sections of the full wang2021 protocol."""
    db = new_db("wang")
    subjects = {"S01": (0.06, 0.27, 0.33), "S02": (0.05, 0.26, 0.31)}
    link = LinkModel(latency_s=0.001, jitter_s=0.004, corrupt=0.003, drop=0.003)
    store, clock, board, client, subject = make_rig(db, "wang2021", seed=11, link=link,
                                                    subjects=subjects)
    log = []
    for code in subjects:
        for section in ("human", "robot"):
            sid, status = run_section(store, client, code, section,
                                      on_action=lambda a: log.append(repr(a)))
            assert status == "complete"
    return store, client, log


def test_counts_targets_and_times(wang_study):
    store, client, _ = wang_study
    trials = store.trials()
    hits = store.hits()
    assert trials["complete"].all()
    valid = hits[hits["flag"].isna()]
    per_trial = valid.groupby("trial_id").size()
    kinds = trials.set_index("trial_id")["test"]
    assert (per_trial[kinds[per_trial.index] == "Seq"] == 6).all()  # 6 hits, 5 times
    assert (per_trial[kinds[per_trial.index] != "Seq"] == 10).all()  # 10 hits per reaction trial
    human = trials[trials["section"] == "human"].groupby(["subject", "test"]).size()
    assert human.tolist() == [12, 12, 20] * 2
    robot_seq = trials[(trials["section"] == "robot") & (trials["test"] == "Seq")]
    assert (robot_seq.groupby(["subject", "part_index"]).size() >= 30).all()
    # numbering is continuous within subject, section, part and test
    for _, g in trials.groupby(["subject", "section", "part_index", "test"]):
        assert sorted(g["trial_number"]) == list(range(1, len(g) + 1))
    assert client.stats.frames_lost == 0


def test_rxns_always_tm_rxnm_uniform_delays_uniform(wang_study):
    store, _, _ = wang_study
    stim = store.stimuli()
    assert set(stim[stim["test"] == "RxnS"]["target"]) == {"TM"}
    rxnm = stim[stim["test"] == "RxnM"]["target"].value_counts()
    assert len(rxnm) == 6
    assert stats.chisquare(rxnm.to_numpy()).pvalue > 0.001
    delays = stim[stim["test"] != "Seq"]["planned_delay_us"].astype(float).to_numpy() / 1e6
    assert delays.min() >= 0.5 and delays.max() <= 1.0
    assert stats.kstest(delays, "uniform", args=(0.5, 0.5)).pvalue > 0.001
    shown = stim[stim["onset_board_us"].notna()]
    assert len(shown) > 1000


def test_reaction_times_are_board_time_differences(wang_study):
    store, _, _ = wang_study
    hits = store.hits()
    stim = store.stimuli().set_index("stimulus_id")
    rxn = hits[hits["rt_us"].notna() & hits["stimulus_id"].notna()]
    onset = stim.loc[rxn["stimulus_id"], "onset_board_us"].to_numpy()
    assert (rxn["board_us"].to_numpy() - onset == rxn["rt_us"].to_numpy()).all()


def test_mapping_order_counterbalanced_and_blinded(wang_study):
    store, _, log = wang_study
    parts = store.table("part")
    orders = parts.dropna(subset=["mapping_code"]).sort_values("index") \
        .groupby("session_id")["mapping_code"].apply(tuple)
    assert sorted(orders) == [("A", "B"), ("B", "A")]
    text = "\n".join(log).lower()
    for name in MAPPING_NAMES:
        assert name not in text
    for table in ("part", "event", "trial", "hit", "stimulus", "session", "allocation"):
        dump = store.table(table).to_csv().lower()
        assert not any(f"'{n}'" in dump or f",{n}," in dump or f'"{n}"' in dump
                       for n in MAPPING_NAMES), table


def test_anticipations_wrong_targets_and_misses_are_flagged_and_repeated(new_db):
    store, clock, board, client, subject = make_rig(new_db("s"), "short",
                                                    wrong=0.15, miss=0.1)
    sid, status = run_section(store, client, "S01", "human")
    assert status == "complete"
    hits = store.hits()
    flags = hits["flag"].value_counts()
    assert flags.get("wrong_target", 0) > 0 and flags.get("miss", 0) > 0
    rxn = hits[hits["test"] != "Seq"]
    valid = rxn[rxn["flag"].isna()].groupby("trial_id").size()
    assert (valid == 4).all()  # every reaction trial still has its valid hits


def test_a_second_session_of_a_finished_section_is_refused(new_db):
    from batak.errors import EngineError

    store, clock, board, client, subject = make_rig(new_db("s"), "short")
    run_section(store, client, "S01", "human")
    with pytest.raises(EngineError, match="already completed the human section"):
        run_section(store, client, "S01", "human")
    with pytest.raises(EngineError, match="no open human session"):
        run_section(store, client, "S01", "human", resume=True)
