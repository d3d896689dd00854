"""The DYNAMIXEL robot link end to end: ActuatorRobot -> dynamixel-sdk -> pty -> emulated XM540s.

Two buses of two servos each (the default rig's geometry, gains and limits), each emulator in its
own process as real servos are, the host through the real SDK and pyserial. Waits are on
conditions (a servo's state, an event line), never on a fixed sleep alone.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import pytest

from batak.errors import ActuatorFault
from batak.teleop.actuators import open_robot
from batak.teleop.actuators.emulate import EmulatedRig
from batak.teleop.rig import load_rig
from tests.teleop.actuators.rigs import dynamixel_bus, write_rig

LOADED = "reply_timeout_ms = 20\n"  # this VM's other work delays the emulator by ms at times


def two_buses(watchdog_ms=500, offsets=(10.0, -20.0, 5.0, 30.0)):
    """Two buses, on two ports (the emulators put a pty in each: these are placeholders)."""
    return (dynamixel_bus("/dev/ttyUSB0", ids=(1, 2), joints=("differential A", "differential B"),
                          directions=(1, -1), offsets_deg=offsets[:2], watchdog_ms=watchdog_ms,
                          extra=LOADED),
            dynamixel_bus("/dev/ttyUSB1", ids=(3, 4), joints=("shoulder pitch", "elbow"),
                          directions=(1, -1), offsets_deg=offsets[2:], watchdog_ms=watchdog_ms,
                          extra=LOADED))


@pytest.fixture
def emulated(tmp_path):
    src = write_rig(tmp_path / "rig.toml", *two_buses())
    with EmulatedRig(src, tmp_path / "emulated.toml") as emu:
        rig = load_rig(emu.path)
        robot = open_robot(rig)
        yield rig, robot, emu
        robot.close()


def servo(emu, ident):
    return emu.buses[1 if ident <= 2 else 2].state(ident)


def enabled_at_rest(rig, robot):
    """Start, release and command the measured pose (torque on); that pose."""
    robot.start()
    robot.release()
    pose = rig.transmission.theta_from_phi(robot.read(0.0)[0])
    robot.send(0.0, pose, (0.0,) * 4)
    return pose


def drive(robot, rig, target, seconds, t0=None):
    """Ramp from the measured pose to ``target`` over half the time, hold; 1 ms ticks."""
    start = rig.transmission.theta_from_phi(robot.read(0.0)[0]) if t0 is None else t0
    n = round(seconds * 1000)
    begin = time.perf_counter()
    for k in range(n):
        s = min(1.0, 2 * k / n)
        robot.send(k * 1e-3, tuple(a + s * (b - a) for a, b in zip(start, target, strict=True)),
                   (0.0,) * 4)
        time.sleep(max(0.0, begin + (k + 1) * 1e-3 - time.perf_counter()))
    return rig.transmission.theta_from_phi(robot.read(0.0)[0])


def test_a_commanded_theta_reads_back_as_the_same_theta(emulated):
    rig, robot, emu = emulated
    robot.start()
    robot.release()
    target = (0.3, 0.25, 0.6, 0.5)
    theta = drive(robot, rig, target, 2.0)
    # within what Coulomb friction leaves the PD (tau_c / kp per actuator, through G^-1)
    assert theta == pytest.approx(target, abs=0.012)
    # and on the wire each servo holds direction * (phi - offset) of the commanded phi
    phi = rig.transmission.phi_from_theta(target)
    d, o = (1, -1, 1, -1), [math.radians(v) for v in (10.0, -20.0, 5.0, 30.0)]
    for ident in (1, 2, 3, 4):
        j = ident - 1
        assert servo(emu, ident)["angle"] == pytest.approx(d[j] * (phi[j] - o[j]), abs=0.012)
    assert all(b.counters.hardware_errors == 0 for b in robot.buses)


def test_torque_comes_on_only_after_release_and_near_the_measured_pose(emulated):
    rig, robot, emu = emulated
    robot.start()
    pose = rig.transmission.theta_from_phi(robot.read(0.0)[0])
    before = [servo(emu, i)["angle"] for i in (1, 2, 3, 4)]
    robot.send(0.0, pose, (0.0,) * 4)  # near, but not released
    assert not robot.enabled
    robot.release()
    far = tuple(p + 0.3 for p in pose)
    for k in range(50):
        robot.send(k * 1e-3, far, (0.0,) * 4)  # released, but the command jumps
    assert not robot.enabled
    assert all(servo(emu, i)["torque"] == 0 for i in (1, 2, 3, 4))
    assert [servo(emu, i)["angle"] for i in (1, 2, 3, 4)] == before  # nothing moved
    robot.send(0.1, pose, (0.0,) * 4)
    assert robot.enabled
    assert all(servo(emu, i)["torque"] == 1 for i in (1, 2, 3, 4))
    assert robot.notices[-1].startswith("torque enabled on all actuators")


def test_a_corrupt_and_a_missing_status_packet_are_counted_and_survived(emulated):
    rig, robot, emu = emulated
    pose = enabled_at_rest(rig, robot)
    b1, b2 = robot.buses
    c0, m0 = b1.counters.corrupt, b2.counters.missing
    emu.buses[1].control("corrupt 2")
    emu.buses[2].control("drop 3")
    theta = drive(robot, rig, tuple(p + 0.1 for p in pose), 0.6, t0=pose)
    assert b1.counters.corrupt >= c0 + 1 and b1.counters.by_joint.get(1, 0) >= 1
    assert b2.counters.missing >= m0 + 1 and b2.counters.by_joint.get(2, 0) >= 1
    assert robot.fault is None and robot.enabled
    assert theta == pytest.approx(tuple(p + 0.1 for p in pose), abs=0.03)  # and it went on


@pytest.mark.parametrize(("ident", "fault", "name", "text"), [
    (3, "overload", "actuator 3 (shoulder pitch)", "overload error"),
    (2, "overheating", "actuator 2 (differential B)", "overheating error"),
])
def test_a_hardware_error_stops_everything_and_names_the_joint(emulated, ident, fault, name,
                                                               text):
    rig, robot, emu = emulated
    pose = enabled_at_rest(rig, robot)
    assert robot.enabled
    emu.buses[1 if ident <= 2 else 2].control(f"fail {ident} {fault}")
    with pytest.raises(ActuatorFault) as err:
        for k in range(200):
            robot.send(k * 1e-3, pose, (0.0,) * 4)
    assert str(err.value).startswith(name) and text in str(err.value)
    assert f"id {ident}" in str(err.value)
    assert all(servo(emu, i)["torque"] == 0 for i in (1, 2, 3, 4))
    assert "torque disabled on all actuators" in robot.notices[-1]
    with pytest.raises(ActuatorFault):
        robot.send(1.0, pose, (0.0,) * 4)  # stays stopped


def test_estop_disables_torque_and_says_so(emulated):
    rig, robot, emu = emulated
    pose = enabled_at_rest(rig, robot)
    robot.estop("operator e-stop")
    assert robot.notices[-1] == "operator e-stop: torque disabled on all actuators"
    assert all(servo(emu, i)["torque"] == 0 for i in (1, 2, 3, 4))
    robot.send(0.1, pose, (0.0,) * 4)
    assert not robot.enabled  # back only after the next release


def test_the_pose_the_actuators_report_is_checked_against_the_joint_limits(tmp_path):
    # pitch offset 200 deg: the servo at its centre reports theta3 = 200 deg > 160 deg
    src = write_rig(tmp_path / "rig.toml", *two_buses(offsets=(0.0, 0.0, 200.0, 0.0)))
    with EmulatedRig(src, tmp_path / "emulated.toml") as emu:
        robot = open_robot(load_rig(emu.path))
        with pytest.raises(ActuatorFault, match=r"actuator 3 \(shoulder pitch\): joint 3 "
                                                r"measured at 200.0 deg, outside its limits"):
            robot.start()
        robot.close()


HOST = """
import math, sys, time
from batak.teleop.actuators import open_robot
from batak.teleop.rig import load_rig
rig = load_rig(sys.argv[1])
robot = open_robot(rig)
robot.start()
robot.release()
pose = rig.transmission.theta_from_phi(robot.read(0.0)[0])
k = 0
while True:
    k += 1
    s = 0.4 * math.sin(k * 1e-3 * 3.0)
    robot.send(k * 1e-3, tuple(p + s for p in pose), (0.0,) * 4)
    if k == 300:
        print("moving", flush=True)
    time.sleep(0.001)
"""


def test_kill_9_of_the_host_leaves_the_servos_stopped_within_their_watchdog(tmp_path):
    # 300 ms: arming one bus's watchdog while the other is still being enabled must not trip
    # it on this loaded VM (at 100 ms it once did, before the host's first tick)
    src = write_rig(tmp_path / "rig.toml", *two_buses(watchdog_ms=300))
    with EmulatedRig(src, tmp_path / "emulated.toml") as emu:
        host = subprocess.Popen([sys.executable, "-c", HOST, str(emu.path)],
                                stdout=subprocess.PIPE, text=True)
        try:
            assert host.stdout.readline().strip() == "moving"
            moving = max(abs(servo(emu, i)["velocity"]) for i in (1, 2, 3, 4))
            killed = time.monotonic()
            os.kill(host.pid, signal.SIGKILL)
            host.wait(10)
        finally:
            if host.poll() is None:
                host.kill()
        assert moving > 0.05  # it was really moving when it died
        for ident in (1, 2, 3, 4):
            ev = emu.buses[1 if ident <= 2 else 2].wait_event(f"watchdog {ident} ", 10.0)
            assert ev is not None, f"servo {ident} never tripped its watchdog"
            _, _, tripped, _, heard = ev.split()
            # the servo stopped one watchdog time after it last heard the host, which was
            # before the kill (plus however late this loaded VM let the emulator read)
            assert float(tripped) - float(heard) == pytest.approx(0.300, abs=0.0011)
            assert float(heard) <= killed + 0.5
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:  # a condition: every servo at rest, holding
            states = [servo(emu, i) for i in (1, 2, 3, 4)]
            if all(abs(s["velocity"]) < 0.03 for s in states):
                break
            time.sleep(0.02)
        assert all(s["watchdog"] == -1 and abs(s["velocity"]) < 0.03 for s in states)
