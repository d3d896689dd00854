"""Cheetah buses from the rig file's [[robot.bus]] tables: what reaches the bus, and one-line
errors naming the key."""

import pytest

from batak.errors import ConfigError
from batak.teleop.actuators import open_robot
from batak.teleop.actuators.bus import ActuatorBus
from batak.teleop.actuators.cheetah import CheetahBus, Ranges
from batak.teleop.rig import DEFAULT_RIG, load_rig

BUS = """
[[robot.bus]]
kind = "cheetah"
interface = "virtual"
channel = "rig-test"
bitrate = 1000000
command_timeout_ms = 40
{bus_extra}
"""
ACTUATORS = [("differential A", 1, ""), ("differential B", 2, "direction = -1"),
             ("shoulder pitch", 3, "offset_deg = 90\n{pitch_extra}"),
             ("elbow", 4, "p_max = 95.5\nv_max = 30.0\nt_max = 18.0")]
BUS += "".join(f'[[robot.bus.actuator]]\njoint = "{j}"\nid = {i}\n{extra}\n'
               for j, i, extra in ACTUATORS)


def rig_file(tmp_path, bus_extra="", pitch_extra=""):
    text = DEFAULT_RIG.read_text()
    # the [[robot.bus]] tables go at the end of the [robot...] tables, before [safety]
    head, tail = text.split("[safety]", 1)
    p = tmp_path / "rig.toml"
    p.write_text(head + BUS.format(bus_extra=bus_extra, pitch_extra=pitch_extra)
                 + "\n[safety]" + tail)
    return p


def test_the_rig_file_reaches_the_bus(tmp_path):
    rig = load_rig(rig_file(tmp_path, "reply_timeout_ms = 2.5\nhost_id = 9"))
    robot = open_robot(rig)
    (bus,) = robot.buses
    assert isinstance(bus, CheetahBus) and isinstance(bus, ActuatorBus)
    assert bus.joints == (0, 1, 2, 3)
    c = bus.config
    assert (c.interface, c.channel, c.bitrate, c.host_id) == ("virtual", "rig-test", 1_000_000, 9)
    assert c.command_timeout_s == pytest.approx(0.040)
    assert c.reply_timeout_s == pytest.approx(0.0025)
    assert [(m.joint, m.can_id) for m in c.motors] == [(0, 1), (1, 2), (2, 3), (3, 4)]
    assert [(m.kp, m.kd) for m in c.motors] == list(zip(rig.gains.kp, rig.gains.kd,
                                                       strict=True))
    assert c.motors[2].ranges == Ranges()
    assert c.motors[3].ranges == Ranges(p_max=95.5, v_max=30.0, t_max=18.0)
    assert robot.directions == (1.0, -1.0, 1.0, 1.0)
    assert robot.offsets[2] == pytest.approx(1.5707963, abs=1e-6)


@pytest.mark.parametrize("bus_extra, pitch_extra, message", [
    ("", "kp_max = 100", "key 'robot.bus[1].actuator[3].kp_max': the rig's gain kp = 134.0 "
                         "for actuator 3 exceeds kp_max = 100"),
    ("", "kd_max = 2", "key 'robot.bus[1].actuator[3].kd_max': the rig's gain kd = 3.1"),
    ("", "p_max = 2", "key 'robot.bus[1].actuator[3].p_max': the joint limits need positions "
                      "up to 2.269 rad"),
])
def test_what_the_frames_cannot_carry_is_refused_naming_the_key(tmp_path, bus_extra,
                                                                pitch_extra, message):
    rig = load_rig(rig_file(tmp_path, bus_extra, pitch_extra))
    with pytest.raises(ConfigError, match="^" + str(tmp_path).replace("\\", "\\\\")) as e:
        open_robot(rig)
    assert message in str(e.value)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("bus_extra, pitch_extra, message", [
    ("", "kp_max = -1",
     "key 'robot.bus[1].actuator[3].kp_max': expected a number in [0.1, 100000], got -1"),
    ("", "t_max = 'big'",
     "key 'robot.bus[1].actuator[3].t_max': expected a number in [0.1, 10000], got 'big'"),
    ("", "i_max = 40", "key 'robot.bus[1].actuator[3].i_max': not a known key; allowed: "
                       "direction, id, joint, kd_max, kp_max, offset_deg, p_max, t_max, v_max"),
    ("host_id = 3", "", "key 'robot.bus[1].actuator[3].id': id 3 is the host's (host_id)"),
    ("udp_port = 70000", "", "key 'robot.bus[1].udp_port': expected an integer in [0, 65535], "
                             "got 70000"),
    ('port = "/dev/ttyUSB0"', "", "key 'robot.bus[1].port': not a known key; allowed: actuator, "
     "bitrate, channel, command_timeout_ms, host_id, interface, kind, reply_timeout_ms, "
     "udp_port"),
])
def test_a_bad_bus_key_is_refused_when_the_rig_loads(tmp_path, bus_extra, pitch_extra, message):
    p = rig_file(tmp_path, bus_extra, pitch_extra)
    with pytest.raises(ConfigError) as e:
        load_rig(p)
    assert str(e.value) == f"{p}: {message}"


def test_the_command_timeout_must_be_stated(tmp_path):
    p = rig_file(tmp_path)
    p.write_text(p.read_text().replace("command_timeout_ms = 40\n", ""))
    with pytest.raises(ConfigError) as e:
        load_rig(p)
    assert str(e.value) == (f"{p}: key 'robot.bus[1].command_timeout_ms': missing; expected "
                            "a number in [1, 1000] ms")
