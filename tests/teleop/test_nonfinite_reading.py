"""A non-finite linkage reading through the real chain (``build_loop``: mapping, velocity
approximator, safety, transmission, the simulated robot): the safety layer's fault, held and
counted, never a NaN command to the robot, and never the approximator's state; a run of them
longer than the watchdog trips the e-stop."""

import math

import numpy as np

from batak.clock import VirtualClock
from batak.teleop.chain import build_loop, build_robot
from batak.teleop.mappings import make_mapping
from batak.teleop.safety import SafetyFlag
from batak.teleop.sources import ReplaySource, SimulatedPilot


class Recorded:
    """The simulated robot, keeping each command it is sent."""

    def __init__(self, robot) -> None:
        self.robot, self.sent = robot, []

    def send(self, t, theta_cmd, theta_dot_cmd) -> None:
        self.sent.append((t, tuple(theta_cmd), tuple(theta_dot_cmd)))
        self.robot.send(t, theta_cmd, theta_dot_cmd)

    def read(self, t):
        return self.robot.read(t)


def _run(rig, bad: range, ticks: int = 1500, reset_at: int | None = None):
    c = rig.human_targets.centres()
    pilot = SimulatedPilot(rig.human, [c["TM"], c["BL"], c["TR"]], [0.5, 0.5], hold_s=0.5)
    theta_h = np.array(pilot.theta_h[:ticks + 1], float)
    theta_h[list(bad), 1] = math.nan  # the roll of a broken linkage reading
    source = ReplaySource(np.arange(len(theta_h)) * rig.loop.period_s, theta_h)
    th0 = make_mapping("task3d", rig.human, rig.robot).command(pilot.theta_h[0])
    robot = Recorded(build_robot(rig, th0))
    clock = VirtualClock()
    flags = []
    loop = build_loop(rig, "task3d", source, clock, robot=robot, sink=flags.append)
    if reset_at is None:
        loop.run(ticks)
    else:
        loop.run(reset_at)
        loop.reset_estop()
        loop.run(ticks - reset_at)
    return loop, robot.sent


def test_one_nan_reading_is_held_counted_and_forgotten(rig):
    loop, sent = _run(rig, range(300, 301))
    assert all(math.isfinite(x) for _, th, td in sent for x in (*th, *td))
    assert loop.safety.counts["non_finite"] == 1  # the one tick, not the rest of the session
    assert not loop.safety.estopped
    assert sent[299][1] == sent[298][1] or sent[299][2] == (0.0, 0.0, 0.0, 0.0)  # held
    assert all(math.isfinite(z) for z in loop.velocity.z)
    assert sent[-1][1] != sent[400][1]  # the robot follows the pilot again
    target = np.array(rig.robot_targets.centres()["TR"])
    assert np.linalg.norm(np.array(loop.last.robot_ee) - target) < 0.02
    events = [e for e in loop.drain_events() if e.kind == "non_finite"]
    assert len(events) == 1 and "rejected; holding the last good command" in events[0].reason


def test_nan_readings_longer_than_the_watchdog_trip_the_estop(rig):
    loop, sent = _run(rig, range(300, 330), reset_at=600)
    assert all(math.isfinite(x) for _, th, td in sent for x in (*th, *td))
    events = loop.drain_events()
    (trip,) = [e for e in events if e.kind == "estop"]
    last_good_t = sent[298][0]  # tick k reads sample k: 299 is the last good one
    # the watchdog's bound since the last finite reading (within the rounding of t)
    assert rig.safety.watchdog_s - 1e-9 <= trip.t - last_good_t <= rig.safety.watchdog_s + 0.002
    assert "non-finite input for more than 10 ms" in trip.reason
    # latched past the bad readings: the pose is held until the operator resets
    held = [th for t, th, _ in sent if trip.t <= t < 0.6]
    assert len(held) > 250 and all(th == held[0] for th in held)
    assert loop.safety.counts["non_finite"] == 30
    assert any(e.kind == "estop_reset" for e in events)
    assert not loop.safety.estopped and sent[-1][1] != held[0]  # and then it follows again
    assert not loop.last.flags & SafetyFlag.NON_FINITE
