"""Test-wide set-up: temporary files on tmpfs, and the study database as a parameter.

Study databases run with synchronous=FULL, so every commit is an fsync; on tmpfs an
fsync costs nothing, which keeps whole simulated studies fast. Crash tests kill
processes, which tmpfs survives like any disk (power loss is not tested here).

Databases: tests that take ``db_backend`` (directly or through ``new_db``) run once on
SQLite and once on PostgreSQL. The PostgreSQL server is named by ``$BATAK_TEST_PG``
(an SQLAlchemy URL of a database whose user may CREATE DATABASE; `.ci/pg-start`
starts one). Without a reachable server those runs are skipped with the reason,
except in CI (``CI=true``), where a missing server fails them.

Parallel runs (pytest-xdist, ``-n auto`` in pyproject's addopts): each worker gets its own
folder under the run's tmpfs folder, and tests share no file, port or database; the
firmware tests, which build into ``firmware/build/`` in the checkout, run in one worker
(``xdist_group``). numba's cache is written atomically by each process that compiles.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from collections.abc import Callable, Iterator

import pytest
import sqlalchemy as sa
from hypothesis import settings
from sqlalchemy.engine import make_url

# Property tests assert behaviour, never speed: no per-example deadline (hypothesis's 200 ms
# failed the kinematics round trips on a loaded two-core machine, where numba compiles on
# the first call).
settings.register_profile("batak", deadline=None)
settings.load_profile("batak")

PG_ENV = "BATAK_TEST_PG"
BACKENDS = ("sqlite", "postgresql")


_SHM_BASETEMP: list[str] = []


def pytest_configure(config):
    shm = "/dev/shm"
    if config.option.basetemp is None and os.path.isdir(shm) and os.access(shm, os.W_OK):
        config.option.basetemp = tempfile.mkdtemp(prefix="batak-pytest-", dir=shm)
        _SHM_BASETEMP.append(config.option.basetemp)
    config.addinivalue_line("markers", "pg: needs a PostgreSQL server ($BATAK_TEST_PG)")
    config.addinivalue_line(
        "markers", "slow: a long end-to-end or firmware run, left out of the default run "
        "(pyproject's -m 'not slow'); `-m slow` runs them, `-m ''` everything, as .ci/run does")


def pytest_unconfigure(config):
    """tmpfs is memory: the run's files go with it (``BATAK_KEEP_TMP=1`` keeps them)."""
    if not os.environ.get("BATAK_KEEP_TMP"):
        for path in _SHM_BASETEMP:
            shutil.rmtree(path, ignore_errors=True)


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


class PgServer:
    """The test server: creates one fresh database per request, drops them at the end."""

    def __init__(self, url: str) -> None:
        self.url = make_url(url)
        self._admin = sa.create_engine(self.url, isolation_level="AUTOCOMMIT",
                                       poolclass=sa.pool.NullPool)
        self._made: list[str] = []

    def ping(self) -> None:
        with self._admin.connect() as conn:
            conn.execute(sa.text("SELECT 1"))

    def new_database(self, name: str = "t") -> str:
        db = f"batak_{''.join(c for c in name.lower() if c.isalnum())[:20]}_{uuid.uuid4().hex[:10]}"
        with self._admin.connect() as conn:
            conn.exec_driver_sql(f'CREATE DATABASE "{db}"')
        self._made.append(db)
        return self.url.set(database=db).render_as_string(hide_password=False)

    def close(self) -> None:
        with self._admin.connect() as conn:
            for db in self._made:
                conn.exec_driver_sql(f'DROP DATABASE IF EXISTS "{db}" WITH (FORCE)')
        self._admin.dispose()


def _unavailable(reason: str) -> None:
    if in_ci():
        pytest.fail(f"PostgreSQL tests cannot run in CI: {reason}", pytrace=False)
    pytest.skip(f"no PostgreSQL server: {reason}")


@pytest.fixture(scope="session")
def pg_server() -> Iterator[PgServer]:
    """The PostgreSQL server of ``$BATAK_TEST_PG`` (skip outside CI if unreachable)."""
    url = os.environ.get(PG_ENV)
    if not url:
        _unavailable(f"${PG_ENV} is not set (start one with `eval \"$(.ci/pg-start)\"`)")
    try:
        import psycopg  # noqa: F401
    except ImportError:
        _unavailable("psycopg is not installed")
    server = PgServer(url)
    try:
        server.ping()
    except sa.exc.SQLAlchemyError as err:
        _unavailable(f"{server.url.render_as_string(hide_password=True)} is not reachable: "
                     f"{str(getattr(err, 'orig', err)).splitlines()[0]}")
    yield server
    server.close()


@pytest.fixture(scope="session", params=BACKENDS)
def db_backend(request) -> str:
    """'sqlite' or 'postgresql': every test using it runs on both."""
    if request.param == "postgresql":
        request.getfixturevalue("pg_server")
    return request.param


@pytest.fixture(scope="session")
def new_db(db_backend: str, tmp_path_factory,
           request) -> Callable[[str], str]:
    """A factory of fresh, empty study database URLs on the test's backend.

    ``new_db("study")`` -> an SQLite file URL in a new temp dir, or a new PostgreSQL
    database; both are empty (``open_store(url, create=True)`` migrates them).
    """
    if db_backend == "postgresql":
        server = request.getfixturevalue("pg_server")
        return server.new_database

    def sqlite_url(name: str = "study") -> str:
        return f"sqlite+pysqlite:///{tmp_path_factory.mktemp(name) / (name + '.sqlite')}"

    return sqlite_url
