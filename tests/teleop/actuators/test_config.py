"""``[[robot.bus]]`` tables: parsed into frozen dataclasses; every mistake is one line naming
the file and the key."""

from __future__ import annotations

import dataclasses
import math

import pytest

from batak.errors import ConfigError
from batak.teleop.rig import load_rig
from tests.teleop.actuators.rigs import JOINTS, cheetah_bus, dynamixel_bus, write_rig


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


ALLOWED = ("actuator, baud, bus_watchdog_ms, feedforward_1st_gain, feedforward_2nd_gain, kind, "
           "operating_mode, port, position_d_gain, position_i_gain, position_p_gain, "
           "profile_acceleration, profile_velocity, reply_timeout_ms, return_delay_us")
BAD = [
    ('kind = "dynamixel"', 'kind = "servo"',
     "'robot.bus[1].kind': expected one of 'dynamixel', 'cheetah', got 'servo'"),
    ('kind = "dynamixel"\n', "", "'robot.bus[1].kind': missing; expected one of 'dynamixel', "
                                  "'cheetah'"),
    ("baud = 4000000", "baud = 12",
     "'robot.bus[1].baud': expected an integer in [9600, 10000000] baud, got 12"),
    ("bus_watchdog_ms = 100", "bus_watchdog_ms = 100\nwatchdog = 3",
     f"'robot.bus[1].watchdog': not a known key; allowed: {ALLOWED}"),
    ('kind = "dynamixel"', 'kind = "dynamixel"\nchannel = "can0"',
     f"'robot.bus[1].channel': not a known key; allowed: {ALLOWED}"),
    ("bus_watchdog_ms = 100", 'bus_watchdog_ms = 100\noperating_mode = "pwm"',
     "'robot.bus[1].operating_mode': expected one of 'position', 'extended_position', "
     "'current_based_position', got 'pwm'"),
    ("bus_watchdog_ms = 100", "bus_watchdog_ms = 10",
     "'robot.bus[1].bus_watchdog_ms': expected an integer in [20, 2540] ms, got 10"),
    ("direction = -1", "direction = 0.5",
     "'robot.bus[1].actuator[2].direction': expected one of 1, -1, got 0.5"),
    ('joint = "elbow"', 'joint = "wrist"',
     "'robot.bus[1].actuator[4].joint': expected one of 'differential A', 'differential B', "
     "'shoulder pitch', 'elbow' or an integer in [1, 4], got 'wrist'"),
    ('joint = "elbow"', 'joint = "shoulder pitch"',
     "'robot.bus[1].actuator[4].joint': actuator 3 (shoulder pitch) is already on robot.bus[1]"),
    ("id = 4", "id = 3", "'robot.bus[1].actuator[4].id': id 3 twice on one bus (also "
                         "actuator[3])"),
    ("offset_deg = 5.0", "offset_deg = 5.0\nmax_angle_deg = 400",
     "'robot.bus[1].actuator[3].max_angle_deg': expected a number in [-180, 180] deg, got 400"),
    ("offset_deg = 5.0", "offset_deg = 5.0\nmin_angle_deg = 100\nmax_angle_deg = 90",
     "'robot.bus[1].actuator[3].min_angle_deg': must be below max_angle_deg (90), got 100"),
    ('port = "/dev/ttyUSB0"\n', "", "'robot.bus[1].port': missing; expected a non-empty string"),
    ("baud = 4000000\n", "",
     "'robot.bus[1].baud': missing; expected an integer in [9600, 10000000] baud"),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD)
def test_a_wrong_bus_table_is_one_line_naming_file_and_key(tmp_path, old, new, message):
    path = write_rig(tmp_path / "r.toml", dynamixel_bus("/dev/ttyUSB0"))
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    assert str(err.value) == f"{path}: key {message}"


def test_every_actuator_must_be_on_a_bus(tmp_path):
    path = write_rig(tmp_path / "r.toml", dynamixel_bus("/dev/ttyUSB0", ids=(1, 2, 3),
                                                        joints=("differential A",
                                                                "differential B", "elbow")))
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    assert str(err.value) == f"{path}: key 'robot.bus': no bus drives shoulder pitch"


def test_an_actuator_is_on_one_bus_only(tmp_path):
    path = write_rig(tmp_path / "r.toml",
                     dynamixel_bus("/dev/ttyUSB0", ids=(1, 2), joints=JOINTS[:2]),
                     dynamixel_bus("/dev/ttyUSB1", ids=(1, 2), joints=(JOINTS[2], JOINTS[1])))
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    assert str(err.value) == (f"{path}: key 'robot.bus[2].actuator[2].joint': actuator 2 "
                              "(differential B) is already on robot.bus[1]")


def test_two_cheetah_buses_on_one_can_channel_are_refused(tmp_path):
    """Each would read the other's replies (and count them as corrupt)."""
    shoulder = dynamixel_bus("/dev/ttyUSB0", ids=(1, 2), joints=JOINTS[:2])
    path = write_rig(tmp_path / "r.toml", shoulder,
                     cheetah_bus("can0", ids=(1,), joints=JOINTS[2:3]),
                     cheetah_bus("can0", ids=(2,), joints=JOINTS[3:]))
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    assert str(err.value) == (f"{path}: key 'robot.bus[3].channel': CAN channel 'can0' "
                              "(socketcan) is already robot.bus[2]'s; one bus per port or channel")
    assert "\n" not in str(err.value)
    apart = write_rig(tmp_path / "ok.toml", shoulder,
                      cheetah_bus("can0", ids=(1,), joints=JOINTS[2:3]),
                      cheetah_bus("can1", ids=(2,), joints=JOINTS[3:]))
    assert [b.channel for b in load_rig(apart).buses[1:]] == ["can0", "can1"]
    other = write_rig(tmp_path / "virtual.toml", shoulder,
                      cheetah_bus("can0", ids=(1,), joints=JOINTS[2:3]),
                      cheetah_bus("can0", ids=(2,), joints=JOINTS[3:], interface="virtual"))
    assert [b.interface for b in load_rig(other).buses[1:]] == ["socketcan", "virtual"]
    # emulated side by side on udp_multicast: one group, each bus on a UDP port of its own
    group = "239.74.163.2"
    udp = [cheetah_bus(group, ids=(1,), joints=JOINTS[2:3], interface="udp_multicast",
                       extra="udp_port = 43001\n"),
           cheetah_bus(group, ids=(2,), joints=JOINTS[3:], interface="udp_multicast",
                       extra="udp_port = 43002\n")]
    assert len(load_rig(write_rig(tmp_path / "udp.toml", shoulder, *udp)).buses) == 3
    same = write_rig(tmp_path / "udp_same.toml", shoulder, udp[0], udp[1].replace("43002", "43001"))
    with pytest.raises(ConfigError, match=r"key 'robot.bus\[3\].channel': CAN channel"):
        load_rig(same)


def test_two_buses_on_one_serial_port_are_refused(tmp_path):
    path = write_rig(tmp_path / "r.toml",
                     dynamixel_bus("/dev/ttyUSB0", ids=(1, 2), joints=JOINTS[:2]),
                     dynamixel_bus("/dev/ttyUSB0", ids=(3, 4), joints=JOINTS[2:]))
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    assert str(err.value) == (f"{path}: key 'robot.bus[2].port': serial port '/dev/ttyUSB0' "
                              "is already robot.bus[1]'s; one bus per port or channel")
