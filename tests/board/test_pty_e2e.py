"""End to end through a real pty, against both boards: the virtual board in its own
process and the C firmware emulated in simavr (``tests/board/boards.py``).

The host side is exactly what a session uses with hardware: pyserial on a device
path, the board client, wall time. Ground truth comes from the board process (the
virtual board's own log; the emulator's exact LED and switch edge cycles). Link faults
(jitter, corruption, drops, a start before the 32-bit wrap) are injected into the
virtual board only; the firmware variant is skipped only without avr-gcc/simavr.
"""

import subprocess
import sys

import pytest

from batak.board import messages as m
from batak.board.client import BoardClient, BoardReset
from batak.board.host import Received
from batak.clock import WallClock
from tests.board.boards import BOARDS, open_board
from tests.board.virtual_process import VirtualBoardProcess

WRAP_START_US = 2**32 - 3_000_000
pytestmark = pytest.mark.xdist_group("firmware")  # it builds into firmware/build/ too


@pytest.fixture(params=BOARDS)
def jittery_board(request):
    """A board on a bad link (the virtual one) or a clean emulated UART (the firmware)."""
    b = open_board(request.param, "--latency-ms", "1", "--jitter-ms", "9", "--corrupt", "0.005",
                   "--drop", "0.005", "--seed", "11", "--start-us", str(WRAP_START_US))
    yield b
    b.close()


@pytest.fixture(params=BOARDS)
def board(request):
    b = open_board(request.param)
    yield b
    b.close()


def wait_for(client, clock, pred, limit_s=5.0):
    deadline = clock.now() + limit_s
    while clock.now() < deadline:
        for ev in client.poll(deadline):
            if pred(ev):
                return ev
    raise AssertionError("event did not arrive")


def is_msg(cls):
    return lambda ev: isinstance(ev, Received) and isinstance(ev.msg, cls)


def test_reaction_times_equal_ground_truth_through_a_pty(jittery_board):
    """Exactly for the virtual board; within the firmware's 1 us stamp resolution."""
    b = jittery_board
    clock = WallClock()
    with BoardClient.for_url(b.path, clock) as client:
        assert client.hello.n_targets == 6
        client.command(m.Arm(0x3F))
        b.react(237_000)
        for k in range(12):
            target = k % 6
            client.command(m.SetLeds(0))
            client.command(m.ScheduleOnset(target, m.OnsetMode.AFTER_NOW, 500_000 + 40_000 * k))
            onset = wait_for(client, clock, is_msg(m.Onset))
            hit = wait_for(client, clock, is_msg(m.Hit))
            name, true_onset = b.next_onset()
            hname, true_hit = b.next_hit()
            assert (name, hname) == (m.TARGETS[target],) * 2
            true_rt = true_hit - true_onset  # simavr applies a press a few cycles late
            assert abs(true_rt - 237_000) <= b.rt_tolerance_us / 2
            assert abs((hit.board_us - onset.board_us) - true_rt) <= b.rt_tolerance_us
        if b.faults:
            assert client.hello.time_us > WRAP_START_US  # started just before the wrap...
            assert hit.board_us > 2**32  # ...and the session crossed it
        assert client.stats.frames_lost == 0


def test_reset_and_watchdog_are_reported_through_a_pty(board):
    b = board
    clock = WallClock()
    client = BoardClient.for_url(b.path, clock, watchdog_ms=200)
    client.connect()
    client.command(m.SetLeds(0b1))
    clock.sleep_until(clock.now() + 0.5)  # the host goes silent past the watchdog
    fault = wait_for(client, clock, lambda e: is_msg(m.Fault)(e) and
                     e.msg.code == m.FaultCode.HOST_RETURNED)
    assert fault.msg.target == m.NO_TARGET
    assert client.status().flags & m.StatusFlag.WATCHDOG_TRIPPED
    b.reset()
    client.connect()
    assert client.proto.resets == 1
    assert any(isinstance(e, BoardReset) for e in client.poll(clock.now()))
    client.close()


def test_board_check_against_the_virtual_board():
    vb = VirtualBoardProcess("--jitter-ms", "2")
    try:
        out = subprocess.run([sys.executable, "-m", "batak", "board", "check", "--port", vb.path,
                              "--pings", "30", "--sync-s", "0.5", "--json"],
                             capture_output=True, text=True, timeout=60, check=False)
        assert out.returncode == 0, out.stderr
        import json

        report = json.loads(out.stdout)
        assert report["light_test_ok"] and report["firmware"] == "1.0.0"
        assert 0 < report["rtt_us_min"] <= report["rtt_us_median"] <= report["rtt_us_p99"]
    finally:
        vb.close()


def test_board_check_on_a_missing_port_is_one_clear_line():
    out = subprocess.run([sys.executable, "-m", "batak", "board", "check", "--port",
                          "/dev/does-not-exist"], capture_output=True, text=True, timeout=30,
                         check=False)
    assert out.returncode == 3
    assert out.stderr.strip().count("\n") == 0
    assert "cannot open board port '/dev/does-not-exist'" in out.stderr
