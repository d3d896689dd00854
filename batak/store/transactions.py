"""The Store's transactions: one short write or read each, errors converted on the way out.

``Transactions`` owns the engine, the SQLite write lock and the pool's process, and gives
the record modules (``study_records``, ``session_records``, ``trial_records``,
``table_reads``) ``_write``, ``_read`` and ``_insert``; ``store.Store`` is all of them.
SQLAlchemy and driver errors become ``StoreError`` in ``db.converted``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from typing import Any, Self

import sqlalchemy as sa
from sqlalchemy import exc
from sqlalchemy.engine import URL

from batak.errors import StoreError
from batak.store import db
from batak.store import schema as S
from batak.store.writelock import WriteLock


class Transactions:
    """The database connection of a Store and its transactions."""

    def __init__(self, engine: sa.Engine, url: URL) -> None:
        self._engine = engine
        self._writer = db.writer(engine)
        self.url = url
        self.where = db.describe(url)
        path = db.sqlite_file(url)
        self._lock = (WriteLock(path, db.BUSY_TIMEOUT_MS / 1000) if path is not None
                      else nullcontext())
        self._pid = os.getpid()  # the process the engine's pool belongs to

    # -- lifecycle --------------------------------------------------------------------

    @property
    def engine(self) -> sa.Engine:
        self._own_pool()
        return self._engine

    def close(self) -> None:
        if self._pid == os.getpid():
            self._engine.dispose()
        if isinstance(self._lock, WriteLock):
            self._lock.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _own_pool(self) -> None:
        """In a forked child, a pool of its own before the first use: never a connection
        of the parent's (SQLAlchemy's recipe for os.fork, ``dispose(close=False)``)."""
        if self._pid != os.getpid():
            self._engine.dispose(close=False)
            self._pid = os.getpid()

    @contextmanager
    def _write(self, action: str) -> Iterator[sa.Connection]:
        self._own_pool()
        with db.converted(action, self.where), self._lock, self._writer.begin() as conn:
            yield conn

    @contextmanager
    def _read(self, action: str) -> Iterator[sa.Connection]:
        self._own_pool()
        with db.converted(action, self.where), self._engine.connect() as conn:
            yield conn

    def _insert(self, table: sa.Table, action: str, duplicate: str | None = None,
                **values: Any) -> str:
        """Insert one row in its own transaction; ``duplicate`` names a unique-key clash."""
        unknown = set(values) - set(table.c.keys())
        if unknown:  # parameters name no column: SQLAlchemy would drop them silently
            raise StoreError(f"{table.name} has no column {', '.join(sorted(unknown))}")
        row_id = db.new_id()
        try:
            with self._write(action) as conn:
                conn.execute(table.insert(), {"id": row_id, **values})
        except StoreError as err:
            cause = err.__cause__
            if duplicate and isinstance(cause, exc.IntegrityError) \
                    and is_unique(cause):
                raise StoreError(duplicate) from cause
            raise
        return row_id


def is_unique(err: exc.IntegrityError) -> bool:
    """The driver refused a row for a unique key (SQLite's and PostgreSQL's wordings)."""
    message = db.driver_message(err).lower()
    return "unique" in message or "duplicate key" in message


def check_in(value: str, allowed: tuple[str, ...], what: str) -> None:
    if value not in allowed:
        raise StoreError(f"{what} {value!r} is not one of {', '.join(allowed)}")


def int_or_none(value: int | None) -> int | None:
    return None if value is None else int(value)


def subject_id_of(conn: sa.Connection, code: str) -> str:
    subject_id = conn.execute(sa.select(S.subject.c.id).where(S.subject.c.code == code)).scalar()
    if subject_id is None:
        raise StoreError(f"no subject {code!r} in this database")
    return subject_id

