"""The fast samples build gives what a lookup per sample gives.

The samples table is built from runs of samples (one session and part, one trial window)
and the sample blocks are decoded a group at a time; each test here checks one of those
shortcuts against the plain per-sample (or per-block) answer.
"""

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
import sqlalchemy as sa

from batak.analysis import samples_table as T
from batak.analysis.load import HUMAN_MAPPING, load_samples, load_study
from batak.errors import StoreError
from batak.store import open_store, sample_dtype
from batak.store import schema as S
from batak.store.bulk import SampleColumns, read_store_samples
from batak.store.samples import VALUE_COLUMNS, encode_block
from tests.analysis.known import L_R


def _lookup(t_s: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> list[int]:
    """Per sample, the window (in start order, ties in given order) that holds it: the
    latest start at or before it, if it is not past that window's end; else -1."""
    out = []
    for x in t_s.tolist():
        before = [j for j, s in enumerate(starts.tolist()) if s <= x]
        out.append(before[-1] if before and x <= ends[before[-1]] else -1)
    return out


def _spread(counts: np.ndarray, codes: np.ndarray) -> list[int]:
    return np.repeat(codes, counts).tolist()


@pytest.mark.parametrize("seed", range(20))
def test_trial_windows_cut_at_bounds_match_a_lookup_per_sample(seed):
    rng = np.random.default_rng(seed)
    t_s = np.sort(rng.choice(np.arange(0.0, 30.0, 0.25), size=rng.integers(1, 80)))
    k = int(rng.integers(0, 8))
    starts = np.sort(rng.choice(np.arange(-2.0, 32.0, 0.5), size=k))  # ties, exact hits
    ends = starts + rng.choice([-1.0, 0.0, 0.25, 1.0, 3.0, 40.0], size=k)  # some overlap
    want = _lookup(t_s, starts, ends)
    counts, window = T._windows_of(t_s, starts, ends)
    assert counts.sum() == len(t_s) and (counts > 0).all()
    assert _spread(counts, window) == want
    # times out of order take the per-sample path, with the same answers
    order = rng.permutation(len(t_s))
    counts, window = T._windows_of(t_s[order], starts, ends)
    assert _spread(counts, window) == [want[i] for i in order]


def test_trial_windows_with_a_missing_bound_hold_nothing_past_it():
    t_s = np.arange(10.0)
    starts, ends = np.array([1.0, 4.0]), np.array([np.nan, 6.0])
    counts, window = T._windows_of(t_s, starts, ends)
    assert _spread(counts, window) == [-1, -1, -1, -1, 1, 1, 1, -1, -1, -1]


@pytest.mark.parametrize("seed", range(10))
def test_text_from_runs_is_the_labels_row_by_row(seed):
    rng = np.random.default_rng(seed)
    labels = ["Seq", "RxnS", None, "", "naïve é", "x" * 40]
    codes = rng.integers(-1, len(labels), size=rng.integers(0, 30))
    counts = rng.integers(0, 9, size=len(codes))  # runs of every length, empty ones too
    got = T._text(labels, codes, counts)
    rows = np.repeat(codes, counts)
    want = [pd.NA if c < 0 or labels[c] is None else labels[c] for c in rows.tolist()]
    assert got.tolist() == want and got.dtype == pd.StringDtype()
    arrow = pa.chunked_array(got._pa_array).combine_chunks()
    assert arrow.type == pa.large_string() and arrow.null_count == sum(v is pd.NA for v in want)
    assert T._text(labels, rows).tolist() == want  # per-row codes: the same


def test_text_of_one_label_size_is_a_ramp_and_tiles_long_runs():
    got = T._text(["ab", "cd"], np.array([0, 1, 0]), np.array([5, 1000, 3000]))
    assert got.tolist() == ["ab"] * 5 + ["cd"] * 1000 + ["ab"] * 3000
    offsets = np.frombuffer(got._pa_array.chunk(0).buffers()[1], dtype=np.int64)
    assert np.array_equal(offsets, 2 * np.arange(4006))


def test_ints_from_runs_are_the_values_row_by_row():
    per_code = pd.Series([3, None, 7], dtype=object)
    got = T._ints(per_code, np.array([2, -1, 0, 1]), np.array([2, 1, 0, 3]))
    assert got.tolist() == [7, 7, pd.NA, pd.NA, pd.NA, pd.NA]
    assert T._ints(per_code, np.array([2, 2, -1])).tolist() == [7, 7, pd.NA]


def test_sample_columns_keep_runs_and_give_per_sample_indices():
    session = np.array([0, 0, 0, 1, 1, 0, 0, -1])
    part = np.array([-1, 2, 2, 2, 2, 2, 3, -1])
    n = len(session)
    sc = SampleColumns.from_codes(("a", "b"), ("p", "q", "r", "s"), session, part,
                                  np.arange(n, dtype=float), np.zeros((len(VALUE_COLUMNS), n)),
                                  np.arange(n, dtype=np.uint32))
    assert sc.starts.tolist() == [0, 1, 3, 5, 6, 7] and sc.counts.tolist() == [1, 2, 2, 1, 1, 1]
    assert sc.session.tolist() == session.tolist() and sc.part.tolist() == part.tolist()
    assert sc.flags.dtype == np.int64 and sc.frame()["flags"].dtype == np.uint32


def _rows(t0: float, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = np.zeros(n, dtype=sample_dtype())
    rows["t_s"] = t0 + np.arange(n) * 0.001
    for c in VALUE_COLUMNS:
        rows[c] = rng.normal(0, 0.3, n)
    rows["flags"] = rng.integers(0, 2**32 - 1, n, dtype=np.uint64)
    return rows


@pytest.fixture(scope="module")
def many_blocks(new_db):
    """Two sessions of many small bs-zstd blocks, some in a part, some of odd sizes."""
    store = open_store(str(new_db("many")), create=True)
    store.create_study("many", "[study]\nname = 'many'\n", seed=1)
    store.add_subject("S01", 0.05, 0.30, 0.35)
    sessions = []
    for s in range(2):
        sid = store.start_session("S01", "human", "op", "rig")
        part = store.add_part(sid, 1)
        store.add_samples(sid, None, _rows(10.0 * s, 95, s), block_rows=10)
        store.add_samples(sid, part, _rows(10.0 * s + 1, 203, s + 5), block_rows=20)
        store.add_samples(sid, None, _rows(10.0 * s + 2, 7, s + 9), block_rows=10)
        store.end_session(sid, "complete")
        sessions.append(sid)
    yield store, sessions
    store.close()


def _same(a: SampleColumns, b: SampleColumns) -> None:
    for name in ("starts", "run_session", "run_part", "session", "part", "t_s", "values",
                 "flags"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True), name
    assert a.session_ids == b.session_ids and a.part_ids == b.part_ids


def test_grouped_decoding_matches_block_by_block(many_blocks, monkeypatch):
    import batak.store.bulk as B

    store, sessions = many_blocks
    want = read_store_samples(store, sessions)
    assert want.counts.tolist() == [95, 203, 7, 95, 203, 7]  # runs: one session and part
    frames = pd.concat([store.read_samples(s) for s in sessions], ignore_index=True)
    assert np.array_equal(want.t_s, frames["t_s"].to_numpy())
    assert np.array_equal(want.flags, frames["flags"].to_numpy(dtype=np.int64))
    for group, fetch in ((1, 256), (3, 7), (64, 5)):
        monkeypatch.setattr(B, "GROUP_BLOCKS", group)
        monkeypatch.setattr(B, "FETCH_ROWS", fetch)
        monkeypatch.setattr(B, "THREADED_BYTES", 0)
        _same(read_store_samples(store, sessions), want)


@pytest.mark.parametrize(("data", "message"), [
    ("short", "sample block"),
    ("garbage", "does not decompress"),
])
def test_a_bad_block_in_a_group_is_reported_as_itself(new_db, data, message):
    store = open_store(str(new_db("bad")), create=True)
    store.create_study("bad", "[study]\nname = 'bad'\n", seed=1)
    store.add_subject("S01", 0.05, 0.30, 0.35)
    sid = store.start_session("S01", "human", "op", "rig")
    ids = store.add_samples(sid, None, _rows(0.0, 60, 1), block_rows=10)
    wrong = encode_block(np.zeros((9, 24)))  # a block of 9 samples where 10 are indexed
    b = S.sample_block.c
    with store.engine.begin() as conn:
        conn.execute(sa.update(S.sample_block).where(b.id == ids[3]).values(
            data=wrong.data if data == "short" else b"\x28\xb5\x2f\xfd" + b"x" * 40))
    with pytest.raises(StoreError, match=message):
        read_store_samples(store, [sid])
    store.close()


def test_a_short_and_a_long_block_that_add_up_are_not_read_as_two_good_ones(new_db):
    """Blocks 3 and 4 swapped for 9 and 11 samples: together the size a group expects,
    but the times at the blocks' ends are not the index's, so each block is decoded on
    its own and the short one is reported."""
    store = open_store(str(new_db("cancel")), create=True)
    store.create_study("cancel", "[study]\nname = 'cancel'\n", seed=1)
    store.add_subject("S01", 0.05, 0.30, 0.35)
    sid = store.start_session("S01", "human", "op", "rig")
    rows = _rows(0.0, 60, 2)
    ids = store.add_samples(sid, None, rows, block_rows=10)
    b = S.sample_block.c
    with store.engine.begin() as conn:
        for bid, chunk in ((ids[3], rows[30:39]), (ids[4], rows[39:50])):
            conn.execute(sa.update(S.sample_block).where(b.id == bid).values(
                data=encode_block(chunk).data))
    with pytest.raises(StoreError, match="sample block"):
        read_store_samples(store, [sid])
    store.close()


def _expected_context(frame: pd.DataFrame, data, windows: pd.DataFrame) -> pd.DataFrame:
    """The context columns worked out sample by sample."""
    sessions = data.sessions.set_index("session_id")
    parts = data.trials.drop_duplicates("part_id").set_index("part_id")
    w = windows.sort_values("start_s", kind="stable").reset_index(drop=True)
    rows = []
    for sid, pid, x in zip(frame["session_id"], frame["part_id"], frame["t_s"], strict=True):
        section = sessions.loc[sid, "section"]
        code = parts.loc[pid, "mapping_code"] if pid is not None else None
        mine = w[w["session_id"] == sid]
        k = _lookup(np.array([x]), mine["start_s"].to_numpy(), mine["end_s"].to_numpy())[0]
        rows.append({
            "session_id": sid, "subject": sessions.loc[sid, "subject"], "section": section,
            "part": parts.loc[pid, "part_index"] if pid is not None else pd.NA,
            "mapping": HUMAN_MAPPING if code is None or section == "human"
            else data.label(section, code),
            "test": mine["test"].iloc[k] if k >= 0 else pd.NA,
            "trial": mine["trial"].iloc[k] if k >= 0 else pd.NA,
        })
    out = pd.DataFrame(rows)
    for c in ("session_id", "subject", "section", "mapping", "test"):
        out[c] = out[c].astype(pd.StringDtype())
    for c in ("part", "trial"):
        out[c] = out[c].astype("Int64")
    return out


@pytest.mark.parametrize("shuffle", [False, True])
def test_samples_table_context_matches_a_lookup_per_sample(known, shuffle):
    store, _ = known
    data = load_study(store)
    frame = load_samples(store, data).frame()
    if shuffle:  # times out of order within a run take the per-sample path
        frame = frame.iloc[np.random.default_rng(3).permutation(len(frame))]
        frame = frame.sort_values(["session_id", "part_id"], kind="stable")
    frame = frame.reset_index(drop=True)
    windows = T.trial_windows(data)
    extra = windows.iloc[:2].assign(start_s=windows["start_s"].iloc[0] - 0.01,
                                    test="RxnM", trial=99)  # ties and overlaps
    windows = pd.concat([windows, extra], ignore_index=True)
    got = T.samples_table(frame, data, L_R, windows)
    want = _expected_context(frame, data, windows)
    pd.testing.assert_frame_equal(got[list(want.columns)], want)
    assert (got["t_s"].to_numpy() == frame["t_s"].to_numpy()).all()
    assert got["trial"].notna().sum() > 0 and got["trial"].isna().sum() > 0
