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
            return make_url(text)
        except exc.ArgumentError as err:
            raise StoreError(f"not a database URL: {text!r}") from err
    return URL.create("sqlite+pysqlite", database=str(Path(text)))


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


def make_engine(url: URL, busy_timeout_ms: int = BUSY_TIMEOUT_MS) -> Engine:
    """An engine; on SQLite every connection gets the pragmas batak relies on."""
    if url.get_backend_name() != "sqlite":
        return sa.create_engine(url, pool_pre_ping=True)
    engine = sa.create_engine(url, connect_args={"timeout": busy_timeout_ms / 1000})
    _install_sqlite_hooks(engine, busy_timeout_ms)
    return engine


def _install_sqlite_hooks(engine: Engine, busy_timeout_ms: int) -> None:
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
            cursor.execute("PRAGMA synchronous = FULL")
        finally:
            cursor.close()

    @event.listens_for(engine, "begin")
    def do_begin(conn: sa.Connection) -> None:
        mode = conn.get_execution_options().get(BEGIN_MODE, "")
        conn.exec_driver_sql(f"BEGIN {mode}".strip())


def writer(engine: Engine) -> Engine:
    """The same engine, but its transactions take SQLite's write lock at BEGIN."""
    return engine.execution_options(**{BEGIN_MODE: "IMMEDIATE"})


def driver_message(err: BaseException) -> str:
    """The driver's own one-line message, without SQLAlchemy's SQL and parameters."""
    orig = getattr(err, "orig", None) or err
    return str(orig).splitlines()[0] if str(orig) else type(orig).__name__


def is_locked(err: BaseException) -> bool:
    message = driver_message(err).lower()
    return "database is locked" in message or "database table is locked" in message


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
            raise StoreError(f"database locked while trying to {action}{suffix}: "
                             "another process holds the write lock") from err
        if is_not_a_database(err):
            raise StoreError(f"not a batak database{suffix}: not an SQLite file") from err
        raise StoreError(f"cannot {action}{suffix}: {driver_message(err)}") from err
