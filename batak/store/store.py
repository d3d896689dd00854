"""The Store: every write and read of the study database goes through it.

Each write method is one short transaction that has committed when the method returns
(``add_hit`` included: the engine commits a hit before arming the next stimulus).
SQLAlchemy and driver errors become ``StoreError`` here, with one-line messages.
"""

from __future__ import annotations

import sqlalchemy as sa

from batak.errors import StoreError
from batak.store import db, migrate
from batak.store import schema as S
from batak.store.session_records import SessionRecords
from batak.store.study_records import SUBJECT_CODE, StudyRecords, sha256_text
from batak.store.table_reads import TableReads
from batak.store.trial_records import TrialRecords


def open_store(url_or_path: str | None = None, create: bool = False, *,
               durable: bool = True) -> Store:
    """Open the study database; with ``create=True`` a new or empty one is migrated to head.

    ``None`` means ``$BATAK_DB`` or ``data/study.sqlite``; a plain path means SQLite;
    any SQLAlchemy URL is accepted. ``durable=False``: simulations only (see
    ``db.make_engine``).
    """
    url = db.resolve_url(url_or_path)
    where = db.describe(url)
    path = db.sqlite_file(url)
    if path is not None:
        if path.is_dir():
            raise StoreError(f"not a batak database: {where} is a directory")
        if not path.exists():
            if not create:
                raise StoreError(f"database file not found: {where} (create it first)")
            path.parent.mkdir(parents=True, exist_ok=True)
    engine = db.make_engine(url, durable=durable)
    try:
        with db.converted("open the database", where):
            migrate.check_schema(engine, where, create)
    except BaseException:
        engine.dispose()
        raise
    return Store(engine, url)


def upgrade(url_or_path: str | None = None, revision: str = "head") -> str:
    """Migrate an existing batak database forward; returns the revision it is at."""
    return migrate.migrate_url(db.resolve_url(url_or_path), revision, migrate.upgrade_to)


def downgrade(url_or_path: str | None, revision: str) -> str:
    """Migrate back to ``revision`` ("base" drops everything); for rollbacks and tests."""
    return migrate.migrate_url(db.resolve_url(url_or_path), revision, migrate.downgrade_to)


class Store(StudyRecords, SessionRecords, TrialRecords, TableReads):
    """The study database (see the module doc and ``schema.py`` for the rules): the records
    of ``study_records``, ``session_records`` and ``trial_records``, the reads of
    ``table_reads``, over ``transactions.Transactions``."""

    def schema_revision(self) -> str | None:
        with self._read("read the schema version") as conn:
            return migrate.current_revision(conn)

    def integrity_check(self) -> str:
        """SQLite's ``PRAGMA integrity_check`` ('ok' when healthy); elsewhere 'ok' once a
        sanity query answers (``batak db check`` goes further)."""
        if self.url.get_backend_name() != "sqlite":
            with self._read("check integrity") as conn:
                conn.execute(sa.select(sa.func.count()).select_from(S.study)).scalar()
            return "ok"
        with self._read("check integrity") as conn:
            rows = conn.exec_driver_sql("PRAGMA integrity_check").scalars().all()
        return "\n".join(rows)


__all__ = ["SUBJECT_CODE", "Store", "downgrade", "open_store", "sha256_text", "upgrade"]
