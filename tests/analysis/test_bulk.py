"""Bulk sample decoding, the samples table it feeds, and the CSV writer."""

import numpy as np
import pandas as pd
import pytest

from batak.analysis import export as E
from batak.analysis import samples_table as T
from batak.analysis.export import read_table, write_csv
from batak.analysis.load import load_samples, load_study
from batak.store import open_store, sample_dtype
from batak.store.bulk import read_store_samples, store_sample_blocks
from batak.store.samples import VALUE_COLUMNS
from tests.analysis.known import L_R


def _rows(t0: float, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = np.zeros(n, dtype=sample_dtype())
    rows["t_s"] = t0 + np.arange(n) * 0.005
    for c in VALUE_COLUMNS:
        rows[c] = rng.normal(0, 0.3, n)
    rows["human_ee_y"][: n // 3] = -0.0  # signed zeros must survive
    rows["theta_cmd1"][::7] = np.nan  # not measured
    rows["flags"] = rng.integers(0, 2**32 - 1, n, dtype=np.uint64)
    return rows


def _study_store(new_db, name: str):
    """A new database with a study and subject S01."""
    store = open_store(str(new_db(name)), create=True)
    store.create_study(name, f"[study]\nname = '{name}'\n", seed=1)
    store.add_subject("S01", 0.05, 0.30, 0.35)
    return store


@pytest.fixture(scope="module")
def mixed(new_db):
    """Two sessions; blocks in every layout and codec, with and without a part."""
    store = _study_store(new_db, "bulk")
    a = store.start_session("S01", "human", "op", "rig")
    pa_ = store.add_part(a, 1)
    store.add_samples(a, None, _rows(0.0, 30, 1), block_rows=7)
    store.add_samples(a, pa_, _rows(1.0, 50, 2), layout="v1-f8", compress=False, block_rows=20)
    store.add_samples(a, pa_, _rows(2.0, 40, 3), compress=False, block_rows=16)
    store.end_session(a, "complete")
    b = store.start_session("S01", "robot", "op", "rig")
    store.add_samples(b, None, _rows(5.0, 25, 4), block_rows=10)
    yield store, (a, b)
    store.close()


def test_bulk_decode_matches_read_samples(mixed):
    store, sessions = mixed
    got = read_store_samples(store, list(sessions)).frame()
    want = pd.concat([store.read_samples(s).assign(session_id=s) for s in sessions],
                     ignore_index=True)
    cols = [c for c in want.columns if c not in ("part_id", "session_id")]
    pd.testing.assert_frame_equal(got[cols], want[cols])
    for c in ("part_id", "session_id"):
        assert got[c].fillna("-").tolist() == want[c].fillna("-").tolist()
    assert got["flags"].dtype == np.uint32 and got["part_id"].isna().sum() == 30 + 25
    # session order is the caller's, block order within a session is write order
    back = read_store_samples(store, list(sessions[::-1])).frame()
    assert back["session_id"].iloc[0] == sessions[1] and len(back) == len(got)
    assert np.signbit(got["human_ee_y"].iloc[0])


def test_bulk_keeps_float32_only_when_every_block_is(mixed):
    store, (a, b) = mixed
    assert read_store_samples(store, [b]).values.dtype == np.float32
    assert read_store_samples(store, [a, b]).values.dtype == np.float64  # a has v1-f8 blocks


def test_bulk_windows_read_only_overlapping_blocks(mixed):
    store, (a, b) = mixed
    windows = pd.DataFrame({"session_id": [a, b], "t_from": [1.02, 99.0], "t_to": [1.03, 100]})
    got = read_store_samples(store, [a, b], windows)
    assert set(got.session_ids[i] for i in np.unique(got.session)) == {a}
    t = got.t_s
    assert len(t) == 20 and t.min() == pytest.approx(1.0) and t.max() == pytest.approx(1.095)
    none = read_store_samples(store, [a, b], windows.iloc[:0])
    assert len(none) == 0 and none.values.shape == (len(VALUE_COLUMNS), 0)
    assert store_sample_blocks(store) == 5 + 3 + 3 + 3


def test_samples_table_from_frame_or_columns_agree(known):
    store, _ = known
    data = load_study(store)
    cols = load_samples(store, data)
    a = T.samples_table(cols, data, L_R)
    b = T.samples_table(cols.frame(), data, L_R)  # float64 input: float64 value columns
    assert a["theta_h1"].dtype == np.float32 and b["theta_h1"].dtype == np.float64
    for c in a.columns:
        x = a[c]
        y = b[c].astype(np.float32) if x.dtype == np.float32 else b[c]
        assert x.equals(y), c
    # nondimensional columns are the float64 quotient rounded once to float32
    want = (cols.frame()["human_ee_y"] / 0.65).astype(np.float32)
    assert a["human_ee_y_ndl"].equals(want.rename("human_ee_y_ndl"))


def test_samples_export_records_float32_and_reads_back_float32(known, tmp_path):
    store, _ = known
    for fmt in ("csv", "parquet", "json"):
        path = E.export_table(store, "samples", fmt, tmp_path / f"s.{fmt}")
        df, meta = read_table(path)
        assert "theta_h1" in meta["float32_columns"] and "t_s" not in meta["float32_columns"]
        assert df["robot_ee_z_ndl"].dtype == np.float32 and df["t_s"].dtype == np.float64
    # a float32 cell is the float32's shortest text, not the float64 one of its value
    cells = pd.read_csv(tmp_path / "s.csv", dtype=str, keep_default_na=False)
    parquet, _ = read_table(tmp_path / "s.parquet")
    y = parquet["robot_ee_y"]
    row = int(np.flatnonzero(y.notna() & (y.abs() > 0.01) & (y != y.round(3)))[0])
    value = parquet["robot_ee_y"].iloc[row]
    assert cells["robot_ee_y"].iloc[row] == str(np.float32(value))
    assert len(cells["robot_ee_y"].iloc[row]) < len(repr(float(value)))


def _frame(n: int) -> pd.DataFrame:
    rng = np.random.default_rng(5)
    return pd.DataFrame({
        "s": pd.array(rng.choice(["a", "b", None], n), dtype="string"),
        "i": pd.Series(rng.integers(-5, 5, n), dtype="Int64").where(rng.random(n) > 0.2),
        "f": np.where(rng.random(n) > 0.2, rng.normal(0, 1, n), np.nan),
        "g": np.repeat(rng.normal(0, 1, n // 4 + 1).astype(np.float32), 4)[:n],
        "b": pd.Series(rng.random(n) > 0.5, dtype="boolean").where(rng.random(n) > 0.1),
    })


def _read(path) -> pd.DataFrame:
    df = pd.read_csv(path, keep_default_na=False, na_values=[""],
                     dtype={"s": "string", "i": "Int64", "f": "float64", "g": "float32",
                            "b": "string"})
    df["b"] = df["b"].map({"True": True, "False": False}, na_action="ignore").astype("boolean")
    return df


def test_csv_threaded_pieces_write_the_same_file(tmp_path, monkeypatch):
    df = _frame(5003)
    write_csv(df, tmp_path / "one.csv")  # one piece, one thread
    monkeypatch.setattr(E, "CSV_PIECE_ROWS", 333)
    write_csv(df, tmp_path / "many.csv")  # 16 pieces on threads
    assert (tmp_path / "one.csv").read_bytes() == (tmp_path / "many.csv").read_bytes()
    pd.testing.assert_frame_equal(_read(tmp_path / "many.csv"), df)
    assert (tmp_path / "one.csv").read_text().splitlines()[0] == "s,i,f,g,b"


def test_csv_quotes_cells_that_need_it(tmp_path):
    df = _frame(50)
    df["s"] = pd.array(["plain", 'has "quote"', "a,b", "two\nlines", None] * 10,
                       dtype="string")
    write_csv(df, tmp_path / "q.csv")
    pd.testing.assert_frame_equal(_read(tmp_path / "q.csv"), df)


def test_bulk_decode_on_threads_in_small_batches_is_the_same(mixed, monkeypatch):
    """Batches are decoded on worker threads in any order, each block into its own rows."""
    import batak.store.bulk as B

    store, sessions = mixed
    want = read_store_samples(store, list(sessions))
    monkeypatch.setattr(B, "THREADED_BYTES", 0)
    monkeypatch.setattr(B, "FETCH_ROWS", 2)
    monkeypatch.setattr(B, "ID_CHUNK", 3)
    windows = pd.DataFrame({"session_id": list(sessions), "t_from": [0.0, 0.0],
                            "t_to": [100.0, 100.0]})
    for got in (read_store_samples(store, list(sessions)),
                read_store_samples(store, list(sessions), windows)):
        assert got.session_ids == want.session_ids and got.part_ids == want.part_ids
        for name in ("session", "part", "t_s", "values", "flags"):
            a, b = getattr(got, name), getattr(want, name)
            assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name


def test_bulk_read_refuses_blocks_that_vanish_midway(mixed, monkeypatch):
    import batak.store.bulk as B
    from batak.errors import StoreError

    store, sessions = mixed
    batches = B._payload_batches

    def lose_one(*args):
        for i, rows in enumerate(batches(*args)):
            yield rows[1:] if i == 0 else rows

    monkeypatch.setattr(B, "_payload_batches", lose_one)
    with pytest.raises(StoreError, match="deleted while they were read"):
        read_store_samples(store, list(sessions))


def test_context_text_columns_are_arrow_strings_built_by_take():
    codes = np.array([0, 0, 1, -1, 2, 2, 0])
    got = T._text(["a", None, "ccc"], codes)
    assert got.dtype == pd.StringDtype() and isinstance(got, pd.arrays.ArrowStringArray)
    assert got.tolist() == ["a", "a", pd.NA, pd.NA, "ccc", "ccc", "a"]
    assert T._text([], np.array([-1, -1])).isna().all()
    assert len(T._text(["a"], np.zeros(0, dtype=int))) == 0


def test_samples_table_context_columns_are_arrow_backed(known):
    store, _ = known
    data = load_study(store)
    s = T.samples_table(load_samples(store, data), data, L_R)
    for c in ("session_id", "subject", "section", "mapping", "test"):
        assert s[c].dtype == pd.StringDtype() and isinstance(s[c].array, pd.arrays.ArrowStringArray)
    assert s["session_id"].notna().all() and set(s["subject"]) == {"S01"}


@pytest.fixture(scope="module")
def codecs(new_db):
    """One session with blocks in every codec and layout, zlib ones as older stores wrote."""
    import zlib

    import sqlalchemy as sa

    from batak.store import schema as S

    store = _study_store(new_db, "codecs")
    a = store.start_session("S01", "human", "op", "rig")
    for i, layout in enumerate(("v1-f4", "v1-f8", "v1-f4", "v1-f8")):
        store.add_samples(a, None, _rows(float(i), 40, i), layout=layout, block_rows=15)
    old = store.add_samples(a, None, _rows(9.0, 30, 9), compress=False, block_rows=10)
    b = S.sample_block.c
    with store.engine.begin() as conn:  # as zlib, the codec stores used to write
        for bid in old[:2]:
            raw = conn.execute(sa.select(b.data).where(b.id == bid)).scalar_one()
            conn.execute(sa.update(S.sample_block).where(b.id == bid)
                         .values(codec="zlib", data=zlib.compress(raw, 1)))
    store.end_session(a, "complete")
    yield store, a
    store.close()


def test_bulk_decodes_every_codec_like_read_samples(codecs, monkeypatch):
    import batak.store.bulk as B

    store, a = codecs
    want = store.read_samples(a)
    cols = [c for c in want.columns if c not in ("part_id", "session_id")]
    for threaded in (False, True):
        if threaded:
            monkeypatch.setattr(B, "THREADED_BYTES", 0)
            monkeypatch.setattr(B, "FETCH_ROWS", 3)
        got = read_store_samples(store, [a])
        assert got.values.dtype == np.float64  # v1-f8 blocks among them
        pd.testing.assert_frame_equal(got.frame()[cols], want[cols])
    # float32 blocks alone: bs-zstd ones go straight into the columns, zlib ones too
    windows = pd.DataFrame({"session_id": [a] * 3, "t_from": [0.0, 2.0, 9.0],
                            "t_to": [0.2, 2.2, 9.05]})
    got = read_store_samples(store, [a], windows)
    assert got.values.dtype == np.float32
    f32 = {c: np.float32 for c in VALUE_COLUMNS}
    mine = want[want["t_s"].isin(got.t_s)].reset_index(drop=True)
    assert len(mine) == len(got) == 40 + 40 + 20
    pd.testing.assert_frame_equal(got.frame()[cols].astype(f32), mine[cols].astype(f32))
    from batak.store.samples import CODECS

    assert set(store.table("sample_block")["codec"]) == set(CODECS)
