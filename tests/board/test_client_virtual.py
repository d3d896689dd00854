"""The board client against the in-process virtual board, on virtual time."""

import numpy as np
import pytest
import serial

from batak.board import messages as m
from batak.board.client import BoardClient, BoardReset, LinkDown
from batak.board.host import Received
from batak.board.virtual import BoardWorld, LinkModel, VirtualBoard, VirtualPort
from batak.clock import VirtualClock
from batak.errors import BoardNack, BoardTimeout, BoardVersionError

IMPAIRED = LinkModel(latency_s=0.001, jitter_s=0.009, corrupt=0.005, drop=0.005)


def rig(**world):
    clock = VirtualClock()
    board = VirtualBoard(clock, BoardWorld(**world))
    client = BoardClient(lambda: VirtualPort(board, clock), clock)
    client.connect()
    return clock, board, client


def events_until(client, clock, pred, limit_s=5.0):
    seen = []
    deadline = clock.now() + limit_s
    while clock.now() < deadline:
        for ev in client.poll(deadline):
            seen.append(ev)
            if pred(ev):
                return seen
    raise AssertionError(f"condition not met; saw {seen}")


def is_msg(cls):
    return lambda ev: isinstance(ev, Received) and isinstance(ev.msg, cls)


def test_reaction_times_exact_through_an_impaired_link_and_a_wrap():
    clock, board, client = rig(down=IMPAIRED, up=IMPAIRED, seed=5, start_us=2**32 - 20_000_000)
    rng = np.random.default_rng(0)
    truth = {}
    board.tracers.append(lambda msg, t: truth.setdefault(type(msg).__name__, []).append(t))
    board.listeners.append(lambda t, b, leds: leds and board.press(
        (leds & -leds).bit_length() - 1, b + int(rng.integers(150_000, 400_000))))
    client.command(m.Arm(0x3F))
    ours = []
    for k in range(150):
        client.command(m.SetLeds(0))
        client.command(m.ScheduleOnset(k % 6, m.OnsetMode.AFTER_HIT, 500_000 + 3_000 * k))
        seen = events_until(client, clock, is_msg(m.Hit))
        onset = next(e for e in seen if is_msg(m.Onset)(e))
        ours.append(seen[-1].board_us - onset.board_us)
    true_rt = np.array(truth["Hit"]) - np.array(truth["Onset"])
    assert ours == true_rt.tolist()
    hits = np.array(truth["Hit"])
    delays = np.array(truth["Onset"][1:]) - hits[:-1]
    assert delays.tolist() == [500_000 + 3_000 * k for k in range(1, 150)]
    assert (hits[-1] > 2**32) and (hits[0] < 2**32)  # the session crossed the wrap
    assert sum(board.link_stats.values()) > 0 and client.stats.frames_lost == 0


def test_nack_raises_with_its_code():
    _, _, client = rig()
    with pytest.raises(BoardNack) as exc:
        client.command(m.SetProximity(2, 5000))
    assert exc.value.code == m.NackCode.BAD_ARG and "BAD_ARG" in str(exc.value)


def test_old_firmware_is_refused():
    from batak.board.core import Firmware

    clock = VirtualClock()
    board = VirtualBoard(clock, BoardWorld(firmware=Firmware(version=(0, 9, 0))))
    with pytest.raises(BoardVersionError, match="too old"):
        BoardClient(lambda: VirtualPort(board, clock), clock).connect()


def test_watchdog_is_detected_when_the_host_comes_back():
    clock, _, client = rig()
    client.command(m.SetLeds(0b101))
    clock.advance(2.0)  # the host hangs: nothing sent for 2 s (watchdog 1 s)
    seen = events_until(client, clock, lambda e: is_msg(m.Fault)(e) and
                        e.msg.code == m.FaultCode.HOST_RETURNED)
    codes = [e.msg.code for e in seen if is_msg(m.Fault)(e)]
    assert codes == [m.FaultCode.WATCHDOG, m.FaultCode.HOST_RETURNED]
    assert client.status().leds == 0


def test_board_reset_is_detected_and_reported():
    clock, board, client = rig()
    board.reset(clock.now() + 0.05)
    clock.advance(0.1)
    client.connect()
    assert client.proto.resets == 1
    assert any(isinstance(e, BoardReset) and e.boot_count == 2 for e in client.poll(clock.now()))


class Unpluggable:
    """A cable that can be pulled: the port fails while out, and reopens after."""

    def __init__(self, board, clock):
        self.board, self.clock, self.out_until = board, clock, -1.0

    def __call__(self):
        if self.clock.now() < self.out_until:
            raise serial.SerialException("no such device")
        self.board.host_read()  # bytes in flight while unplugged are gone
        port = VirtualPort(self.board, self.clock)
        real_read = port.read

        def read(size=1):
            if self.clock.now() < self.out_until:
                raise serial.SerialException("device disconnected")
            return real_read(size)

        port.read = read
        return port


def test_unplug_and_replug_loses_no_hit():
    clock = VirtualClock()
    board = VirtualBoard(clock, BoardWorld(seed=2))
    cable = Unpluggable(board, clock)
    client = BoardClient(cable, clock)
    client.connect()
    client.command(m.Arm(0x3F))
    t0 = board.board_us(clock.now())
    for i in range(5):  # presses while the cable is out
        board.press(i, t0 + 100_000 + 50_000 * i)
    cable.out_until = clock.now() + 0.6
    seen = events_until(client, clock, lambda e: is_msg(m.Hit)(e) and e.msg.target == 4)
    assert any(isinstance(e, LinkDown) for e in seen)
    assert [e.msg.target for e in seen if is_msg(m.Hit)(e)] == [0, 1, 2, 3, 4]
    assert client.reconnects >= 1 and client.stats.resend_requests >= 1


def test_clock_sync_estimates_drift():
    clock, board, client = rig(drift_ppm=80.0, start_us=123_456_789,
                               down=LinkModel(0.0005, 0.0002), up=LinkModel(0.0005, 0.0002))
    est = client.sync(n=100, spacing_s=0.1)
    assert abs(est.drift_ppm - 80.0) < 5
    assert est.residual_us < 100
    t = clock.now()
    assert abs(est.board_from_host(t) - board.board_us(t)) < 200


def test_clock_sync_under_heavy_loss_keeps_pinging_within_its_budget():
    """At start-up under 30 % loss each way a fixed count of pings brought back about
    half as many pongs (and under 15 % once fewer than 2): now every round trip asked
    for comes back, and a dead link fails within the budget, saying how many did."""
    lossy = LinkModel(latency_s=0.001, jitter_s=0.02, drop=0.3)
    clock, board, client = rig(down=lossy, up=lossy, seed=21)
    est = client.sync(n=10, spacing_s=0.02)
    assert est.n_samples == 10
    assert abs(est.board_from_host(clock.now()) - board.board_us(clock.now())) < 25_000
    board._down.model = LinkModel(drop=1.0)  # the link goes dead: nothing comes back
    start = clock.now()
    with pytest.raises(BoardTimeout, match="0 of 10 pongs came back within 2 s"):
        client.sync(n=10, spacing_s=0.02, budget_s=2.0)
    assert 2.0 <= clock.now() - start < 2.5
