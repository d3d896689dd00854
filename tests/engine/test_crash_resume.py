"""A real subprocess killed with SIGKILL mid-session, then resumed."""

import signal
import subprocess
import sys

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
