"""Store test fixtures. ``store_url`` is the one place a database is chosen: it runs
every store test on SQLite and on PostgreSQL (``new_db`` in tests/conftest.py);
SQLite-only tests ask for ``sqlite_path``."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.engine import make_url

from batak.store import Store, open_store
from tests.store.helpers import make_study


@pytest.fixture
def store_url(new_db) -> str:
    return new_db("study")


@pytest.fixture
def sqlite_path(store_url: str) -> Path:
    url = make_url(store_url)
    if url.get_backend_name() != "sqlite":
        pytest.skip("SQLite-specific behaviour")
    return Path(url.database)


@pytest.fixture
def store(store_url: str) -> Iterator[Store]:
    opened = open_store(store_url, create=True)
    yield opened
    opened.close()


@pytest.fixture
def study(store: Store) -> Store:
    make_study(store)
    return store
