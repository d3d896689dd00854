"""Write-then-read properties: what goes in comes back, with its context."""

from __future__ import annotations

import json

import pandas as pd
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from batak.store import Store
from tests.store.helpers import make_test

FIXTURE_OK = settings(max_examples=30, deadline=None,
                      suppress_health_check=[HealthCheck.function_scoped_fixture])
BOARD_US = st.integers(0, 2**63 - 1)
TARGETS = st.sampled_from(["TL", "TM", "TR", "BL", "BM", "BR"])
HITS = st.lists(st.tuples(TARGETS, st.sampled_from(["button", "proximity"]), BOARD_US,
                          st.none() | st.integers(-(2**40), 2**40),
                          st.none() | st.sampled_from(["anticipation", "wrong_target"])),
                min_size=0, max_size=15)


@FIXTURE_OK
@given(trials=st.lists(HITS, min_size=1, max_size=4))
def test_hits_come_back_as_written(study: Store, trials: list) -> None:
    session_id, test_id = make_test(study)
    try:
        written = []
        for number, hits in enumerate(trials, start=1):
            trial_id = study.start_trial(test_id, number)
            for index, (target, source, board_us, rt_us, flag) in enumerate(hits, start=1):
                stimulus = study.add_stimulus(trial_id, index, target, 750_000, board_us)
                study.add_hit(trial_id, index, target, source, board_us, rt_us, flag, stimulus)
                written.append((number, index, target, source, board_us, rt_us, flag))
            study.end_trial(trial_id, complete=True)
        frame = study.hits(session_id=session_id)
        read = [(r.trial_number, r.hit_index, r.target, r.source, int(r.board_us),
                 None if pd.isna(r.rt_us) else int(r.rt_us), r.flag)
                for r in frame.itertuples()]
        assert read == written
        assert set(frame["subject"]) <= {"S01"} and set(frame["mapping_code"]) <= {"A"}
        stimuli = study.stimuli(session_id=session_id)
        assert stimuli["onset_board_us"].tolist() == [w[4] for w in written]
        trials_frame = study.trials(session_id=session_id)
        assert trials_frame["trial_number"].tolist() == list(range(1, len(trials) + 1))
        assert trials_frame["complete"].all()
    finally:
        study.end_session(session_id, "complete")


JSON = st.recursive(st.none() | st.booleans() | st.integers(-(2**53), 2**53) | st.text(),
                    lambda kids: st.lists(kids, max_size=3)
                    | st.dictionaries(st.text(max_size=5), kids, max_size=3), max_leaves=8)


def _canonical(event: tuple) -> str:
    return json.dumps(event, sort_keys=True)


@FIXTURE_OK
@given(events=st.lists(st.tuples(st.sampled_from(["mapping_switch", "estop", "safety",
                                                  "board_fault", "note", "pause"]),
                                 st.dictionaries(st.text(max_size=8), JSON, max_size=4),
                                 st.none() | BOARD_US), max_size=6))
def test_events_come_back_as_written(study: Store, events: list) -> None:
    session_id = study.start_session("S02", "robot", "op", "rig")
    try:
        for kind, detail, board_us in events:
            study.add_event(session_id, kind, detail, board_us)
        frame = study.events(session_id)
        read = [(r.kind, json.loads(r.detail), None if pd.isna(r.board_us)
                 else int(r.board_us)) for r in frame.itertuples()]
        assert sorted(read, key=_canonical) == sorted(events, key=_canonical)
    finally:
        study.end_session(session_id, "complete")


@FIXTURE_OK
@given(code=st.text("ABCDEFGHJKLMNPQRSTUVWXYZ0123456789", min_size=1, max_size=12),
       lengths=st.tuples(*[st.floats(0.01, 3.0)] * 3), seed=st.integers(0, 2**128))
def test_subjects_and_study_values_round_trip(store: Store, code: str, lengths: tuple,
                                              seed: int) -> None:
    if store.study() is None:
        store.create_study("s", "protocol = 1\n", seed)
    known = {s.code for s in store.subjects()}
    if code in known:
        return
    store.add_subject(code, *lengths, source_sha256="f" * 64)
    subject = next(s for s in store.subjects() if s.code == code)
    assert (subject.l1_m, subject.upper_arm_m, subject.forearm_m) == lengths
    assert isinstance(store.study().seed, int)
