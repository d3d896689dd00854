"""Alembic migrations shipped in the package: upgrade, downgrade, and agreement with schema.py."""

from __future__ import annotations

import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext

from batak.store import downgrade, open_store, upgrade
from batak.store import schema as S
from batak.store.db import make_engine, resolve_url
from batak.store.migrate import VERSION_TABLE, head_revision


def _tables(url: str) -> set[str]:
    engine = make_engine(resolve_url(url))
    try:
        return set(sa.inspect(engine).get_table_names()) - {VERSION_TABLE}
    finally:
        engine.dispose()


def test_upgrade_creates_every_table(store_url: str) -> None:
    open_store(store_url, create=True).close()
    assert _tables(store_url) == set(S.metadata.tables)


def test_migrated_schema_matches_schema_module(store_url: str) -> None:
    open_store(store_url, create=True).close()
    engine = make_engine(resolve_url(store_url))
    try:
        with engine.connect() as conn:
            context = MigrationContext.configure(conn, opts={"version_table": VERSION_TABLE})
            assert compare_metadata(context, S.metadata) == []
    finally:
        engine.dispose()


def test_downgrade_then_upgrade_round_trip(store_url: str) -> None:
    with open_store(store_url, create=True) as store:
        store.create_study("s", "p", seed=1)
    assert downgrade(store_url, "base") == "base"
    assert _tables(store_url) == set()
    assert upgrade(store_url) == head_revision()
    assert _tables(store_url) == set(S.metadata.tables)
    with open_store(store_url) as store:
        assert store.study() is None  # a downgrade to base drops the data with the tables
        store.create_study("again", "p", seed=2)
        assert store.study().name == "again"
