"""End to end through a real pty to the virtual board in its own process.

The host side is exactly what a session uses with hardware: pyserial on a device
path, the board client, wall time. Ground truth comes from the board process.
"""

import subprocess
import sys

import pytest

from batak.board import messages as m
from batak.board.client import BoardClient, BoardReset
from batak.board.host import Received
from batak.clock import WallClock
from tests.board.virtual_process import VirtualBoardProcess


@pytest.fixture
def jittery_board():
    vb = VirtualBoardProcess("--latency-ms", "1", "--jitter-ms", "9", "--corrupt", "0.005",
                             "--drop", "0.005", "--seed", "11",
                             "--start-us", str(2**32 - 3_000_000))
    yield vb
    vb.close()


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
    vb = jittery_board
    clock = WallClock()
    with BoardClient.for_url(vb.path, clock) as client:
        assert client.hello.n_targets == 6
        client.command(m.Arm(0x3F))
        vb.say("reflex 237000")
        vb.expect("ok")
        for k in range(12):
            target = k % 6
            client.command(m.SetLeds(0))
            client.command(m.ScheduleOnset(target, m.OnsetMode.AFTER_NOW, 500_000 + 40_000 * k))
            onset = wait_for(client, clock, is_msg(m.Onset))
            hit = wait_for(client, clock, is_msg(m.Hit))
            _, name, true_onset = vb.expect("onset")
            _, hname, _, true_hit = vb.expect("hit")
            assert (name, hname) == (m.TARGETS[target],) * 2
            assert hit.board_us - onset.board_us == int(true_hit) - int(true_onset) == 237_000
        assert client.hello.time_us > 2**32 - 3_000_000  # started just before the wrap...
        assert hit.board_us > 2**32  # ...and the session crossed it
        assert client.stats.frames_lost == 0


def test_reset_and_watchdog_are_reported_through_a_pty():
    vb = VirtualBoardProcess()
    try:
        clock = WallClock()
        client = BoardClient.for_url(vb.path, clock, watchdog_ms=200)
        client.connect()
        client.command(m.SetLeds(0b1))
        clock.sleep_until(clock.now() + 0.5)  # the host goes silent past the watchdog
        fault = wait_for(client, clock, lambda e: is_msg(m.Fault)(e) and
                         e.msg.code == m.FaultCode.HOST_RETURNED)
        assert fault.msg.target == m.NO_TARGET
        assert client.status().flags & m.StatusFlag.WATCHDOG_TRIPPED
        vb.say("reset")
        vb.expect("reset")
        client.connect()
        assert client.proto.resets == 1
        assert any(isinstance(e, BoardReset) for e in client.poll(clock.now()))
        client.close()
    finally:
        vb.close()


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
