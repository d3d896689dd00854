"""Sample blocks round-trip exactly; the SampleWriter flushes in order and counts drops."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from batak.clock import VirtualClock
from batak.errors import StoreError
from batak.store import SAMPLE_COLUMNS, SampleWriter, Store, WriterReport, sample_dtype
from batak.store.samples import N_COLUMNS, decode_block, encode_block
from tests.store.helpers import make_test

FIXTURE_OK = settings(max_examples=25, deadline=None,
                      suppress_health_check=[HealthCheck.function_scoped_fixture])


@st.composite
def sample_matrices(draw: st.DrawFn, width: int = 32, max_rows: int = 300) -> np.ndarray:
    n = draw(st.integers(1, max_rows))
    values = draw(arrays(np.float64, (n, N_COLUMNS - 2),
                         elements=st.floats(width=width, allow_nan=True, allow_infinity=True)))
    times = draw(arrays(np.float64, n, elements=st.floats(-1e6, 1e6, allow_nan=False)))
    flags = draw(arrays(np.uint32, n))
    return np.column_stack([np.sort(times), values, flags.astype(np.float64)])


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit-for-bit equal, NaN included (signed zeros too)."""
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@given(sample_matrices(width=32), st.booleans())
def test_float32_layout_round_trips_float32_values_exactly(matrix: np.ndarray,
                                                          compress: bool) -> None:
    block = encode_block(matrix, "v1-f4", compress)
    back = decode_block(block.data, block.n, block.layout, block.codec)
    assert np.array_equal(back, matrix, equal_nan=True)
    assert (block.t0_s, block.t1_s, block.n) == (matrix[0, 0], matrix[-1, 0], len(matrix))


@given(sample_matrices(width=64), st.booleans())
def test_float64_layout_round_trips_bit_for_bit(matrix: np.ndarray, compress: bool) -> None:
    block = encode_block(matrix, "v1-f8", compress)
    assert _same(decode_block(block.data, block.n, block.layout, block.codec), matrix)


def test_bad_blocks_are_refused() -> None:
    matrix = np.zeros((3, N_COLUMNS))
    matrix[1, -1] = 0.5
    with pytest.raises(StoreError, match="flags"):
        encode_block(matrix)
    matrix[1, -1] = 0
    matrix[1, 1] = 1e300
    with pytest.raises(StoreError, match="float32"):
        encode_block(matrix)
    block = encode_block(np.zeros((3, N_COLUMNS)))
    with pytest.raises(StoreError, match="need"):
        decode_block(block.data, 4, block.layout, block.codec)
    with pytest.raises(StoreError, match="24 columns"):
        encode_block(np.zeros((3, 5)))


@FIXTURE_OK
@given(matrix=sample_matrices(width=32, max_rows=2500), block_rows=st.integers(1, 1200))
def test_samples_written_then_read_through_the_store(study: Store, matrix: np.ndarray,
                                                     block_rows: int) -> None:
    session_id = study.start_session("S01", "human", "op", "rig")
    try:
        part_id = study.add_part(session_id, 1)
        ids = study.add_samples(session_id, part_id, matrix, block_rows=block_rows)
        assert len(ids) == -(-len(matrix) // block_rows)
        frame = study.read_samples(session_id)
        assert list(frame.columns) == [*SAMPLE_COLUMNS, "part_id"]
        assert np.array_equal(frame[list(SAMPLE_COLUMNS)].to_numpy(np.float64), matrix,
                              equal_nan=True)
        assert set(frame["part_id"]) == {part_id}
    finally:
        study.end_session(session_id, "complete")


def test_structured_arrays_and_time_windows(study: Store) -> None:
    session_id, _ = make_test(study)
    rows = np.zeros(50, dtype=sample_dtype())
    rows["t_s"] = np.arange(50) / 10
    rows["phi3"] = np.linspace(-1, 1, 50)
    rows["flags"] = 3
    study.add_samples(session_id, None, rows, block_rows=7)
    window = study.read_samples(session_id, t_from=1.0, t_to=2.0)
    assert window["t_s"].tolist() == pytest.approx([i / 10 for i in range(10, 21)])
    assert (window["flags"] == 3).all()
    assert window["phi3"].tolist() == pytest.approx(rows["phi3"][10:21].tolist(), abs=1e-7)


def _rows(start: int, n: int) -> np.ndarray:
    block = np.zeros((n, N_COLUMNS))
    block[:, 0] = (start + np.arange(n)) / 1000
    block[:, 1] = start + np.arange(n)
    return block


@pytest.mark.parametrize("threaded", [False, True])
def test_writer_keeps_every_sample_in_order(study: Store, threaded: bool) -> None:
    session_id, _ = make_test(study)
    parts = [p.part_id for p in study.session_progress(session_id).parts]
    second = study.add_part(session_id, 2, "B")
    writer = SampleWriter(study, session_id, parts[0], block_rows=100, threaded=threaded)
    for start in range(0, 1000, 7):
        writer.append(_rows(start, 7))
        if start == 497:
            writer.set_part(second)
    writer.append(_rows(1001, 1)[0])  # a single sample as a 1-D row
    report = writer.close()
    assert (report.written, report.dropped, report.write_errors) == (1002, 0, 0)
    frame = study.read_samples(session_id)
    assert frame["theta_h1"].tolist() == list(range(1002))
    assert set(frame.loc[frame["theta_h1"] < 504, "part_id"]) == {parts[0]}
    assert set(frame.loc[frame["theta_h1"] >= 504, "part_id"]) == {second}
    blocks = study.table("sample_block")
    assert blocks["n"].max() <= 100


def test_writer_flushes_after_an_interval_of_host_time(study: Store) -> None:
    session_id, _ = make_test(study)
    clock = VirtualClock()
    writer = SampleWriter(study, session_id, block_rows=10_000, flush_interval_s=1.0,
                          threaded=False, clock=clock)
    writer.append(_rows(0, 10))
    clock.advance(0.99)
    writer.append(_rows(10, 1))
    assert len(study.table("sample_block")) == 0
    clock.advance(0.01)
    writer.append(_rows(11, 1))
    assert study.table("sample_block")["n"].tolist() == [12]
    assert writer.close().written == 12


def test_writer_refuses_bad_samples_at_append_time(study: Store) -> None:
    session_id, _ = make_test(study)
    writer = SampleWriter(study, session_id, threaded=True)
    bad = _rows(0, 3)
    bad[1, -1] = -1
    with pytest.raises(StoreError, match="flags"):
        writer.append(bad)
    writer.append(_rows(0, 3))
    assert writer.close() == WriterReport(3, 0, 1, 0, None)


def test_writer_counts_what_it_could_not_write(study: Store) -> None:
    writer = SampleWriter(study, "no-such-session", block_rows=10, max_backlog_rows=30,
                          threaded=False, close_timeout_s=0.0)
    for start in range(0, 50, 10):
        writer.append(_rows(start, 10))
    report = writer.close()
    assert report.written == 0 and report.dropped == 50
    assert report.write_errors >= 1 and "FOREIGN KEY" in report.last_error
    with pytest.raises(StoreError, match="closed"):
        writer.append(_rows(0, 1))


def test_blocks_written_before_in_zlib_still_decode_and_new_ones_are_smaller() -> None:
    """Old databases hold zlib blocks; new blocks are byte-shuffled zstd (smaller, and
    faster to write and read), and a damaged one is refused with the reason."""
    import zlib

    n = 1000
    t = np.arange(n) * 0.005
    matrix = np.column_stack([t, *(np.sin(t * (1 + c / 7)) for c in range(N_COLUMNS - 2)),
                              np.zeros(n)]).astype(np.float32).astype(np.float64)
    new = encode_block(matrix)
    raw = encode_block(matrix, compress=False)
    old = zlib.compress(raw.data, 1)
    assert new.codec == "bs-zstd" and raw.codec == "raw"
    np.testing.assert_array_equal(decode_block(old, n, "v1-f4", "zlib"), matrix)
    np.testing.assert_array_equal(decode_block(new.data, n, "v1-f4", "bs-zstd"), matrix)
    assert len(new.data) < len(old)
    with pytest.raises(StoreError, match="does not decompress"):
        decode_block(new.data[:-10], n, "v1-f4", "bs-zstd")
    with pytest.raises(StoreError, match="unknown layout"):
        decode_block(new.data, n, "v1-f4", "lz77")
