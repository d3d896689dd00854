"""The board firmware: host unit tests, then the compiled image in simavr over a pty.

Skipped (with the reason) only when avr-gcc or simavr are not installed.
"""

from __future__ import annotations

import subprocess
import time

import pytest

from batak.board import messages as m
from batak.board.codec import FrameDecoder, encode
from batak.board.emulated import (
    CYCLES_PER_US,
    FIRMWARE_DIR,
    EmulatedBoard,
    missing_tools,
)
from batak.board.firmware_bench import firmware_timing_bench

_missing = missing_tools()
pytestmark = [pytest.mark.skipif(
    bool(_missing), reason=f"avr-gcc/simavr not installed (missing: {', '.join(_missing)})"),
    pytest.mark.slow, pytest.mark.xdist_group("firmware")]


class Host:
    """A minimal host over the pty: numbered frames out, decoded frames in."""

    def __init__(self, port: str) -> None:
        import serial

        self.s = serial.Serial(port, 115200, timeout=0.05)
        self.dec = FrameDecoder()
        self.seq = 0
        self.frames: list = []

    def send(self, msg: m.Message) -> int:
        self.seq += 1
        self.s.write(encode(self.seq, msg))
        return self.seq

    def raw(self, data: bytes) -> None:
        self.s.write(data)

    def wait(self, pred, timeout: float = 5.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for i, f in enumerate(self.frames):
                if pred(f):
                    return self.frames.pop(i)
            self.frames.extend(self.dec.feed(self.s.read(4096)))
        raise AssertionError(f"no matching frame; have {self.frames[-5:]}")

    def of(self, cls, timeout: float = 5.0, **fields):
        return self.wait(lambda f: isinstance(f.msg, cls) and all(
            getattr(f.msg, k) == v for k, v in fields.items()), timeout)

    def command(self, msg: m.Message):
        s = self.send(msg)
        return self.wait(lambda f: isinstance(f.msg, (m.Ack, m.Nack)) and f.msg.host_seq == s)

    def hello(self, watchdog_ms: int = 0, heartbeat_ms: int = 100):
        self.send(m.Hello(1, watchdog_ms, heartbeat_ms))
        return self.of(m.HelloReply)

    def close(self) -> None:
        self.s.close()


@pytest.fixture()
def board():
    with EmulatedBoard(free=False) as b:
        yield b


@pytest.fixture()
def host(board):
    h = Host(board.port)
    yield h
    h.close()


def test_host_unit_tests_pass():
    r = subprocess.run(["make", "-C", str(FIRMWARE_DIR), "test"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert " 0 failures" in r.stdout


def test_image_builds_without_warnings():
    r = subprocess.run(["make", "-C", str(FIRMWARE_DIR), "-B", "all"], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    assert "warning" not in (r.stdout + r.stderr).lower()


def test_handshake(host):
    reply = host.hello()
    assert reply.msg.protocol == 1 and reply.msg.n_targets == 6
    assert reply.msg.clock_hz == 1_000_000 and reply.msg.boot_count >= 1
    assert (reply.msg.fw_major, reply.msg.fw_minor) == (1, 0)
    status = (host.send(m.StatusRequest()), host.of(m.Status))[1]
    assert status.msg.pending_target == m.NO_TARGET and status.msg.leds == 0
    assert status.seq == reply.seq + 1


def test_command_before_hello_is_not_ready(host):
    ans = host.command(m.SetLeds(1))
    assert isinstance(ans.msg, m.Nack) and ans.msg.code == m.NackCode.NOT_READY


def test_scheduled_onset_is_stamped_at_the_led_edge(board, host):
    host.hello()
    times, cycles = [], []
    for target in (1, 4):  # one LED on each timer (Timer5, Timer4)
        assert isinstance(host.command(m.ScheduleOnset(target, m.OnsetMode.AFTER_NOW, 30_000)).msg,
                          m.Ack)
        onset = host.of(m.Onset, target=target)
        edge = board.wait_for(lambda: board.led_on_edges(target))[0]  # noqa: B023
        times.append(onset.msg.time_us)
        cycles.append(edge)
    # board time and LED edge cycles advance together, to within a cycle or two
    assert abs((times[1] - times[0]) - (cycles[1] - cycles[0]) / CYCLES_PER_US) < 0.5
    assert board.leds() == 0b10010


def test_hits_at_known_cycles(board, host):
    host.hello()
    assert isinstance(host.command(m.Arm(0x3F)).msg, m.Ack)
    for target, source, src_code, rt_us in ((0, "button", 1, 1234.5), (5, "prox", 2, 20_000.25)):
        board.press(target, source, after_led_cycles=int(rt_us * CYCLES_PER_US))
        board.release(target, source, after_led_cycles=int((rt_us + 5000) * CYCLES_PER_US))
        host.command(m.ScheduleOnset(target, m.OnsetMode.AFTER_NOW, 5000))
        onset = host.of(m.Onset, target=target)
        hit = host.of(m.Hit, target=target)
        assert hit.msg.source == src_code
        led = board.led_on_edges(target)[-1]
        press = board.wait_for(lambda: [e.cycle for e in board.input_edges
                                        if e.target == target and e.value == 1])[-1]  # noqa: B023
        error = (hit.msg.time_us - onset.msg.time_us) - (press - led) / CYCLES_PER_US
        assert abs(error) <= 1.0
    # AFTER_HIT: the next onset is timed from the last hit
    host.command(m.ScheduleOnset(2, m.OnsetMode.AFTER_HIT, 50_000))
    onset = host.of(m.Onset, target=2)
    assert onset.msg.time_us - hit.msg.time_us in range(50_000, 50_002)


def test_disarmed_target_reports_nothing(board, host):
    host.hello()
    host.command(m.Arm(0))
    board.press(3, delay_us=1000)
    board.release(3, delay_us=5000)
    board.wait_for(lambda: len(board.input_edges) >= 2)
    # The board sends a HIT from the main-loop pass after the edge, long before it reads
    # a request that arrives after the edge: a STATUS reply closes the window.
    host.send(m.StatusRequest())
    host.of(m.Status)
    assert not [f for f in host.frames if isinstance(f.msg, m.Hit)]


def test_corrupted_frame_counted_and_resend(host):
    host.hello()
    host.send(m.StatusRequest())
    before = host.of(m.Status).msg.rx_errors
    bad = bytearray(encode(host.seq + 1, m.SetLeds(1)))
    bad[3] ^= 0x01  # a payload bit flips on the line: the CRC fails
    host.raw(bytes(bad))
    host.raw(b"\x07\x01\x02\x00")  # and some noise
    host.send(m.StatusRequest())
    status = host.of(m.Status)
    assert status.msg.rx_errors == before + 2
    assert status.msg.leds == 0  # the corrupted command did nothing
    # drop a frame host-side, then get it back byte for byte
    ack = host.command(m.SetLeds(4))
    host.send(m.Resend(ack.seq, 1))
    again = host.wait(lambda f: f.seq == ack.seq and f.msg.SEQUENCED)
    assert again == ack
    # a seq long gone from the 64-frame ring
    for _ in range(70):
        host.send(m.HostHeartbeat())
        host.command(m.Arm(0))
    s = host.send(m.Resend(ack.seq, 1))
    gone = host.of(m.Nack, host_seq=s)
    assert gone.msg.code == m.NackCode.GONE
    # a resent command (same seq) is answered again, not executed twice
    host.seq += 1
    host.raw(encode(host.seq, m.SetLeds(1)))
    host.raw(encode(host.seq, m.SetLeds(1)))
    a1 = host.of(m.Ack, host_seq=host.seq)
    a2 = host.of(m.Ack, host_seq=host.seq)
    assert a2.seq == a1.seq + 1


def test_watchdog(board, host):
    host.hello(watchdog_ms=200, heartbeat_ms=100)
    host.command(m.SetLeds(0x3F))
    host.command(m.Arm(0x3F))
    assert board.leds() == 0x3F
    fault = host.of(m.Fault, timeout=3.0, code=m.FaultCode.WATCHDOG)
    assert fault.msg.target == m.NO_TARGET
    assert board.leds() == 0  # switched off before the FAULT was queued
    host.send(m.HostHeartbeat())
    host.of(m.Fault, code=m.FaultCode.HOST_RETURNED)
    host.send(m.StatusRequest())
    status = host.of(m.Status)
    assert status.msg.flags & m.StatusFlag.WATCHDOG_TRIPPED and status.msg.armed == 0


def test_reset_increments_boot_counter(board, host):
    first = host.hello().msg.boot_count
    host.frames.clear()  # what came before the reply: HEARTBEATs of seq 0 among them
    board.reset()
    # The new boot's first frame: a HEARTBEAT repeating seq 0 (the old boot's repeat the
    # HELLO_REPLY's); from it on the decoder is past whatever frame the reset cut short.
    host.wait(lambda f: isinstance(f.msg, m.Heartbeat) and f.seq == 0)
    second = host.hello()
    assert second.msg.boot_count == first + 1
    assert second.seq == 1  # the board sequence restarts at boot


@pytest.fixture(scope="module")
def timing():
    """The deterministic 1,000-trial bench on the stepped emulator (same seed, same numbers)."""
    return firmware_timing_bench(1000)


def test_timing_regression_bound_1000_onsets_and_hits(timing):
    """What the firmware achieves today (seed 0: max 0.63 us, p99 0.56 us): onsets exact
    (switched by the compare units on whole-us ticks), hits within rounding, the 0.5 us
    tick and the stamp wait behind another ISR; no LED glitch, no frame lost."""
    assert timing["firmware_rt_error_us_max"] <= 0.875, timing
    assert timing["firmware_rt_error_us_p99"] <= 0.625, timing
    assert timing["firmware_rt_error_us_p50"] <= 0.375, timing
    assert timing["firmware_onset_vs_led_us_max"] <= 0.5, timing
    assert timing["firmware_hit_vs_press_us_max"] <= 0.875, timing
    assert timing["firmware_led_glitches"] == 0 and timing["frames_lost"] == 0, timing


def test_timing_goal_1us_1000_onsets_and_hits(timing):
    """Issue 8's goal: every onset-to-hit time within 1 us of the injected cycles."""
    assert timing["firmware_rt_error_us_max"] <= 1.0, timing


def test_timing_goal_1us_another_seed():
    """The same bound on another random draw of onsets, reaction times and collisions."""
    other = firmware_timing_bench(1000, seed=3)
    assert other["firmware_rt_error_us_max"] <= 1.0, other
    assert other["firmware_led_glitches"] == 0 and other["frames_lost"] == 0, other


def test_hits_within_1us_when_edges_collide():
    """A hit and another input's edge -40..40 cycles apart, on the other input port (the
    pin-change ISRs nest) or the same one (two edges sharing a pin read): every
    onset-to-hit time, the other edge's included, within 1 us of the injected cycles for
    edges on the other port and 1.25 us on the same one."""
    from batak.board.client import BoardClient
    from batak.board.emulated import EmulatedClock, EmulatedPort
    from batak.board.host import Received

    errors = []
    with EmulatedBoard(step=True) as b:
        clock = EmulatedClock(b)
        client = BoardClient(lambda: EmulatedPort(b, clock), clock)
        client.connect()
        client.command(m.Arm(0x3F))

        def collect(cls, k):
            got, end = [], clock.now() + 5.0
            while len(got) < k and clock.now() < end:
                got += [e.msg for e in client.poll(end)
                        if isinstance(e, Received) and isinstance(e.msg, cls)]
            assert len(got) >= k, got
            return got

        for i, d in enumerate(range(-40, 41)):
            t = i % 6
            other = (t + 1 + i // 6 % 5) % 6
            src = ("button", "prox")[i % 2]
            other_src = ("button", "prox")[i // 2 % 2]  # same port or the other one
            n = len(b.led_on_edges(t))
            client.command(m.ScheduleOnset(t, m.OnsetMode.AFTER_NOW, 1000 + 37 * i))
            onset = collect(m.Onset, 1)[0]
            led = b.wait_for(lambda: b.led_on_edges(t)[n:])[0]  # noqa: B023
            at = b.at_cycle + 20_000 + 7 * i
            b.press(t, src, at_cycle=at)
            b.press(other, other_src, at_cycle=at + d)
            b.release(t, src, at_cycle=at + 5000 * CYCLES_PER_US)
            b.release(other, other_src, at_cycle=at + d + 5000 * CYCLES_PER_US + 3 * i)
            hits = {h.target: h.time_us for h in collect(m.Hit, 2)}
            for target, cycle in ((t, at), (other, at + d)):
                errors.append(((hits[target] - onset.time_us) - (cycle - led) / CYCLES_PER_US,
                               d, src, other_src))
            clock.sleep_until(clock.now() + 0.03)
            client.command(m.SetLeds(0))
        client.close()
    # the other port: <= 1 us; the same port (two edges sharing a pin read take the middle
    # of the two stamps): <= 1.25 us, 20 cycles (firmware/README.md)
    worst = [e for e in errors if abs(e[0]) > (1.25 if e[2] == e[3] else 1.0)]
    assert not worst, sorted(worst, key=lambda e: -abs(e[0]))[:5]
