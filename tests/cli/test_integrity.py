"""Wrong input and interruptions leave the study database whole (CLI side)."""

import hashlib
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from batak.store import open_store
from tests.cli.test_commands import SUBJECTS, fails, ok


@pytest.fixture
def db(tmp_path):
    path = str(tmp_path / "study.sqlite")
    ok("init", "--protocol", "short", "--seed", "5", "--db", path)
    return path


def digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def sessions_with_trials(path: Path) -> int:
    """How many sessions have trials in a database being written by another process (0
    while it has no tables yet, or for a moment it is locked)."""
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=0.1)
    except sqlite3.Error:
        return 0
    try:
        return con.execute("SELECT count(DISTINCT part.session_id) FROM trial "
                           "JOIN test ON trial.test_id = test.id "
                           "JOIN part ON test.part_id = part.id").fetchone()[0]
    except sqlite3.Error:
        return 0
    finally:
        con.close()


def test_a_negative_seed_is_refused_before_anything_is_written(tmp_path):
    path = tmp_path / "s.sqlite"
    code, line = fails("init", "--protocol", "short", "--seed", "-5", "--db", str(path))
    assert code == 2 and "--seed is -5" in line
    assert not path.exists()
    ok("init", "--protocol", "short", "--seed", "5", "--db", str(path))  # not blocked


def test_a_negative_demo_seed_is_refused(tmp_path):
    path = tmp_path / "d.sqlite"
    code, line = fails("demo", "--protocol", "short", "--seed", "-1", "--db", str(path))
    assert code == 2 and "--seed is -1" in line
    assert not path.exists()


@pytest.fixture
def robot_done(db):
    """S02 with a completed robot section (no trials needed for the questionnaire)."""
    ok("subject", "add", "--file", str(SUBJECTS / "S02.toml"), "--db", db)
    with open_store(db) as store:
        sid = store.start_session("S02", "robot", "op", "rig: test\n")
        store.end_session(sid, "complete")
    return db


def test_questionnaire_saves_nothing_when_input_ends_at_a_prompt(robot_done):
    code, _ = fails("questionnaire", "--subject", "S02", "--answer", "preference=B",
                    "--db", robot_done, input="")
    assert code != 0
    assert open_store(robot_done).table("answer").empty
    out = ok("questionnaire", "--subject", "S02", "--answer", "preference=B",
             "--db", robot_done, input="the cable\n")
    assert "Answers recorded for S02" in out
    answers = open_store(robot_done).table("answer")
    assert dict(zip(answers["question_key"], answers["answer"], strict=True)) == {
        "preference": "B", "hindrance": "the cable"}


def test_questionnaire_names_an_unknown_subject(db):
    code, line = fails("questionnaire", "--subject", "NOPE", "--answer", "preference=A",
                       "--db", db)
    assert code == 5 and "unknown subject 'NOPE'" in line


def test_unblind_refuses_an_altered_key_and_records_nothing(db):
    with sqlite3.connect(db) as con:
        con.execute("update blinding_key set mapping='teleport' where code='A'")
    con.close()
    code, line = fails("unblind", "--reason", "analysis", "--yes", "--db", db)
    assert code == 5 and "altered" in line and "seal" in line
    assert not open_store(db).unblindings()


@pytest.mark.parametrize("url", ["mysql://x@127.0.0.1:1/none", "foo://bar"])
def test_an_unsupported_database_url_is_one_line(url):
    code, line = fails("status", "--db", url)
    assert code == 5 and "unsupported database URL scheme" in line
    assert url.split("://")[0] in line


def test_an_unsupported_batak_db_variable_is_one_line(monkeypatch):
    monkeypatch.setenv("BATAK_DB", "foo://x")
    code, line = fails("status")
    assert code == 5 and "'foo'" in line


def test_an_empty_file_points_to_batak_init(tmp_path):
    path = tmp_path / "empty.sqlite"
    path.touch()
    code, line = fails("status", "--db", str(path))
    assert "batak init" in line and "create=True" not in line


def test_demo_checks_the_protocol_before_replacing_the_old_demo(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ok("demo", "--protocol", "short", "--subjects", "1", "--seed", "3")
    old = tmp_path / "data" / "demo.sqlite"
    before = digest(old)
    code, line = fails("demo", "--protocol", "nosuch")
    assert code == 2 and "nosuch" in line
    assert digest(old) == before


@pytest.mark.slow
def test_demo_interrupted_leaves_the_old_database_as_it_was(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ok("demo", "--protocol", "short", "--subjects", "1", "--seed", "3")
    data = tmp_path / "data"
    before = digest(data / "demo.sqlite")
    proc = subprocess.Popen([sys.executable, "-m", "batak", "demo", "--seed", "4",
                             "--workers", "2"],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    # Interrupted once both workers are simulating, as their trials in the file being
    # built show. A fixed delay after the file appeared ("well into the simulation")
    # was, on a loaded machine, still the setup before it: a Ctrl-C there can land in
    # a worker being forked, or before its first subject (a traceback on stderr), or
    # in a database connection being closed (logged on stderr).
    building = data / f".demo.sqlite.{proc.pid}.building"
    deadline = time.monotonic() + 120  # a bound for a busy machine
    while sessions_with_trials(building) < 2 and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1]
        time.sleep(0.01)
    assert sessions_with_trials(building) >= 2, "the demo did not get to simulating"
    os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C does: the demo and its workers
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err.strip().splitlines() == ["error: demo interrupted: data/demo.sqlite left as "
                                        "it was"]
    assert sorted(p.name for p in data.iterdir()) == ["demo.sqlite"]
    assert digest(data / "demo.sqlite") == before
    assert open_store(data / "demo.sqlite").study() is not None


@pytest.mark.parametrize(("args", "expected"), [
    (["", "--l1", ".06", "--upper-arm", ".27", "--forearm", ".33"], "subject code ''"),
    (["Jane Doe", "--l1", ".06", "--upper-arm", ".27", "--forearm", ".33"], "'Jane Doe'"),
    (["S" * 33, "--l1", ".06", "--upper-arm", ".27", "--forearm", ".33"], "1-32 letters"),
    (["S07", "--l1", "0", "--upper-arm", ".27", "--forearm", ".33"], "l1 length is 0.0 m"),
    (["--file", str(SUBJECTS / "S01.toml"), "--l1", "0.5"], "not both (--l1 given"),
])
def test_subject_add_refuses_a_bad_code_or_length_and_writes_nothing(db, args, expected):
    code, line = fails("subject", "add", *args, "--db", db)
    assert code != 0 and expected in line
    assert open_store(db).subjects() == []
