"""The teleop loop process seen through the session's adapter: positions, rows, no names."""

import time

import numpy as np

from batak.samplerow import SAMPLE_ROW
from batak.store.samples import SAMPLE_COLUMNS
from batak.teleop.effector import LoopEffector
from batak.teleop.ipc import LoopSpec, TeleopProcess
from batak.teleop.loop import SAMPLE_DTYPE


def test_loop_records_become_rows_with_every_column_in_order():
    s = np.zeros(3, dtype=SAMPLE_DTYPE)
    s["t"] = [1.0, 2.0, 3.0]
    s["theta_h"][:, 2] = 0.5
    s["robot_ee"][:, 0] = [0.1, 0.2, 0.3]
    s["flags"] = 7
    s["mapping"] = "task3d"
    rows = SAMPLE_ROW.rows_from_records(s)
    assert rows.shape == (3, len(SAMPLE_COLUMNS))
    col = dict(zip(SAMPLE_COLUMNS, rows.T, strict=True))
    assert col["t_s"].tolist() == [1.0, 2.0, 3.0] and (col["theta_h3"] == 0.5).all()
    assert col["robot_ee_x"].tolist() == [0.1, 0.2, 0.3] and (col["flags"] == 7).all()


def test_loop_effector_over_a_real_loop_process():
    proc = TeleopProcess(LoopSpec(mapping="task", source="sim", robot="sim"))
    proc.start()
    try:
        eff = LoopEffector(proc, "robot")
        # Each health() is a round trip to the loop process: it paces the polling, and
        # everything the loop queued before answering has arrived when it returns. The
        # deadline is a bound for a busy machine, not a timing assertion.
        deadline = time.monotonic() + 60
        parts = []
        while time.monotonic() < deadline and sum(map(len, parts)) < 100:
            proc.health()
            got = eff.samples(time.perf_counter())
            if got is not None:
                parts.append(got)
        rows = np.concatenate(parts) if parts else np.empty((0, len(SAMPLE_COLUMNS)))
        assert len(rows) >= 100
        assert np.all(np.diff(rows[:, 0]) > 0)  # host time, increasing
        assert eff.position(time.perf_counter()) is not None  # the latest sample's
        health = eff.health()
        assert health["rate_hz"] >= 0 and "mapping" not in health
        proc.estop("test")
        events: list = []
        while time.monotonic() < deadline and not any(e.get("kind") == "estop" for e in events):
            proc.health()
            events += eff.events(time.perf_counter())
        assert any(e.get("kind") == "estop" and e.get("reason") == "test" for e in events)
        assert all("mapping" not in e and "task" not in str(e.values()) for e in events)
    finally:
        proc.stop()
