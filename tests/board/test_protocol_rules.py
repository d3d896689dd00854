"""PROTOCOL.md's rules that an implementation written from the document alone found
unclear or contradicted (issue 16 part 7), one test each, on the virtual board's core.
The firmware's host unit tests (firmware/test/test_proto.c) check the same rules on
the C state machine: test_heartbeat_before_hello, test_resend_partly_gone_and_bad_counts,
test_board_type_frame_and_mask_bits, test_hits_debounce_and_stuck (stuck at 5 s exactly),
test_watchdog_and_heartbeat (heartbeat time = time sent)."""

from batak.board import messages as m
from batak.board.codec import FrameDecoder, encode
from batak.board.core import RING_SIZE, STUCK_US, BoardCore
from batak.board.framing import frame_bytes
from tests.board.helpers import Bench


def ready(watchdog_ms=0, heartbeat_ms=0) -> Bench:
    b = Bench()
    b.send(m.Hello(1, watchdog_ms, heartbeat_ms), 10)
    return b


def test_unknown_types_and_wrong_lengths_are_dropped_silently_and_counted():
    """Section 1: dropped and counted in rx_errors, no NACK (BAD_LENGTH is never sent)."""
    b = ready()
    unknown = bytes([0x3F, 5, 0])  # a type no version-1 board knows
    too_long = bytes([0x02, 7, 0, 1, 9])  # SET_LEDS with a byte too many
    for body in (unknown, too_long):
        b.core.receive(frame_bytes(body), 20)
    assert b.read() == [] and b.core.rx_errors == 2 and b.core.rx_frames == 1
    assert b.core.leds == 0
    b.core.receive(encode(6, m.SetLeds(1)), 30)  # the next good frame is not disturbed
    assert [f.msg for f in b.read()] == [m.Ack(6)]


def test_a_board_type_sent_to_the_board_is_nacked_counted_as_a_frame_and_feeds_the_watchdog():
    b = ready(watchdog_ms=200)
    before = (b.core.rx_frames, b.core.rx_errors)
    [f] = b.send(m.Heartbeat(1234), 150_000)
    assert f.msg.code == m.NackCode.BAD_TYPE
    assert (b.core.rx_frames, b.core.rx_errors) == (before[0] + 1, before[1])
    assert b.msgs(349_999) == []  # the watchdog runs from that frame, not from HELLO
    assert b.msgs(350_000) == [m.Fault(m.FaultCode.WATCHDOG, m.NO_TARGET, 350_000)]


def test_mask_bits_6_and_7_are_bad_target_and_change_nothing():
    b = ready()
    b.send(m.SetLeds(0b11), 20)
    b.send(m.Arm(0b11), 20)
    for mask in (0x40, 0x80, 0xFF):
        assert b.send(m.SetLeds(mask), 30)[0].msg.code == m.NackCode.BAD_TARGET
        assert b.send(m.Arm(mask), 30)[0].msg.code == m.NackCode.BAD_TARGET
    status = b.core.status(40)
    assert (status.leds, status.armed) == (0b11, 0b11)


def test_resend_sends_each_frame_still_held_then_one_gone_and_a_bad_count_is_bad_arg():
    b = ready()
    sent = [b.send(m.Arm(0), 100 + i)[0] for i in range(RING_SIZE + 6)]  # seqs 2..71
    held = [f for f in sent if f.seq >= sent[-1].seq - RING_SIZE + 1]
    first = held[0].seq - 4  # four frames gone, then four held
    got = b.send(m.Resend(first, 8), 10_000, seq=900)
    assert got[:4] == held[:4]  # byte for byte as before
    assert got[4].msg == m.Nack(900, m.NackCode.GONE) and len(got) == 5
    for count in (0, RING_SIZE + 1):
        assert b.send(m.Resend(held[0].seq, count), 10_001)[0].msg.code == m.NackCode.BAD_ARG


def test_heartbeats_from_boot_at_the_default_period_with_seq_0():
    b = Bench()
    assert b.msgs(99_999) == []
    frames = (b.core.step(200_000), b.read())[1]
    assert [f.msg for f in frames] == [m.Heartbeat(100_000), m.Heartbeat(200_000)]
    assert {f.seq for f in frames} == {0}  # no sequenced frame yet


def test_the_first_sequenced_frame_after_boot_is_seq_1():
    b = Bench(BoardCore(boot_count=4))
    [f] = b.send(m.SetLeds(1), 5)  # refused (not ready), still sequenced
    assert f.seq == 1 and f.msg == m.Nack(1, m.NackCode.NOT_READY)


def test_a_switch_is_stuck_after_exactly_5_s_closed():
    b = ready()
    b.send(m.Arm(0x3F), 20)
    b.core.switch(2, m.Source.PROXIMITY, True, 1000)
    assert b.msgs(1000 + STUCK_US - 1) == [m.Hit(2, 2, 1000)]
    assert b.msgs(1000 + STUCK_US) == [m.Fault(m.FaultCode.STUCK_SWITCH, 2, 1000 + STUCK_US)]


def test_a_heartbeat_carries_the_board_time_it_was_sent():
    """The virtual board sends at the due time itself; a host frame arriving late in the
    period does not move it (the firmware, polling, stamps the time it actually sends)."""
    b = ready(heartbeat_ms=100)
    b.send(m.HostHeartbeat(), 60_000)
    frames = (b.core.step(100_010), b.read())[1]
    assert [f.msg for f in frames] == [m.Heartbeat(100_010)]
    assert FrameDecoder().feed(encode(frames[0].seq, frames[0].msg))[0] == frames[0]
