"""Constraints that guard the record: foreign keys, append-only ends, unique numbering."""

from __future__ import annotations

import pytest
import sqlalchemy as sa

from batak.errors import StoreError
from batak.store import Store
from batak.store import schema as S
from tests.store.helpers import make_test


def test_foreign_key_violation_is_rejected(study: Store) -> None:
    with pytest.raises(StoreError, match="FOREIGN KEY"):
        study.add_hit("no-such-trial", 1, "TM", "button", 1_000)
    with pytest.raises(StoreError):
        study.add_event("no-such-session", "note", {"text": "x"})
    with study.engine.connect() as conn:
        assert conn.execute(sa.select(sa.func.count()).select_from(S.hit)).scalar() == 0


def test_foreign_keys_hold_for_raw_sql_too(study: Store) -> None:
    with pytest.raises(sa.exc.IntegrityError):
        with study.engine.begin() as conn:
            conn.execute(S.part.insert().values(id="p", session_id="missing", index=1,
                                                started_at="now"))


def test_check_constraints(study: Store) -> None:
    with pytest.raises(StoreError, match="section"):
        study.start_session("S01", "alien", "op", "rig")
    session_id, test_id = make_test(study)
    with pytest.raises(StoreError, match="test name"):
        study.add_test(study.session_progress(session_id).parts[0].part_id, "Other", 2)
    with pytest.raises(StoreError, match="source"):
        study.add_hit(study.start_trial(test_id, 1), 1, "TM", "foot", 5)


def test_trial_end_is_written_once(study: Store) -> None:
    _, test_id = make_test(study)
    trial_id = study.start_trial(test_id, 1)
    study.end_trial(trial_id, complete=False, reason="anticipation storm")
    with pytest.raises(StoreError, match="already ended"):
        study.end_trial(trial_id, complete=True)
    trials = study.trials()
    assert trials["complete"].tolist() == [False]
    assert trials["reason"].tolist() == ["anticipation storm"]


def test_trial_numbers_are_unique_per_test(study: Store) -> None:
    _, test_id = make_test(study)
    study.start_trial(test_id, 1)
    with pytest.raises(StoreError, match="trial 1 already exists"):
        study.start_trial(test_id, 1)
    assert study.next_trial_number(test_id) == 2


def test_hit_index_unique_per_trial(study: Store) -> None:
    _, test_id = make_test(study)
    trial_id = study.start_trial(test_id, 1)
    study.add_hit(trial_id, 1, "TM", "button", 10)
    with pytest.raises(StoreError, match="hit 1 already exists"):
        study.add_hit(trial_id, 1, "TM", "button", 20)


def test_a_miss_needs_no_source(study: Store) -> None:
    _, test_id = make_test(study)
    trial_id = study.start_trial(test_id, 1)
    study.add_hit(trial_id, 1, "TM", None, None, flag="miss")
    with pytest.raises(StoreError, match="unless it is a miss"):
        study.add_hit(trial_id, 2, "TM", None, None)
    assert study.hits()["flag"].tolist() == ["miss"]


def test_session_end_is_written_once_and_frees_the_section(study: Store) -> None:
    first = study.start_session("S01", "human", "op", "rig")
    with pytest.raises(StoreError, match="already has an open human session " + first):
        study.start_session("S01", "human", "op", "rig")
    other = study.start_session("S01", "robot", "op", "rig")  # another section is fine
    study.start_session("S02", "human", "op", "rig")  # another subject is fine
    study.end_session(first, "aborted", note="fire alarm")
    with pytest.raises(StoreError, match="already ended"):
        study.end_session(first, "complete")
    second = study.start_session("S01", "human", "op", "rig")
    statuses = {s.id: s.status for s in study.sessions(subject="S01")}
    assert statuses == {first: "aborted", other: None, second: None}


def test_parts_follow_the_section(study: Store) -> None:
    human = study.start_session("S01", "human", "op", "rig")
    robot = study.start_session("S01", "robot", "op", "rig")
    with pytest.raises(StoreError, match="no mapping code"):
        study.add_part(human, 1, "A")
    with pytest.raises(StoreError, match="a mapping code"):
        study.add_part(robot, 1, None)
    with pytest.raises(StoreError, match="FOREIGN KEY"):
        study.add_part(robot, 1, "Z")
    study.add_part(human, 1)
    study.add_part(robot, 1, "A")
    with pytest.raises(StoreError, match="part 1 already exists"):
        study.add_part(robot, 1, "B")


def test_corrections_are_rows_not_updates(study: Store) -> None:
    _, test_id = make_test(study)
    trial_id = study.start_trial(test_id, 1)
    hit_id = study.add_hit(trial_id, 1, "TM", "proximity", 900, rt_us=80_000,
                           flag="anticipation")
    study.add_correction("exclude", "sensor glitch", "alice", hit_id=hit_id)
    study.add_correction("flag", "recheck: valid", "bob", hit_id=hit_id, value=None)
    hits = study.hits()
    assert hits.loc[0, "excluded"] and hits.loc[0, "flag"] is None
    assert hits.loc[0, "flag_recorded"] == "anticipation"
    study.add_correction("reinstate", "glitch was elsewhere", "alice", hit_id=hit_id)
    assert not study.hits().loc[0, "excluded"]
    study.add_correction("exclude", "bad trial", "alice", trial_id=trial_id)
    assert study.hits().loc[0, "excluded"] and study.trials().loc[0, "excluded"]
    assert len(study.corrections()) == 4
    with pytest.raises(StoreError, match="exactly one"):
        study.add_correction("exclude", "r", "w", hit_id=hit_id, trial_id=trial_id)


def test_session_progress_shows_the_interrupted_trial(study: Store) -> None:
    session_id, test_id = make_test(study)
    for number in (1, 2):
        trial = study.start_trial(test_id, number)
        study.end_trial(trial, complete=number == 1, reason=None if number == 1 else "estop")
    interrupted = study.start_trial(test_id, 3)
    (part,) = study.session_progress(session_id).parts
    (test,) = part.tests
    assert (test.name, test.ended, test.complete) == ("RxnS", (1, 2), (1,))
    assert test.interrupted == (3,) and test.interrupted_ids == (interrupted,)
    assert test.next_number == 4
    study.end_trial(interrupted, complete=False, reason="interrupted")
    (test,) = study.session_progress(session_id).parts[0].tests
    assert test.interrupted == () and test.ended == (1, 2, 3)


def test_provenance_in_the_session(study: Store) -> None:
    session_id, _ = make_test(study)
    info = study.session(session_id)
    assert (info.firmware_version, info.board_id, info.boot_count) == ("fw-1", "board-1", 7)
    assert info.protocol_sha256 == study.study().protocol_sha256
    study.add_clock_sync(session_id, 12.5, -3.2, 40.0, 800.0)
    study.add_calibration(session_id, "TM", 0.1, 0.2, 0.3, 25.0)
    study.add_instruction(session_id, "no_prediction", "Do not predict a hit.")
    study.add_answers(session_id, {"preferred_mapping": "the second one"})
    with pytest.raises(StoreError, match="already answered"):
        study.add_answers(session_id, {"preferred_mapping": "the first one"})
    for name in ("clock_sync", "calibration", "instruction", "answer"):
        assert len(study.table(name)) == 1


def test_resume_is_claimed_once_and_only_while_open(study: Store) -> None:
    session_id, _ = make_test(study)
    assert study.find_open_session("S01", "robot").id == session_id
    seen = study.session_progress(session_id).resumes
    assert seen == 0
    assert study.resume_session(session_id, seen, "op2", boot_count=8) == 1
    with pytest.raises(StoreError, match="resumed by another process"):
        study.resume_session(session_id, seen, "op3", boot_count=9)  # a stale reader
    assert study.session_progress(session_id).resumes == 1
    study.end_session(session_id, "complete")
    assert study.find_open_session("S01", "robot") is None
    with pytest.raises(StoreError, match="cannot be resumed"):
        study.resume_session(session_id, 1, "op2")
