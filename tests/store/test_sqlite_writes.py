"""SQLite writes: the cross-process writer lock, failed inserts, forked children."""

from __future__ import annotations

import multiprocessing

import pytest
import sqlalchemy as sa

from batak.errors import StoreError
from batak.store import open_store
from batak.store.writelock import WriteLock, lock_path
from tests.store.helpers import make_study, make_test


def _try_lock(path: str, queue) -> None:
    import fcntl
    import os

    fd = os.open(path, os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        queue.put("free")
    except BlockingIOError:
        queue.put("held")
    finally:
        os.close(fd)


def _lock_state(path) -> str:
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_try_lock, args=(str(path), queue))
    proc.start()
    proc.join(10)
    return queue.get(timeout=5)


def test_write_lock_is_held_for_the_transaction_only(sqlite_path):
    store = open_store(sqlite_path, create=True)
    try:
        make_study(store)
        path = lock_path(sqlite_path)
        assert path.name == sqlite_path.name + "-lock"
        with store._write("test") as conn:
            conn.execute(sa.select(1))
            assert _lock_state(path) == "held"
        assert _lock_state(path) == "free"
    finally:
        store.close()


def test_write_lock_is_reentrant_and_falls_back_without_a_file(tmp_path):
    lock = WriteLock(tmp_path / "x.sqlite", timeout_s=1)
    with lock, lock:
        assert _lock_state(lock.path) == "held"
    assert _lock_state(lock.path) == "free"
    lock.close()
    nowhere = WriteLock(tmp_path / "missing" / "x.sqlite", timeout_s=1)
    with nowhere:  # the folder does not exist: no lock file, SQLite's locking alone
        pass
    assert not nowhere.path.exists()


def test_a_failed_insert_leaves_nothing_and_the_store_usable(study):
    _, test_id = make_test(study)
    trial = study.start_trial(test_id, 1)
    study.add_hit(trial, 0, "TL", "button", 1, 2, None)
    with pytest.raises(StoreError, match="hit 0 already exists in this trial"):
        study.add_hit(trial, 0, "TM", "button", 3, 4, None)
    with pytest.raises(StoreError, match="FOREIGN KEY"):
        study.add_hit("no-such-trial", 0, "TL", "button", 1, 2, None)
    study.add_hit(trial, 1, "TM", "button", 3, 4, None)
    hits = study.hits()
    assert sorted(hits["target"]) == ["TL", "TM"]


def test_a_ctrl_c_while_waiting_for_the_lock_leaves_it_free(tmp_path):
    """An interrupt during the wait must not leave the lock held by a half-entered caller."""
    import fcntl
    import os
    import signal
    import threading

    lock = WriteLock(tmp_path / "x.sqlite", timeout_s=5)
    holder = os.open(lock.path, os.O_RDWR | os.O_CREAT)
    fcntl.flock(holder, fcntl.LOCK_EX)  # another process's hold, as far as flock can tell

    def interrupt(*_):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGALRM, interrupt)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.05)
        with pytest.raises(KeyboardInterrupt):
            lock.acquire()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    fcntl.flock(holder, fcntl.LOCK_UN)
    os.close(holder)
    got = []
    other = threading.Thread(target=lambda: (lock.acquire(), got.append(_lock_state(lock.path)),
                                             lock.release()))
    other.start()
    other.join(5)
    assert got == ["held"]  # another thread takes it, and really holds the file lock
    lock.close()


def test_a_forked_child_writes_on_connections_of_its_own(sqlite_path):
    import os

    store = open_store(sqlite_path, create=True)
    try:
        make_study(store)
        session_id, _ = make_test(store)
        store.add_event(session_id, "note", {"who": "parent"})
        parents_pool = store.engine.pool  # its idle connections are the parent's
        pid = os.fork()
        if pid == 0:  # the child: exit code 0 only if it wrote on a fresh connection
            ok = 1
            try:
                store.add_event(session_id, "note", {"who": "child"})
                ok = 0 if store.engine.pool is not parents_pool else 3
            finally:
                os._exit(ok)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0
        notes = store.events(session_id)
        assert sorted(notes["detail"].str.contains("child")) == [False, True]
    finally:
        store.close()
