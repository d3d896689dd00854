import time

import numpy as np

from batak.teleop.ipc import LoopSpec, TeleopProcess


def wait_for(proc: TeleopProcess, ready, timeout_s: float = 60.0) -> dict:
    """The child's health once ``ready`` holds of it. Each ``health()`` is a round trip
    that waits for the child's answer, so this paces itself; the timeout is a bound for
    a busy machine, not a timing assertion."""
    deadline = time.monotonic() + timeout_s
    h = proc.health()
    while not ready(h) and time.monotonic() < deadline:
        h = proc.health()
    return h


def test_ipc_round_trip_with_a_real_subprocess():
    proc = TeleopProcess(LoopSpec(mapping="joint", max_s=60))
    try:
        ready = proc.start()
        assert ready["mapping"] == "joint"
        proc.set_mapping("task3d")
        h = wait_for(proc, lambda h: h["mapping"] == "task3d" and h["ticks"] > 300)
        assert h["mapping"] == "task3d"
        proc.estop("test e-stop")
        assert wait_for(proc, lambda h: h["estopped"])["estopped"]
        # The e-stop's event goes out with the next flush: health round trips (which
        # collect whatever the child queued before answering) until it has come.
        got: list = []
        events: list = []

        def estop_reported(_health: dict) -> bool:
            got.append(proc.samples())
            events.extend(proc.events())
            return any(e["kind"] == "estop" for e in events)

        wait_for(proc, estop_reported)
        samples = np.concatenate([s for s in got if s is not None])
        assert len(samples) > 10
        assert set(samples["mapping"]) <= {"joint", "task3d"}
        assert any(e["kind"] == "estop" and e["reason"] == "test e-stop" for e in events)
    finally:
        final = proc.stop()
    assert final is not None and final["ticks"] > 0
