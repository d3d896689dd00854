import time

import numpy as np

from batak.teleop.ipc import LoopSpec, TeleopProcess
from batak.teleop.loop import SAMPLE_DTYPE
from batak.teleop.safety import SafetyFlag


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
        assert ready["realtime"].startswith("real-time: SCHED_FIFO")  # granted or refused
        assert "\n" not in ready["realtime"]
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


def test_a_held_loop_moves_nothing_and_reports_no_intervention_until_released():
    """The robot section's loop starts held: from its first tick the robot keeps its pose
    while the pilot moves, and nothing but the hold itself is reported, until the
    e-stop's own release lets it go."""
    proc = TeleopProcess(LoopSpec(mapping="joint", max_s=60, held=True))
    got: list = []
    events: list = []

    def collect() -> np.ndarray:
        s = proc.samples()
        if s is not None:
            got.append(s)
        events.extend(proc.events())
        return np.concatenate(got) if got else np.zeros(0, dtype=SAMPLE_DTYPE)

    try:
        assert proc.start()["estopped"]
        h = wait_for(proc, lambda _h: len(collect()) >= 200 and events)  # > 1 s of the pilot
        held = collect()
        assert h["estopped"]
        assert {k: n for k, n in h["safety_counts"].items() if n and k != "estop"} == {}
        assert [e["kind"] for e in events] == ["estop"]
        assert set(held["flags"]) == {int(SafetyFlag.ESTOP)}  # no limit engaged, ever
        assert np.ptp(held["theta_h"], axis=0).max() > 0.1  # the pilot did move ...
        assert (held["theta_cmd"] == held["theta_cmd"][0]).all()  # ... the robot did not
        assert (held["robot_ee"] == held["robot_ee"][0]).all()
        got.clear()
        events.clear()
        proc.reset_estop()

        def robot_moved(s: np.ndarray) -> bool:
            return len(s) > 1 and np.ptp(s["robot_ee"], axis=0).max() > 0.01

        h = wait_for(proc, lambda h: not h["estopped"] and robot_moved(collect()))
        assert not h["estopped"] and robot_moved(collect())
        assert events[0]["kind"] == "estop_reset"  # released the way an e-stop is
    finally:
        proc.stop()


def test_the_timed_link_passes_through_and_keeps_the_last_ticks(rig):
    from batak.teleop.chain import build_robot
    from batak.teleop.ipc import TimedLink

    robot = build_robot(rig)
    link = TimedLink(robot, 3)
    for k in range(5):
        link.send(k * 0.001, (0.1, 0.0, 0.0, 0.0), (0.0,) * 4)
        assert link.read(k * 0.001) == robot.read(k * 0.001)
    assert robot.phi_cmd == list(rig.transmission.phi_from_theta((0.1, 0.0, 0.0, 0.0)))
    times = link.recorded()
    assert link.n == 5 and len(times) == 3 and (times >= 0).all()
    assert len(TimedLink(robot, 8).recorded()) == 0
