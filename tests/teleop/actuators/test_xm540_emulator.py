"""The emulated XM540 bus on a stepped clock, through its bytes: what a real servo would answer."""

from __future__ import annotations

import math

import pytest

from batak.teleop.actuators import dxl_packets as P
from batak.teleop.actuators import xm540_table as X
from batak.teleop.actuators.xm540_emulator import XM540Bus


@pytest.fixture
def bus(rig):
    return XM540Bus(rig, {1: 0, 2: 1}, angles={2: 0.5})


def ask(bus, t, ident, inst, params=b""):
    out = P.PacketParser().feed(bus.handle(P.encode(ident, inst, bytes(params)), t))
    return out


def u16(v):
    return [v & 0xFF, v >> 8]


def u32(v):
    return list((v & 0xFFFFFFFF).to_bytes(4, "little"))


def write(bus, t, ident, entry, value):
    (st,) = ask(bus, t, ident, P.WRITE, u16(entry[0]) + list(
        (value & ((1 << 8 * entry[1]) - 1)).to_bytes(entry[1], "little")))
    return st.error


def read(bus, t, ident, entry):
    (st,) = ask(bus, t, ident, P.READ, u16(entry[0]) + u16(entry[1]))
    v = int.from_bytes(st.params[1:], "little")
    return X.signed(v, entry[1]) if entry[2] else v


def test_ping_answers_model_and_firmware_in_id_order(bus):
    out = ask(bus, 0.0, P.BROADCAST_ID, P.PING)
    assert [p.ident for p in out] == [1, 2]
    assert out[0].params[1:3] == X.MODEL_XM540_W270.to_bytes(2, "little")
    assert ask(bus, 0.0, 9, P.PING) == []  # nobody home


def test_refusals_are_a_real_servos(bus):
    assert write(bus, 0.0, 1, X.PRESENT_POSITION, 5) == P.ERR_ACCESS
    assert write(bus, 0.0, 1, X.TORQUE_ENABLE, 1) == 0
    assert write(bus, 0.0, 1, X.OPERATING_MODE, 4) == P.ERR_ACCESS  # EEPROM, torque on
    assert write(bus, 0.0, 1, X.TORQUE_ENABLE, 0) == 0
    assert write(bus, 0.0, 1, X.MAX_POSITION_LIMIT, 3000) == 0
    assert write(bus, 0.0, 1, X.GOAL_POSITION, 3500) == P.ERR_DATA_LIMIT
    assert read(bus, 0.0, 1, X.GOAL_POSITION) == X.CENTRE  # nothing written on error
    (st,) = ask(bus, 0.0, 1, 0x77)
    assert st.error == P.ERR_INSTRUCTION


def test_indirect_data_mirror_the_feedback(bus):
    n = 0
    for addr, size, _ in X.FEEDBACK_ORDER:
        for b in range(size):
            assert write(bus, 0.0, 2, (X.INDIRECT_ADDRESS_1 + 2 * n, 2, False), addr + b) == 0
            n += 1
    (st,) = ask(bus, 0.0, P.BROADCAST_ID, P.SYNC_READ, u16(X.INDIRECT_DATA_1) + u16(n) + [2])
    pos = X.signed(int.from_bytes(st.params[9:13], "little"), 4)
    assert X.from_counts(pos) == pytest.approx(0.5, abs=X.RAD_PER_COUNT)
    assert st.params[1] == 0 and st.params[2] == 0  # no hardware error, watchdog off


def test_sync_write_moves_the_servo_to_the_commanded_angle(bus, rig):
    goal = X.to_counts(-0.7)
    write(bus, 0.0, 1, X.TORQUE_ENABLE, 1)
    assert ask(bus, 0.0, P.BROADCAST_ID, P.SYNC_WRITE,
               u16(X.GOAL_POSITION[0]) + u16(4) + [1] + u32(goal)) == []
    t = 0.0
    for _ in range(300):  # keep the bus busy like a host would, 10 ms apart
        t += 0.01
        bus.advance(t)
    # settles within the band Coulomb friction leaves a PD: tau_c / kp
    band = rig.actuators[0].coulomb / rig.gains.kp[0] / X.RAD_PER_COUNT
    assert read(bus, t, 1, X.PRESENT_POSITION) == pytest.approx(goal, abs=band + 1)
    assert read(bus, t, 2, X.PRESENT_POSITION) == X.to_counts(0.5)  # torque off: stays put


def test_bulk_read_and_write(bus):
    out = ask(bus, 0.0, P.BROADCAST_ID, P.BULK_WRITE,
              [1, *u16(X.POSITION_P_GAIN[0]), *u16(2), *u16(640),
               2, *u16(X.PROFILE_VELOCITY[0]), *u16(4), *u32(77)])
    assert out == []
    out = ask(bus, 0.0, P.BROADCAST_ID, P.BULK_READ,
              [1, *u16(X.POSITION_P_GAIN[0]), *u16(2), 2, *u16(X.PROFILE_VELOCITY[0]), *u16(4)])
    assert [p.ident for p in out] == [1, 2]
    assert int.from_bytes(out[0].params[1:], "little") == 640
    assert int.from_bytes(out[1].params[1:], "little") == 77


def test_bus_watchdog_trips_holds_and_refuses_goals_until_cleared(bus):
    trips = []
    bus.on_trip = lambda ident, t: trips.append((ident, t))
    assert write(bus, 0.0, 1, X.BUS_WATCHDOG, 5) == 0  # 100 ms
    write(bus, 0.0, 1, X.TORQUE_ENABLE, 1)
    write(bus, 0.001, 1, X.GOAL_POSITION, X.to_counts(1.0))
    bus.advance(0.05)
    assert trips == []
    bus.advance(0.5)
    assert trips == [(1, pytest.approx(0.101, abs=0.0011))]
    assert read(bus, 0.5, 1, X.BUS_WATCHDOG) == -1
    held = read(bus, 0.5, 1, X.PRESENT_POSITION)
    assert X.from_counts(held) < 1.0 - 0.05  # stopped on its way, short of the goal
    assert write(bus, 0.5, 1, X.GOAL_POSITION, X.to_counts(1.0)) == P.ERR_DATA_RANGE
    assert write(bus, 0.5, 1, X.BUS_WATCHDOG, 0) == 0
    assert write(bus, 0.5, 1, X.GOAL_POSITION, X.to_counts(1.0)) == 0


def test_hardware_error_turns_torque_off_and_sets_the_alert_bit(bus):
    write(bus, 0.0, 2, X.TORQUE_ENABLE, 1)
    bus.fail(2, "overheating")
    (st,) = ask(bus, 0.0, 2, P.PING)
    assert st.error & P.ALERT
    assert read(bus, 0.0, 2, X.TORQUE_ENABLE) == 0
    assert read(bus, 0.0, 2, X.HARDWARE_ERROR_STATUS) == X.HW_OVERHEATING
    assert write(bus, 0.0, 2, X.TORQUE_ENABLE, 1) == P.ALERT | P.ERR_RESULT_FAIL
    ask(bus, 0.0, 2, P.REBOOT)
    assert read(bus, 0.0, 2, X.HARDWARE_ERROR_STATUS) == 0


def test_faults_drop_or_corrupt_one_status_packet(bus):
    bus.drop.add(1)
    bus.corrupt.add(2)
    parser = P.PacketParser()
    raw = bus.handle(P.encode(P.BROADCAST_ID, P.PING), 0.0)
    assert parser.feed(raw) == [] and parser.bad == [2]
    assert [p.ident for p in ask(bus, 0.0, P.BROADCAST_ID, P.PING)] == [1, 2]
    assert not math.isnan(bus.servos[1].present_angle())
