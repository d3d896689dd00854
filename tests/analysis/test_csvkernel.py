"""The compiled CSV kernel writes Arrow's text byte for byte, or declines the piece."""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pcsv
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from batak.analysis.csvkernel import KernelTable, piece_csv
from batak.analysis.export import csv_arrow_table, write_csv
from batak.analysis.samples_table import _text
from batak.analysis.shortest import f32_digits, shortest_f32


def arrow_text(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    pcsv.write_csv(table, sink, pcsv.WriteOptions(include_header=False, quoting_style="none"))
    return sink.getvalue().to_pybytes()


def kernel_text(table: pa.Table) -> bytes:
    text = piece_csv(table)
    assert text is not None, "the kernel declined a table it should write"
    return bytes(text)


def f32_from_bits(bits: np.ndarray) -> np.ndarray:
    return bits.astype(np.uint32).view(np.float32)


def float32_samples(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    """Every kind of float32: any bits, logged magnitudes, powers of two (the uneven gap),
    large integers (decimals exactly halfway between two floats), subnormals, specials."""
    return {
        "bits": f32_from_bits(rng.integers(0, 2 ** 32, n, dtype=np.uint64)),
        "logged": (rng.standard_normal(n) * 10.0 ** rng.integers(-8, 8, n)).astype(np.float32),
        "pow2": (np.ldexp(1.0, rng.integers(-149, 128, n)) *
                 rng.choice([-1.0, 1.0], n)).astype(np.float32),
        "ties": rng.integers(2 ** 22, 2 ** 31, n).astype(np.float32),
        "subnormal": f32_from_bits(rng.integers(1, 2 ** 23, n, dtype=np.uint64)),
        "specials": np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1.0, -1.0, 0.1, 1e-7,
                              1e-6, 1e10, 3.4028235e38, 1.4e-45] * (n // 13 + 1),
                             dtype=np.float32)[:n],
    }


@pytest.mark.parametrize("seed", [0, 1])
def test_float32_text_is_arrows_for_every_kind_of_value(seed):
    rng = np.random.default_rng(seed)
    for name, values in float32_samples(rng, 100_000).items():
        table = pa.table({"x": pa.array(values, from_pandas=False)})
        assert kernel_text(table) == arrow_text(table), name


def test_float32_text_reads_back_to_the_same_value():
    values = float32_samples(np.random.default_rng(7), 50_000)["bits"]
    values = values[np.isfinite(values)]
    lines = kernel_text(pa.table({"x": pa.array(values)})).decode().splitlines()
    through_double = np.array([float(s) for s in lines]).astype(np.float32)
    assert np.array_equal(through_double.view(np.uint32), values.view(np.uint32))
    again = pd.read_csv(io.StringIO("x\n" + "\n".join(lines)), dtype={"x": "float32"})["x"]
    assert np.array_equal(again.to_numpy().view(np.uint32), values.view(np.uint32))


def test_float64_text_is_arrows_and_a_17_digit_value_goes_to_arrow():
    rng = np.random.default_rng(3)
    short = np.round(rng.uniform(0, 5000, 50_000), 3)  # times in seconds, as logged
    table = pa.table({"t": pa.array(short)})
    assert kernel_text(table) == arrow_text(table)
    assert piece_csv(pa.table({"t": pa.array([0.5, 0.1 + 0.2])})) is None  # 0.30000000000000004


def test_float64_columns_whose_decimal_places_change_are_arrows_text():
    """The kernel tries a column's decimal places so far first: values needing fewer,
    more, none, or more than 15 digits (the piece goes to Arrow) after a run of them."""
    rng = np.random.default_rng(11)
    grid = np.round(np.arange(1, 20_001) * 0.005, 3)  # a 200 Hz clock: 1 to 3 places
    finer = np.round(rng.uniform(0, 100, 5000), 6)  # then 6
    coarse = np.round(rng.uniform(-1e6, 1e6, 5000), 1)  # then fewer, negative, large
    whole = rng.integers(-10 ** 14, 10 ** 14, 5000).astype(np.float64)  # 15 digits, none
    tiny = rng.uniform(0, 1e-9, 5000).round(20)  # more than 22 places
    values = np.concatenate([grid, finer, coarse, whole, tiny, grid])
    table = pa.table({"t": pa.array(values), "u": pa.array(values[::-1])})
    assert kernel_text(table) == arrow_text(table)
    long = pa.table({"t": pa.array(np.append(grid, 1 / 3))})  # 16 digits: Arrow's piece
    assert piece_csv(long) is None


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(-10 ** 15, 10 ** 15), st.integers(0, 25)), min_size=1,
                max_size=40))
def test_any_float64_decimals(pairs):
    values = np.array([d / 10.0 ** p for d, p in pairs])
    table = pa.table({"x": pa.array(values)})
    text = piece_csv(table)
    if text is not None:  # else: a value of over 15 digits, Arrow's to write
        assert bytes(text) == arrow_text(table)


def test_integers_strings_and_missing_cells():
    table = pa.table({
        "i": pa.array([0, -1, None, 2 ** 63 - 1, -2 ** 63], pa.int64()),
        "j": pa.array([1, 2, 3, None, 5], pa.int32()),
        "s": pa.array(["S01", "", None, "ünïcode", "TL"], pa.large_string()),
        "u": pa.array(["a", "b", "c", "d", None], pa.string()),
        "f": pa.array([1.5, None, float("nan"), -0.0, 2.0], pa.float32()),
    })
    assert kernel_text(table) == arrow_text(table)
    sliced = table.slice(1, 3)  # offsets into shared buffers
    assert kernel_text(sliced) == arrow_text(sliced)


@pytest.mark.parametrize("text", ["a,b", 'say "x"', "two\nlines", "cr\r"])
def test_a_string_arrow_would_quote_is_left_to_arrow(text):
    assert piece_csv(pa.table({"s": pa.array(["ok", text])})) is None


def test_other_column_types_are_left_to_arrow():
    assert piece_csv(pa.table({"b": pa.array([True, False])})) is None
    assert piece_csv(pa.table({"x": pa.array([1.0])}).slice(0, 0)) is None


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(width=32, allow_nan=True, allow_infinity=True), min_size=1,
                max_size=50))
def test_any_float32_list(values):
    table = pa.table({"x": pa.array(np.array(values, dtype=np.float32), from_pandas=False),
                      "y": pa.array(np.array(values[::-1], dtype=np.float32))})
    assert kernel_text(table) == arrow_text(table)


def test_write_csv_of_a_big_frame_is_arrows_text(tmp_path, monkeypatch):
    """Pieces by the kernel and pieces Arrow had to write join into Arrow's file."""
    import batak.analysis.export as E

    written = []
    piece = E.KernelTable.piece

    def counting(self, lo, hi, *buffers):
        text = piece(self, lo, hi, *buffers)
        written.append(text is not None)
        return text

    monkeypatch.setattr(E.KernelTable, "piece", counting)
    rng = np.random.default_rng(5)
    n = 250_000  # above the threaded size: pieces on worker threads
    t = np.round(np.arange(n) * 0.005, 3)
    t[123_456] = 0.1 + 0.2  # this piece needs Arrow's 17 digits
    df = pd.DataFrame({
        "subject": pd.array(np.where(np.arange(n) < n // 2, "S01", "S02"), dtype="string"),
        "trial": pd.array(np.where(rng.random(n) < 0.1, None, np.arange(n) // 400),
                          dtype="Int64"),
        "t_s": t,
        "x": np.repeat(rng.standard_normal(n // 5), 5).astype(np.float32),
        "ok": pd.array(rng.random(n) < 0.5, dtype="boolean"),
    })
    write_csv(df, tmp_path / "x.csv")
    expected = b"subject,trial,t_s,x,ok\n" + arrow_text(csv_arrow_table(df))
    assert (tmp_path / "x.csv").read_bytes() == expected
    assert sorted(written) == [False] + [True] * (len(written) - 1)  # one piece for Arrow


def test_any_rows_of_a_table_with_nulls_are_arrows_text():
    """A piece may start at any row of a (sliced) table: validity bits and string offsets
    are read from there."""
    rng = np.random.default_rng(7)
    n = 3_000
    x = rng.standard_normal(n).astype(np.float32)
    table = pa.table({
        "s": pa.array(np.where(rng.random(n) < 0.2, None, rng.choice(["a", "bc", ""], n))),
        "x": pa.array(x, mask=rng.random(n) < 0.3),
        "t": pa.array(np.arange(n) * 0.25, mask=rng.random(n) < 0.1),
        "k": pa.array(np.arange(n), mask=rng.random(n) < 0.1),
    }).slice(13, n - 20)
    kernel = KernelTable.prepare(table)
    for lo, hi in [(0, 1), (1, 9), (5, 700), (699, 2_900), (0, table.num_rows)]:
        assert bytes(kernel.piece(lo, hi)) == arrow_text(table.slice(lo, hi - lo))
    out, scratch = kernel.out_buffer(3_000), kernel.scratch(3_000)  # used again and again
    for lo, hi in [(699, 2_900), (0, 1), (5, 700), (0, table.num_rows), (1, 9)]:
        assert bytes(kernel.piece(lo, hi, out, scratch)) == arrow_text(table.slice(lo, hi - lo))
    with pytest.raises(ValueError, match="too small"):
        kernel.piece(0, 2_000, kernel.out_buffer(1_000), scratch)


def test_labels_spread_over_runs_of_codes():
    codes = np.array([0, 0, -1, 1, 2, 2, 0, -1])
    out = _text(["S01", None, "ü"], codes)
    assert list(out.astype(object)) == ["S01", "S01", pd.NA, pd.NA, "ü", "ü", "S01", pd.NA]
    assert list(_text([], np.array([-1, -1])).astype(object)) == [pd.NA, pd.NA]
    assert len(_text(["a"], np.array([], dtype=np.int64))) == 0


def test_the_vectorised_digits_are_the_scalar_searchs_and_cover_logged_values():
    rng = np.random.default_rng(11)
    values = rng.standard_normal(200_000) * 10.0 ** rng.integers(-2, 5, 200_000)  # logged sizes
    bits = values.astype(np.float32).view(np.uint32)
    digits = np.empty(len(bits), dtype=np.int32)
    exponent = np.empty(len(bits), dtype=np.int8)
    width = np.empty(len(bits), dtype=np.int8)
    f32_digits(bits, digits, exponent, width)
    done = np.flatnonzero(width > 0)
    assert len(done) > 0.9 * len(bits)  # the fast path is the one logged values take
    for i in done[::7]:
        assert (digits[i], exponent[i], width[i]) == shortest_f32(int(bits[i]) & 0x7FFFFFFF)


def test_short_values_get_their_digits_padded_from_the_vectorised_loop():
    """A value of few digits (a pose at rest: 0.35, -0.27225) is its rounding to
    p_safe - 2 digits with the zeros stripped: the scalar search's digits."""
    rng = np.random.default_rng(12)
    short = [round(float(v), int(k)) for v, k in
             zip(rng.standard_normal(50_000), rng.integers(1, 7, 50_000), strict=True)]
    values = np.concatenate([short, [0.35, -0.45, 0.21175, -0.27225, 1e-4, 123.5, 1e6]])
    bits = values.astype(np.float32).view(np.uint32)
    digits = np.empty(len(bits), dtype=np.int32)
    exponent = np.empty(len(bits), dtype=np.int8)
    width = np.empty(len(bits), dtype=np.int8)
    f32_digits(bits, digits, exponent, width)
    padded = np.flatnonzero(width < 0)
    assert len(padded) > 0.5 * len(bits)
    for i in padded:
        d, q = int(digits[i]), int(exponent[i])
        while d % 10 == 0:
            d, q = d // 10, q + 1
        assert (d, q, len(str(d))) == shortest_f32(int(bits[i]) & 0x7FFFFFFF)


def test_the_longest_float32_texts_fit_their_rows():
    """-0.0000140663515 is 16 characters: a row of them fills its estimate to the byte."""
    rng = np.random.default_rng(21)
    x = -rng.uniform(1e-5, 1.5e-5, 50_000).astype(np.float32)
    longest = np.array([v for v in x if len(np.format_float_positional(v, unique=True)) == 16],
                       dtype=np.float32)[:1_600].reshape(200, 8)
    table = pa.table({f"c{j}": pa.array(longest[:, j]) for j in range(8)})
    assert kernel_text(table) == arrow_text(table)


def test_a_buffer_short_of_a_row_is_declined_not_overrun():
    from batak.analysis.csvkernel import SLACK, piece_text

    table = pa.table({"x": pa.array(np.arange(100, dtype=np.float32) / 7)})
    kernel = KernelTable.prepare(table)
    out = np.zeros(kernel.per_row * 10 + SLACK, dtype=np.uint8)  # room for 10 rows of 100
    assert piece_text(kernel.kinds, kernel.cols, *kernel._args, 0, 100, kernel.per_row, out,
                      kernel.scratch(100)) == -1


def test_uint64_columns_go_to_arrow():
    assert piece_csv(pa.table({"u": pa.array([2**64 - 1, 1], pa.uint64())})) is None


def test_integers_of_every_length_are_arrows_text():
    ints = [0] + [s * (10 ** k + d) for k in range(19) for d in (0, 7, -1) for s in (1, -1)
                  if 0 < 10 ** k + d < 2 ** 63]
    table = pa.table({"i": pa.array(ints, pa.int64())})
    assert kernel_text(table) == arrow_text(table)


def _from_pandas_text(df: pd.DataFrame) -> bytes:
    """Arrow's CSV of the frame converted by ``from_pandas`` (NaN as missing)."""
    sink = io.BytesIO()
    pcsv.write_csv(pa.Table.from_pandas(df, preserve_index=False), sink,
                   pcsv.WriteOptions(include_header=True, quoting_style="none"))
    return sink.getvalue()


def test_float_columns_go_to_arrow_with_nan_as_missing_like_from_pandas():
    nan_bits = np.array([0x7FC00001, 0xFFC00000], dtype=np.uint32).view(np.float32)
    grid = np.arange(12, dtype=np.float64).reshape(4, 3)  # columns of a 2-D block: strided
    df = pd.DataFrame({
        "clean32": np.array([0.35, -1.5, 1e-7, 3e38], dtype=np.float32),
        "nan32": np.array([np.nan, 1.0, nan_bits[0], nan_bits[1]], dtype=np.float32),
        "nan64": [np.inf, np.nan, -0.0, 2.5],
        "all_nan": [np.nan] * 4,
        "strided": grid[:, 1],
        "text": ["a", None, "b", "c"],
        "n": pd.array([1, None, 3, 4], dtype="Int64"),
    })
    table = csv_arrow_table(df)
    assert table.column_names == list(df.columns)
    for name in df.columns:
        expected = pa.Table.from_pandas(df[[name]], preserve_index=False).column(0)
        assert table.column(name).equals(expected), name
        assert table.column(name).null_count == expected.null_count
    sink = io.BytesIO()
    pcsv.write_csv(table, sink, pcsv.WriteOptions(include_header=True, quoting_style="none"))
    assert sink.getvalue() == _from_pandas_text(df)
    swapped = pd.DataFrame({"s": np.array([1.25, np.nan], dtype=">f8")})
    with pytest.raises(pa.ArrowException):  # as from_pandas: write_csv then goes to pandas
        csv_arrow_table(swapped)


def test_a_big_frames_float_columns_are_converted_alike_on_threads():
    rng = np.random.default_rng(5)
    n = 200_000  # CSV_THREADED_ROWS: the columns are converted on threads
    x = rng.standard_normal(n).astype(np.float32)
    x[::7] = np.nan
    df = pd.DataFrame({"x": x, "t": np.arange(n) * 0.005, "s": ["a"] * n,
                       "y": np.where(np.arange(n) % 3 == 0, np.nan, 1.5)})
    table = csv_arrow_table(df)
    expected = pa.Table.from_pandas(df, preserve_index=False)
    assert table.column_names == expected.column_names
    for name in df.columns:
        assert table.column(name).equals(expected.column(name)), name
