"""SampleWriter: buffer teleop samples and flush them as blocks, off the engine's path.

The engine calls ``append`` at up to 1 kHz and must never wait for the disk, so
``append`` only copies into memory. A block is cut when it holds ``block_rows``
samples or its first sample has waited ``flush_interval_s`` (host time from the
injected clock); blocks are written by a background thread (``threaded=True``) or,
for simulations on virtual time, inline by ``append`` itself (``threaded=False``).

Memory is bounded: samples that would push the backlog past ``max_backlog_rows``
are dropped and counted, never silently lost; ``close()`` flushes and reports.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from batak.clock import Clock, WallClock
from batak.errors import StoreError
from batak.store.samples import DEFAULT_LAYOUT, as_matrix, check_matrix

if TYPE_CHECKING:
    from batak.store.store import Store


@dataclass(frozen=True, slots=True)
class WriterReport:
    """What a SampleWriter did; ``dropped`` should be 0."""

    written: int
    dropped: int
    blocks: int
    write_errors: int
    last_error: str | None


@dataclass(slots=True)
class _Block:
    part_id: str | None
    matrix: np.ndarray


class SampleWriter:
    """Buffers samples of one session and writes them in blocks (see module doc)."""

    POLL_S = 0.05
    RETRY_S = 0.2

    def __init__(self, store: Store, session_id: str, part_id: str | None = None, *,
                 block_rows: int = 1000, flush_interval_s: float = 1.0,
                 max_backlog_rows: int = 120_000, threaded: bool = True,
                 clock: Clock | None = None, layout: str = DEFAULT_LAYOUT,
                 compress: bool = True, close_timeout_s: float = 30.0) -> None:
        if block_rows < 1 or max_backlog_rows < block_rows:
            raise StoreError("SampleWriter needs 1 <= block_rows <= max_backlog_rows")
        self._store = store
        self._session_id = session_id
        self._part_id = part_id
        self._block_rows = block_rows
        self._flush_interval_s = flush_interval_s
        self._max_backlog = max_backlog_rows
        self._clock = clock or WallClock()
        self._layout = layout
        self._compress = compress
        self._close_timeout_s = close_timeout_s
        self._cond = threading.Condition()
        self._open: list[np.ndarray] = []
        self._open_rows = 0
        self._open_since: float | None = None
        self._ready: deque[_Block] = deque()
        self._ready_rows = 0
        self._written = self._dropped = self._blocks = self._errors = 0
        self._last_error: str | None = None
        self._closing = False
        self._closed = False
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(target=self._run, name="batak-samples", daemon=True)
            self._thread.start()

    # -- engine side ------------------------------------------------------------------

    def append(self, samples: np.ndarray) -> int:
        """Buffer samples (one row, a 2-D array or a structured array); returns how many
        were kept. Never blocks on the database in threaded mode."""
        matrix = as_matrix(samples).copy()
        check_matrix(matrix, self._layout)
        with self._cond:
            if self._closing:
                raise StoreError("SampleWriter is closed")
            if self._thread is not None and not self._thread.is_alive():
                raise StoreError(f"SampleWriter thread stopped: {self._last_error}")
            room = self._max_backlog - self._open_rows - self._ready_rows
            if matrix.shape[0] > room:
                self._dropped += matrix.shape[0] - max(room, 0)
                matrix = matrix[:max(room, 0)]
            if matrix.shape[0]:
                if self._open_since is None:
                    self._open_since = self._clock.now()
                self._open.append(matrix)
                self._open_rows += matrix.shape[0]
            self._cut_due_blocks(self._clock.now())
            if self._thread is not None:
                if self._ready:
                    self._cond.notify()
                return matrix.shape[0]
        self._write_ready()
        return matrix.shape[0]

    def set_part(self, part_id: str | None) -> None:
        """Samples appended from now on belong to ``part_id``; cuts the open block."""
        with self._cond:
            self._cut_open()
            self._part_id = part_id
            self._cond.notify()
        if self._thread is None:
            self._write_ready()

    def flush(self, timeout_s: float | None = None) -> bool:
        """Write everything buffered so far; False if that did not happen in time
        (the database refused writes; see ``report().last_error``)."""
        timeout_s = self._close_timeout_s if timeout_s is None else timeout_s
        with self._cond:
            self._cut_open()
            self._cond.notify()
            if self._thread is not None:
                return self._cond.wait_for(
                    lambda: not self._ready_rows or not self._thread.is_alive(), timeout_s
                ) and not self._ready_rows
        return self._write_ready(deadline=time.monotonic() + timeout_s)

    def close(self) -> WriterReport:
        """Flush, stop the thread, and report; samples still unwritten count as dropped."""
        with self._cond:
            if not self._closed:
                self._cut_open()
                self._closing = True
                self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(self._close_timeout_s + 5 * self.RETRY_S)
        elif not self._closed:
            self._write_ready(deadline=time.monotonic() + self._close_timeout_s)
        with self._cond:
            if not self._closed:
                self._dropped += self._ready_rows
                self._ready.clear()
                self._ready_rows = 0
                self._closed = True
            return self.report()

    def report(self) -> WriterReport:
        return WriterReport(self._written, self._dropped, self._blocks, self._errors,
                            self._last_error)

    @property
    def max_backlog_rows(self) -> int:
        return self._max_backlog

    @property
    def backlog_rows(self) -> int:
        """Samples buffered but not yet committed."""
        with self._cond:
            return self._open_rows + self._ready_rows

    def wait_backlog_below(self, rows: int, timeout_s: float) -> bool:
        """For benchmarks running faster than real time: wait until the writer caught up."""
        with self._cond:
            return self._cond.wait_for(lambda: self._open_rows + self._ready_rows < rows,
                                       timeout_s)

    def __enter__(self) -> SampleWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- internals (the lock is held where the name says so) --------------------------------

    def _cut_due_blocks(self, now: float) -> None:
        while self._open_rows >= self._block_rows:
            merged = np.concatenate(self._open) if len(self._open) > 1 else self._open[0]
            head, rest = merged[:self._block_rows], merged[self._block_rows:]
            self._enqueue(head)
            self._open = [rest] if rest.shape[0] else []
            self._open_rows = rest.shape[0]
            self._open_since = now if rest.shape[0] else None
        if self._open_since is not None and now - self._open_since >= self._flush_interval_s:
            self._cut_open()

    def _cut_open(self) -> None:
        if self._open_rows:
            merged = np.concatenate(self._open) if len(self._open) > 1 else self._open[0]
            self._enqueue(merged)
        self._open, self._open_rows, self._open_since = [], 0, None

    def _enqueue(self, matrix: np.ndarray) -> None:
        self._ready.append(_Block(self._part_id, matrix))
        self._ready_rows += matrix.shape[0]

    def _write_ready(self, deadline: float | None = None) -> bool:
        """Write queued blocks in order; False if a write failed (the block stays queued)."""
        while True:
            with self._cond:
                if not self._ready:
                    self._cond.notify_all()
                    return True
                block = self._ready[0]
            try:
                self._store.add_samples(self._session_id, block.part_id, block.matrix,
                                        layout=self._layout, compress=self._compress,
                                        block_rows=block.matrix.shape[0])
            except StoreError as err:
                with self._cond:
                    self._errors += 1
                    self._last_error = str(err)
                if deadline is None or time.monotonic() >= deadline:
                    return False
                time.sleep(self.RETRY_S)
                continue
            with self._cond:
                self._ready.popleft()
                self._ready_rows -= block.matrix.shape[0]
                self._written += block.matrix.shape[0]
                self._blocks += 1
                self._cond.notify_all()

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as err:  # a bug, not a database refusal: stop and say so
            with self._cond:
                self._last_error = f"{type(err).__name__}: {err}"
                self._cond.notify_all()
            raise

    def _loop(self) -> None:
        while True:
            with self._cond:
                if not self._ready and not self._closing:
                    self._cond.wait(self.POLL_S)
                self._cut_due_blocks(self._clock.now())
                closing = self._closing
            if closing:
                self._write_ready(deadline=time.monotonic() + self._close_timeout_s)
                return
            if not self._write_ready():
                with self._cond:
                    self._cond.wait(self.RETRY_S)
