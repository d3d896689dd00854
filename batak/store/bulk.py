"""Bulk, read-only decoding of sample blocks for exports and analyses.

``queries.read_samples`` decodes one session's blocks one at a time into a float64 frame;
an export of a whole study wants all of them at once, column by column, in the width they
were stored in. ``read_sample_columns`` does that with one metadata query, one query for
the payloads, fetched in batches that are inflated and copied straight into the output
columns on worker threads (the codecs release the GIL) while the next batch is fetched;
neither the compressed nor the inflated bytes of the whole read are ever held at once.

The block format is the one documented in ``samples.py`` (column-major payload, layouts
``v1-f4`` / ``v1-f8``, its codecs, ``samples.inflate``); nothing here writes.
"""

from __future__ import annotations

import os
import sys
from collections import deque
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd
import pyarrow as pa
import sqlalchemy as sa

from batak.errors import StoreError
from batak.store import db
from batak.store import schema as S
from batak.store.samples import (
    CODECS,
    LAYOUTS,
    SAMPLE_COLUMNS,
    VALUE_COLUMNS,
    inflate,
    payload_size,
)

N_VALUES = len(VALUE_COLUMNS)
ID_CHUNK = 500  # ids per IN (...) when only some blocks are read
THREADED_BYTES = 4 << 20  # inflate in threads only when there is this much to do
FETCH_ROWS = 256  # blocks fetched (and handed to a decoding thread) at a time
GROUP_BLOCKS = 16  # bs-zstd blocks inflated and unshuffled together (about 1.6 MB)
_ZSTD = pa.Codec("zstd")
LITTLE = sys.byteorder == "little"  # byte planes go straight into native-order columns


@dataclass(frozen=True)
class SampleColumns:
    """Decoded samples of many sessions, in session order then block order.

    Samples come in runs of one session and part (blocks are written that way), so they
    are kept as runs: ``starts`` (each run's first sample), ``run_session`` and
    ``run_part`` (indices into ``session_ids`` / ``part_ids``; part -1 for samples written
    outside any part). Context per session or part is then spread over the runs, never
    looked up per sample; ``session`` and ``part`` give per-sample indices when wanted.
    ``values`` is ``(len(VALUE_COLUMNS), n)``: one contiguous row per value column, float32
    when every block read is in layout v1-f4, else float64. ``flags`` holds the uint32 bit
    fields as int64, the width of the table's integer column (taken without a copy).
    """

    session_ids: tuple[str, ...]
    part_ids: tuple[str, ...]
    starts: np.ndarray  # int64, first sample of each run
    run_session: np.ndarray  # int32, per run
    run_part: np.ndarray  # int32, per run, -1 = no part
    t_s: np.ndarray  # float64
    values: np.ndarray  # (22, n) float32 or float64
    flags: np.ndarray  # int64, 0 .. 2**32-1

    @classmethod
    def from_codes(cls, session_ids: Sequence[str], part_ids: Sequence[str],
                   session: np.ndarray, part: np.ndarray, t_s: np.ndarray,
                   values: np.ndarray, flags: np.ndarray) -> SampleColumns:
        """From per-sample session and part indices (a run ends where either changes)."""
        session = np.asarray(session, dtype=np.int32)
        part = np.asarray(part, dtype=np.int32)
        first = _run_heads(session, part)
        return cls(tuple(session_ids), tuple(part_ids), first, session[first], part[first],
                   t_s, values, np.asarray(flags, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def counts(self) -> np.ndarray:
        """Samples in each run."""
        return np.diff(np.append(self.starts, len(self)))

    @cached_property
    def session(self) -> np.ndarray:
        """Per sample: its index into ``session_ids`` (int32)."""
        return np.repeat(self.run_session, self.counts)

    @cached_property
    def part(self) -> np.ndarray:
        """Per sample: its index into ``part_ids`` (int32), -1 for none."""
        return np.repeat(self.run_part, self.counts)

    def column(self, name: str) -> np.ndarray:
        if name == "t_s":
            return self.t_s
        if name == "flags":
            return self.flags
        return self.values[VALUE_COLUMNS.index(name)]

    def frame(self) -> pd.DataFrame:
        """As ``read_samples`` frames, with ``session_id`` first: float64 values, uint32 flags."""
        sessions = np.asarray([*self.session_ids, None], dtype=object)
        parts = np.asarray([*self.part_ids, None], dtype=object)
        columns: dict[str, object] = {
            "session_id": pd.Series(sessions[self.session], dtype=object)}
        for name in SAMPLE_COLUMNS:
            col = self.column(name)
            columns[name] = col if name == "t_s" else col.astype(
                np.uint32 if name == "flags" else np.float64)
        columns["part_id"] = pd.Series(parts[self.part], dtype=object)  # -1: None
        return pd.DataFrame(columns, copy=False)


def _run_heads(session: np.ndarray, part: np.ndarray) -> np.ndarray:
    """Where a run of equal (session, part) pairs starts (int64 positions)."""
    if not len(session):
        return np.zeros(0, dtype=np.int64)
    change = session[1:] != session[:-1]
    change |= part[1:] != part[:-1]
    return np.concatenate([[0], np.flatnonzero(change) + 1]).astype(np.int64)


def _block_index(conn: sa.Connection, session_ids: Sequence[str] | None) -> pd.DataFrame:
    b = S.sample_block.c
    query = sa.select(b.id, b.session_id, b.part_id, b.seq, b.t0_s, b.t1_s, b.n, b.layout,
                      b.codec).order_by(b.session_id, b.seq)
    if session_ids is not None:
        query = query.where(b.session_id.in_(list(session_ids)))
    result = conn.execute(query)
    keys = list(result.keys())
    rows = result.all()
    columns = list(zip(*rows, strict=True)) if rows else [()] * len(keys)
    return pd.DataFrame({k: pd.Series(list(c), dtype=object) if k in ("id", "session_id",
                                                                      "part_id", "layout",
                                                                      "codec")
                         else np.asarray(c, dtype=float if k in ("t0_s", "t1_s") else np.int64)
                         for k, c in zip(keys, columns, strict=True)})


def count_sample_blocks(conn: sa.Connection) -> int:
    """How many sample blocks the database holds (0: no trajectories logged)."""
    return int(conn.execute(sa.select(sa.func.count()).select_from(S.sample_block)).scalar())


def _select_windows(index: pd.DataFrame, windows: pd.DataFrame) -> np.ndarray:
    """Which blocks overlap any (session_id, t_from, t_to) window."""
    keep = np.zeros(len(index), dtype=bool)
    if not len(index) or not len(windows):
        return keep
    bs = index["session_id"].to_numpy(dtype=object)
    t0 = index["t0_s"].to_numpy(dtype=float)
    t1 = index["t1_s"].to_numpy(dtype=float)
    ws = windows["session_id"].to_numpy(dtype=object)
    lo = windows["t_from"].to_numpy(dtype=float)
    hi = windows["t_to"].to_numpy(dtype=float)
    for sid in pd.unique(ws):
        rows = np.flatnonzero(bs == sid)
        if not len(rows):
            continue
        mine = ws == sid
        order = np.argsort(lo[mine], kind="stable")
        wlo, whi = lo[mine][order], hi[mine][order]
        reach = np.maximum.accumulate(whi)  # furthest end among windows starting so far
        # a block [t0, t1] overlaps a window iff some window starts <= t1 and ends >= t0
        k = np.searchsorted(wlo, t1[rows], side="right") - 1
        ok = k >= 0
        ok[ok] = reach[k[ok]] >= t0[rows][ok]
        keep[rows[ok]] = True
    return keep


def _payload_batches(conn: sa.Connection, ids: list[str], everything: bool,
                     session_ids: Sequence[str] | None) -> Iterator[list[tuple[str, bytes]]]:
    """(id, data) of the blocks, a batch of rows at a time (one query when reading
    everything); callers drop ids they did not index (blocks written since)."""
    b = S.sample_block.c
    if everything:
        query = sa.select(b.id, b.data)
        if session_ids is not None:
            query = query.where(b.session_id.in_(list(session_ids)))
        yield from conn.execute(query).partitions(FETCH_ROWS)
        return
    for lo in range(0, len(ids), ID_CHUNK):
        chunk = ids[lo:lo + ID_CHUNK]
        yield conn.execute(sa.select(b.id, b.data).where(b.id.in_(chunk))).all()


class _Decoder:
    """Inflates blocks straight into their slices of the output columns.

    Each block goes to the samples it owns in index order, so batches can be decoded in
    any order, on any thread; the compressed and inflated bytes of a batch are dropped as
    soon as it is done, never all held at once. ``bs-zstd`` blocks that sit side by side
    in the output with one size are inflated and unshuffled a group at a time: a few
    numpy calls per group rather than per block, so the decoding threads seldom wait on
    the GIL for each other.
    """

    def __init__(self, index: pd.DataFrame, value_dtype: np.dtype) -> None:
        self.slot = {bid: k for k, bid in enumerate(index["id"].tolist())}
        self.ns = index["n"].to_numpy(dtype=np.int64).tolist()
        self.t0 = index["t0_s"].to_numpy(dtype=float)  # each block's first and last time
        self.t1 = index["t1_s"].to_numpy(dtype=float)
        self.codecs = index["codec"].tolist()
        self.layouts = index["layout"].tolist()
        self.firsts = np.concatenate([[0], np.cumsum(self.ns, dtype=np.int64)]).tolist()
        total = self.firsts[-1]
        self.t_s = np.empty(total, dtype=np.float64)
        self.values = np.empty((N_VALUES, total), dtype=value_dtype)
        self.flags = np.zeros(total, dtype=np.int64)  # its high bytes stay zero

    def decode(self, rows: list[tuple[str, bytes]]) -> int:
        """Decode the indexed blocks among ``rows``; returns how many there were."""
        done = 0
        for group in self._groups(rows):
            if len(group) == 1 or not self._decode_group(group):
                for k, data in group:
                    self._decode_one(k, data)
            done += len(group)
        return done

    def _shuffled(self, k: int) -> bool:
        """Whether block k's planes go straight into the columns (see ``_unshuffle``)."""
        return (self.codecs[k] == "bs-zstd" and LAYOUTS[self.layouts[k]] == self.values.dtype
                and LITTLE)

    def _groups(self, rows: list[tuple[str, bytes]]) -> Iterator[list[tuple[int, bytes]]]:
        """The indexed rows as (slot, data), in groups of consecutive slots of one size
        that ``_unshuffle`` takes together; other blocks alone."""
        group: list[tuple[int, bytes]] = []
        for bid, data in rows:
            k = self.slot.get(bid)
            if k is None:  # written after the index was read
                continue
            if group:
                last = group[-1][0]
                if (k != last + 1 or len(group) >= GROUP_BLOCKS or self.ns[k] != self.ns[last]
                        or not self._shuffled(k) or not self._shuffled(last)):
                    yield group
                    group = []
            group.append((k, data))
        if group:
            yield group

    def _decode_one(self, k: int, data: bytes) -> None:
        n, layout, codec = self.ns[k], self.layouts[k], self.codecs[k]
        lo = self.firsts[k]
        hi = lo + n
        if self._shuffled(k):
            self._unshuffle(_zstd_planes(data, n, layout), n, lo, 1)
            return
        raw = inflate(data, n, layout, codec)
        width = LAYOUTS[layout]
        self.t_s[lo:hi] = np.frombuffer(raw, "<f8", n)
        self.values[:, lo:hi] = np.frombuffer(raw, width, N_VALUES * n,
                                              8 * n).reshape(N_VALUES, n)
        self.flags[lo:hi] = np.frombuffer(raw, "<u4", n, len(raw) - 4 * n)

    def _decode_group(self, group: list[tuple[int, bytes]]) -> bool:
        """Inflate a group's blocks as one zstd stream (frames concatenated) and unshuffle
        them together; False if that fails, or if a block's first or last time is not
        the index's (a short block and a long one would add up to the right size): the
        blocks are then decoded one by one, over what this wrote, each checked for its own
        size as ever, so the one at fault is reported."""
        k = group[0][0]
        n = self.ns[k]
        try:
            planes = _zstd_planes(b"".join(data for _, data in group), n, self.layouts[k],
                                  len(group))
        except StoreError:
            return False
        lo = self.firsts[k]
        self._unshuffle(planes, n, lo, len(group))
        slots = np.arange(k, k + len(group))
        heads = lo + n * np.arange(len(group))
        return bool((self.t_s[heads] == self.t0[slots]).all()
                    and (self.t_s[heads + n - 1] == self.t1[slots]).all())

    def _unshuffle(self, planes: bytes, n: int, lo: int, blocks: int) -> None:
        """Put the byte-shuffled payloads of ``blocks`` consecutive blocks of ``n`` samples
        straight into the output columns' bytes from sample ``lo`` on: one strided copy
        per byte plane and section, no unshuffled payload in between."""
        src = np.frombuffer(planes, np.uint8).reshape(blocks, -1)
        hi = lo + blocks * n
        width = self.values.dtype.itemsize
        sections = (  # (destination bytes: (columns, blocks, n, element bytes), plane count)
            (self.t_s[lo:hi].view(np.uint8).reshape(1, blocks, n, 8), 8),
            (self.values[:, lo:hi].view(np.uint8).reshape(N_VALUES, blocks, n, width), width),
            (self.flags[lo:hi].view(np.uint8).reshape(1, blocks, n, 8), 4),  # low 4 bytes
        )
        at = 0
        for dest, size in sections:
            count = dest.shape[0] * n
            plane = src[:, at:at + size * count].reshape(blocks, size, dest.shape[0], n)
            for j in range(size):  # plane j: byte j of every element, in element order
                dest[:, :, :, j] = plane[:, j].transpose(1, 0, 2)
            at += size * count


def _zstd_planes(data: bytes, n: int, layout: str, blocks: int = 1) -> bytes:
    """The byte planes of a ``bs-zstd`` block (see ``samples``), or of ``blocks`` blocks of
    ``n`` samples each (their frames concatenated), checked for size."""
    expected = payload_size(n, layout) * blocks
    try:
        planes = _ZSTD.decompress(data, decompressed_size=expected, asbytes=True)
    except (OSError, pa.ArrowException) as err:
        raise StoreError(f"sample block does not decompress (bs-zstd): {err}") from err
    if len(planes) != expected:
        raise StoreError(f"sample block is {len(planes)} bytes; {n * blocks} samples in {layout} "
                         f"need {expected}")
    return planes


def _decode_all(decoder: _Decoder, batches: Iterator[list[tuple[str, bytes]]],
                threaded: bool) -> int:
    """Decode batches as they are fetched, on worker threads when ``threaded`` (the
    codecs and numpy's copies release the GIL); returns how many indexed blocks were decoded."""
    if not threaded:
        return sum(decoder.decode(rows) for rows in batches)
    workers = min(os.cpu_count() or 1, 4)
    done = 0
    with ThreadPoolExecutor(workers) as pool:
        pending: deque = deque()
        for rows in batches:
            pending.append(pool.submit(decoder.decode, rows))
            while len(pending) > 2 * workers:  # bounds the fetched bytes not yet decoded
                done += pending.popleft().result()
        while pending:
            done += pending.popleft().result()
    return done


def read_sample_columns(conn: sa.Connection, session_ids: Sequence[str] | None = None,
                        windows: pd.DataFrame | None = None) -> SampleColumns:
    """Decode the sample blocks of ``session_ids`` (all sessions when None), in that order.

    ``windows`` (columns session_id, t_from, t_to, host seconds) restricts the read to the
    blocks that overlap one of them; whole blocks are returned, so callers cut the samples
    to their windows themselves.
    """
    index = _block_index(conn, session_ids)
    if session_ids is None:
        order = list(pd.unique(index["session_id"]))
    else:
        order = list(dict.fromkeys(session_ids))
    rank = {sid: i for i, sid in enumerate(order)}
    everything = windows is None
    if not everything:
        index = index[_select_windows(index, windows)]
    index = index[index["session_id"].isin(rank)]
    index = index.assign(_rank=index["session_id"].map(rank))
    index = index.sort_values(["_rank", "seq"], kind="stable").reset_index(drop=True)
    bad = set(index["layout"]) - set(LAYOUTS) | set(index["codec"]) - set(CODECS)
    if bad:
        raise StoreError(f"sample blocks in unknown layout/codec: {', '.join(sorted(bad))}")
    ns = index["n"].to_numpy(dtype=np.int64)
    f8 = (index["layout"] == "v1-f8").any()
    decoder = _Decoder(index, np.dtype("<f8") if f8 else np.dtype("<f4"))
    workers = min(os.cpu_count() or 1, 4)
    raw_bytes = int(ns.sum()) * (12 + N_VALUES * (8 if f8 else 4))  # about, inflated
    batches = _payload_batches(conn, index["id"].tolist(), everything, session_ids)
    done = _decode_all(decoder, batches, workers >= 2 and raw_bytes >= THREADED_BYTES)
    if done != len(index):
        raise StoreError(f"{len(index) - done} of {len(index)} sample blocks were deleted "
                         "while they were read")

    part_codes, part_ids = pd.factorize(index["part_id"], use_na_sentinel=True)
    session_codes = index["_rank"].to_numpy(dtype=np.int32)  # blocks are never empty (n >= 1)
    part_codes = part_codes.astype(np.int32)
    heads = _run_heads(session_codes, part_codes)
    return SampleColumns(
        session_ids=tuple(order),
        part_ids=tuple(part_ids),
        starts=np.asarray(decoder.firsts[:-1], dtype=np.int64)[heads],
        run_session=session_codes[heads],
        run_part=part_codes[heads],
        t_s=decoder.t_s, values=decoder.values, flags=decoder.flags)


def store_sample_blocks(store) -> int:
    """``count_sample_blocks`` on a ``Store``."""
    with db.converted("count samples", store.where), store.engine.connect() as conn:
        return count_sample_blocks(conn)


def read_store_samples(store, session_ids: Sequence[str] | None = None,
                       windows: pd.DataFrame | None = None) -> SampleColumns:
    """``read_sample_columns`` on a ``Store``, with its errors turned into ``StoreError``s."""
    with db.converted("read samples", store.where), store.engine.connect() as conn:
        return read_sample_columns(conn, session_ids, windows)
