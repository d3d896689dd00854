"""The teleop loop process driving emulated DYNAMIXEL buses: hold, release, e-stop, a fault.

The robot section's loop starts held (``LoopSpec.held``); the actuators keep torque off until
the release, come on at the measured pose, go off at an e-stop and at a fault, and every change
is an event of the study log's shape that says so.
"""

from __future__ import annotations

import time

import pytest

from batak.teleop.actuators.emulate import EmulatedRig
from batak.teleop.ipc import LoopSpec, TeleopProcess
from tests.teleop.actuators.rigs import write_rig
from tests.teleop.actuators.test_dynamixel_link import servo, two_buses


def until(cond, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def loop(tmp_path):
    src = write_rig(tmp_path / "rig.toml", *two_buses())
    with EmulatedRig(src, tmp_path / "emulated.toml") as emu:
        proc = TeleopProcess(LoopSpec(source="sim", robot="rig", rig_path=str(emu.path),
                                      held=True, max_s=60))
        proc.start(timeout=60)
        events: list[dict] = []
        yield proc, emu, events
        proc.stop()


def reasons(proc, events):
    events += proc.events()
    return [e["reason"] for e in events if e["kind"] == "actuators"]


def test_held_until_released_then_estop_turns_torque_off(loop):
    proc, emu, events = loop
    time.sleep(0.3)  # the pilot moves behind the hold
    assert all(servo(emu, i)["torque"] == 0 for i in (1, 2, 3, 4))
    proc.reset_estop()
    assert until(lambda: all(servo(emu, i)["torque"] == 1 for i in (1, 2, 3, 4)))
    assert until(lambda: any(r.startswith("torque enabled") for r in reasons(proc, events)))
    proc.estop("operator e-stop")
    assert until(lambda: all(servo(emu, i)["torque"] == 0 for i in (1, 2, 3, 4)))
    assert until(lambda: "operator e-stop: torque disabled on all actuators"
                 in reasons(proc, events))


def test_an_overload_stops_the_loop_with_torque_off_and_names_the_joint(loop):
    proc, emu, events = loop
    proc.reset_estop()
    assert until(lambda: all(servo(emu, i)["torque"] == 1 for i in (1, 2, 3, 4)))
    emu.buses[2].control("fail 3 overload")
    assert until(lambda: (proc.pump() or proc.failed) is not None)
    assert "actuator 3 (shoulder pitch)" in proc.failed and "overload error" in proc.failed
    assert all(servo(emu, i)["torque"] == 0 for i in (1, 2, 3, 4))
    assert until(lambda: any("overload error" in r and "torque disabled" in r
                             for r in reasons(proc, events)))
    assert proc.health(timeout=2.0)["failed"] == proc.failed  # the loop has stopped
