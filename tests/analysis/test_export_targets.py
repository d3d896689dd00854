"""Where the exports may write: refused targets fail in one line and lose nothing."""

import os
import stat
from pathlib import Path

import pytest

from batak.analysis import step_responses as SR
from batak.analysis.export import export_bids
from batak.analysis.report import write_report
from batak.errors import ExportError
from batak.store import open_store
from tests.cli.test_commands import SUBJECTS, fails, ok


@pytest.fixture
def db(tmp_path):
    """A small study (two subjects, nothing run) in a folder of its own."""
    path = tmp_path / "study" / "study.sqlite"
    ok("init", "--protocol", "short", "--seed", "1", "--db", str(path))
    ok("subject", "add", "--file", str(SUBJECTS / "S01.toml"), "--db", str(path))
    return str(path)


def test_bids_replaces_an_earlier_export_but_no_other_folder_or_file(db, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    _, line = fails("export", "bids", "--db", db, "--out", str(mine))
    assert "not an earlier BIDS export" in line
    assert (mine / "notes.txt").read_text() == "keep me"
    afile = tmp_path / "afile"
    afile.write_text("keep me too")
    _, line = fails("export", "bids", "--db", db, "--out", str(afile))
    assert "not a folder" in line
    assert afile.read_text() == "keep me too"
    assert not (tmp_path / ".afile.old").exists()
    bids = tmp_path / "bids"
    ok("export", "bids", "--db", db, "--out", str(bids))
    ok("export", "bids", "--db", db, "--out", str(bids))  # an earlier export: replaced
    assert (bids / "participants.tsv").exists()


@pytest.mark.slow
@pytest.mark.parametrize("suffix", ["", "-wal", "-journal", "-lock"])
def test_exports_refuse_the_database_and_its_companions(db, suffix):
    for args in (("export", "hits"), ("export", "bids"), ("report",)):
        _, line = fails(*args, "--db", db, "--out", db + suffix)
        assert "study database" in line
        assert Path(db).read_bytes().startswith(b"SQLite format 3\0")
    assert "S01" in ok("status", "--db", db)


def test_a_folder_export_refuses_the_folder_holding_the_database(db):
    fails("export", "bids", "--db", db, "--out", str(Path(db).parent))
    assert Path(db).read_bytes().startswith(b"SQLite format 3\0")


def test_exports_refuse_a_target_that_is_not_a_regular_file(db, tmp_path):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    _, line = fails("export", "hits", "--db", db, "--out", str(fifo))
    assert "not a regular file" in line
    assert stat.S_ISFIFO(fifo.lstat().st_mode)
    if Path("/dev/full").exists():
        fails("export", "hits", "--db", db, "--out", "/dev/full")
        assert stat.S_ISCHR(os.lstat("/dev/full").st_mode)
    _, line = fails("report", "--db", db, "--out", str(fifo))
    assert "not a folder" in line


def test_an_existing_folder_is_refused_and_no_sidecar_is_left(db, tmp_path):
    (tmp_path / "hits.csv").mkdir()
    _, line = fails("export", "hits", "--db", db, "--out", str(tmp_path / "hits.csv"))
    assert "not a regular file" in line
    assert not (tmp_path / "hits.meta.json").exists()
    (tmp_path / "t.meta.json").mkdir()  # the sidecar's place taken: the CSV not written
    fails("export", "hits", "--db", db, "--out", str(tmp_path / "t.csv"))
    assert not (tmp_path / "t.csv").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hits.csv", "study", "t.meta.json"]


def test_a_file_and_its_sidecar_commit_together(tmp_path):
    from batak.analysis.export import atomic_paths

    main, side = tmp_path / "a.csv", tmp_path / "a.meta.json"
    main.write_text("old")
    side.write_text("old")
    with pytest.raises(RuntimeError), atomic_paths(main, side) as (tmp, tmp_side):
        tmp.write_text("new")
        tmp_side.write_text("new")
        raise RuntimeError("interrupted")
    assert main.read_text() == side.read_text() == "old"
    order = []
    real = os.replace

    def replace(src, dst):
        order.append(Path(dst).name)
        real(src, dst)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(os, "replace", replace)
        with atomic_paths(main, side) as (tmp, tmp_side):
            tmp.write_text("new")
            tmp_side.write_text("new")
    assert order == ["a.meta.json", "a.csv"]  # the file last: never new beside an old sidecar
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "a.meta.json"]


@pytest.mark.slow
def test_unusable_out_paths_fail_in_one_line(db, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for args in (("export", "hits", "--out", str(afile / "x.csv")),
                 ("export", "bids", "--out", str(afile / "bids")),
                 ("report", "--out", str(afile)),
                 ("report", "--out", str(afile / "r")),
                 ("export", "hits", "--out", "/proc/batak-x.csv"),
                 ("export", "hits", "--out", ""),
                 ("report", "--out", ""),
                 ("export", "bids", "--out", ".")):
        _, line = fails(*args, "--db", db)
        assert line.startswith("error: "), (args, line)
    assert afile.read_text() == "x"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes in a read-only folder")
def test_a_folder_that_cannot_be_written_fails_in_one_line(db, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        _, line = fails("export", "hits", "--db", db, "--out", str(ro / "h.csv"))
        assert "cannot write" in line
    finally:
        ro.chmod(0o755)


def test_report_is_moved_into_place_whole_or_not_at_all(db, tmp_path, monkeypatch):
    out = tmp_path / "report"
    store = open_store(db)
    try:
        write_report(store, out)
        before = (out / "report.md").read_text()

        def interrupted(*args, **kwargs):
            raise KeyboardInterrupt

        monkeypatch.setattr(SR, "draw", interrupted)
        with pytest.raises(KeyboardInterrupt):
            write_report(store, out)
        with pytest.raises(KeyboardInterrupt):
            write_report(store, tmp_path / "fresh")
    finally:
        store.close()
    assert (out / "report.md").read_text() == before
    assert not (tmp_path / "fresh").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report", "study"]


def test_report_refuses_a_folder_that_is_not_an_earlier_report(db, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("keep me")
    _, line = fails("report", "--db", db, "--out", str(mine))
    assert "not an earlier report" in line
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]


def test_bids_labels_that_collide_are_refused(db, tmp_path):
    ok("subject", "add", "S-01", "--l1", "0.06", "--upper-arm", "0.27", "--forearm", "0.33",
       "--db", db)
    _, line = fails("export", "bids", "--db", db, "--out", str(tmp_path / "bids"))
    assert "'S01'" in line and "'S-01'" in line and "sub-S01" in line
    assert not (tmp_path / "bids").exists()
    store = open_store(db)
    try:
        with pytest.raises(ExportError):
            export_bids(store, tmp_path / "bids")
    finally:
        store.close()


@pytest.mark.parametrize("fmt", ["csv", "parquet", "json"])
def test_a_file_export_replaces_only_an_earlier_export_of_its_table(db, tmp_path, fmt):
    """'export hits --out existing.csv' silently replaced an unrelated file (issue 16.6)."""
    theirs = tmp_path / f"existing.{fmt}"
    theirs.write_text("a user's file\n")
    _, line = fails("export", "hits", "--format", fmt, "--db", db, "--out", str(theirs))
    assert "not an earlier batak export" in line and "--force" in line
    assert theirs.read_text() == "a user's file\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [theirs.name, "study"]
    mine = tmp_path / f"hits.{fmt}"
    ok("export", "hits", "--format", fmt, "--db", db, "--out", str(mine))
    ok("export", "hits", "--format", fmt, "--db", db, "--out", str(mine))  # ours: replaced
    _, line = fails("export", "trials", "--format", fmt, "--db", db, "--out", str(mine))
    assert "not an earlier batak export" in line  # an export of another table is kept
    ok("export", "hits", "--format", fmt, "--db", db, "--out", str(theirs), "--force")
    assert theirs.read_bytes() != b"a user's file\n"


def test_a_csv_whose_sidecar_is_not_batak_is_not_replaced(db, tmp_path):
    out, side = tmp_path / "h.csv", tmp_path / "h.meta.json"
    out.write_text("x\n")
    side.write_text('{"software": "another tool", "table": "hits"}')
    fails("export", "hits", "--db", db, "--out", str(out))
    assert out.read_text() == "x\n"
    out.unlink()  # no CSV, but the sidecar's place holds someone else's file
    fails("export", "hits", "--db", db, "--out", str(out))
    assert side.read_text().startswith('{"software": "another tool"')


def test_missing_folders_are_created_and_said(db, tmp_path):
    out = tmp_path / "new" / "deeper" / "hits.csv"
    text = ok("export", "hits", "--db", db, "--out", str(out))
    assert f"Created folder {tmp_path / 'new'}" in " ".join(text.split())
    assert out.is_file()
    assert "Created folder" not in ok("export", "hits", "--db", db, "--out", str(out))
