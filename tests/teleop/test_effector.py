"""The teleop loop process seen through the session's adapter: positions, rows, no names."""

import time

import numpy as np

from batak.store.samples import SAMPLE_COLUMNS
from batak.teleop.effector import LoopEffector, store_rows
from batak.teleop.ipc import LoopSpec, TeleopProcess
from batak.teleop.loop import SAMPLE_DTYPE


def test_store_rows_keep_every_column_in_order():
    s = np.zeros(3, dtype=SAMPLE_DTYPE)
    s["t"] = [1.0, 2.0, 3.0]
    s["theta_h"][:, 2] = 0.5
    s["robot_ee"][:, 0] = [0.1, 0.2, 0.3]
    s["flags"] = 7
    s["mapping"] = "task3d"
    rows = store_rows(s)
    assert rows.shape == (3, len(SAMPLE_COLUMNS))
    col = dict(zip(SAMPLE_COLUMNS, rows.T, strict=True))
    assert col["t_s"].tolist() == [1.0, 2.0, 3.0] and (col["theta_h3"] == 0.5).all()
    assert col["robot_ee_x"].tolist() == [0.1, 0.2, 0.3] and (col["flags"] == 7).all()


def test_loop_effector_over_a_real_loop_process():
    proc = TeleopProcess(LoopSpec(mapping="task", source="sim", robot="sim"))
    proc.start()
    try:
        eff = LoopEffector(proc, "robot")
        deadline = time.monotonic() + 60  # a bound for a busy machine, not a timing assertion
        rows = None
        while time.monotonic() < deadline and (rows is None or len(rows) < 100):
            time.sleep(0.2)
            got = eff.samples(time.perf_counter())
            rows = got if rows is None else (np.concatenate([rows, got]) if got is not None
                                             else rows)
        assert rows is not None and len(rows) >= 100
        assert np.all(np.diff(rows[:, 0]) > 0)  # host time, increasing
        time.sleep(0.2)
        assert eff.position(time.perf_counter()) is not None
        health = eff.health()
        assert health["rate_hz"] >= 0 and "mapping" not in health
        proc.estop("test")
        time.sleep(0.3)
        assert all("mapping" not in e and "task" not in str(e.values())
                   for e in eff.events(time.perf_counter()))
    finally:
        proc.stop()
