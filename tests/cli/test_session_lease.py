"""One host at a time per subject: the session lease, through the CLI and the library.

The CLI tests run two real ``batak`` processes on one study; the library tests take
leases as other hosts would (another machine is another ``Holder``) and run on SQLite
and PostgreSQL (``new_db``).
"""

import signal
import socket
import time

import pytest

from batak.errors import LeaseHeld, LeaseLost
from batak.store import open_store
from batak.store.lease import Holder, SessionLease, expired
from tests.cli.terminal import session, study, to_first_trial
from tests.engine.rig import make_rig


def until(condition, timeout: float = 30.0) -> None:
    """Wait on a condition (the database's clock passing a lease's end)."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "the condition never held"
        time.sleep(0.05)


def refused(db: str, command: str = "resume", section: str = "human") -> str:
    """A second host's attempt: its one line, exit 5, nothing run."""
    with session(db, command, section=section) as term:
        code, out = term.finish()
    lines = [x for x in out.splitlines() if x.strip()]
    assert code == 5 and len(lines) == 1, out
    return lines[0]


def second_host_story(db: str) -> None:
    with session(db) as first:
        to_first_trial(first)
        line = refused(db)  # the same subject and section from a second host
        assert f"host {socket.gethostname()} pid {first.proc.pid}" in line
        assert "subject S01 is in use" in line and "human section since" in line
        assert "expires" in line
        # the same subject's other section, on another rig, at the same time
        assert f"pid {first.proc.pid}" in refused(db, "run", section="robot")
        first.signal(signal.SIGKILL)
        first.proc.wait(timeout=20)
    # after a kill -9 the dead host's lease is no obstacle (its pid is gone on this machine)
    with session(db, "resume") as term:
        term.frame("Seq  trial 1 of 3  (no. 2)")
        term.type("ay")
        term.finish()
    store = open_store(db)
    trials = store.trials()
    assert list(trials["trial_number"]) == [1, 2]  # the refused hosts wrote nothing
    assert len(store.table("session_resume")) == 1


def test_a_second_host_is_refused_while_the_first_runs(tmp_path):
    second_host_story(study(tmp_path))


def test_a_lease_of_another_machine_holds_until_it_expires(tmp_path):
    db = study(tmp_path)
    store = open_store(db)
    other = SessionLease(store, "S01", "human", Holder("rig-b", 4242, "another-machine"),
                         length_s=6.0)
    other.acquire()  # rig B took the subject, then lost its power (it never renews)
    line = refused(db, "run")  # (well within the 6 s)
    assert "host rig-b pid 4242" in line and "run this again then" in line
    until(lambda: expired(store, "S01"))
    with session(db) as term:
        term.wait_for("Read to the subject")
        term.type("ay")
        assert term.finish()[0] == 1
    with pytest.raises(LeaseLost, match="taken by another host"):
        other.renew(float("inf"))


def holder(name: str, pid: int = 4242) -> Holder:
    return Holder(name, pid, f"machine-{name}")


def test_lease_rules_on_both_backends(new_db):
    store, *_ = make_rig(new_db("lease"))
    a = SessionLease(store, "S01", "human", holder("rig-a"), length_s=1.0)
    b = SessionLease(store, "S01", "robot", holder("rig-b"), length_s=1.0)
    a.acquire()
    with pytest.raises(LeaseHeld, match="host rig-a pid 4242 has run its human section"):
        b.acquire()
    SessionLease(store, "S02", "human", holder("rig-b")).acquire()  # another subject: free
    a.renew(0.0)
    a.release()
    b.acquire()  # released: free at once
    until(lambda: expired(store, "S01"))  # b never renews
    a.acquire()  # expired: taken over
    with pytest.raises(LeaseLost):
        b.renew(0.0)
    # this machine's dead process: its lease is free before it expires
    here = SessionLease(store, "S03", "human", length_s=3600)
    dead = Holder(here.holder.host, 2**22 + 12345, here.holder.machine)
    SessionLease(store, "S03", "human", dead, length_s=3600).acquire()
    here.acquire()
    with pytest.raises(LeaseHeld, match=f"pid {here.holder.pid}"):
        SessionLease(store, "S03", "robot").acquire()  # this live process holds it
