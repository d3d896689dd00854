"""Same seed, same simulated study, on SQLite and on PostgreSQL: identical exports.

Two ways: (1) the study simulated twice, once into each backend, from the same seed:
every exported column is equal except the rows' random UUIDs and host wall-clock times,
which no seed fixes; (2) the SQLite study pushed into PostgreSQL: then the exports are
identical in every column, and only the provenance's database path differs.
"""

from __future__ import annotations

import pandas as pd
import pytest

from batak.analysis.export import export_table, read_table
from batak.store import open_store, sync
from tests.store.sync_helpers import rig_study

pytestmark = pytest.mark.pg
TABLES = ("hits", "trials", "stable")
PATH_FIELDS = ("source_database", "exported_at")  # where from, and when exported


def _exports(url: str, out) -> dict[str, tuple[pd.DataFrame, dict]]:
    out.mkdir()
    with open_store(url) as store:
        store.record_unblinding("statistician", "export comparison")
        return {name: read_table(export_table(store, name, "csv", out / f"{name}.csv"))
                for name in TABLES}


def _unseeded(df: pd.DataFrame) -> list[str]:
    return [c for c in df.columns if c.endswith(("_id", "_at")) or c in ("id", "at")]


@pytest.fixture(scope="module")
def studies(pg_server, tmp_path_factory):
    lite = f"sqlite+pysqlite:///{tmp_path_factory.mktemp('lite') / 'study.sqlite'}"
    pg = pg_server.new_database("simulated")
    pushed = pg_server.new_database("pushed")
    for url in (lite, pg):
        rig_study(url, subjects=("S01", "S02"), seed=9)
    sync.push(lite, pushed)
    out = tmp_path_factory.mktemp("exports")
    return {name: _exports(url, out / name)
            for name, url in (("lite", lite), ("pg", pg), ("pushed", pushed))}


@pytest.mark.parametrize("name", TABLES)
def test_same_seed_same_exports(studies, name):
    lite, lite_meta = studies["lite"][name]
    pg, pg_meta = studies["pg"][name]
    assert len(lite) > 0
    drop = _unseeded(lite)
    pd.testing.assert_frame_equal(lite.drop(columns=drop), pg.drop(columns=drop))
    assert {k: v for k, v in lite_meta.items() if k not in PATH_FIELDS} == \
        {k: v for k, v in pg_meta.items() if k not in PATH_FIELDS}


@pytest.mark.parametrize("name", TABLES)
def test_pushed_study_exports_identically(studies, name):
    lite, lite_meta = studies["lite"][name]
    pushed, pushed_meta = studies["pushed"][name]
    pd.testing.assert_frame_equal(lite, pushed)  # every column, ids and times included
    assert lite_meta["source_database"] != pushed_meta["source_database"]
    assert {k: v for k, v in lite_meta.items() if k not in PATH_FIELDS} == \
        {k: v for k, v in pushed_meta.items() if k not in PATH_FIELDS}
