"""``batak db push`` / ``pull``: a union by row id, idempotent, all or nothing, conflicts named.

The central database is the parametrised backend (SQLite and PostgreSQL); rigs are
SQLite files, as in the lab.
"""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest
import sqlalchemy as sa
from typer.testing import CliRunner

from batak.errors import StoreError
from batak.store import open_store, sync
from batak.store import schema as S
from tests.store.sync_helpers import dump, rig_study


@pytest.fixture(scope="module")
def rig_db(tmp_path_factory) -> str:
    url = f"sqlite+pysqlite:///{tmp_path_factory.mktemp('rig') / 'rig.sqlite'}"
    rig_study(url)
    return url


@pytest.fixture(scope="module")
def clean(rig_db, new_db) -> dict:
    central = new_db("clean")
    report = sync.push(rig_db, central)
    assert report.present == 0 and report.new > 0
    return dump(central)


def test_one_push_copies_every_row(rig_db, clean):
    assert clean == dump(rig_db)  # open_session too: the rig's sessions have all ended
    assert len(clean["hit"]) > 100


def test_pushing_twice_changes_nothing(rig_db, clean, new_db):
    central = new_db("twice")
    sync.push(rig_db, central)
    again = sync.push(rig_db, central)
    assert again.new == 0 and again.present == sum(len(v) for k, v in clean.items()
                                                    if k != "open_session")
    assert dump(central) == clean


def test_a_push_that_fails_half_way_leaves_nothing_and_repeats_cleanly(rig_db, clean, new_db):
    central = new_db("broken")

    def boom(table: str, new: int, present: int) -> None:
        if table == "hit" and new >= 30:
            raise RuntimeError("network lost")

    with pytest.raises(RuntimeError, match="network lost"):
        sync.push(rig_db, central, chunk_rows=10, progress=boom)
    assert all(not rows for rows in dump(central).values())  # one transaction: all or nothing
    report = sync.push(rig_db, central)
    assert report.present == 0
    assert dump(central) == clean


def test_a_killed_push_process_can_be_repeated(rig_db, clean, new_db):
    central = new_db("killed")
    proc = subprocess.run([sys.executable, "-m", "tests.store.push_child", rig_db, central],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert "killed in hit" in proc.stdout
    assert dump(central)["hit"] == []
    sync.push(rig_db, central)
    assert dump(central) == clean


def test_a_conflicting_row_is_an_error_naming_table_and_id(tmp_path, new_db):
    rig = f"sqlite+pysqlite:///{tmp_path / 'rig.sqlite'}"
    rig_study(rig, subjects=("S01",))
    central = new_db("conflict")
    sync.push(rig, central)
    before = dump(central)
    with open_store(rig) as store, store.engine.begin() as conn:
        hit_id = conn.execute(sa.select(S.hit.c.id).order_by(S.hit.c.id).limit(1)).scalar()
        conn.execute(S.hit.update().where(S.hit.c.id == hit_id).values(rt_us=1))
    with pytest.raises(StoreError, match=f"conflict in table hit: row {hit_id} differs .*rt_us"):
        sync.push(rig, central)
    assert dump(central) == before  # nothing overwritten


def test_pull_then_run_offline_then_push(tmp_path, new_db):
    central = new_db("central")
    rig_study(central, subjects=("S01",))  # the study lives centrally; S01 ran there
    rig = f"sqlite+pysqlite:///{tmp_path / 'rig.sqlite'}"
    first = sync.pull(central, rig)
    assert {c.table for c in first.tables if c.new} == {
        "study", "blinding_key", "blinding_seal", "subject", "allocation", "allocation_claim"}
    assert sync.pull(central, rig).new == 0  # idempotent
    from tests.engine.rig import make_rig, run_section

    store, _, _, client, _ = make_rig(rig, "short", create=False)
    try:
        assert len(store.mapping_codes()) >= 2
        for section in ("human", "robot"):  # offline; the robot section claims slot 2 here
            assert run_section(store, client, "S02", section)[1] == "complete"
    finally:
        store.close()
    report = sync.push(rig, central)
    assert {c.table: c.new for c in report.tables}["allocation_claim"] == 1
    with open_store(central) as store:
        assert [s.subject_code for s in store.allocation() if s.subject_code] == ["S01", "S02"]
        assert {s.section for s in store.sessions("S02")} == {"human", "robot"}


def test_an_offline_claim_of_a_taken_slot_is_a_conflict(tmp_path, new_db):
    central = new_db("central")
    rig_study(central, subjects=())
    rig = f"sqlite+pysqlite:///{tmp_path / 'rig.sqlite'}"
    sync.pull(central, rig)
    with open_store(central) as store:
        store.claim_allocation("S01")  # the central database hands slot 1 to S01
    with open_store(rig) as store:
        store.claim_allocation("S02")  # the offline rig hands slot 1 to S02
    with pytest.raises(StoreError, match=r"in table allocation_claim: row .*UNIQUE constraint"):
        sync.push(rig, central)


def test_another_study_is_refused(tmp_path, new_db):
    central = new_db("central")
    rig_study(central, subjects=())
    rig = f"sqlite+pysqlite:///{tmp_path / 'rig.sqlite'}"
    rig_study(rig, subjects=())
    with pytest.raises(StoreError, match="not the same study"):
        sync.push(rig, central)


def test_cli_push_reports_what_moved(rig_db, new_db):
    from batak.cli import app

    central = new_db("cli")
    runner = CliRunner()
    first = runner.invoke(app, ["db", "push", "--to", central, "--db", rig_db])
    assert first.exit_code == 0, first.output
    assert "hit" in first.output and "total" in first.output
    second = runner.invoke(app, ["db", "push", "--to", central, "--db", rig_db])
    assert second.exit_code == 0, second.output
    total = next(line for line in second.output.splitlines() if line.startswith("total"))
    assert " 0 new" in total
    pulled = runner.invoke(app, ["db", "pull", "--from", central, "--db", rig_db])
    assert pulled.exit_code == 0 and "already present" in pulled.output
