"""``run_bench()``: how fast a whole simulated study runs (``batak bench sim``).

Measured for real, in this process, never assumed: the demo (``run_demo``, the full
wang2021 protocol by default) runs end to end through the engine, the runner, the board
client over the virtual port, the 1 kHz chain with robot dynamics and 200 Hz logging into a
fresh SQLite file, and the simulated trial time is divided by the wall time it took.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from batak.sim.demo import run_demo


def run_bench(n_subjects: int = 6, protocol: str = "wang2021", seed: int = 0,
              directory: str | None = None, workers: int | None = None) -> dict:
    """``realtime_factor``: simulated session time per wall second over the demo;
    ``demo_wall_s``: wall time of the demo; ``cpu_s``: CPU time the sessions took in
    their processes (start-up and waits not included, so less noisy on a busy machine)
    and ``cpu_realtime_factor``, simulated time per CPU second. ``directory``: where the
    database goes (default a temporary folder; SQLite's per-commit sync makes the disk
    matter)."""
    with tempfile.TemporaryDirectory(dir=directory) as tmp:
        db = str(Path(tmp) / "bench.sqlite")
        t0 = time.perf_counter()
        result = run_demo(db, protocol=protocol, n_subjects=n_subjects, seed=seed,
                          workers=workers or os.cpu_count() or 1)
        wall = time.perf_counter() - t0
    sim = result.sim_s
    cpu = sum(s.cpu_s for s in result.sessions)
    by_section: dict[str, float] = {}
    for s in result.sessions:
        by_section[s.section] = by_section.get(s.section, 0.0) + s.sim_s
    return {
        "realtime_factor": round(sim / wall, 1),
        "demo_wall_s": round(wall, 2),
        "sim_s": round(sim, 1),
        "subjects": n_subjects,
        "workers": result.workers,
        "cpu_s": round(cpu, 2),
        "cpu_realtime_factor": round(sim / cpu, 1) if cpu > 0 else None,
        "protocol": protocol,
        "trials": sum(s.trials for s in result.sessions),
        "sim_s_human": round(by_section.get("human", 0.0), 1),
        "sim_s_robot": round(by_section.get("robot", 0.0), 1),
    }


__all__ = ["run_bench"]
