"""The board's protocol logic (the firmware model), stepped message by message."""

from batak.board import messages as m
from batak.board.core import DEBOUNCE_US, RING_SIZE, STUCK_US, BoardCore, Firmware
from tests.board.helpers import Bench

ALL = 0x3F


def ready(watchdog_ms=0, heartbeat_ms=0) -> Bench:
    b = Bench(BoardCore(Firmware(board_id=7), boot_count=3))
    [f] = b.send(m.Hello(1, watchdog_ms, heartbeat_ms), 10)
    assert f.msg == m.HelloReply(1, 1, 0, 0, 7, 6, 1_000_000, 3, 10)
    return b


def test_commands_before_hello_are_refused():
    b = Bench()
    [f] = b.send(m.SetLeds(1), 5)
    assert f.msg == m.Nack(1, m.NackCode.NOT_READY)
    assert b.core.leds == 0


def test_command_acked_and_resent_command_not_executed_twice():
    b = ready()
    [f] = b.send(m.ScheduleOnset(1, m.OnsetMode.AFTER_NOW, 1000), 100, seq=50)
    assert f.msg == m.Ack(50)
    [again] = b.send(m.ScheduleOnset(1, m.OnsetMode.AFTER_NOW, 5000), 600, seq=50)
    assert again.msg == m.Ack(50) and again.seq > f.seq
    assert b.core.pending == (1, 1100)  # the resend did not reschedule


def test_bad_arguments_are_nacked():
    b = ready()
    assert b.send(m.SetLeds(0x40), 1)[0].msg.code == m.NackCode.BAD_TARGET
    assert b.send(m.ScheduleOnset(6, 0, 0), 2)[0].msg.code == m.NackCode.BAD_TARGET
    assert b.send(m.ScheduleOnset(1, 9, 0), 3)[0].msg.code == m.NackCode.BAD_ARG
    assert b.send(m.SetProximity(1, 0), 4)[0].msg.code == m.NackCode.BAD_ARG
    assert b.send(m.Ack(1), 5)[0].msg.code == m.NackCode.BAD_TYPE


def test_onset_after_hit_is_timed_by_the_board():
    b = ready()
    b.send(m.Arm(ALL), 100)
    b.core.switch(1, m.Source.BUTTON, True, 2_000)
    assert b.msgs() == [m.Hit(1, m.Source.BUTTON, 2_000)]
    b.send(m.ScheduleOnset(4, m.OnsetMode.AFTER_HIT, 750_000), 3_000)
    assert b.msgs(751_999) == []
    assert b.msgs(900_000) == [m.Onset(4, 752_000)]  # stamped when due, not when stepped
    assert b.core.leds == 1 << 4


def test_onset_at_board_time_across_the_wrap():
    b = ready()
    near = 2**32 - 1000
    b.send(m.ScheduleOnset(2, m.OnsetMode.AT, (near + 3000) & 0xFFFFFFFF), near)
    assert b.msgs(near + 5000) == [m.Onset(2, (near + 3000) & 0xFFFFFFFF)]


def test_disarmed_targets_report_nothing_and_debounce_holds():
    b = ready()
    b.send(m.Arm(0b10), 0)
    b.core.switch(0, m.Source.BUTTON, True, 1000)
    b.core.switch(1, m.Source.PROXIMITY, True, 1500)
    b.core.switch(1, m.Source.BUTTON, True, 1600)  # same hit: the other switch
    b.core.switch(1, m.Source.PROXIMITY, False, 1700)
    b.core.switch(1, m.Source.BUTTON, False, 1800)
    b.core.switch(1, m.Source.BUTTON, True, 1800 + DEBOUNCE_US - 1)  # bounce: ignored
    b.core.switch(1, m.Source.BUTTON, False, 1800 + DEBOUNCE_US)
    t = 1800 + 3 * DEBOUNCE_US
    b.core.switch(1, m.Source.BUTTON, True, t)
    assert b.msgs() == [m.Hit(1, m.Source.PROXIMITY, 1500), m.Hit(1, m.Source.BUTTON, t)]


def test_stuck_switch_fault_and_release():
    b = ready()
    b.send(m.Arm(ALL), 0)
    b.core.switch(3, m.Source.BUTTON, True, 100)
    assert b.msgs(100 + STUCK_US) == [
        m.Hit(3, 1, 100), m.Fault(m.FaultCode.STUCK_SWITCH, 3, 100 + STUCK_US)]
    assert b.core.status(STUCK_US + 200).stuck == 1 << 3
    b.core.switch(3, m.Source.BUTTON, False, STUCK_US + 500)
    assert b.msgs() == [m.Fault(m.FaultCode.SWITCH_RELEASED, 3, STUCK_US + 500)]


def test_watchdog_trips_then_host_returns():
    b = ready(watchdog_ms=100)
    b.send(m.Arm(ALL), 0)
    b.send(m.SetLeds(0b11), 0)
    b.send(m.ScheduleOnset(1, m.OnsetMode.AFTER_NOW, 500_000), 0)
    assert b.msgs(99_999) == []
    assert b.msgs(150_000) == [m.Fault(m.FaultCode.WATCHDOG, m.NO_TARGET, 100_000)]
    assert b.core.leds == 0 and b.core.pending is None
    assert not any(t.armed for t in b.core.targets)
    got = [f.msg for f in b.send(m.StatusRequest(), 200_000)]
    assert got[0] == m.Fault(m.FaultCode.HOST_RETURNED, m.NO_TARGET, 200_000)
    assert got[1].flags & m.StatusFlag.WATCHDOG_TRIPPED


def test_heartbeats_repeat_the_last_seq():
    b = ready(heartbeat_ms=100)
    b.core.step(250_010)
    frames = b.read()
    assert [f.msg for f in frames] == [m.Heartbeat(100_010), m.Heartbeat(200_010)]
    assert {f.seq for f in frames} == {b.core._seq}


def test_resend_from_the_ring_and_gone_beyond_it():
    b = ready()
    b.send(m.Arm(ALL), 0)
    first = None
    for i in range(RING_SIZE + 10):
        b.core.switch(i % 6, 1, True, 1000 * i + 100)
        b.core.switch(i % 6, 1, False, 1000 * i + 200)
        b.core.step(1000 * i + 100_000)
    frames = b.read()
    first, last = frames[0], frames[-1]
    got = b.send(m.Resend(last.seq - 2, 3), 10**7)
    assert got == frames[-3:]
    [nack] = b.send(m.Resend(first.seq, 3), 10**7)
    assert nack.msg.code == m.NackCode.GONE
