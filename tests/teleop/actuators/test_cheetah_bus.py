"""CheetahBus against the emulated actuators on python-can's virtual bus, stepped in virtual time.

The emulator answers on its own thread (as an actuator would), but its dynamics follow a
VirtualClock that only the test moves, so every run is the same. The host waits for replies up to
a generous reply timeout (0.25 s), so a reply is missing only when the emulator was told to drop it.
"""

import contextlib
import uuid

import pytest

from batak.clock import VirtualClock
from batak.errors import ActuatorFault, TeleopError
from batak.teleop.actuators.bus import ActuatorRobot
from batak.teleop.actuators.cheetah import CheetahBus, CheetahConfig, CheetahMotor, Ranges
from batak.teleop.actuators.cheetah_emulator import CheetahEmulator
from batak.teleop.control import mini_cheetah, xm540_w270
from batak.teleop.transmission import Transmission

T = 0.001
SPECS = (xm540_w270(0.02), xm540_w270(0.02), mini_cheetah(0.025), mini_cheetah(0.004))
KP, KD = (40.0, 40.0, 134.0, 31.0), (1.8, 1.8, 3.1, 0.72)   # the rig's eq. 9 gains


def config(joints=(2, 3), ids=None, timeout_s=0.05, ranges=Ranges()):
    ids = ids or tuple(range(1, len(joints) + 1))
    motors = tuple(CheetahMotor(j, i, ranges, KP[j], KD[j]) for j, i in zip(joints, ids,
                                                                            strict=True))
    return CheetahConfig("virtual", f"cheetah-{uuid.uuid4().hex}", motors, timeout_s,
                         reply_timeout_s=0.25)


@pytest.fixture
def line():
    """(clock, host bus, emulator) for the shoulder pitch and the elbow, host not started."""
    clock = VirtualClock()
    cfg = config()
    emu = CheetahEmulator(cfg, SPECS, clock, phi0=(0.0, 0.0, 0.2, 0.4)).start()
    bus = CheetahBus(cfg)
    yield clock, bus, emu
    bus.close()
    emu.stop()


def tick(clock, bus, angle, velocity=(0.0, 0.0)):
    clock.advance(T)
    bus.command(angle, velocity)
    return bus.measure()


def test_start_reads_the_pose_without_torque(line):
    clock, bus, emu = line
    bus.start()
    ang, vel = bus.measure()
    assert ang == pytest.approx((0.2, 0.4), abs=4e-4)
    assert not emu.motor_mode(2) and not emu.motor_mode(3)
    for _ in range(200):     # commands before enable are answered, not obeyed
        tick(clock, bus, (1.0, -1.0))
    assert emu.phi()[2:] == pytest.approx((0.2, 0.4), abs=1e-12)
    assert bus.counters.missing == bus.counters.corrupt == 0


def test_enable_holds_then_follows_the_command(line):
    clock, bus, emu = line
    bus.start()
    bus.command(bus.measure()[0], (0.0, 0.0))
    bus.enable()
    assert emu.motor_mode(2) and emu.motor_mode(3)
    for _ in range(100):
        tick(clock, bus, (0.2, 0.4))
    assert emu.phi()[2:] == pytest.approx((0.2, 0.4), abs=4e-3)   # no jump at torque on
    for _ in range(1500):
        ang, _ = tick(clock, bus, (0.5, -0.3))
    # the reading is the true angle to one step; the angle is the command to within what
    # Coulomb friction leaves against kp (0.1 N m / 31 N m/rad on the elbow)
    assert ang == pytest.approx(emu.phi()[2:], abs=4e-4)
    assert ang == pytest.approx((0.5, -0.3), abs=0.1 / 31 + 4e-4)


def test_a_missing_reply_is_counted_and_survived(line):
    clock, bus, emu = line
    bus.start()
    good = bus.measure()
    emu.drop_replies = 1
    assert tick(clock, bus, good[0]) == good          # the last good state stands
    assert bus.counters.missing == 1
    assert bus.counters.by_joint == {2: 1}
    assert "actuator 3 (id 1)" in bus.counters.last_error
    for _ in range(5):
        tick(clock, bus, good[0])
    assert bus.counters.missing == 1 and bus.replies == [6, 7]   # 7 frames each


@pytest.mark.parametrize("how, what", [("length", "5 bytes"), ("id", "not on this bus")])
def test_a_corrupt_reply_is_counted_and_survived(line, how, what):
    clock, bus, emu = line
    bus.start()
    good = bus.measure()
    emu.corrupt_next = how
    assert tick(clock, bus, good[0]) == good
    assert bus.counters.corrupt == 1
    assert bus.counters.missing == 1      # the bad frame answered nothing
    assert what in bus.last_corrupt
    tick(clock, bus, good[0])
    assert bus.counters.corrupt == 1 and bus.counters.missing == 1


def first_reading_fails(emu_cfg, host_cfg, phi0, error, match):
    with CheetahEmulator(emu_cfg, SPECS, VirtualClock(), phi0=phi0):
        bus = CheetahBus(host_cfg)
        try:
            with pytest.raises(error, match=match):
                bus.start()
                bus.measure()
        finally:
            bus.close()


def test_an_actuator_that_never_answers_stops_the_start():
    cfg = config()
    emu_cfg = CheetahConfig(cfg.interface, cfg.channel, cfg.motors[:1], cfg.command_timeout_s)
    host_cfg = CheetahConfig(cfg.interface, cfg.channel, cfg.motors, 0.05, reply_timeout_s=0.05)
    first_reading_fails(emu_cfg, host_cfg, (0.0,) * 4, TeleopError,
                        r"no reply from actuator 4 \(id 2\)")


def test_the_host_going_silent_stops_the_actuators_at_their_command_timeout(line):
    clock, bus, emu = line
    bus.start()
    bus.command(bus.measure()[0], (0.0, 0.0))
    bus.enable()
    for k in range(300):    # moving: a ramp at 2 rad/s on both
        tick(clock, bus, (0.2 + 0.002 * k, 0.4 - 0.002 * k), (2.0, -2.0))
    last = clock.now()
    assert abs(emu.velocity(2)) > 1.0
    limit = emu.config.command_timeout_s
    clock.advance(limit - 0.0005)
    emu.advance(clock.now())
    assert emu.driving(2) and emu.driving(3) and not emu.timeouts
    clock.advance(0.001)
    emu.advance(clock.now())
    assert not emu.driving(2) and not emu.driving(3)
    assert [j for j, _ in emu.timeouts] == [2, 3]
    assert [t for _, t in emu.timeouts] == pytest.approx([last + limit] * 2, abs=1e-9)
    clock.advance(1.0)      # no torque: friction brings both to rest
    emu.advance(clock.now())
    assert emu.velocity(2) == 0.0 and emu.velocity(3) == 0.0
    # as the firmware, it stays in motor mode: the next command drives again
    assert emu.motor_mode(2) and emu.motor_mode(3)
    for _ in range(1000):
        ang, _ = tick(clock, bus, (0.5, -0.3))
    assert ang == pytest.approx((0.5, -0.3), abs=0.1 / 31 + 4e-4)


def test_disable_and_close_exit_motor_mode(line):
    clock, bus, emu = line
    bus.start()
    bus.command(bus.measure()[0], (0.0, 0.0))
    bus.enable()
    tick(clock, bus, (0.3, 0.3))
    bus.disable()
    bus.measure()
    assert not emu.motor_mode(2) and not emu.motor_mode(3)
    assert bus.notices[-1].endswith("motor mode exited")
    bus.enable()
    bus.measure()
    assert emu.motor_mode(2)
    bus.close()
    clock.advance(T)
    emu.advance(clock.now())
    assert not emu.motor_mode(2) and not emu.motor_mode(3)


def test_a_position_at_the_end_of_the_frame_s_range_is_a_fault_naming_the_joint():
    cfg = config(ranges=Ranges(p_max=1.0))
    first_reading_fails(cfg, cfg, (0.0, 0.0, 0.2, 1.7), ActuatorFault,
                        r"actuator 4 \(elbow\): position at the end")


def test_the_emulator_ignores_frames_no_actuator_takes(line):
    import can

    clock, bus, emu = line
    for data, ident in ((b"\x01\x02\x03", 1), (bytes(8), 9), (bytes(8), 0)):
        assert emu.handle(can.Message(arbitration_id=ident, data=data, is_extended_id=False),
                          clock.now()) is None
    assert emu.handle(can.Message(arbitration_id=1, data=bytes(8), is_extended_id=True),
                      clock.now()) is None
    assert emu.ignored == 1      # the short frame to actuator 1; the others were not for it
    assert [a.frames for a in emu.acts] == [1, 0]


def test_zeroing_makes_the_present_position_zero(line):
    clock, bus, emu = line
    bus.start()
    bus.zero()
    assert bus.measure()[0] == pytest.approx((0.0, 0.0), abs=2e-4)
    assert emu.phi()[2:] == pytest.approx((0.2, 0.4))      # nothing moved
    bus.enable()
    with pytest.raises(TeleopError, match="motor mode off"):
        bus.zero()


# ---------------------------------------------------------------------- through ActuatorRobot
TR = Transmission(differential_ratio=1.5, pitch_ratio=1.0, elbow_ratio=1.0, elbow_coupling=1.0,
                  signs=(1.0, -1.0, -1.0, 1.0), offsets=(0.1, -0.2, 0.3, 0.05))
DIRECTIONS = (-1.0, 1.0, -1.0, 1.0)
OFFSETS = (0.25, -0.1, 0.5, -0.3)
JMIN, JMAX = (-1.2, -0.2, -0.7, -0.1), (1.2, 1.6, 2.8, 2.4)
VMAX = (3.0, 3.0, 20.0, 25.0)


@contextlib.contextmanager
def arm(theta0, mounting=None, release=True):
    """(clock, emulator, link) of an arm of four Cheetah-type actuators on one line
    (differential, pitch, elbow), started at theta0; closed and stopped after."""
    clock = VirtualClock()
    cfg = config(joints=(0, 1, 2, 3))
    mounting = mounting or list(zip(DIRECTIONS, OFFSETS, strict=True))
    emu = CheetahEmulator(cfg, SPECS, clock, mounting=mounting,
                          phi0=TR.phi_from_theta(theta0)).start()
    robot = ActuatorRobot([CheetahBus(cfg)], TR, DIRECTIONS, OFFSETS, JMIN, JMAX, VMAX)
    try:
        if release:
            robot.start()
            robot.release()
        yield clock, emu, robot
    finally:
        robot.close()
        emu.stop()


def drive(clock, robot, theta0, theta1, seconds=1.0, hold=1.0):
    n = round(seconds / T)
    for k in range(1, n + round(hold / T) + 1):
        s = min(1.0, k / n)
        m = 10 * s**3 - 15 * s**4 + 6 * s**5
        clock.advance(T)
        robot.send(clock.now(), tuple(a + m * (b - a) for a, b in zip(theta0, theta1,
                                                                       strict=True)),
                   (0.0,) * 4)
    return TR.theta_from_phi(robot.read(clock.now())[0])


def test_units_directions_and_offsets_round_trip_through_the_robot_link():
    theta0, theta1 = (0.1, 0.3, 0.4, 0.8), (-0.5, 0.9, 1.2, 0.3)
    with arm(theta0) as (clock, emu, robot):
        assert TR.theta_from_phi(robot.read(0.0)[0]) == pytest.approx(theta0, abs=1e-3)
        read = drive(clock, robot, theta0, theta1)
        true = TR.theta_from_phi(emu.phi())
        assert robot.enabled
        assert read == pytest.approx(true, abs=1e-3)
        assert true == pytest.approx(theta1, abs=0.01)   # friction against kp, as above
        assert robot.buses[0].counters.missing == robot.buses[0].counters.corrupt == 0


def mirrored_pitch():
    truth = list(zip(DIRECTIONS, OFFSETS, strict=True))
    truth[2] = (-truth[2][0], truth[2][1])   # the pitch actuator is mounted the other way
    return truth


def test_a_wrong_direction_in_the_rig_file_is_caught_at_start_where_the_pose_shows_it():
    with arm((0.1, 0.3, 0.4, 0.8), mirrored_pitch(), release=False) as (_, emu, robot):
        with pytest.raises(ActuatorFault, match=r"joint 3 measured at -45\.8 deg"):
            robot.start()
        assert not robot.enabled and not any(emu.motor_mode(j) for j in range(4))


def test_a_wrong_direction_the_pose_hides_sends_the_arm_elsewhere():
    """Started where the mirror image is the same pose, the link reads back its commands while
    the arm goes the other way: only the arm itself shows it (the first power-on check)."""
    theta0, theta1 = (0.0, 0.3, -0.2, 0.8), (0.0, 0.3, 0.6, 0.8)
    with arm(theta0, mirrored_pitch()) as (clock, emu, robot):
        assert drive(clock, robot, theta0, theta1) == pytest.approx(theta1, abs=0.01)
        assert TR.theta_from_phi(emu.phi())[2] == pytest.approx(-1.0, abs=0.01)


def test_estop_exits_motor_mode_on_every_actuator_and_says_so():
    theta0 = (0.1, 0.3, 0.4, 0.8)
    with arm(theta0) as (clock, emu, robot):
        drive(clock, robot, theta0, (0.2, 0.5, 0.6, 0.9), 0.2, 0.05)
        assert all(emu.motor_mode(j) for j in range(4))
        robot.estop("operator e-stop")
        assert not any(emu.motor_mode(j) for j in range(4))
        assert robot.notices[-1] == "operator e-stop: torque disabled on all actuators"
        assert robot.buses[0].notices[-1].endswith("motor mode exited")
        # held: commands keep coming, nothing is driven until the operator releases again
        drive(clock, robot, theta0, theta0, 0.05, 0.1)
        assert not robot.enabled and not any(emu.motor_mode(j) for j in range(4))


def test_an_aborted_section_closes_the_link_out_of_motor_mode():
    theta0 = (0.1, 0.3, 0.4, 0.8)
    with arm(theta0) as (clock, emu, robot):
        with pytest.raises(ActuatorFault, match="joint 3 measured"):
            # a command far beyond joint 3's limit: the measured pose leaves it, the link faults
            drive(clock, robot, theta0, (0.1, 0.3, 3.4, 0.8), 0.6, 0.5)
        assert not any(emu.motor_mode(j) for j in range(4))
        assert "torque disabled on all actuators" in robot.notices[-1]
