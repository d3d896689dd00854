"""``batak bench store``: can the store keep a 6-hour, 1 kHz session without losing data?

A simulated robot session runs as fast as the machine allows: 1 kHz trajectory samples
(synthetic but shaped like real ones: smooth joint motions with sensor noise) go
through a threaded SampleWriter in 1 s blocks, while RxnM trials hit roughly once a
second, each ``add_hit`` commit timed on the wall clock. The simulation runs much faster
than real time, so it waits for the writer when the backlog reaches half its bound; a
real session never needs to, as long as ``samples_per_s`` stays well above the sample
rate (``realtime_factor`` > 1). Every figure is measured, none assumed.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np
import sqlalchemy as sa

from batak.clock import VirtualClock
from batak.store.db import sqlite_file
from batak.store.sample_writer import SampleWriter
from batak.store.samples import FLAGS_COLUMN, N_COLUMNS, T_COLUMN, VALUE_COLUMNS, VALUES
from batak.store.store import Store, open_store

TARGETS = ("TL", "TM", "TR", "BL", "BM", "BR")
HITS_PER_TRIAL = 10


def run_bench(url: str | None = None, hours: float = 6.0, *, rate_hz: int = 1000,
              chunk: int = 10, seed: int = 0) -> dict[str, float | int | str]:
    """Run the simulated session and return its figures (see the module doc)."""
    if hours <= 0:
        raise ValueError("hours must be positive")
    with tempfile.TemporaryDirectory(prefix="batak-bench-") as tmp:
        target = url or str(Path(tmp) / "bench.sqlite")
        store = open_store(target, create=True)
        try:
            return _simulate(store, hours, rate_hz, chunk, seed)
        finally:
            store.close()


def _simulate(store: Store, hours: float, rate_hz: int, chunk: int,
              seed: int) -> dict[str, float | int | str]:
    rng = np.random.default_rng(seed)
    session_id, test_id = _set_up(store, seed)
    clock = VirtualClock()
    writer = SampleWriter(store, session_id, None, block_rows=rate_hz, clock=clock)
    motion = _Motion(rng, rate_hz)
    seconds = round(hours * 3600)
    hit_ms: list[float] = []
    next_hit_s = rng.uniform(0.5, 1.5)
    trial_id, trial_number, hit_index = None, 0, 0
    waits = 0
    started = time.perf_counter()
    for second in range(seconds):
        block = motion.second(second)
        for i in range(0, rate_hz, chunk):
            clock.advance(chunk / rate_hz)
            writer.append(block[i:i + chunk])
            now_s = second + (i + chunk) / rate_hz
            if now_s < next_hit_s:
                continue
            if trial_id is None:
                trial_number += 1
                trial_id = store.start_trial(test_id, trial_number)
                hit_index = 0
            hit_index += 1
            onset_us = int((next_hit_s - 0.25) * 1e6)
            board_us = int(next_hit_s * 1e6)
            target = TARGETS[int(rng.integers(len(TARGETS)))]
            stimulus_id = store.add_stimulus(trial_id, hit_index, target,
                                             int(rng.uniform(5e5, 1e6)), onset_us)
            t0 = time.perf_counter()
            store.add_hit(trial_id, hit_index, target, "proximity", board_us,
                          board_us - onset_us, stimulus_id=stimulus_id)
            hit_ms.append((time.perf_counter() - t0) * 1000)
            if hit_index == HITS_PER_TRIAL:
                store.end_trial(trial_id, True, end_board_us=board_us)
                trial_id = None
            next_hit_s += rng.uniform(0.5, 1.5)
        if writer.backlog_rows > writer.max_backlog_rows // 2:
            waits += 1
            writer.wait_backlog_below(rate_hz * 2, timeout_s=60)
    report = writer.close()
    elapsed = time.perf_counter() - started
    size_mb = _database_mb(store)
    hits = np.asarray(hit_ms)
    return {
        "samples_per_s": round(report.written / elapsed, 1),
        "hit_commit_ms_p50": round(float(np.percentile(hits, 50)), 3) if hits.size else 0.0,
        "hit_commit_ms_p99": round(float(np.percentile(hits, 99)), 3) if hits.size else 0.0,
        "dropped_samples": report.dropped,
        "db_mb_per_hour": round(size_mb / hours, 2),
        "hours_simulated": hours,
        "samples_written": report.written,
        "sample_blocks": report.blocks,
        "hits": int(hits.size),
        "hit_commit_ms_max": round(float(hits.max()), 3) if hits.size else 0.0,
        "write_errors": report.write_errors,
        "realtime_factor": round(report.written / elapsed / rate_hz, 1),
        "writer_waits": waits,
        "wall_s": round(elapsed, 1),
        "backend": store.url.get_backend_name(),
        "integrity": store.integrity_check(),
    }


def _set_up(store: Store, seed: int) -> tuple[str, str]:
    store.create_study("bench", "# bench protocol\n", seed)
    store.create_blinding_key({"A": "mapping-1", "B": "mapping-2"})
    store.write_allocation([["A", "B"]], seed)
    store.add_subject("B01", 0.62, 0.30, 0.34)
    store.claim_allocation("B01")
    session_id = store.start_session("B01", "robot", "bench", "rig: bench\n",
                                     firmware_version="bench", board_id="bench", boot_count=1)
    part_id = store.add_part(session_id, 1, "A")
    return session_id, store.add_test(part_id, "RxnM", 1)


class _Motion:
    """Smooth reaching-like joint motions plus sensor noise, one second at a time."""

    def __init__(self, rng: np.random.Generator, rate_hz: int) -> None:
        self._rng = rng
        self._rate = rate_hz
        n = len(VALUE_COLUMNS)
        self._freq = rng.uniform(0.3, 1.2, size=n)
        self._phase = rng.uniform(0, 2 * np.pi, size=n)
        self._amp = rng.uniform(0.05, 0.8, size=n)

    def second(self, second: int) -> np.ndarray:
        t = second + np.arange(self._rate) / self._rate
        block = np.empty((self._rate, N_COLUMNS))
        block[:, T_COLUMN] = t
        block[:, VALUES] = self._amp * np.sin(2 * np.pi * self._freq * t[:, None] + self._phase)
        block[:, VALUES] += self._rng.normal(0, 1e-4, size=(self._rate, len(VALUE_COLUMNS)))
        block[:, FLAGS_COLUMN] = 0
        return block


def _database_mb(store: Store) -> float:
    path = sqlite_file(store.url)
    if path is not None:
        with store.engine.connect() as conn:
            conn.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
        wal = Path(f"{path}-wal")
        return (path.stat().st_size + (wal.stat().st_size if wal.exists() else 0)) / 1e6
    if store.url.get_backend_name() == "postgresql":
        with store.engine.connect() as conn:
            size = conn.execute(sa.text("SELECT pg_database_size(current_database())")).scalar()
            return size / 1e6
    return float("nan")


if __name__ == "__main__":  # pragma: no cover
    print(run_bench(os.environ.get("BATAK_DB"), float(os.environ.get("BATAK_BENCH_HOURS", "0.1"))))
