"""Opening, creating and refusing databases; pragmas on every connection."""

from __future__ import annotations

import re
import sqlite3
import threading
from pathlib import Path

import pytest

from batak.errors import StoreError
from batak.store import open_store, upgrade
from batak.store.db import resolve_url
from batak.store.migrate import VERSION_TABLE, head_revision


def test_create_then_reopen_keeps_data(store_url: str) -> None:
    with open_store(store_url, create=True) as store:
        store.create_study("s", "protocol", seed=7)
        assert store.schema_revision() == head_revision()
    with open_store(store_url) as store:
        study = store.study()
    assert study is not None and study.seed == 7 and study.protocol_text == "protocol"
    assert len(study.protocol_sha256) == 64


def test_create_on_existing_database_is_harmless(store_url: str) -> None:
    with open_store(store_url, create=True) as store:
        store.create_study("s", "p", seed=1)
    with open_store(store_url, create=True) as store:
        assert store.study().name == "s"


def test_pragmas_on_every_connection(store, sqlite_path: Path) -> None:
    seen = []

    def look() -> None:
        with store.engine.connect() as conn:
            seen.append(tuple(conn.exec_driver_sql(f"PRAGMA {p}").scalar()
                              for p in ("foreign_keys", "journal_mode", "synchronous",
                                        "busy_timeout")))

    # Several connections at once (each a new pooled DBAPI connection), from threads.
    held = [store.engine.connect() for _ in range(3)]
    threads = [threading.Thread(target=look) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for conn in held:
        seen.append(tuple(conn.exec_driver_sql(f"PRAGMA {p}").scalar()
                          for p in ("foreign_keys", "journal_mode", "synchronous",
                                    "busy_timeout")))
        conn.close()
    assert len(seen) == 7
    assert all(s[:3] == (1, "wal", 2) and s[3] > 0 for s in seen)


def test_a_simulation_store_commits_without_a_flush_each(store_url: str) -> None:
    """durable=False (simulations): SQLite WAL with synchronous=NORMAL, PostgreSQL with
    synchronous_commit=off; a commit is still atomic and visible to the next connection,
    it is only not flushed to disk one by one. The default stays durable."""
    sqlite = store_url.startswith("sqlite")
    ask = "PRAGMA synchronous" if sqlite else "SHOW synchronous_commit"
    with open_store(store_url, create=True, durable=False) as store:
        store.create_study("s", "p", seed=3)
        with store.engine.connect() as conn:
            assert conn.exec_driver_sql(ask).scalar() == (1 if sqlite else "off")
            if sqlite:
                assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
    with open_store(store_url) as store:
        assert store.study().seed == 3
        with store.engine.connect() as conn:
            assert conn.exec_driver_sql(ask).scalar() == (2 if sqlite else "on")


def test_savepoint_rollback_is_real(store) -> None:
    """The pysqlite BEGIN fix: a nested transaction rolls back alone."""
    from batak.store import schema as S
    with store.engine.begin() as conn:
        conn.execute(S.unblinding.insert().values(id="u1", who="a", at="t", reason="r",
                                                  scope="s"))
        nested = conn.begin_nested()
        conn.execute(S.unblinding.insert().values(id="u2", who="a", at="t", reason="r",
                                                  scope="s"))
        nested.rollback()
    assert [u.id for u in store.unblindings()] == ["u1"]


def test_missing_file_is_not_created(tmp_path: Path) -> None:
    path = tmp_path / "nope.sqlite"
    with pytest.raises(StoreError, match="file not found"):
        open_store(str(path))
    assert not path.exists()


def test_garbage_file_is_not_a_batak_database(tmp_path: Path) -> None:
    path = tmp_path / "junk.sqlite"
    path.write_bytes(b"definitely not sqlite " * 100)
    with pytest.raises(StoreError, match="not a batak database"):
        open_store(str(path))


def test_foreign_sqlite_database_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.sqlite"
    with sqlite3.connect(path) as conn:
        conn.execute("CREATE TABLE t (x)")
    with pytest.raises(StoreError, match="not a batak database"):
        open_store(str(path))
    with pytest.raises(StoreError, match="not a batak database"):
        open_store(str(path), create=True)


def test_empty_database_needs_create(tmp_path: Path) -> None:
    path = tmp_path / "empty.sqlite"
    sqlite3.connect(path).close()
    with pytest.raises(StoreError, match="empty"):
        open_store(str(path))
    with open_store(str(path), create=True) as store:
        assert store.schema_revision() == head_revision()


def test_newer_schema_is_refused_with_both_versions(store_url: str, sqlite_path: Path) -> None:
    open_store(store_url, create=True).close()
    with sqlite3.connect(sqlite_path) as conn:
        conn.execute(f"UPDATE {VERSION_TABLE} SET version_num = '9999'")
    message = re.escape(f"database schema 9999 is newer than this batak "
                        f"(knows up to {head_revision()})")
    with pytest.raises(StoreError, match=message):
        open_store(store_url)
    with pytest.raises(StoreError, match="newer"):
        upgrade(store_url)


def test_default_location_and_env_override(monkeypatch: pytest.MonkeyPatch,
                                           tmp_path: Path) -> None:
    monkeypatch.delenv("BATAK_DB", raising=False)
    assert resolve_url(None).database == "data/study.sqlite"
    monkeypatch.setenv("BATAK_DB", str(tmp_path / "env.sqlite"))
    with open_store(None, create=True) as store:
        assert store.where == str(tmp_path / "env.sqlite")
    assert (tmp_path / "env.sqlite").exists()


def test_plain_path_and_url_are_the_same_database(tmp_path: Path) -> None:
    path = tmp_path / "both.sqlite"
    with open_store(str(path), create=True) as store:
        store.create_study("s", "p", seed=3)
    with open_store(f"sqlite:///{path}") as store:
        assert store.study().seed == 3


def test_locked_database_is_reported_as_locked(store_url: str, sqlite_path: Path) -> None:
    from batak.store import db
    with open_store(store_url, create=True) as store:
        store.create_study("s", "p", seed=1)
    engine = db.make_engine(resolve_url(store_url), busy_timeout_ms=50)
    from batak.store.store import Store
    blocked = Store(engine, resolve_url(store_url))
    holder = sqlite3.connect(sqlite_path, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        with pytest.raises(StoreError, match="database locked"):
            blocked.add_subject("S09", 0.6, 0.3, 0.3)
    finally:
        holder.execute("ROLLBACK")
        holder.close()
        blocked.close()


def test_errors_survive_pickling() -> None:
    """A demo worker's error is pickled to the parent; every error class must survive it."""
    import pickle

    from batak import errors

    made = {errors.BoardNack: ("boom", 7), errors.SessionStopped: ("boom", 7),
            errors.ActuatorFault: (2, "overload", "shoulder pitch")}
    for cls in vars(errors).values():
        if isinstance(cls, type) and issubclass(cls, errors.BatakError):
            e = cls(*made.get(cls, ("boom",)))
            back = pickle.loads(pickle.dumps(e))
            assert type(back) is cls and str(back) == str(e)
            assert str(back) == ("actuator 3 (shoulder pitch): overload"
                                 if cls is errors.ActuatorFault else "boom")
            assert getattr(back, "code", None) == getattr(e, "code", None)
            assert back.exit_code == e.exit_code


def test_an_insert_naming_no_column_is_refused(store) -> None:
    from batak.store import schema as S

    with pytest.raises(StoreError, match="event has no column bogus"):
        store._insert(S.event, "record an event", session_id=None, bogus=1)
