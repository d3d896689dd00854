"""The host protocol: unwrapping, in-order delivery across gaps, duplicates, losses."""

from hypothesis import given
from hypothesis import strategies as st

from batak.board import messages as m
from batak.board.codec import FrameDecoder, encode
from batak.board.host import FramesLost, HostProtocol, Received, ResetSeen, Unwrapper


def connected(seq=10) -> HostProtocol:
    p = HostProtocol()
    p.send(m.Hello(), 0.0)
    got, _ = p.receive(encode(seq, m.HelloReply(1, 1, 0, 0, 1, 6, 10**6, 1, 1000)), 0.0)
    assert isinstance(got[0].msg, m.HelloReply)
    return p


@given(st.integers(0, 2**40), st.lists(st.integers(-(2**24), 2**31 - 1), max_size=50))
def test_unwrap_follows_any_walk(start, steps):
    """Forward by anything under half the wrap; back (resent frames) by up to 16 s."""
    u = Unwrapper()
    t = start
    assert u(t & 0xFFFFFFFF) == t & 0xFFFFFFFF
    base = t - (t & 0xFFFFFFFF)
    for d in steps:
        t = max(t + d, base)
        assert u(t & 0xFFFFFFFF) == t - base


def test_reaction_time_spanning_the_wrap():
    p = connected()
    got, _ = p.receive(encode(11, m.Onset(1, 2**32 - 100_000)), 0.1)
    got2, _ = p.receive(encode(12, m.Hit(1, 1, 150_000)), 0.2)
    assert got2[0].board_us - got[0].board_us == 250_000


def test_gap_is_asked_for_and_delivery_waits_in_order():
    p = connected()
    got, reply = p.receive(encode(12, m.Hit(2, 1, 5000)), 0.1)
    assert got == []
    [req] = FrameDecoder().feed(reply)
    assert req.msg == m.Resend(11, 1)
    got, _ = p.receive(encode(11, m.Onset(2, 4000)), 0.12)
    assert [r.msg for r in got] == [m.Onset(2, 4000), m.Hit(2, 1, 5000)]
    got, _ = p.receive(encode(11, m.Onset(2, 4000)), 0.13)
    assert got == [] and p.stats.duplicates == 1


def test_heartbeat_reveals_a_lost_last_frame():
    p = connected()
    _, reply = p.receive(encode(11, m.Heartbeat(9000)), 0.1)
    assert FrameDecoder().feed(reply)[0].msg == m.Resend(11, 1)
    assert p.poll(0.12) == b""  # already asked, not yet timed out
    assert FrameDecoder().feed(p.poll(0.2))[0].msg == m.Resend(11, 1)


def test_gone_frames_are_reported_lost_and_delivery_goes_on():
    p = connected()
    p.receive(encode(13, m.Hit(0, 1, 7000)), 0.1)
    resend_seq = p._seq
    got, _ = p.receive(encode(14, m.Nack(resend_seq, m.NackCode.GONE)), 0.2)
    assert got[0] == FramesLost(11, 2)
    assert [r.msg for r in got[1:] if isinstance(r, Received)] == [
        m.Hit(0, 1, 7000), m.Nack(resend_seq, m.NackCode.GONE)]
    assert p.stats.frames_lost == 2


def test_command_resend_until_acked():
    p = connected()
    wire = p.send(m.SetLeds(1), 1.0)
    assert p.poll(1.01) == b""
    assert p.poll(1.06) == wire  # same bytes, same seq
    p.receive(encode(11, m.Ack(FrameDecoder().feed(wire)[0].seq)), 1.07)
    assert not p.command_pending and p.stats.command_retries == 1


def test_reset_is_detected_from_the_boot_count():
    p = connected()
    p.send(m.Hello(), 5.0)
    got, _ = p.receive(encode(1, m.HelloReply(1, 1, 0, 0, 1, 6, 10**6, 2, 50)), 5.0)
    assert p.resets == 1 and got[0] == ResetSeen("boot_count")
    # the new boot's times go on from where the old ones were (1000 us at host 0 s)
    assert got[1].board_us == 1000 + 5_000_000 and p.unwrap.offset == 5_001_000 - 50


def test_reset_is_detected_from_an_unasked_hello_reply():
    p = connected()
    got, _ = p.receive(encode(1, m.HelloReply(1, 1, 0, 0, 1, 6, 10**6, 2, 50)), 1.0)
    assert got[0] == ResetSeen("boot_count") and p.resets == 1


def test_reset_is_detected_from_not_ready_and_the_command_is_dropped():
    """The rebooted board NACKs the command with its new seq 1: once a 'duplicate'
    (an old seq) that the host dropped until it gave up; now a reset."""
    p = connected(seq=153)
    wire = p.send(m.Arm(0x3F), 1.0)
    host_seq = FrameDecoder().feed(wire)[0].seq
    got, _ = p.receive(encode(1, m.Nack(host_seq, m.NackCode.NOT_READY)), 1.01)
    assert got == [ResetSeen("not_ready")] and p.resets == 1
    assert not p.command_pending and p.poll(5.0) == b""  # not resent to a board not greeted
    got, _ = p.receive(encode(2, m.Hit(0, 1, 7000)), 1.02)
    assert got == []  # nothing counts until the next handshake


def test_reset_is_detected_from_a_heartbeat_whose_seq_went_back():
    p = connected(seq=30)
    assert p.receive(encode(30, m.Heartbeat(2000)), 0.1)[0][0].board_us == 2000
    got, _ = p.receive(encode(0, m.Heartbeat(100_000)), 0.2)
    assert got == [ResetSeen("sequence")]


def test_a_frame_older_than_the_ring_is_a_reset_a_resent_one_is_not():
    p = connected(seq=200)
    p.receive(encode(201, m.Hit(0, 1, 2000)), 0.1)
    assert p.receive(encode(201, m.Hit(0, 1, 2000)), 0.2)[0] == []  # a duplicate
    assert p.stats.duplicates == 1
    assert p.receive(encode(3, m.Hit(1, 1, 5000)), 0.3)[0] == [ResetSeen("sequence")]


def test_settings_follow_the_acks_and_a_watchdog_trip():
    p = connected()
    for k, cmd in enumerate((m.SetProximity(2, 40), m.Arm(0x3F), m.SetLeds(4),
                             m.SetProximity(2, 60), m.SetLeds(1))):
        wire = p.send(cmd, 1.0)
        if k < 4:  # the last one is never acknowledged
            p.receive(encode(11 + k, m.Ack(FrameDecoder().feed(wire)[0].seq)), 1.0)
    assert p.settings.commands() == [m.SetProximity(2, 60), m.Arm(0x3F), m.SetLeds(4)]
    p.receive(encode(15, m.Fault(m.FaultCode.WATCHDOG, m.NO_TARGET, 9000)), 2.0)
    assert p.settings.commands() == [m.SetProximity(2, 60), m.Arm(0), m.SetLeds(0)]
