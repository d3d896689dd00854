"""One-row transactions on an SQLite file without SQLAlchemy's execution layer.

The engine commits every hit and stimulus before it arms the next one, so a session is
thousands of one-row transactions; through SQLAlchemy each costs a pool checkout, event
hooks and result handling, several times SQLite's own work. ``SqliteInserter`` keeps one
connection of the engine's pool (so the pragmas of ``db.make_engine`` apply) and runs
``BEGIN IMMEDIATE; INSERT ...; COMMIT`` on it directly. The SQL and the columns' bind
processors come from the SQLAlchemy table, so what is stored is what SQLAlchemy would
store; errors are the driver's own and go through ``db.converted`` like any other.
"""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import Any

import sqlalchemy as sa


class SqliteInserter:
    """Insert single rows, each in its own committed transaction, under ``lock``."""

    def __init__(self, engine: sa.Engine, lock: AbstractContextManager) -> None:
        self._engine = engine
        self._lock = lock
        self._fairy: Any = None
        self._pid = os.getpid()  # the process the engine (and its pool) belongs to
        self._plans: dict[tuple[str, tuple[str, ...]], tuple[str, list[Callable | None]]] = {}

    def _connection(self) -> sqlite3.Connection:
        if self._pid != os.getpid():  # a forked child: never a connection of the parent's
            self._engine.dispose(close=False)  # (SQLAlchemy's recipe: a pool of its own)
            self._fairy, self._pid = None, os.getpid()
        if self._fairy is None:
            self._fairy = self._engine.raw_connection()
        return self._fairy.driver_connection

    def _plan(self, table: sa.Table, columns: tuple[str, ...]):
        key = (table.name, columns)
        plan = self._plans.get(key)
        if plan is None:
            dialect = self._engine.dialect
            quote = dialect.identifier_preparer.quote
            sql = (f"INSERT INTO {quote(table.name)} ({', '.join(quote(c) for c in columns)}) "
                   f"VALUES ({', '.join('?' * len(columns))})")
            procs = [table.c[c].type._cached_bind_processor(dialect) for c in columns]
            plan = self._plans[key] = (sql, procs)
        return plan

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """A write transaction on the kept connection: committed on leaving, else rolled back."""
        with self._lock:
            con = self._connection()
            try:
                con.execute("BEGIN IMMEDIATE")
                yield con
                con.execute("COMMIT")
            except BaseException:
                self._abandon(con)
                raise

    def add(self, con: sqlite3.Connection, table: sa.Table, values: dict[str, Any]) -> None:
        """Insert one row inside ``transaction()``."""
        sql, procs = self._plan(table, tuple(values))
        con.execute(sql, tuple(v if p is None or v is None else p(v)
                               for v, p in zip(values.values(), procs, strict=True)))

    def insert(self, table: sa.Table, values: dict[str, Any]) -> None:
        """One row in its own transaction, committed when this returns (or nothing of it)."""
        with self.transaction() as con:
            self.add(con, table, values)

    def _abandon(self, con: sqlite3.Connection) -> None:
        """Roll back what a failed insert began; a connection that cannot is dropped."""
        try:
            if con.in_transaction:
                con.execute("ROLLBACK")
        except sqlite3.Error:
            fairy, self._fairy = self._fairy, None
            fairy.invalidate()

    def close(self) -> None:
        if self._fairy is not None and self._pid == os.getpid():
            self._fairy.close()
        self._fairy = None


__all__ = ["SqliteInserter"]
