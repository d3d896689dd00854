"""``batak db check``: a healthy study passes; each kind of damage is one clear problem line."""

from __future__ import annotations

import sqlite3

import sqlalchemy as sa

from batak.store import downgrade, open_store
from batak.store import schema as S
from batak.store.check import check_database
from batak.store.migrate import head_revision
from tests.store.helpers import make_study


def _raw(store_url: str, *statements) -> None:
    """Write around the store, and around foreign keys."""
    with open_store(store_url) as store:
        if store.url.get_backend_name() == "sqlite":
            raw = sqlite3.connect(store.url.database, isolation_level=None)
            try:
                raw.execute("PRAGMA foreign_keys = OFF")
                for statement in statements:
                    raw.execute(str(statement.compile(dialect=store.engine.dialect,
                                                      compile_kwargs={"literal_binds": True})))
            finally:
                raw.close()
            return
        with store.engine.begin() as conn:
            conn.exec_driver_sql("SET LOCAL session_replication_role = replica")
            for statement in statements:
                conn.execute(statement)


def test_a_healthy_study_passes(study, store_url):
    study.claim_allocation("S01")
    result = check_database(store_url)
    assert result.ok, result.problems
    assert any(f.startswith(f"schema: {head_revision()}") for f in result.facts)
    assert "blinding key: 2 codes, sealed" in result.facts


def test_an_edited_blinding_key_breaks_the_seal(study, store_url):
    _raw(store_url, S.blinding_key.update().where(S.blinding_key.c.code == "A")
         .values(mapping="task3d"))
    assert check_database(store_url).problems == [
        "blinding key: altered since it was written (its rows no longer match the seal)"]


def test_a_deleted_blinding_key_is_reported(study, store_url):
    _raw(store_url, S.blinding_key.delete())
    problems = check_database(store_url).problems
    assert "blinding key: missing (the study has no code -> mapping key)" in problems


def test_orphan_rows_name_table_and_column(study, store_url):
    _raw(store_url, S.allocation_claim.insert().values(
        id="claim-1", allocation_id="no-such-slot",
        subject_id=sa.select(S.subject.c.id).where(S.subject.c.code == "S01").scalar_subquery(),
        claimed_at="2026-01-01T00:00:00+00:00"))
    problems = check_database(store_url).problems
    assert ("orphans: 1 allocation_claim row(s) whose allocation_id has no allocation.id "
            "(first: claim-1)") in problems


def test_an_unbalanced_allocation_is_reported(store, store_url):
    store.create_study("s", "p", seed=1)
    store.create_blinding_key({"A": "joint", "B": "task"})
    store.write_allocation([["A", "B"], ["A", "B"], ["B"]], seed=1)
    problems = check_database(store_url).problems
    assert problems == [
        "allocation: slot 3 order B is not a permutation of the study's codes"]


def test_an_unbalanced_block_is_reported(store, store_url):
    store.create_study("s", "p", seed=1)
    store.create_blinding_key({"A": "joint", "B": "task"})
    store.write_allocation([["A", "B"], ["A", "B"]], seed=1)
    assert check_database(store_url).problems == [
        "allocation: slots 1-2 are not balanced (codes do not take every position equally "
        "often)"]


def test_a_session_without_end_or_open_row_is_reported(study, store_url):
    sid = study.start_session("S01", "human", "op", "rig")
    _raw(store_url, S.open_session.delete())
    assert check_database(store_url).problems == [
        f"sessions: session {sid} has no end and no open-session row"]


def test_an_old_schema_asks_for_an_upgrade(store_url):
    with open_store(store_url, create=True) as store:
        make_study(store)
    downgrade(store_url, "0001")
    assert check_database(store_url).problems == [
        f"schema: 0001 is older than {head_revision()}; run `batak db upgrade`"]


def test_upgrade_from_0001_seals_the_existing_key(store_url):
    from batak.store import upgrade

    with open_store(store_url, create=True) as store:
        make_study(store)
    downgrade(store_url, "0001")
    assert upgrade(store_url) == head_revision()
    assert check_database(store_url).ok
