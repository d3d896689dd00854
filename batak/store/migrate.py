"""Schema versions: Alembic run programmatically from the package's own migrations folder.

No alembic.ini is needed: the Config is built here with ``script_location`` pointing at
``batak/store/migrations``, and env.py is handed the connection to migrate.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import sqlalchemy as sa
from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util.exc import CommandError

from batak.errors import StoreError
from batak.store import db

VERSION_TABLE = "batak_schema_version"
MIGRATIONS = Path(__file__).with_name("migrations")


def alembic_config(connection: sa.Connection | None = None) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    if connection is not None:
        config.attributes["connection"] = connection
    return config


def head_revision() -> str:
    """The newest schema this software knows."""
    heads = ScriptDirectory.from_config(alembic_config()).get_heads()
    if len(heads) != 1:
        raise StoreError(f"batak's migrations have {len(heads)} heads; expected one")
    return heads[0]


def current_revision(connection: sa.Connection) -> str | None:
    """The schema revision recorded in the database, or None if it has none."""
    context = MigrationContext.configure(connection, opts={"version_table": VERSION_TABLE})
    return context.get_current_revision()


def is_known(revision: str) -> bool:
    script = ScriptDirectory.from_config(alembic_config())
    try:
        return script.get_revision(revision) is not None
    except CommandError:
        return False


def upgrade_to(engine: sa.Engine, revision: str = "head") -> None:
    with engine.connect() as connection:
        _run(command.upgrade, connection, revision)


def downgrade_to(engine: sa.Engine, revision: str) -> None:
    with engine.connect() as connection:
        _run(command.downgrade, connection, revision)


def _run(step, connection: sa.Connection, revision: str) -> None:
    try:
        step(alembic_config(connection), revision)
    except CommandError as err:
        raise StoreError(f"cannot migrate to {revision!r}: {err}") from err
    connection.commit()


def migrate_url(url: sa.URL, revision: str, step: Callable[[sa.Engine, str], None]) -> str:
    """Run ``step`` (upgrade_to / downgrade_to) on an existing database at ``url``."""
    where = db.describe(url)
    path = db.sqlite_file(url)
    if path is not None and not path.exists():
        raise StoreError(f"database file not found: {where}")
    engine = db.make_engine(url)
    try:
        with db.converted("migrate the database", where):
            with engine.connect() as conn:
                current = revision_of(conn, where)
            if current is not None and not is_known(current):
                raise newer_error(current)
            step(db.writer(engine), revision)
            with engine.connect() as conn:
                return current_revision(conn) or "base"
    finally:
        engine.dispose()


def revision_of(conn: sa.Connection, where: str) -> str | None:
    """The database's revision; None if it is empty; StoreError if it is someone else's."""
    tables = set(sa.inspect(conn).get_table_names())
    if VERSION_TABLE in tables:
        return current_revision(conn)
    if tables:
        raise StoreError(f"not a batak database: {where} has tables but no batak schema version")
    return None


def newer_error(revision: str) -> StoreError:
    return StoreError(f"database schema {revision} is newer than this batak "
                      f"(knows up to {head_revision()})")


def check_schema(engine: sa.Engine, where: str, create: bool) -> None:
    """Open-time check: migrate an empty database if asked, refuse any other mismatch."""
    with engine.connect() as conn:
        current = revision_of(conn, where)
    head = head_revision()
    if current is None:
        if not create:
            raise StoreError(f"database {where} is empty: not a batak database yet "
                             "(create a study in it with 'batak init')")
        upgrade_to(db.writer(engine), "head")
    elif not is_known(current):
        raise newer_error(current)
    elif current != head:
        raise StoreError(f"database schema {current} is older than this batak ({head}); "
                         "run the upgrade first (batak.store.upgrade / `batak db upgrade`)")
