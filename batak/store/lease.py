"""One host at a time per subject: a lease in the study database that a live host renews.

A host that runs a session of a subject (either section) holds the subject's
``session_lease`` row. It renews the row every ``RENEW_S`` while it runs; a second
host (another process, or another machine sharing a PostgreSQL study) is refused
with one line naming the holder, its process and since when. The lease ends when its
holder releases it, or ``LEASE_S`` after its last renewal: a host that died (a kill -9,
a power cut, a lost network) needs nothing else. On the holder's own machine a dead
process is seen at once (its pid is gone), so a resume after a crash need not wait.

Times are the database server's clock (epoch seconds), so hosts whose clocks differ
agree on when a lease expires. ``$BATAK_LEASE_S`` sets the lease length (seconds).
"""

from __future__ import annotations

import os
import socket
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime

import sqlalchemy as sa
from sqlalchemy import exc

from batak.errors import LeaseHeld, LeaseLost, StoreError
from batak.store import db
from batak.store import schema as S

LEASE_S = 15.0
"""How long a lease holds after its last renewal (a dead host's subject is free then)."""
ENV_VAR = "BATAK_LEASE_S"


@dataclass(frozen=True, slots=True)
class Holder:
    """Who holds a lease. ``machine`` tells whether ``pid`` can be checked from here."""

    host: str
    pid: int
    machine: str


def this_process() -> Holder:
    """This process: host name, pid, and the machine (boot and pid namespace) it runs in."""
    parts = []
    try:
        with open("/proc/sys/kernel/random/boot_id", encoding="ascii") as f:
            parts.append(f.read().strip())
    except OSError:  # not Linux: the host name alone
        pass
    try:
        parts.append(os.readlink("/proc/self/ns/pid"))
    except OSError:
        pass
    host = socket.gethostname() or "unknown-host"
    return Holder(host, os.getpid(), "/".join(parts) or host)


def lease_s() -> float:
    """The lease length: ``$BATAK_LEASE_S`` or ``LEASE_S``."""
    text = os.environ.get(ENV_VAR)
    if not text:
        return LEASE_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.5 <= value <= 3600:
        raise StoreError(f"${ENV_VAR} is {text!r}; expected seconds from 0.5 to 3600")
    return value


def _db_now(conn: sa.Connection) -> float:
    """The database server's clock, epoch seconds (SQLite: this machine's)."""
    if conn.dialect.name == "postgresql":
        query = sa.text("SELECT EXTRACT(EPOCH FROM clock_timestamp())")
    else:
        query = sa.text("SELECT (julianday('now') - 2440587.5) * 86400.0")
    return float(conn.execute(query).scalar())


def _utc(seconds: float) -> str:
    return datetime.fromtimestamp(seconds, UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def _alive_here(holder: Holder, row) -> bool | None:
    """Whether the row's process is alive, if it ran on this machine; None if unknowable."""
    if row.machine != holder.machine:
        return None
    try:
        os.kill(int(row.pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


class SessionLease:
    """The lease of one subject for one host; ``acquire`` first, ``renew`` while running."""

    def __init__(self, store, subject: str, section: str, holder: Holder | None = None,
                 length_s: float | None = None) -> None:
        self.store = store
        self.subject = subject
        self.section = section
        self.holder = holder or this_process()
        self.length_s = lease_s() if length_s is None else length_s
        self.renew_s = self.length_s / 5
        self.token = str(uuid.uuid4())
        self.held = False
        self._next_renew = -float("inf")

    def acquire(self) -> None:
        """Take the subject's lease, or LeaseHeld naming the live holder (one line)."""
        for attempt in range(2):
            try:
                self._acquire()
                return
            except StoreError as err:  # two hosts inserting at once (PostgreSQL): re-read
                if attempt or not isinstance(err.__cause__, exc.IntegrityError) \
                        or isinstance(err, LeaseHeld):
                    raise

    def _acquire(self) -> None:
        lease, h = S.session_lease, self.holder
        with self.store._write("take the session lease") as conn:
            subject_id = conn.execute(sa.select(S.subject.c.id).where(
                S.subject.c.code == self.subject)).scalar()
            if subject_id is None:
                raise StoreError(f"unknown subject {self.subject!r}: add it with "
                                 "'batak subject add'")
            now = _db_now(conn)
            row = conn.execute(sa.select(lease).where(lease.c.subject_id == subject_id)
                               .with_for_update()).first()
            values = {"section": self.section, "token": self.token, "host": h.host,
                      "pid": h.pid, "machine": h.machine, "since_s": now, "renewed_s": now,
                      "expires_s": now + self.length_s}
            if row is None:
                conn.execute(lease.insert().values(id=db.new_id(), subject_id=subject_id,
                                                   **values))
            else:
                if row.expires_s > now and _alive_here(h, row) is not False:
                    raise LeaseHeld(self._held_line(row, now))
                conn.execute(lease.update().where(lease.c.id == row.id).values(**values))
        self.held = True
        self._next_renew = -float("inf")

    def _held_line(self, row, now: float) -> str:
        return (f"subject {self.subject} is in use: host {row.host} pid {row.pid} has run its "
                f"{row.section} section since {_utc(row.since_s)} (lease renewed "
                f"{max(now - row.renewed_s, 0):.0f} s ago); if that host died, its lease "
                f"expires {max(row.expires_s - now, 0):.0f} s from now: run this again then")

    def renew(self, host_now: float) -> None:
        """Renew when due (``host_now``: any monotonic host clock); LeaseLost if taken."""
        if not self.held or host_now < self._next_renew:
            return
        lease = S.session_lease
        with self.store._write("renew the session lease") as conn:
            now = _db_now(conn)
            done = conn.execute(lease.update().where(lease.c.token == self.token)
                                .values(renewed_s=now, expires_s=now + self.length_s))
        if done.rowcount != 1:
            self.held = False
            raise LeaseLost(f"this host's lease on subject {self.subject} was taken by "
                            "another host (it was not renewed in time); the session stops "
                            "here and can be resumed")
        self._next_renew = host_now + self.renew_s

    def release(self) -> None:
        """Give the lease up (a host that ends normally, or stops on an error)."""
        if not self.held:
            return
        self.held = False
        lease = S.session_lease
        with self.store._write("release the session lease") as conn:
            conn.execute(lease.delete().where(lease.c.token == self.token))

    def __enter__(self) -> SessionLease:
        self.acquire()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.release()


def expired(store, subject: str) -> bool:
    """True when no live lease holds the subject (by the database's clock)."""
    lease = S.session_lease
    with store._read("read the session lease") as conn:
        row = conn.execute(sa.select(lease.c.expires_s).join(
            S.subject, S.subject.c.id == lease.c.subject_id).where(
            S.subject.c.code == subject)).first()
        return row is None or row.expires_s <= _db_now(conn)


__all__ = ["LEASE_S", "Holder", "SessionLease", "expired",
           "this_process"]
