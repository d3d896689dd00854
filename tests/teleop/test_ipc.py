import time

from batak.teleop.ipc import LoopSpec, TeleopProcess


def wait_for(proc: TeleopProcess, ready, timeout_s: float = 60.0) -> dict:
    """The child's health once ``ready`` holds of it (a bound for a busy machine, not a
    timing assertion)."""
    deadline = time.monotonic() + timeout_s
    h = proc.health()
    while not ready(h) and time.monotonic() < deadline:
        time.sleep(0.02)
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
        time.sleep(0.2)
        samples = proc.samples()
        assert samples is not None and len(samples) > 10
        assert set(samples["mapping"]) <= {"joint", "task3d"}
        events = proc.events()
        assert any(e["kind"] == "estop" and e["reason"] == "test e-stop" for e in events)
    finally:
        final = proc.stop()
    assert final is not None and final["ticks"] > 0
