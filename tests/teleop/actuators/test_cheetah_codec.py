"""The Cheetah-type CAN frames: layout, round trips at the range ends, clipping, special frames."""

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from batak.errors import TeleopError
from batak.teleop.actuators.cheetah import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    SPECIAL_FRAMES,
    ZERO_POSITION,
    Ranges,
    clips,
    pack_command,
    pack_reply,
    reply_id,
    unpack_command,
    unpack_reply,
)

ORIGINAL = Ranges()                                    # Mini Cheetah firmware
OTHER = Ranges(p_max=95.5, v_max=30.0, kp_max=500.0, kd_max=5.0, t_max=18.0)   # a copy's
FIRMWARES = [ORIGINAL, OTHER]


def steps(r: Ranges):
    """Half a step of each command field: what a round trip may be off by."""
    return (r.p_max / 65535, r.v_max / 4095, r.kp_max / 8190, r.kd_max / 8190, r.t_max / 4095)


def test_the_special_frames_are_the_firmware_s():
    assert ENTER_MOTOR_MODE == bytes.fromhex("FFFFFFFFFFFFFFFC")
    assert EXIT_MOTOR_MODE == bytes.fromhex("FFFFFFFFFFFFFFFD")
    assert ZERO_POSITION == bytes.fromhex("FFFFFFFFFFFFFFFE")


def test_fields_sit_where_the_firmware_reads_them():
    r = ORIGINAL
    # p at its top (0xFFFF), v at its bottom (0), kp at its top, kd 0, torque at its top
    assert pack_command(r, r.p_max, -r.v_max, r.kp_max, 0.0, r.t_max) == bytes.fromhex(
        "FFFF000FFF000FFF")
    # p 0, v top, kp 0, kd top, torque bottom
    assert pack_command(r, -r.p_max, r.v_max, 0.0, r.kd_max, -r.t_max) == bytes.fromhex(
        "0000FFF000FFF000")
    assert pack_reply(r, 0x2A, r.p_max, -r.v_max, r.t_max) == bytes.fromhex("2AFFFF000FFF")
    assert pack_reply(r, 0x01, -r.p_max, r.v_max, -r.t_max) == bytes.fromhex("010000FFF000")


@pytest.mark.parametrize("r", FIRMWARES)
def test_range_ends_round_trip_exactly(r):
    for p in (-r.p_max, r.p_max):
        for v in (-r.v_max, r.v_max):
            for kp in (0.0, r.kp_max):
                for kd in (0.0, r.kd_max):
                    for t in (-r.t_max, r.t_max):
                        got = unpack_command(r, pack_command(r, p, v, kp, kd, t))
                        want = (p, v, kp, kd, t)
                        if (p, v, kp, kd, t) == (r.p_max, r.v_max, r.kp_max, r.kd_max, r.t_max):
                            want = (p, v, kp, kd, got[4])  # the one corner moved off FC-FE
                        assert got == pytest.approx(want, abs=1e-12)
    for p in (-r.p_max, r.p_max):
        for v in (-r.v_max, r.v_max):
            for t in (-r.t_max, r.t_max):
                d = pack_reply(r, 7, p, v, t)
                assert reply_id(d) == 7
                assert unpack_reply(r, d) == pytest.approx((p, v, t), abs=1e-12)


@given(st.sampled_from(FIRMWARES), st.floats(-1, 1), st.floats(-1, 1), st.floats(0, 1),
       st.floats(0, 1), st.floats(-1, 1))
def test_inside_the_ranges_a_round_trip_is_within_half_a_step(r, p, v, kp, kd, t):
    x = (p * r.p_max, v * r.v_max, kp * r.kp_max, kd * r.kd_max, t * r.t_max)
    assume(pack_command(r, *x)[:7] != b"\xff" * 7)   # the corner moved off FC-FE, tested below
    got = unpack_command(r, pack_command(r, *x))
    for g, want, half in zip(got, x, steps(r), strict=True):
        assert abs(g - want) <= half * (1 + 1e-9) + 1e-12
    got = unpack_reply(r, pack_reply(r, 3, x[0], x[1], x[4]))
    h = steps(r)
    assert abs(got[0] - x[0]) <= h[0] * (1 + 1e-9) + 1e-12
    assert abs(got[1] - x[1]) <= h[1] * (1 + 1e-9) + 1e-12
    assert abs(got[2] - x[4]) <= h[4] * (1 + 1e-9) + 1e-12


@pytest.mark.parametrize("r", FIRMWARES)
def test_values_beyond_the_ranges_are_clipped_to_the_ends(r):
    got = unpack_command(r, pack_command(r, 3 * r.p_max, -2 * r.v_max, -5.0, 9 * r.kd_max,
                                         -7 * r.t_max))
    assert got == pytest.approx((r.p_max, -r.v_max, 0.0, r.kd_max, -r.t_max), abs=1e-12)
    assert unpack_reply(r, pack_reply(r, 1, -4 * r.p_max, 4 * r.v_max, 0.0))[:2] == (
        pytest.approx(-r.p_max), pytest.approx(r.v_max))
    assert clips(r, 1.01 * r.p_max, 0.0) and clips(r, 0.0, -1.01 * r.v_max)
    assert not clips(r, r.p_max, -r.v_max)


@pytest.mark.parametrize("r", FIRMWARES)
def test_no_command_is_ever_a_special_frame(r):
    top = pack_command(r, r.p_max, r.v_max, r.kp_max, r.kd_max, r.t_max)
    assert top not in SPECIAL_FRAMES
    assert top == bytes.fromhex("FFFFFFFFFFFFFFFB")
    assert unpack_command(r, top)[4] == pytest.approx(r.t_max * (1 - 8 / 4095))


def test_a_non_finite_value_is_refused_not_packed():
    for bad in (math.nan, math.inf):
        with pytest.raises(TeleopError, match="non-finite"):
            pack_command(ORIGINAL, bad, 0.0, 1.0, 0.1, 0.0)


frames = st.lists(st.tuples(st.integers(0, 0x7FF), st.booleans(), st.binary(max_size=8)),
                  max_size=12)


@settings(max_examples=60)
@given(frames)
def test_any_frame_on_the_line_is_a_reply_a_counted_reject_or_not_ours(sent):
    """The host's invariant: whatever arrives, measure() neither raises nor loses a good reply,
    and every frame for the host that is not a good reply is counted corrupt."""
    import uuid

    import can

    from batak.teleop.actuators.cheetah import CheetahBus, CheetahConfig, CheetahMotor

    chan = uuid.uuid4().hex
    cfg = CheetahConfig("virtual", chan, (CheetahMotor(2, 1), CheetahMotor(3, 2)), 0.05)
    with can.Bus(interface="virtual", channel=chan) as host, \
            can.Bus(interface="virtual", channel=chan) as line:
        bus = CheetahBus(cfg, host)
        good = [(0, False, pack_reply(ORIGINAL, k, 1.25 * k, -3.0, 0.5)) for k in (1, 2)]
        for ident, ext, data in [*sent, *good]:
            line.send(can.Message(arbitration_id=ident, data=data, is_extended_id=ext))
        angle, velocity = bus.measure()
        ours = [d for i, e, d in sent if i == 0 and not e]
        bad = [d for d in ours if len(d) != 6 or d[0] not in (1, 2)]
        assert bus.counters.corrupt == len(bad)
        for k in (1, 2):
            assert bus.replies[k - 1] == 1 + sum(len(d) == 6 and d[0] == k for d in ours)
        assert angle == pytest.approx((1.25, 2.5), abs=2e-4)   # the last frames: never lost
        assert velocity == pytest.approx((-3.0, -3.0), abs=0.016)
