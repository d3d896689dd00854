"""The experimenter CLI, command by command, with its error paths."""

import subprocess
import sys

import pytest
from typer.testing import CliRunner

from batak.cli import app
from batak.engine.protocol import PROJECT_PROTOCOLS
from batak.store import open_store

runner = CliRunner()
SUBJECTS = PROJECT_PROTOCOLS.parent / "subjects"
NAMES = ("joint", "task3d")


def ok(*args, input=None):
    result = runner.invoke(app, list(args), input=input)
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result.output


def fails(*args, input=None):
    """Run through the real entry point: one line on stderr, a non-zero exit."""
    proc = subprocess.run([sys.executable, "-m", "batak", *args], capture_output=True,
                          text=True, input=input, timeout=60, check=False)
    assert proc.returncode != 0, proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return proc.returncode, lines[0]


@pytest.fixture
def db(tmp_path):
    path = str(tmp_path / "study.sqlite")
    ok("init", "--protocol", "short", "--seed", "5", "--db", path)
    return path


def test_init_records_the_study_and_refuses_a_second(db):
    store = open_store(db)
    assert store.study().name == "short" and store.study().seed == 5
    assert len(store.allocation()) == 6
    code, line = fails("init", "--protocol", "short", "--db", db)
    assert code == 5 and "already holds study 'short'" in line


def test_init_with_a_bad_protocol_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[study]\nname = "x"\nmappings = ["joint", "teleport"]\n')
    code, line = fails("init", "--protocol", str(bad), "--db", str(tmp_path / "s.sqlite"))
    assert code == 2 and line == (f"error: {bad}: key 'study.mappings[2]': expected one of "
                                  f"'joint', 'task', 'task3d', got 'teleport'")
    assert not (tmp_path / "s.sqlite").exists()


def _broken(tmp_path, shipped, old, new):
    text = shipped.read_text()
    assert old in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(old, new, 1))
    return bad


def test_a_bad_file_on_any_command_is_one_line_exit_2_and_nothing_written(tmp_path):
    """The protocol of init and demo, a subject file, the rig: each says the file and the key
    in the one wording; no database appears and none is changed."""
    bad = _broken(tmp_path, PROJECT_PROTOCOLS / "short.toml", "[logging]", "[logging]\nspeed = 3")
    for cmd in ("init", "demo"):
        db = tmp_path / f"{cmd}.sqlite"
        assert fails(cmd, "--protocol", str(bad), "--db", str(db)) == (
            2, f"error: {bad}: key 'logging.speed': not a known key; allowed: rate_hz")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
    db = str(tmp_path / "study.sqlite")
    ok("init", "--protocol", "short", "--seed", "5", "--db", db)
    bad = _broken(tmp_path, SUBJECTS / "S01.toml", "forearm_m = 0.335", "forearm_m = 33.5")
    assert fails("subject", "add", "--file", str(bad), "--db", db) == (
        2, f"error: {bad}: key 'anthropometrics.forearm_m': expected a number in [0.22, 0.45] m,"
           f" got 33.5")
    assert open_store(db).subjects() == []
    bad = _broken(tmp_path, PROJECT_PROTOCOLS / "rig_default.toml", "watchdog_s = 0.010",
                  "watchdog_s = 10")
    for cmd in ("offsets", "steps"):
        assert fails("teleop", cmd, "--rig", str(bad)) == (
            2, f"error: {bad}: key 'safety.watchdog_s': expected a number in [0.0001, 1] s,"
               f" got 10")


def test_paths_and_names_print_as_written_not_as_markup(tmp_path):
    folder = tmp_path / "[lab] [/x] :x:"  # Rich markup and an emoji code, as a path
    folder.mkdir(parents=True)  # ("[lab] [" holds "x] :x:")
    path = str(folder / "study.sqlite")
    def squeezed(text: str) -> str:  # as written, whatever the lines were wrapped at
        return "".join(text.split())

    out = ok("init", "--protocol", "short", "--seed", "5", "--db", path)
    assert squeezed(path) in squeezed(out)
    ok("subject", "add", "--file", str(SUBJECTS / "S01.toml"), "--db", path)
    assert squeezed(path) in squeezed(ok("status", "--db", path))


def test_subjects_from_files_and_options(db):
    ok("subject", "add", "--file", str(SUBJECTS / "S01.toml"), "--db", db)
    ok("subject", "add", "P07", "--l1", "0.05", "--upper-arm", "0.28", "--forearm", "0.31",
       "--db", db)
    out = ok("subject", "list", "--db", db)
    assert "S01" in out and "P07" in out and "0.605" in out
    code, line = fails("subject", "add", "P08", "--l1", "0.05", "--db", db)
    assert code == 2 and "--upper-arm" in line
    code, line = fails("subject", "add", "P07", "--l1", "0.05", "--upper-arm", "0.3",
                       "--forearm", "0.3", "--db", db)
    assert "already exists" in line


def test_allocate_prints_codes_only(db):
    ok("subject", "add", "--file", str(SUBJECTS / "S02.toml"), "--db", db)
    out = ok("allocate", "--subject", "S02", "--db", db)
    assert "S02: mapping order" in out
    assert not any(n in out for n in NAMES) and " task " not in out
    assert open_store(db).allocation()[0].subject_code == "S02"
    code, line = fails("allocate", "--subject", "NOPE", "--db", db)
    assert "unknown subject 'NOPE'" in line


def test_status_and_questionnaire_before_anything_ran(db):
    ok("subject", "add", "--file", str(SUBJECTS / "S03.toml"), "--db", db)
    out = ok("status", "--db", db)
    assert "batak run --subject S03 --section human" in out
    code, line = fails("questionnaire", "--subject", "S03", "--answer", "preference=A",
                       "--db", db)
    assert "no completed robot section" in line


def test_unblind_asks_then_records_who_and_why(db):
    out = runner.invoke(app, ["unblind", "--reason", "analysis", "--db", db], input="n\n")
    assert out.exit_code != 0 and not open_store(db).unblindings()
    out = ok("unblind", "--reason", "final analysis", "--who", "pi", "--yes", "--db", db)
    assert "task3d" in out
    [u] = open_store(db).unblindings()
    assert (u.who, u.reason) == ("pi", "final analysis")


def test_run_error_paths(db):
    ok("subject", "add", "--file", str(SUBJECTS / "S01.toml"), "--db", db)
    code, line = fails("run", "--subject", "S09", "--section", "human", "--board", "virtual",
                       "--realtime", "--db", db)
    assert "unknown subject 'S09'" in line
    code, line = fails("run", "--subject", "S01", "--section", "arm", "--db", db)
    assert "--section is 'arm'" in line
    from tests.cli.terminal import Terminal  # a session needs a terminal before its board

    with Terminal("run", "--subject", "S01", "--section", "human", "--board",
                  "/dev/no-such-board", "--db", db) as term:
        code, out = term.finish()
    [line] = [x for x in out.splitlines() if x.strip()]
    assert code == 3 and "cannot open board port" in line
    code, line = fails("resume", "--subject", "S01", "--section", "human", "--board", "virtual",
                       "--realtime", "--db", db)
    assert "no open human session" in line


def test_a_file_that_is_not_a_database(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not sqlite" * 100)
    code, line = fails("status", "--db", str(junk))
    assert code == 5 and "junk.sqlite" in line


def test_exports_and_report_on_a_study(db, tmp_path):
    from tests.engine.rig import make_rig, run_section

    store, clock, board, client, subject = make_rig(db, create=False)
    store.add_subject("S01", 0.06, 0.27, 0.33)
    run_section(store, client, "S01", "human")
    out_csv = tmp_path / "hits.csv"
    ok("export", "hits", "--db", db, "--out", str(out_csv))
    header = out_csv.read_text().splitlines()[0].split(",")
    assert header[:13] == ["subject", "section", "part", "mapping", "test", "trial", "hit",
                           "target", "delay_ms", "rt_ms", "source", "valid", "flag"]
    ok("export", "trials", "--format", "parquet", "--db", db, "--out", str(tmp_path / "t.parquet"))
    ok("export", "bids", "--db", db, "--out", str(tmp_path / "bids"))
    assert list((tmp_path / "bids").rglob("*_events.tsv"))
    ok("report", "--db", db, "--out", str(tmp_path / "report"))
    assert (tmp_path / "report" / "report.md").exists()


@pytest.mark.slow
def test_demo_runs_a_study_and_prints_the_summary(tmp_path):
    db = str(tmp_path / "demo.sqlite")
    out = ok("demo", "--protocol", "short", "--subjects", "2", "--seed", "3", "--db", db)
    assert "stable mean reaction times" in out and "S01" in out and "S02" in out
    assert f"Database: {db}" in out.replace("\n", "")
    assert not any(n in out for n in NAMES)
    store = open_store(db)
    sessions = store.sessions()
    assert len(sessions) == 4 and all(s.status == "complete" for s in sessions)
    stim = store.stimuli()
    assert set(stim[stim["test"] == "RxnS"]["target"]) == {"TM"}
    code, line = fails("demo", "--protocol", "short", "--subjects", "1", "--db", db)
    assert "already holds a study" in line
