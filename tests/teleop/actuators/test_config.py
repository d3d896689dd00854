"""``[[robot.bus]]`` tables: parsed into frozen dataclasses; every mistake is one line naming
the file and the key."""

from __future__ import annotations

import dataclasses
import math

import pytest

from batak.errors import ConfigError
from batak.teleop.rig import load_rig
from tests.teleop.actuators.rigs import dynamixel_bus, write_rig


def test_a_dynamixel_bus_parses_into_frozen_dataclasses(tmp_path):
    rig = load_rig(write_rig(tmp_path / "r.toml", dynamixel_bus("/dev/ttyUSB0", extra=(
        'operating_mode = "extended_position"\nposition_p_gain = 640\n'))))
    (bus,) = rig.buses
    assert (bus.kind, bus.port, bus.baud, bus.joints) == ("dynamixel", "/dev/ttyUSB0",
                                                          4_000_000, (0, 1, 2, 3))
    assert bus.settings.operating_mode == "extended_position"
    assert bus.settings.position_p_gain == 640 and bus.settings.bus_watchdog_ms == 100
    a = bus.actuators[1]
    assert (a.id, a.direction, a.offset) == (2, -1.0, pytest.approx(math.radians(-20)))
    assert a.settings.max_angle_deg == 180.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        bus.port = "x"


def test_the_default_rig_has_no_buses():
    assert load_rig().buses == ()


def test_rig_file_for_the_paper_arm_puts_the_shoulder_on_dynamixel_and_the_rest_on_can():
    pytest.importorskip("batak.teleop.actuators.cheetah")  # can19's, merged separately
    from batak.builtin import PROTOCOLS_DIR

    dxl, can = load_rig(PROTOCOLS_DIR / "rig_wang2021_arm.toml").buses
    assert (dxl.kind, dxl.joints, [a.id for a in dxl.actuators]) == ("dynamixel", (0, 1), [1, 2])
    assert (can.kind, can.joints, can.interface, can.channel) == ("cheetah", (2, 3),
                                                                  "socketcan", "can0")


BAD = [
    ('kind = "dynamixel"', 'kind = "servo"', "robot.bus[1].kind: expected one of"),
    ("baud = 4000000", "baud = 12", "robot.bus[1].baud: expected an integer in"),
    ("bus_watchdog_ms = 100", "bus_watchdog_ms = 100\nwatchdog = 3",
     "robot.bus[1].watchdog: not a known key"),
    ("bus_watchdog_ms = 100", 'bus_watchdog_ms = 100\noperating_mode = "pwm"',
     "robot.bus[1].operating_mode: expected one of"),
    ("direction = -1", "direction = 0.5", "robot.bus[1].actuator[2].direction: expected 1 or -1"),
    ('joint = "elbow"', 'joint = "wrist"', "robot.bus[1].actuator[4].joint: expected one of"),
    ('joint = "elbow"', 'joint = "shoulder pitch"',
     "robot.bus[1].actuator[4].joint: actuator 3 (shoulder pitch) is already on robot.bus[1]"),
    ("id = 4", "id = 3", "robot.bus[1].actuator[4].id: id 3 twice on one bus"),
    ("offset_deg = 5.0", "offset_deg = 5.0\nmax_angle_deg = 400",
     "robot.bus[1].actuator[3].max_angle_deg: expected a number in"),
    ('port = "/dev/ttyUSB0"\n', "", "robot.bus[1].port: a bus needs a port"),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD)
def test_a_wrong_bus_table_is_one_line_naming_file_and_key(tmp_path, old, new, message):
    path = write_rig(tmp_path / "r.toml", dynamixel_bus("/dev/ttyUSB0"))
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    assert str(err.value).startswith(f"{path}: key {message}")
    assert "\n" not in str(err.value)


def test_every_actuator_must_be_on_a_bus(tmp_path):
    path = write_rig(tmp_path / "r.toml", dynamixel_bus("/dev/ttyUSB0", ids=(1, 2, 3),
                                                        joints=("differential A",
                                                                "differential B", "elbow")))
    with pytest.raises(ConfigError, match=r"key robot.bus: no bus drives shoulder pitch$"):
        load_rig(path)
