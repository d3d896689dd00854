"""CSV rows of a big table in compiled code, byte for byte the text Arrow's writer gives.

A samples export is millions of rows of float32 values, and Arrow spends most of a CSV
export turning floats into text (about 70 ns a value); this kernel writes the same bytes
in a fraction of the time. Digits are the shortest that read back, as Arrow picks them
(``shortest``); the layout is Arrow's too (positional for decimal exponents -6..9, else
``1.5e+10``; ``-0``, ``inf``, ``nan``; an empty cell for a missing value). A value the
kernel cannot prove (a float64 that needs 16 or 17 digits, say) makes it decline its
piece of rows, which then goes to Arrow: a file is Arrow's text throughout.

``KernelTable`` reads an Arrow table of floats, integers and strings out once; its
``piece`` gives some rows' text, or None for Arrow to do. Digits are made and cells
copied a word at a time (``words``). The kernels release the GIL: pieces format in
parallel.
"""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from batak.analysis.shortest import (
    POW10_I,
    f32_digits,
    ndigits,
    normalised,
    shortest_f32,
    shortest_f64,
)
from batak.analysis.words import load8, store8
from batak.jit import jit

F32, F64, INT, STR = 0, 1, 2, 3
STRUCTURAL = np.zeros(256, dtype=np.bool_)  # bytes a cell written unquoted must not hold
STRUCTURAL[[ord(","), ord('"'), ord("\n"), ord("\r")]] = True


U8, U10, U16, U19, U32, U64 = (np.uint64(k) for k in (8, 10, 16, 19, 32, 64))
U100, U103, U5243, U1E4, U1E8 = (np.uint64(k) for k in (100, 103, 5243, 10_000, 10 ** 8))
LANES_7F = np.uint64(0x0000007F0000007F)
LANES_0F = np.uint64(0x000F000F000F000F)
ZEROS8 = np.uint64(0x3030303030303030)  # "00000000"
POINT_ZEROS8 = np.uint64(0x3030303030302E30)  # "0.000000"
POINT = np.uint64(46)
LOW_BYTES = np.array([(1 << (8 * k)) - 1 for k in range(8)], dtype=np.uint64)


@jit(inline=True)
def _ascii8(v: np.uint64) -> np.uint64:
    """v < 10**8 as its 8 digits (zero-padded) in ASCII, the first in the lowest byte:
    split into halves, quarters and digits side by side in one word (division by a
    constant as multiply and shift, exact in these ranges)."""
    x = (v // U1E4) | ((v % U1E4) << U32)
    q = ((x * U5243) >> U19) & LANES_7F
    y = ((x - q * U100) << U16) | q
    r = ((y * U103) >> U10) & LANES_0F
    return (((y - r * U10) << U8) | r) + ZEROS8


@jit(inline=True)
def _put_digits(d: int, nd: int, out: np.ndarray, pos: int) -> int:
    """The nd digits of 0 <= d < 10**nd (nd <= 16) at out[pos:], in one or two word
    stores (up to 16 bytes written: the ones past the digits are written over later)."""
    u = np.uint64(d)
    lo = _ascii8(u % U1E8)
    z = 16 - nd  # leading zeros of the 16-digit form
    if z >= 8:
        store8(out, pos, lo >> np.uint64(8 * (z - 8)))
    elif z == 0:
        store8(out, pos, _ascii8(u // U1E8))
        store8(out, pos + 8, lo)
    else:
        s = np.uint64(8 * z)
        store8(out, pos, (_ascii8(u // U1E8) >> s) | (lo << (U64 - s)))
        store8(out, pos + 8, lo >> s)
    return pos + nd


@jit(inline=True)
def _copy_words(src: np.ndarray, a: int, b: int, out: np.ndarray, pos: int) -> int:
    """src[a:b] to out[pos:], a word at a time: two words whatever the length (most cells
    are short: no branch for them), then the rest; it reads up to 15 bytes past b and
    writes up to 15 past the copy (slack in both). Right when src is out too, as long as
    b <= pos: the bytes copied are all before any byte written."""
    store8(out, pos, load8(src, a))
    store8(out, pos + 8, load8(src, a + 8))
    for i in range(a + 16, b, 8):
        store8(out, pos + i - a, load8(src, i))
    return pos + b - a


@jit(inline=True)
def _put_decimal(neg: bool, d: int, q: int, nd: int, out: np.ndarray, pos: int) -> int:
    """d * 10**q as Arrow writes it (d > 0: nd <= 16 digits, the last not 0); returns the
    position after the text. The digits are written once, a word at a time, then a point
    or the integer digit before it is moved in (no division by a variable)."""
    e10 = q + nd - 1
    if neg:
        out[pos] = 45
        pos += 1
    if -6 <= e10 <= 9:
        if q >= 0:  # an integer: its digits, then zeros (q <= 9)
            pos = _put_digits(d, nd, out, pos)
            store8(out, pos, ZEROS8)
            store8(out, pos + 8, ZEROS8)
            return pos + q
        if e10 >= 0:  # a point among the digits: d.ddd with the first k moved left
            k = e10 + 1
            _put_digits(d, nd, out, pos + 1)
            if k < 8:  # in one word: k digits moved, the point, the rest as they are
                moved = load8(out, pos + 1) & LOW_BYTES[k]
                rest = load8(out, pos) & ~(LOW_BYTES[k] | (np.uint64(255) << np.uint64(8 * k)))
                store8(out, pos, moved | (POINT << np.uint64(8 * k)) | rest)
            else:
                for i in range(pos, pos + k):
                    out[i] = out[i + 1]
                out[pos + k] = 46
            return pos + nd + 1
        store8(out, pos, POINT_ZEROS8)  # 0.000ddd: "0." and -e10 - 1 zeros, then the digits
        return _put_digits(d, nd, out, pos + 1 - e10)
    end = pos + nd + (1 if nd > 1 else 0)  # d.ddde+x
    _put_digits(d, nd, out, pos + 1)
    out[pos] = out[pos + 1]
    if nd > 1:
        out[pos + 1] = 46
    out[end] = 101
    out[end + 1] = 43 if e10 > 0 else 45
    a = abs(e10)
    return _put_digits(a, 1 if a < 10 else 2 if a < 100 else 3, out, end + 2)


@jit(inline=True)
def _put_word(word: bytes, out: np.ndarray, pos: int) -> int:
    for ch in word:
        out[pos] = ch
        pos += 1
    return pos


@jit
def _put_f32(raw: int, out: np.ndarray, pos: int) -> int:
    neg = (raw >> 31) == 1
    bits = np.int64(raw & 0x7FFFFFFF)
    if bits >= 0x7F800000:  # inf, nan
        if bits > 0x7F800000:
            return _put_word(b"nan", out, pos)
        return _put_word(b"-inf" if neg else b"inf", out, pos)
    if bits == 0:
        return _put_word(b"-0" if neg else b"0", out, pos)
    d, q, nd = shortest_f32(bits)
    return _put_decimal(neg, d, q, nd, out, pos)


@jit
def _put_f64(x: float, out: np.ndarray, pos: int, places: np.ndarray, c: int) -> int:
    """-1 if x needs Arrow. ``places[c]``: the decimal places the column's values have
    needed so far, tried first (``shortest_f64``), raised when a value needs more."""
    if math.isnan(x):
        return _put_word(b"nan", out, pos)
    neg = math.copysign(1.0, x) < 0
    if math.isinf(x):
        return _put_word(b"-inf" if neg else b"inf", out, pos)
    if x == 0:
        return _put_word(b"-0" if neg else b"0", out, pos)
    d, q = shortest_f64(abs(x), places[c])
    if d < 0:
        return -1
    if -q > places[c]:
        places[c] = min(-q, 22)
    d, q, nd = normalised(d, q)
    return _put_decimal(neg, d, q, nd, out, pos)


@jit
def _put_int(v: int, out: np.ndarray, pos: int) -> int:
    if v < 0:
        if v == -9223372036854775807 - 1:
            return _put_word(b"-9223372036854775808", out, pos)
        out[pos] = 45
        pos += 1
        v = -v
    n = ndigits(v)
    if n <= 16:
        return _put_digits(v, n, out, pos)
    pos = _put_digits(v // POW10_I[16], n - 16, out, pos)  # the 1-3 leading digits
    return _put_digits(v % POW10_I[16], 16, out, pos)


@jit
def csv_rows(kinds, cols, f32, f32_ok, f32_digits_, f32_exp, f32_width, f64, f64_bits,
             f64_ok, ints, ints_ok, str_start, str_end, str_data, n_rows, row_bytes,
             out) -> int:
    """The rows as CSV text into ``out``; returns the bytes written, or -1 if a value
    needs Arrow. Column c is ``kinds[c]`` (F32, F64, INT, STR), column ``cols[c]`` of
    that kind's 2-D arrays ([row, column]: a row's cells side by side): float32 as their
    bits, float64 as values and bits, ``*_ok`` validity (False: an empty cell), strings
    ``str_data[str_start:str_end]`` (checked for commas, quotes and line breaks before).
    A float with the bits of the one above it copies that
    one's text; the float32 values formatted are, in row order, the ones ``_gather``
    picked, with their ``f32_digits`` (width 0: for the scalar search). A row takes at
    most ``row_bytes``; -1 too if ``out`` has not that and ``SLACK`` left for one."""
    n_cols = len(kinds)
    k = 0  # the next float32 value's digits
    prev_bits = np.zeros(n_cols, dtype=np.uint64)
    prev_start = np.zeros(n_cols, dtype=np.int64)
    prev_end = np.full(n_cols, -1, dtype=np.int64)  # -1: no text above to copy
    places = np.zeros(n_cols, dtype=np.int64)  # a float64 column's decimal places so far
    pos = 0
    for r in range(n_rows):
        if pos + row_bytes + SLACK > len(out):  # never past the buffer, whatever the estimate
            return -1
        for c in range(n_cols):
            if c:
                out[pos] = 44
                pos += 1
            kind = kinds[c]
            j = cols[c]
            if kind == INT:
                if ints_ok[r, j]:
                    pos = _put_int(ints[r, j], out, pos)
                continue
            if kind == STR:  # str_data has 16 bytes of slack
                pos = _copy_words(str_data, str_start[r, j], str_end[r, j], out, pos)
                continue
            if not (f32_ok[r, j] if kind == F32 else f64_ok[r, j]):
                prev_end[c] = -1
                continue
            bits = np.uint64(f32[r, j]) if kind == F32 else f64_bits[r, j]
            start = pos
            if prev_end[c] >= 0 and bits == prev_bits[c]:
                pos = _copy_words(out, prev_start[c], prev_end[c], out, pos)
            else:
                if kind == F64:
                    pos = _put_f64(f64[r, j], out, pos, places, c)
                    if pos < 0:
                        return -1
                else:
                    w = f32_width[k]
                    if w == 0:
                        pos = _put_f32(f32[r, j], out, pos)
                    else:
                        d, q, nd = np.int64(f32_digits_[k]), np.int64(f32_exp[k]), np.int64(w)
                        if w < 0:
                            d, q, nd = normalised(d, q)
                        pos = _put_decimal((f32[r, j] >> 31) == 1, d, q, nd, out, pos)
                    k += 1
                prev_bits[c] = bits
            prev_start[c] = start
            prev_end[c] = pos
        out[pos] = 10
        pos += 1
    return pos


# the longest text of a value, with its comma: -0.0000140663515, -0.00000123456789012345
# (15 digits, the most the kernel writes), -9223372036854775808
CELL_BYTES = {F32: 17, F64: 24, INT: 21}
SLACK = 32  # bytes past the longest text: word stores write up to 16 beyond a cell


def _bitmap(arr: pa.Array) -> tuple[np.ndarray, int]:
    """An array's validity bitmap and its first bit, as Arrow holds it (empty: no nulls)."""
    if arr.null_count == 0:
        return _frozen(np.zeros(0, dtype=np.uint8)), 0
    return _frozen(np.frombuffer(arr.buffers()[0], dtype=np.uint8)), arr.offset


def _slots(arr: pa.Array, dtype) -> np.ndarray:
    """The value slots of a fixed-width array, nulls included (whatever they hold)."""
    return np.frombuffer(arr.buffers()[1], dtype=dtype, count=arr.offset + len(arr))[arr.offset:]


def _kind(t: pa.DataType) -> int | None:
    if pa.types.is_float32(t):
        return F32
    if pa.types.is_float64(t):
        return F64
    if pa.types.is_integer(t) and not pa.types.is_uint64(t):  # uint64 may not fit int64
        return INT
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        return STR
    return None


@jit
def _longest(offsets) -> int:
    """The longest string by its offsets (no array of lengths)."""
    most = 0
    for i in range(len(offsets) - 1):
        most = max(most, offsets[i + 1] - offsets[i])
    return int(most)


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only view: the compiled code takes a kind's columns as one tuple type, and
    most of them are Arrow's read-only buffers."""
    a = a.view()
    a.flags.writeable = False
    return a


@jit
def _gather(columns, bitmaps, first_bits, lo, values, ok, todo) -> int:
    """Rows lo.. of the columns (a tuple of arrays) side by side, values[r, j], with
    ok[r, j] from the columns' validity bitmaps (empty: no nulls); a block of rows at a
    time, so the writes stay in cache. Only the first ``values.shape[1]`` columns are
    read (a kind with none has a dummy).

    With a ``todo`` (float32: the values ``csv_rows`` formats rather than copies,
    present and not the bits of the one above, in row order), each block's are picked
    while it is in cache; returns how many (0 for an empty ``todo``)."""
    m, n_cols = values.shape
    ok[:, :] = True  # one fill; only the columns with nulls are read for their bits
    n = 0
    for b in range(0, m, 64):
        e = min(b + 64, m)
        for j in range(n_cols):
            col = columns[j]
            bits = bitmaps[j]
            for r in range(b, e):
                values[r, j] = col[lo + r]
            if len(bits) != 0:
                first = first_bits[j] + lo
                for r in range(b, e):
                    i = first + r
                    ok[r, j] = ((bits[i >> 3] >> (i & 7)) & 1) == 1
        if len(todo) == 0:
            continue
        for r in range(b, e):
            for j in range(n_cols):
                if ok[r, j] and not (r > 0 and ok[r - 1, j] and values[r, j] == values[r - 1, j]):
                    todo[n] = values[r, j]
                    n += 1
    return n


@jit
def piece_text(kinds, cols, f32_cols, f32_bitmaps, f32_first, n_f32, f64_cols, f64_bitmaps,
               f64_first, n_f64, int_cols, int_bitmaps, int_first, n_int, str_offsets,
               str_data, str_bitmaps, str_first, n_str, lo, hi, row_bytes, out,
               scratch) -> int:
    """Rows lo..hi of a table (its columns by kind as tuples: see ``KernelTable``) as CSV
    text into ``out``, in one call: gathered side by side, the float32 digits made for the
    values formatted, then ``csv_rows``. ``scratch`` holds the arrays for that, flat and
    big enough (``KernelTable.scratch``): a thread keeps one, as freshly allocated memory
    costs a page fault per 4 KB."""
    (s_f32, s_f32_ok, s_todo, s_digits, s_exponent, s_width, s_f64, s_f64_ok, s_ints,
     s_ints_ok, s_start, s_end, s_text) = scratch
    m = hi - lo
    f32 = s_f32[:m * n_f32].reshape((m, n_f32))
    f32_ok = s_f32_ok[:m * n_f32].reshape((m, n_f32))
    n = _gather(f32_cols, f32_bitmaps, f32_first, lo, f32, f32_ok, s_todo)
    digits = s_digits[:n]
    exponent = s_exponent[:n]
    width = s_width[:n]
    f32_digits(s_todo[:n], digits, exponent, width)
    f64 = s_f64[:m * n_f64].reshape((m, n_f64))
    f64_ok = s_f64_ok[:m * n_f64].reshape((m, n_f64))
    _gather(f64_cols, f64_bitmaps, f64_first, lo, f64, f64_ok, s_todo[:0])
    ints = s_ints[:m * n_int].reshape((m, n_int))
    ints_ok = s_ints_ok[:m * n_int].reshape((m, n_int))
    _gather(int_cols, int_bitmaps, int_first, lo, ints, ints_ok, s_todo[:0])
    str_start = s_start[:m * n_str].reshape((m, n_str))
    str_end = s_end[:m * n_str].reshape((m, n_str))
    text = s_text  # with 16 bytes of slack for word copies
    at = 0
    for j in range(n_str):
        offsets = str_offsets[j]
        data = str_data[j]
        bits = str_bitmaps[j]
        first = str_first[j] + lo
        base = offsets[lo]
        for i in range(base, offsets[hi]):
            ch = data[i]
            if STRUCTURAL[ch]:  # Arrow quotes it, or refuses
                return -1
            text[at + i - base] = ch
        for r in range(m):
            str_start[r, j] = at + offsets[lo + r] - base
            valid = len(bits) == 0 or ((bits[(first + r) >> 3] >> ((first + r) & 7)) & 1) == 1
            str_end[r, j] = at + offsets[lo + r + 1] - base if valid else str_start[r, j]
        at += offsets[hi] - base
    return csv_rows(kinds, cols, f32, f32_ok, digits, exponent, width, f64, f64.view(np.uint64),
                    f64_ok, ints, ints_ok, str_start, str_end, text, m, row_bytes, out)


class KernelTable:
    """A table's columns read out of Arrow once (value slots, validity bitmaps, string
    offsets and bytes, no copies), so a piece of rows is one compiled call
    (``piece_text``) that holds no GIL: pieces format on threads in parallel.

    ``prepare`` gives None when Arrow must write the table (a column of another type);
    ``piece`` gives None when its rows need Arrow (a value the kernel cannot prove, a
    string Arrow would quote)."""

    def __init__(self, kinds: list[int], n: int) -> None:
        self.kinds = np.array(kinds, dtype=np.int64)
        self.cols = np.empty(len(kinds), dtype=np.int64)
        self.n = n
        self.per_row = 1  # the longest text a row can have: cells, commas and the newline
        self.text_per_row = 0  # the longest a row's string cells can be together
        self._columns: dict[int, list] = {F32: [], F64: [], INT: [], STR: []}
        self._args: tuple = ()

    @classmethod
    def prepare(cls, table: pa.Table) -> KernelTable | None:
        n = table.num_rows
        kinds = [_kind(f.type) for f in table.schema]
        if not n or any(k is None for k in kinds):
            return None
        self = cls(kinds, n)
        columns = self._columns
        for c, kind in enumerate(kinds):
            col = table.column(c)  # one chunk as it is: combining copies even that
            arr = col.chunk(0) if col.num_chunks == 1 else col.combine_chunks()
            self.cols[c] = len(columns[kind])
            if kind == STR:
                wide = pa.types.is_large_string(arr.type)
                bufs = arr.buffers()
                offsets = np.frombuffer(bufs[1], dtype=np.int64 if wide else np.int32,
                                        count=arr.offset + n + 1)[arr.offset:]
                data = np.frombuffer(bufs[2], dtype=np.uint8, count=int(offsets[-1])) \
                    if offsets[-1] > 0 else np.zeros(0, dtype=np.uint8)
                columns[STR].append((_frozen(offsets.astype(np.int64, copy=False)),
                                     _frozen(data), *_bitmap(arr)))
                longest = _longest(offsets)
                self.per_row += longest + 1
                self.text_per_row += longest
                continue
            if kind == F32:
                values = _slots(arr, np.uint32)
            elif kind == F64:
                values = _slots(arr, np.float64)
            else:
                values = _slots(arr, np.int64) if pa.types.is_int64(arr.type) \
                    else pc.cast(arr, pa.int64()).fill_null(0).to_numpy()
            columns[kind].append((_frozen(values), *_bitmap(arr)))
            self.per_row += CELL_BYTES[kind]
        args = []
        for kind, dtype in ((F32, np.uint32), (F64, np.float64), (INT, np.int64)):
            cols = columns[kind] or [(_frozen(np.zeros(0, dtype=dtype)), *_bitmap(pa.array([])))]
            args += [tuple(v for v, _, _ in cols), tuple(b for _, b, _ in cols),
                     np.array([f for _, _, f in cols], dtype=np.int64), len(columns[kind])]
        text = columns[STR] or [(_frozen(np.zeros(1, dtype=np.int64)),
                                 _frozen(np.zeros(0, dtype=np.uint8)), *_bitmap(pa.array([])))]
        args += [tuple(o for o, _, _, _ in text), tuple(d for _, d, _, _ in text),
                 tuple(b for _, _, b, _ in text),
                 np.array([f for _, _, _, f in text], dtype=np.int64), len(columns[STR])]
        self._args = tuple(args)
        return self

    def out_buffer(self, rows: int) -> np.ndarray:
        """A buffer ``piece`` can write that many rows into."""
        return np.empty(self.per_row * rows + SLACK, dtype=np.uint8)

    def _scratch_sizes(self, rows: int) -> list[tuple[int, type]]:
        n_f32, n_f64, n_int, n_str = (len(self._columns[k]) for k in (F32, F64, INT, STR))
        cells = rows * n_f32
        return [(cells, np.uint32), (cells, np.bool_), (cells, np.uint32), (cells, np.int32),
                (cells, np.int8), (cells, np.int8), (rows * n_f64, np.float64),
                (rows * n_f64, np.bool_), (rows * n_int, np.int64), (rows * n_int, np.bool_),
                (rows * n_str, np.int64), (rows * n_str, np.int64),
                (rows * self.text_per_row + 16, np.uint8)]  # 16: word copies read past

    def scratch(self, rows: int) -> tuple[np.ndarray, ...]:
        """The working arrays of ``piece`` for up to that many rows (one per thread)."""
        return tuple(np.empty(size, dtype) for size, dtype in self._scratch_sizes(rows))

    def piece(self, lo: int, hi: int, out: np.ndarray | None = None,
              scratch: tuple[np.ndarray, ...] | None = None) -> memoryview | None:
        """Rows lo..hi as CSV text (no header; Arrow's text, unquoted), or None. ``out``
        and ``scratch`` (from ``out_buffer`` and ``scratch``, for at least hi - lo rows)
        may be given to be used again; the text is a view of ``out``."""
        rows = hi - lo
        out = self.out_buffer(rows) if out is None else out
        scratch = self.scratch(rows) if scratch is None else scratch
        sizes = self._scratch_sizes(rows)
        if len(out) < self.per_row * rows + SLACK or len(scratch) != len(sizes) or any(
                len(a) < size or a.dtype != dtype for a, (size, dtype) in zip(scratch, sizes,
                                                                               strict=True)):
            raise ValueError(f"buffers too small for {rows} rows")
        used = piece_text(self.kinds, self.cols, *self._args, lo, hi, self.per_row, out,
                          scratch)
        return None if used < 0 else memoryview(out)[:used]


def warm_up(layout: pa.Table) -> None:
    """Load the compiled kernels now: numba's start-up and its cache, about 0.3 s in a new
    process, that a benchmark keeps off its clock (on a thread beside the table's build
    it costs that build more than it saves: both need the GIL). A table's kernel is
    compiled for its count of columns of each kind: ``layout`` (a row or two with the
    columns of the table to come) has that one loaded, or compiled on a new install."""
    piece_csv(layout)


def piece_csv(table: pa.Table) -> memoryview | None:
    """The rows of ``table`` as CSV text (no header; Arrow's text, unquoted), or None when
    Arrow must write them (see ``KernelTable``)."""
    kernel = KernelTable.prepare(table)
    return None if kernel is None else kernel.piece(0, kernel.n)
