"""Engine construction, SQLite connection pragmas, ids, times and error conversion.

Everything that touches the driver directly lives here, so the rest of the store
speaks SQLAlchemy Core only and stays portable to PostgreSQL.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy import event, exc
from sqlalchemy.engine import URL, Engine, make_url

from batak.errors import StoreError

DEFAULT_PATH = "data/study.sqlite"
ENV_VAR = "BATAK_DB"
BUSY_TIMEOUT_MS = 10_000

#: Execution option read by the ``begin`` hook: "IMMEDIATE" for write transactions on
#: SQLite, so that a read-then-write transaction takes the write lock up front and
#: waits on the busy timeout instead of failing with SQLITE_BUSY half way.
BEGIN_MODE = "batak_sqlite_begin"


def new_id() -> str:
    """A client-side UUID, so rows from different rigs can be merged without clashes."""
    return str(uuid.uuid4())


def utc_now() -> str:
    """Host time as an ISO 8601 UTC string with microseconds (sorts as text)."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def resolve_url(url_or_path: str | os.PathLike[str] | None) -> URL:
    """None -> ``$BATAK_DB`` or ``data/study.sqlite``; a plain path -> an SQLite URL."""
    if url_or_path is None:
        url_or_path = os.environ.get(ENV_VAR) or DEFAULT_PATH
    text = os.fspath(url_or_path)
    if "://" in text:
        try:
            url = make_url(text)
        except exc.ArgumentError as err:
            raise StoreError(f"not a database URL: {text!r}") from err
        return supported(url)
    return URL.create("sqlite+pysqlite", database=str(Path(text)))


#: The backends batak is written and tested for; any other URL is refused at open time,
#: before SQLAlchemy tries (and fails with a traceback) to import its driver.
BACKENDS = ("sqlite", "postgresql")


def supported(url: URL) -> URL:
    """The URL itself, or StoreError naming its scheme if it is neither SQLite nor PostgreSQL."""
    if url.get_backend_name() not in BACKENDS:
        raise StoreError(f"unsupported database URL scheme {url.drivername!r} "
                         f"({describe(url)}): use an SQLite path or URL, or PostgreSQL")
    return url


def sqlite_file(url: URL) -> Path | None:
    """The file behind an SQLite URL, or None for memory databases and other backends."""
    if url.get_backend_name() != "sqlite":
        return None
    database = url.database or ""
    if database in ("", ":memory:") or database.startswith("file:"):
        return None
    return Path(database)


def describe(url: URL) -> str:
    """A URL fit for an error message: the file for SQLite, no password otherwise."""
    path = sqlite_file(url)
    return str(path) if path is not None else url.render_as_string(hide_password=True)


def make_engine(url: URL, busy_timeout_ms: int = BUSY_TIMEOUT_MS, durable: bool = True
                ) -> Engine:
    """An engine; on SQLite every connection gets the pragmas batak relies on.

    ``durable`` (the default, and always for real sessions): a commit is on disk before it
    returns (SQLite ``synchronous = FULL``). ``durable=False`` is for simulations, which
    are re-run rather than recovered: commits are atomic and survive a crash or a kill of
    the program, but not a power cut (SQLite WAL ``synchronous = NORMAL``; PostgreSQL
    ``synchronous_commit = off``), and cost no disk flush each."""
    if url.get_backend_name() != "sqlite":
        given = url.query.get("options") or ""  # libpq options already in the URL stay
        given = " ".join(given) if isinstance(given, tuple) else given
        args = {} if durable else {"options": f"{given} -c synchronous_commit=off".strip()}
        return _create(url, pool_pre_ping=True, connect_args=args)
    engine = _create(url, connect_args={"timeout": busy_timeout_ms / 1000})
    _install_sqlite_hooks(engine, busy_timeout_ms, "FULL" if durable else "NORMAL")
    return engine


def _create(url: URL, **kwargs: Any) -> Engine:
    """``sa.create_engine``, with a missing or unknown driver as one StoreError line."""
    try:
        return sa.create_engine(url, **kwargs)
    except (ImportError, exc.NoSuchModuleError) as err:
        raise StoreError(f"no database driver for URL scheme {url.drivername!r} "
                         f"({describe(url)}): {err}") from err


def _install_sqlite_hooks(engine: Engine, busy_timeout_ms: int, synchronous: str = "FULL"
                          ) -> None:
    """Pragmas on every connection, and SQLAlchemy's documented pysqlite transaction fix.

    pysqlite's legacy transaction control emits no BEGIN before DDL or SAVEPOINT, so
    neither is transactional; with ``isolation_level = None`` the driver stays out of
    the way and the ``begin`` hook emits BEGIN itself.
    """

    @event.listens_for(engine, "connect")
    def do_connect(dbapi_connection: sqlite3.Connection, _record: object) -> None:
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        try:
            cursor.execute(f"PRAGMA busy_timeout = {int(busy_timeout_ms)}")
            cursor.execute("PRAGMA foreign_keys = ON")
            cursor.execute("PRAGMA journal_mode = WAL")
            cursor.execute(f"PRAGMA synchronous = {synchronous}")
        finally:
            cursor.close()

    @event.listens_for(engine, "begin")
    def do_begin(conn: sa.Connection) -> None:
        mode = conn.get_execution_options().get(BEGIN_MODE, "")
        conn.exec_driver_sql(f"BEGIN {mode}".strip())


def writer(engine: Engine) -> Engine:
    """The same engine, but its transactions take SQLite's write lock at BEGIN."""
    return engine.execution_options(**{BEGIN_MODE: "IMMEDIATE"})


#: PostgreSQL SQLSTATEs worded the way SQLite words the same failure, so callers and
#: users see one vocabulary whatever the backend ("UNIQUE constraint failed: ...").
_PG_CONSTRAINTS = {"23505": "UNIQUE", "23503": "FOREIGN KEY", "23514": "CHECK",
                   "23502": "NOT NULL"}
#: Lock and serialization failures: retried where the store retries SQLite's busy lock.
PG_RETRYABLE = {"40001": "serialization failure", "40P01": "deadlock detected",
                "55P03": "lock not available", "57014": "statement timeout"}


def sqlstate(err: BaseException) -> str | None:
    """The PostgreSQL SQLSTATE behind an error, or None (SQLite, or no server reply)."""
    orig = getattr(err, "orig", None) or err
    return getattr(orig, "sqlstate", None)


def driver_message(err: BaseException) -> str:
    """The driver's own one-line message, without SQLAlchemy's SQL and parameters."""
    orig = getattr(err, "orig", None) or err
    state = getattr(orig, "sqlstate", None)
    if state in _PG_CONSTRAINTS:
        diag = orig.diag
        name = diag.constraint_name or ""
        if state == "23502" and diag.table_name and diag.column_name:
            name = f"{diag.table_name}.{diag.column_name}"
        return f"{_PG_CONSTRAINTS[state]} constraint failed: {name}".rstrip(": ")
    text = str(orig).strip()
    return text.splitlines()[0] if text else type(orig).__name__


def is_locked(err: BaseException) -> bool:
    if sqlstate(err) in PG_RETRYABLE:
        return True
    message = driver_message(err).lower()
    return "database is locked" in message or "database table is locked" in message


def is_unreachable(err: BaseException) -> bool:
    """A server that cannot be connected to (PostgreSQL: no SQLSTATE, OperationalError)."""
    return isinstance(err, exc.OperationalError) and sqlstate(err) is None \
        and getattr(err, "connection_invalidated", False) is False \
        and "connection" in driver_message(err).lower()


def is_not_a_database(err: BaseException) -> bool:
    message = driver_message(err).lower()
    return "file is not a database" in message or "file is encrypted" in message


@contextlib.contextmanager
def converted(action: str, where: str = "") -> Iterator[None]:
    """Turn driver and SQLAlchemy errors into one-line ``StoreError``s naming the problem."""
    suffix = f" ({where})" if where else ""
    try:
        yield
    except StoreError:
        raise
    except (exc.SQLAlchemyError, sqlite3.Error) as err:
        if is_locked(err):
            state = sqlstate(err)
            why = PG_RETRYABLE[state] if state else "another process holds the write lock"
            raise StoreError(f"database locked while trying to {action}{suffix}: {why}") from err
        if is_unreachable(err):
            raise StoreError(f"cannot reach the database server{suffix} to {action}: "
                             f"{driver_message(err)}") from err
        if is_not_a_database(err):
            raise StoreError(f"not a batak database{suffix}: not an SQLite file") from err
        raise StoreError(f"cannot {action}{suffix}: {driver_message(err)}") from err
