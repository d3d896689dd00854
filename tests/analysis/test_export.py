"""Exports: round trips, provenance, atomic writes, blinding, and the BIDS tree."""

import json
import re

import pandas as pd
import pyarrow.parquet as pq
import pytest

import batak
from batak.analysis.export import export_all, export_table, read_table, write_frame
from batak.analysis.schema import TABLE_NAMES
from batak.errors import ExportError

NAMES = ("joint", "task", "task3d")


def _text_has_mapping_name(text: str) -> bool:
    return bool(re.search(r"\b(joint|task3d)\b", text)) or bool(re.search(r"\btask\b(?!-)", text))


@pytest.fixture(scope="module")
def exported(known, tmp_path_factory):
    store, _ = known
    out = tmp_path_factory.mktemp("exp")
    for fmt in ("csv", "parquet", "json"):
        export_all(store, out / fmt, fmt)
    return out


@pytest.mark.parametrize("name", TABLE_NAMES)
def test_formats_read_back_equal(exported, name, known):
    csv, meta = read_table(exported / "csv" / f"{name}.csv")
    parquet, pmeta = read_table(exported / "parquet" / f"{name}.parquet")
    js, jmeta = read_table(exported / "json" / f"{name}.json")
    pd.testing.assert_frame_equal(csv, parquet)
    pd.testing.assert_frame_equal(csv, js)
    assert len(csv) == meta["n_rows"] > 0
    for m in (meta, pmeta, jmeta):
        assert m["version"] == batak.__version__
        assert m["source_database"].endswith(known[0].url.database)
        assert m["table"] == name and m["blinded"] is True


def test_csv_cells_and_provenance_places(exported):
    text = (exported / "csv" / "hits.csv").read_text().splitlines()
    assert text[0].split(",")[:13] == [
        "subject",
        "section",
        "part",
        "mapping",
        "test",
        "trial",
        "hit",
        "target",
        "delay_ms",
        "rt_ms",
        "source",
        "valid",
        "flag",
    ]
    assert text[1].startswith("S01,human,1,none,RxnS,1,1,")  # tests by name: RxnS first
    seq = next(line for line in text if ",Seq," in line)
    assert seq.startswith("S01,human,1,none,Seq,1,1,TL,,,button,True,,")
    assert json.loads((exported / "csv" / "hits.meta.json").read_text())["columns"]["rt_ms"]
    assert b"batak" in pq.read_schema(exported / "parquet" / "hits.parquet").metadata
    doc = json.loads((exported / "json" / "stable.json").read_text())
    assert set(doc) == {"meta", "rows"} and doc["rows"][0]["subject"] == "S01"


def test_write_is_atomic(tmp_path):
    out = tmp_path / "t.json"
    out.write_text("old")
    bad = pd.DataFrame({"x": [object()]})
    with pytest.raises(TypeError):
        write_frame(bad, out, "json", {})
    assert out.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["t.json"]
    with pytest.raises(ExportError):
        write_frame(bad, tmp_path / "t.xlsx", "xlsx", {})


def test_exports_are_ordinary_files_by_the_umask(tmp_path):
    """The atomic write's temporary file is 0600; the export itself follows the umask."""
    import os

    old = os.umask(0o022)
    try:
        write_frame(pd.DataFrame({"x": [1, 2]}), tmp_path / "t.csv", "csv", {})
    finally:
        os.umask(old)
    assert (tmp_path / "t.csv").stat().st_mode & 0o777 == 0o644


def test_bids_tree_is_an_ordinary_folder(known, tmp_path):
    import os

    from batak.analysis.bids import write_bids
    from batak.analysis.load import load_study

    store, _ = known
    old = os.umask(0o022)
    try:
        out = write_bids(load_study(store), tmp_path / "bids")
    finally:
        os.umask(old)
    assert out.stat().st_mode & 0o777 == 0o755
    assert all(p.stat().st_mode & 0o777 in (0o755, 0o644) for p in out.rglob("*"))


def test_unknown_table_is_a_clear_error(known, tmp_path):
    with pytest.raises(ExportError, match="unknown table"):
        export_table(known[0], "nope", out=tmp_path / "x.csv")


def test_blinded_exports_name_no_mapping(exported):
    for path in exported.rglob("*"):
        if path.is_file() and path.suffix in (".csv", ".json", ".tsv"):
            assert not _text_has_mapping_name(path.read_text()), path
    for name in TABLE_NAMES:
        df = pq.read_table(exported / "parquet" / f"{name}.parquet").to_pandas()
        if "mapping" in df:
            assert set(df["mapping"]) <= {"none", "A", "B"}
            assert not set(df["mapping"]) & set(NAMES)


def test_unblinded_exports_name_mappings(known_unblinded, tmp_path):
    store, _ = known_unblinded
    export_all(store, tmp_path, "csv")
    stable, meta = read_table(tmp_path / "stable.csv")
    assert set(stable["mapping"]) == {"none", "joint", "task"} and meta["blinded"] is False
    a = stable[(stable.subject == "S01") & (stable.test == "Seq") & (stable.mapping == "joint")]
    assert a["stable_mean_ms"].tolist() == [325.0]
    side = json.loads((tmp_path / "bids" / "task-Seq_events.json").read_text())
    levels = side["trial_type"]["Levels"]
    assert set(levels) == {"human", "joint", "task"}
    assert "code A" in levels["joint"] and "code B" in levels["task"]  # the code kept


def test_bids_tree(exported, known):
    root = exported / "csv" / "bids"
    desc = json.loads((root / "dataset_description.json").read_text())
    assert desc["BIDSVersion"] and desc["GeneratedBy"][0]["Version"] == batak.__version__
    assert desc["SourceDatasets"][0]["URL"].endswith(known[0].url.database)
    parts = pd.read_csv(root / "participants.tsv", sep="\t")
    assert parts["participant_id"].tolist() == ["sub-S01", "sub-S02"]
    assert parts["arm_length_m"].tolist() == pytest.approx([0.65, 0.60])
    files = sorted(p.relative_to(root).as_posix() for p in root.rglob("*_events.tsv"))
    assert files == sorted(
        f"sub-{s}/ses-{x}/beh/sub-{s}_ses-{x}_task-{t}{r}_events.tsv"
        for s in ("S01", "S02")
        for x, runs in (("human", [""]), ("robot", ["_run-1", "_run-2"]))
        for t in ("RxnS", "Seq")
        for r in runs
    )
    beh = root / "sub-S01" / "ses-human" / "beh"
    seq = pd.read_csv(
        beh / "sub-S01_ses-human_task-Seq_events.tsv", sep="\t", dtype=str, keep_default_na=False
    )
    assert list(seq.columns[:5]) == ["onset", "duration", "trial_type", "response_time",
                                     "outcome"]
    first = seq.iloc[:6]
    assert first["onset"].tolist() == [
        "0.000000",
        "0.000000",
        "0.270000",
        "0.550000",
        "0.840000",
        "1.140000",
    ]
    assert first["response_time"].tolist() == [
        "n/a",
        "0.270000",
        "0.280000",
        "0.290000",
        "0.300000",
        "0.310000",
    ]
    assert (first["outcome"] == "valid").all() and (first["trial_type"] == "human").all()
    assert seq["outcome"].tolist()[-3:] == ["incomplete_trial", "incomplete_trial", "miss"]
    assert seq["response_time"].tolist()[-1] == "n/a" and set(seq["duration"]) == {"0.000000"}
    rx = pd.read_csv(
        beh / "sub-S01_ses-human_task-RxnS_events.tsv", sep="\t", dtype=str, keep_default_na=False
    )
    assert rx["outcome"].tolist()[:2] == ["valid", "anticipation"]
    assert rx["response_time"].tolist()[0] == "0.250000" and rx["delay"].tolist()[0] == "0.600000"
    # first RxnS onset: the run's origin is the first Seq strike at 1 s board time
    assert float(rx["onset"].iloc[0]) > float(seq["onset"].iloc[-1])
    side = json.loads((root / "task-RxnS_events.json").read_text())
    assert side["onset"]["Units"] == "s" and side["response_time"]["Units"] == "s"
    assert "miss" in side["outcome"]["Levels"] and set(side["trial_type"]["Levels"]) == {
        "human",
        "A",
        "B",
    }


def _without_time(meta: dict) -> dict:
    return {k: v for k, v in meta.items() if k != "exported_at"}


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_export_all_with_samples_aside_matches_one_thread(known, tmp_path, monkeypatch, fmt):
    """The samples table is written on a thread of its own; the files are the same."""
    import os

    store, _ = known
    threaded = export_all(store, tmp_path / "threaded", fmt)
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    serial = export_all(store, tmp_path / "serial", fmt)
    assert [p.relative_to(tmp_path / "threaded") for p in threaded] == \
        [p.relative_to(tmp_path / "serial") for p in serial]
    assert [p.name for p in threaded] == [f"{n}.{fmt}" for n in TABLE_NAMES] + ["bids"]
    for a, b in zip(threaded[:-1], serial[:-1], strict=True):
        (da, ma), (db, mb) = read_table(a), read_table(b)
        pd.testing.assert_frame_equal(da, db)
        assert _without_time(ma) == _without_time(mb)
        if fmt == "csv":
            assert a.read_bytes() == b.read_bytes()


def test_study_tables_build_each_table_once_across_threads(known, monkeypatch):
    import time
    from concurrent.futures import ThreadPoolExecutor

    from batak.analysis.export import StudyTables

    tables = StudyTables(known[0])
    calls: list[str] = []
    build = StudyTables._build

    def slow_build(self, name):
        calls.append(name)
        time.sleep(0.05)  # so the other threads ask while it is being built
        return build(self, name)

    monkeypatch.setattr(StudyTables, "_build", slow_build)
    with ThreadPoolExecutor(4) as pool:
        frames = list(pool.map(lambda _: tables["stable"], range(4)))
    assert calls.count("stable") == 1 and calls.count("trials") == 1
    assert all(f is frames[0] for f in frames)


def test_study_tables_do_not_cache_a_failed_build(known, monkeypatch):
    from batak.analysis.export import StudyTables

    tables = StudyTables(known[0])
    build = StudyTables._build
    failures = ["disk gone"]  # the first build fails, the next one works

    def flaky(self, name):
        if failures:
            raise RuntimeError(failures.pop())
        return build(self, name)

    monkeypatch.setattr(StudyTables, "_build", flaky)
    with pytest.raises(RuntimeError):
        tables["hits"]
    assert len(tables["hits"]) > 0
