"""One writer at a time on an SQLite file, woken at once instead of by SQLite's backoff.

SQLite serialises writers itself: a second ``BEGIN IMMEDIATE`` waits in the busy handler,
which sleeps 1, 2, 5, 10 ... ms between tries. Writers here hold the lock for a fraction
of a millisecond (a hit, a sample block), so processes that share a file (the demo's
workers, a session and a ``batak db`` command) lose most of each wait to oversleeping.
An advisory ``flock`` on ``<file>-lock``, taken just before BEGIN and released just after
COMMIT, queues them with fine-grained polling instead. SQLite stays the authority: the
lock only orders writers, and without it (no ``fcntl``, a lock file that cannot be made,
a holder past the busy timeout) writes go on under SQLite's own locking.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

try:
    import fcntl
except ImportError:  # not on Windows: SQLite's busy handler alone
    fcntl = None  # type: ignore[assignment]

POLL_FIRST_S = 50e-6
POLL_MAX_S = 1e-3


def lock_path(db_file: Path) -> Path:
    """``study.sqlite`` -> ``study.sqlite-lock``, next to SQLite's ``-wal`` and ``-shm``."""
    return db_file.with_name(db_file.name + "-lock")


class WriteLock:
    """A re-entrant, cross-process writer lock for one SQLite file (see the module doc).

    Threads of one process take turns on an ``RLock`` first (a ``flock`` is held per open
    file, so it would not tell them apart); the outermost holder takes the ``flock``.
    """

    def __init__(self, db_file: Path, timeout_s: float) -> None:
        self.db_file = db_file
        self.path = lock_path(db_file)
        self.timeout_s = timeout_s
        self._thread = threading.RLock()
        self._depth = 0
        self._fd: int | None = None
        self._pid = -1
        self._usable = fcntl is not None

    def _file(self) -> int | None:
        if self._pid != os.getpid():  # a forked child must not share its parent's lock
            self._fd, self._pid = None, os.getpid()
        if self._fd is None and self._usable:
            try:
                self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
            except OSError:
                self._usable = False  # e.g. a read-only folder: SQLite's locking alone
                return None
            try:  # whoever may write the database may take the lock
                os.fchmod(self._fd, os.stat(self.db_file).st_mode & 0o666)
            except OSError:
                pass
        return self._fd

    def acquire(self) -> None:
        """Take the lock; past ``timeout_s`` without it, go on under SQLite's own busy
        timeout (which then words the "database locked" error)."""
        self._thread.acquire()
        self._depth += 1
        if self._depth > 1:
            return
        try:
            self._take_file_lock()
        except BaseException:  # e.g. Ctrl-C while waiting: not held, by anyone
            self._depth -= 1
            self._thread.release()
            raise

    def _take_file_lock(self) -> None:
        fd = self._file()
        if fd is None:
            return
        deadline = time.monotonic() + self.timeout_s
        pause = POLL_FIRST_S
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    return
                time.sleep(pause)
                pause = min(pause * 2, POLL_MAX_S)
            except OSError:
                self._usable = False  # a file system without flock
                return

    def release(self) -> None:
        try:
            if self._depth == 1 and self._fd is not None and self._pid == os.getpid():
                try:
                    fcntl.flock(self._fd, fcntl.LOCK_UN)
                except OSError:
                    pass
        finally:
            self._depth -= 1
            self._thread.release()

    def close(self) -> None:
        if self._fd is not None and self._pid == os.getpid():
            os.close(self._fd)
        self._fd = None

    def __enter__(self) -> WriteLock:
        self.acquire()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.release()


__all__ = ["WriteLock", "lock_path"]
