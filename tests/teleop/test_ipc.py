import time

from batak.teleop.ipc import LoopSpec, TeleopProcess


def test_ipc_round_trip_with_a_real_subprocess():
    proc = TeleopProcess(LoopSpec(mapping="joint", max_s=60))
    try:
        ready = proc.start()
        assert ready["mapping"] == "joint"
        proc.set_mapping("task3d")
        h = None
        for _ in range(100):  # until the child reports the switch (no timing asserted)
            h = proc.health()
            if h["mapping"] == "task3d" and h["ticks"] > 300:
                break
            time.sleep(0.02)
        assert h["mapping"] == "task3d"
        proc.estop("test e-stop")
        for _ in range(100):
            h = proc.health()
            if h["estopped"]:
                break
            time.sleep(0.02)
        assert h["estopped"]
        time.sleep(0.2)
        samples = proc.samples()
        assert samples is not None and len(samples) > 10
        assert set(samples["mapping"]) <= {"joint", "task3d"}
        events = proc.events()
        assert any(e["kind"] == "estop" and e["reason"] == "test e-stop" for e in events)
    finally:
        final = proc.stop()
    assert final is not None and final["ticks"] > 0
