"""A real subprocess killed with SIGKILL mid-session, then resumed."""

import signal
import subprocess
import sys

import numpy as np

from tests.engine.rig import make_rig, run_section


def test_sigkill_mid_session_then_resume(new_db):
    db = new_db("study")
    proc = subprocess.run([sys.executable, "-m", "tests.engine.crash_child", db, "23"],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert "killed after 23 hits" in proc.stdout

    store, clock, board, client, subject = make_rig(db, create=False)
    assert store.integrity_check() == "ok"
    before = store.hits()
    assert len(before) == 23  # every committed hit survived the kill
    [session] = store.sessions("S01")
    assert session.status is None  # still open: resumable

    sid, status = run_section(store, client, "S01", "human", resume=True)
    assert sid == session.id and status == "complete"
    after = store.hits()
    assert set(before["hit_id"]) <= set(after["hit_id"])
    trials = store.trials()
    interrupted = trials[~trials["complete"].astype(bool)]
    assert len(interrupted) == 1 and interrupted["reason"].iloc[0] == "interrupted"
    for _, g in trials.groupby(["part_index", "test"]):
        assert sorted(g["trial_number"]) == list(range(1, len(g) + 1))  # continuous numbering
    complete = trials[trials["complete"].astype(bool)].groupby("test").size()
    assert complete.to_dict() == {"Seq": 3, "RxnS": 2, "RxnM": 2}  # the protocol, no more
    assert store.integrity_check() == "ok"


def test_a_resumed_first_trial_is_timed_like_any_other(new_db):
    """The engine's clock starts at 0; a resume hours into the host's clock (a wall clock
    never starts at 0) must not time its first trial from 0 (issue 16: a miss at once)."""
    from batak.engine.runner import ScriptedOperator, SessionRunner
    from batak.engine.study import open_or_resume

    store, clock, board, client, subject = make_rig(new_db("resumed"))
    sid, engine = open_or_resume(store, "S01", "human", "tester", "virtual rig", 0.6,
                                 track_home=False)
    runner = SessionRunner(engine, client, store, sid, ScriptedOperator())
    assert runner.run(stop_when=lambda e: e.state.calibrated and e.state.phase.value == "rest"
                      and len(store.trials()) == 1) == "open"
    # resumed by a process whose clock is an hour on (as a wall clock is), on a board
    # that a scripted subject plays again
    from batak.board.client import BoardClient
    from batak.board.virtual import BoardWorld, VirtualBoard, VirtualPort
    from batak.clock import VirtualClock
    from tests.engine.rig import ScriptedSubject

    clock = VirtualClock(3600.0)
    board = VirtualBoard(clock, BoardWorld(seed=4))
    ScriptedSubject(board, np.random.default_rng(4))
    client = BoardClient(lambda: VirtualPort(board, clock), clock)
    client.connect()
    sid2, status = run_section(store, client, "S01", "human", resume=True)
    assert sid2 == sid and status == "complete"
    trials = store.trials()
    assert trials["complete"].astype(bool).all(), trials[["trial_number", "reason"]]
    hits = store.hits()
    assert not (hits["flag"] == "miss").any()
    assert not (store.events()["kind"] == "stray_hit").any()
