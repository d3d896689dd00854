"""Trajectory samples in blocks: one database row per flush, not one per sample.

At 1 kHz for six hours a row per sample would be 21.6 million rows; a block of about
one second is one row of raw little-endian bytes. The column layout is fixed and
documented in ``batak.samplerow`` (``SAMPLE_COLUMNS``); NaN means "not measured" (e.g.
the robot columns in the human section).

Block payload, column-major, ``n`` samples:

* ``t_s``: n x float64 (host seconds; float64 keeps microseconds over days)
* the 22 value columns: n x float32 each in layout ``v1-f4`` (the default; sub-micron
  for metres and radians) or n x float64 each in layout ``v1-f8`` (lossless)
* ``flags``: n x uint32 (bit field, meaning owned by the teleop loop)

Codecs: ``bs-zstd`` (written by default): each of the three sections byte-shuffled (its
elements' first bytes, then their second bytes, ...: the slowly changing high bytes of
neighbouring samples end up side by side), then zstd level 1, which compresses those
planes both quicker and smaller than zlib does; ``zlib`` (written before, still read);
``raw``.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow as pa

from batak.errors import StoreError
from batak.samplerow import SAMPLE_ROW

SAMPLE_COLUMNS: tuple[str, ...] = SAMPLE_ROW.columns
N_COLUMNS = len(SAMPLE_COLUMNS)
T_COLUMN, VALUES, FLAGS_COLUMN = SAMPLE_ROW["t"].start, slice(1, -1), SAMPLE_ROW["flags"].start
"""A block's three sections in the row's order: t_s first, the values, flags last."""
VALUE_COLUMNS = SAMPLE_COLUMNS[VALUES]
LAYOUTS = {"v1-f4": np.dtype("<f4"), "v1-f8": np.dtype("<f8")}
DEFAULT_LAYOUT = "v1-f4"
CODECS = ("bs-zstd", "zlib", "raw")
DEFAULT_CODEC = "bs-zstd"
ZSTD_LEVEL = 1
_ZSTD = pa.Codec("zstd", ZSTD_LEVEL)  # pyarrow's, already loaded with pandas


def payload_size(n: int, layout: str) -> int:
    """Bytes of an uncompressed block of n samples."""
    return n * (8 + len(VALUE_COLUMNS) * LAYOUTS[layout].itemsize + 4)


def _sections(n: int, layout: str) -> tuple[tuple[int, int], ...]:
    """(length in bytes, element size) of t_s, the values and flags, in payload order."""
    width = LAYOUTS[layout].itemsize
    return (8 * n, 8), (len(VALUE_COLUMNS) * width * n, width), (4 * n, 4)


def _shuffle(raw: np.ndarray, n: int, layout: str, inverse: bool = False) -> bytes:
    """Byte planes of each section (or, ``inverse``, the elements back from their planes:
    one strided copy per plane into its byte column, cheaper than a transposed copy)."""
    out, at = [], 0
    for size, width in _sections(n, layout):
        part = raw[at:at + size]
        at += size
        if inverse:
            planes = part.reshape(width, -1)
            elements = np.empty((planes.shape[1], width), np.uint8)
            for j in range(width):
                elements[:, j] = planes[j]
            out.append(elements.tobytes())
        else:
            out.append(np.ascontiguousarray(part.reshape(-1, width).T).tobytes())
    return b"".join(out)


def inflate(data: bytes, n: int, layout: str, codec: str) -> bytes:
    """A stored block's payload as uncompressed bytes in the layout above."""
    if layout not in LAYOUTS or codec not in CODECS:
        raise StoreError(f"sample block in unknown layout {layout!r} / codec {codec!r}")
    expected = payload_size(n, layout)
    try:
        if codec == "zlib":
            raw = zlib.decompress(data, bufsize=max(expected, 1))
        elif codec == "bs-zstd":
            planes = _ZSTD.decompress(data, decompressed_size=expected, asbytes=True)
            raw = _shuffle(np.frombuffer(planes, np.uint8), n, layout, inverse=True) \
                if len(planes) == expected else planes
        else:
            raw = bytes(data)
    except (zlib.error, OSError, pa.ArrowException) as err:
        raise StoreError(f"sample block ({codec}) does not decompress to the {expected} bytes "
                         f"{n} samples in {layout} need: {err}") from err
    if len(raw) != expected:
        raise StoreError(f"sample block is {len(raw)} bytes; {n} samples in {layout} "
                         f"need {expected}")
    return raw


def sample_dtype() -> np.dtype:
    """The structured dtype ``as_matrix`` accepts (and ``read_samples`` mirrors)."""
    return np.dtype([(c, "<u4" if c == "flags" else "<f8") for c in SAMPLE_COLUMNS])


def as_matrix(samples: np.ndarray) -> np.ndarray:
    """Samples as an (n, N_COLUMNS) float64 matrix in ``SAMPLE_COLUMNS`` order.

    Accepts a structured array with those field names, a 2-D array with
    ``N_COLUMNS`` columns, or one sample as a 1-D array of ``N_COLUMNS`` values.
    """
    array = np.asarray(samples)
    if array.dtype.names is not None:
        missing = [c for c in SAMPLE_COLUMNS if c not in array.dtype.names]
        if missing:
            raise StoreError(f"samples lack columns {', '.join(missing)}")
        matrix = np.column_stack([array[c].astype(np.float64) for c in SAMPLE_COLUMNS])
        return matrix.reshape(-1, N_COLUMNS)
    if array.ndim == 1 and array.shape[0] == N_COLUMNS:
        array = array.reshape(1, N_COLUMNS)
    if array.ndim != 2 or array.shape[1] != N_COLUMNS:
        raise StoreError(f"samples must have {N_COLUMNS} columns "
                         f"({SAMPLE_COLUMNS[0]} .. {SAMPLE_COLUMNS[-1]}); got shape {array.shape}")
    return np.asarray(array, dtype=np.float64)


@dataclass(frozen=True, slots=True)
class EncodedBlock:
    t0_s: float
    t1_s: float
    n: int
    layout: str
    codec: str
    data: bytes


def check_matrix(matrix: np.ndarray, layout: str = DEFAULT_LAYOUT) -> None:
    """Refuse what a block cannot store, so a writer finds out at append time."""
    if layout not in LAYOUTS:
        raise StoreError(f"unknown sample layout {layout!r}; known: {', '.join(LAYOUTS)}")
    if not np.all(np.isfinite(matrix[:, T_COLUMN])):
        raise StoreError("sample times t_s must be finite")
    flags = matrix[:, FLAGS_COLUMN]
    if not np.all((flags >= 0) & (flags <= 0xFFFFFFFF) & (flags == np.floor(flags))):
        raise StoreError("sample flags must be integers in 0..2**32-1")
    if layout == "v1-f4":
        values = matrix[:, VALUES]
        too_big = np.isfinite(values) & (np.abs(values) > np.finfo(np.float32).max)
        if np.any(too_big):
            raise StoreError("a sample value is too large for float32; use layout v1-f8")


def encode_block(matrix: np.ndarray, layout: str = DEFAULT_LAYOUT,
                 compress: bool = True) -> EncodedBlock:
    """Pack an (n, N_COLUMNS) float64 matrix into one block's bytes."""
    matrix = as_matrix(matrix)
    n = matrix.shape[0]
    if n == 0:
        raise StoreError("a sample block needs at least one sample")
    check_matrix(matrix, layout)
    t = matrix[:, T_COLUMN]
    flags = matrix[:, FLAGS_COLUMN]
    with np.errstate(over="ignore"):
        values = matrix[:, VALUES].T.astype(LAYOUTS[layout])
    payload = (t.astype("<f8").tobytes() + np.ascontiguousarray(values).tobytes()
               + flags.astype("<u4").tobytes())
    codec = DEFAULT_CODEC if compress else "raw"
    if compress:
        payload = _ZSTD.compress(_shuffle(np.frombuffer(payload, np.uint8), n, layout),
                                 asbytes=True)
    return EncodedBlock(float(t[0]), float(t[-1]), n, layout, codec, payload)


def decode_block(data: bytes, n: int, layout: str, codec: str) -> np.ndarray:
    """The (n, N_COLUMNS) float64 matrix stored in one block."""
    raw = inflate(data, n, layout, codec)
    value_dtype = LAYOUTS[layout]
    t_end = n * 8
    v_end = t_end + n * len(VALUE_COLUMNS) * value_dtype.itemsize
    matrix = np.empty((n, N_COLUMNS), dtype=np.float64)
    matrix[:, T_COLUMN] = np.frombuffer(raw[:t_end], dtype="<f8")
    matrix[:, VALUES] = np.frombuffer(raw[t_end:v_end], dtype=value_dtype).reshape(-1, n).T
    matrix[:, FLAGS_COLUMN] = np.frombuffer(raw[v_end:], dtype="<u4")
    return matrix


def frame_from_matrix(matrix: np.ndarray) -> pd.DataFrame:
    frame = pd.DataFrame(matrix, columns=list(SAMPLE_COLUMNS))
    frame["flags"] = frame["flags"].astype(np.uint32)
    return frame


def split_rows(matrix: np.ndarray, block_rows: int) -> list[np.ndarray]:
    return [matrix[i:i + block_rows] for i in range(0, matrix.shape[0], block_rows)]
