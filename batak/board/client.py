"""The board client: ``HostProtocol`` over a pyserial port, on an injected clock.

A thin adapter: it moves bytes between the port and the pure protocol, waits for
answers, keeps the board's watchdog fed, and turns serial exceptions into
``BoardError``s. An unplugged cable is survived by reopening the port and shaking
hands again; frames the board sent meanwhile are recovered from its ring buffer.
A board that rebooted (however the protocol noticed it) is greeted again and given
back its LEDs, arming and proximity distances; the command it lost is sent again,
except an onset, whose time base went with the reboot. ``BoardReset`` says so.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import serial

from batak.board import messages as m
from batak.board.host import COMMAND_TIMEOUT_S, FramesLost, HostProtocol, Received, ResetSeen
from batak.board.timesync import SyncEstimate, SyncSample, estimate
from batak.clock import Clock, WallClock
from batak.errors import BoardError, BoardNotFound, BoardTimeout, BoardVersionError

MIN_FIRMWARE = (1, 0, 0)
SYNC_BUDGET_S = 5.0
"""How much longer than its pings' spacing a clock sync may keep pinging for lost ones."""
READ_SLICE_S = 0.25
"""Longest blocking read; shorter when a resend or a heartbeat falls due sooner."""


RECOVER_TRIES = 5
"""Handshakes tried after a reset before the client gives up (each with its own retries)."""


@dataclass(frozen=True, slots=True)
class BoardReset:
    """The board rebooted; its clock restarted (times go on from ``offset_us`` on the
    session's axis) and its state was restored. ``detected_by``: see ``ResetSeen``."""

    boot_count: int
    detected_by: str = "boot_count"
    offset_us: int = 0


@dataclass(frozen=True, slots=True)
class LinkDown:
    """The port failed; the client is reconnecting."""

    reason: str


Event = Received | FramesLost | BoardReset | LinkDown


def open_port(url: str, baudrate: int = 115200) -> serial.SerialBase:
    """Open a device path or a pyserial URL (``loop://``, ``socket://``...)."""
    try:
        return serial.serial_for_url(url, baudrate=baudrate, timeout=0, write_timeout=1.0)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise BoardNotFound(f"cannot open board port {url!r}: {exc}") from exc


class BoardClient:
    """Talks to one board. ``opener()`` returns an open port (called again to reconnect)."""

    def __init__(self, opener: Callable[[], object], clock: Clock | None = None,
                 watchdog_ms: int = 1000, heartbeat_ms: int = 100,
                 reconnect_s: float = 5.0) -> None:
        self._opener = opener
        self.clock = clock or WallClock()
        self.watchdog_ms = watchdog_ms
        self.heartbeat_ms = heartbeat_ms
        self.reconnect_s = reconnect_s
        self.proto = HostProtocol()
        self.port = None
        self._events: deque[Event] = deque()
        self._last_sent = float("-inf")
        self.reconnects = 0
        self.sync_samples: list[SyncSample] = []
        self._pong: m.Pong | None = None
        self._ping_token = 0
        self._ping_sent = 0.0
        self.recoveries = 0  # handshakes after a reset
        self._reset_seen: str | None = None  # a reset noticed, not yet recovered from
        self._greeting = False  # inside connect's own handshake

    @classmethod
    def for_url(cls, url: str, clock: Clock | None = None, **kw) -> BoardClient:
        return cls(lambda: open_port(url), clock, **kw)

    # ----------------------------------------------------------- connection
    @property
    def hello(self) -> m.HelloReply | None:
        return self.proto.hello

    @property
    def stats(self):
        return self.proto.stats

    def connect(self) -> m.HelloReply:
        """Open the port and shake hands; checks protocol and firmware versions."""
        if self.port is None:
            self._open()
        self._greeting = True
        try:
            hello = self._ask(m.Hello(m.PROTOCOL_VERSION, self.watchdog_ms, self.heartbeat_ms))
        finally:
            self._greeting = False
        assert isinstance(hello, m.HelloReply)
        if hello.protocol != m.PROTOCOL_VERSION:
            raise BoardVersionError(
                f"board speaks protocol {hello.protocol}, this batak speaks {m.PROTOCOL_VERSION}")
        fw = (hello.fw_major, hello.fw_minor, hello.fw_patch)
        if fw < MIN_FIRMWARE:
            raise BoardVersionError(
                f"board firmware {'.'.join(map(str, fw))} is too old: batak needs "
                f">= {'.'.join(map(str, MIN_FIRMWARE))}")
        if self._reset_seen is not None:
            how, self._reset_seen = self._reset_seen, None
            self._restore()
            self._events.append(BoardReset(hello.boot_count, how, self.proto.unwrap.offset))
        return hello

    def _recover(self) -> None:
        """Greet a board that rebooted and give it back its state (``connect`` restores)."""
        last: Exception | None = None
        for _ in range(RECOVER_TRIES):
            self.recoveries += 1
            try:
                self.connect()
                return
            except BoardTimeout as exc:  # it rebooted again, or is still booting
                last = exc
        raise BoardTimeout(f"board reset and did not come back after {RECOVER_TRIES} "
                           f"handshakes: {last}")

    def _restore(self) -> None:
        for cmd in self.proto.settings.commands():
            self.command(cmd)

    def _open(self) -> None:
        try:
            self.port = self._opener()
        except (serial.SerialException, OSError) as exc:
            raise BoardNotFound(f"cannot open the board port: {exc}") from exc

    def close(self) -> None:
        if self.port is not None:
            try:
                self.port.close()
            except (serial.SerialException, OSError):
                pass
            self.port = None

    def _reconnect(self, reason: str) -> None:
        self.close()
        self._events.append(LinkDown(reason))
        deadline = self.clock.now() + self.reconnect_s
        last: Exception | None = None
        while self.clock.now() < deadline:
            try:
                self._open()
                self.reconnects += 1
                self.connect()
                return
            except BoardError as exc:
                last = exc
                self.close()
                self.clock.sleep_until(self.clock.now() + 0.2)
        raise BoardError(f"board link lost ({reason}) and not back within "
                         f"{self.reconnect_s:g} s: {last}")

    # ------------------------------------------------------------------ I/O
    def _write(self, data: bytes) -> None:
        if not data:
            return
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as exc:
            self._reconnect(f"write failed: {exc}")
            return
        self._last_sent = self.clock.now()

    def _pump(self, timeout: float) -> bool:
        """Read for up to ``timeout`` seconds (returns early when bytes arrive); True when
        a board reset was seen (and, unless saying HELLO, recovered from)."""
        now = self.clock.now()
        due = [now + timeout, now + READ_SLICE_S]
        if self.watchdog_ms:
            due.append(self._last_sent + self.watchdog_ms / 3000)
        resend = self.proto.next_deadline()
        if resend is not None:
            due.append(resend)
        try:
            self.port.timeout = max(0.0, min(due) - now)
            data = self.port.read(max(1, self.port.in_waiting))  # blocks for the first byte only
            if data and self.port.in_waiting:
                data += self.port.read(self.port.in_waiting)
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            self._reconnect(f"read failed: {exc}")
            return False
        now = self.clock.now()
        reset = False
        if data:
            got, reply = self.proto.receive(data, now)
            for ev in got:
                if isinstance(ev, ResetSeen):
                    self._reset_seen = self._reset_seen or ev.how
                    reset = True
                elif isinstance(ev, Received) and isinstance(ev.msg, m.Pong):
                    if ev.msg.token != self._ping_token or self._pong is not None:
                        continue  # late: the answer to a ping given up on
                    self._pong = ev.msg
                    self.sync_samples.append(SyncSample(self._ping_sent, now, ev.board_us))
                elif isinstance(ev, Received) and isinstance(ev.msg, m.Heartbeat):
                    continue
                else:
                    self._events.append(ev)
            self._write(reply)
        if reset and not self._greeting:
            self._recover()
            return True
        self._write(self.proto.poll(now))
        if self.watchdog_ms and now >= self._last_sent + self.watchdog_ms / 3000:
            self._write(self.proto.send(m.HostHeartbeat(), now))
        return reset

    def _answer(self, msg: m.Message) -> m.Message | None:
        return self.proto.command_answer() if isinstance(msg, m.COMMANDS) \
            else self.proto.query_answer()

    def _ask(self, msg: m.Message) -> m.Message | None:
        """Send and wait for the answer. Across a board reset the question is asked again
        once the board is restored; an onset is not (``None``): its time base is gone."""
        while True:
            recoveries = self.recoveries
            self._write(self.proto.send(msg, self.clock.now()))
            while True:
                ans = self._answer(msg)
                if ans is not None:
                    return ans
                reset = self._pump(COMMAND_TIMEOUT_S)
                if self.recoveries != recoveries or (reset and self._answer(msg) is None):
                    break  # restored (or, saying HELLO, the board rebooted meanwhile)
            if isinstance(msg, m.ScheduleOnset):
                return None

    # ------------------------------------------------------------------ API
    def command(self, msg: m.Message) -> None:
        """Send one command and wait for its ACK; ``BoardNack`` if it is refused."""
        ans = self._ask(msg)
        if ans is not None:
            self.proto.check_command(ans)

    def status(self) -> m.Status:
        ans = self._ask(m.StatusRequest())
        assert isinstance(ans, m.Status)
        return ans

    def poll(self, until: float) -> list[Event]:
        """Events delivered by host time ``until``; returns as soon as there are some."""
        while not self._events:
            now = self.clock.now()
            if now >= until:
                break
            self._pump(until - now)
        out = list(self._events)
        self._events.clear()
        return out

    def ping(self, timeout: float = 0.5) -> SyncSample | None:
        """One time-sync round trip; ``None`` if the pong was lost."""
        self._pong = None
        n = len(self.sync_samples)
        self._ping_sent = self.clock.now()
        self._ping_token = (self._ping_token + 1) & 0xFFFFFFFF
        self._write(self.proto.send(m.Ping(self._ping_token), self._ping_sent))
        deadline = self._ping_sent + timeout
        while self._pong is None and self.clock.now() < deadline:
            self._pump(deadline - self.clock.now())
        return self.sync_samples[-1] if len(self.sync_samples) > n else None

    def sync(self, n: int = 20, spacing_s: float = 0.01, budget_s: float | None = None,
             ping_timeout_s: float = 0.25) -> SyncEstimate:
        """Fit board time against host time from ``n`` round trips: pings go on (a lost
        one is pinged again) until ``n`` pongs are back or ``budget_s`` (by default
        SYNC_BUDGET_S more than the n pings' spacing) has passed; fewer than 2 by then
        is a ``BoardTimeout``. A fixed count of pings failed at start-up under heavy loss
        (1 start in 21 at 15 % loss each way)."""
        if budget_s is None:
            budget_s = SYNC_BUDGET_S + n * spacing_s
        start = len(self.sync_samples)
        deadline = self.clock.now() + budget_s
        while len(self.sync_samples) - start < n and self.clock.now() < deadline:
            self.ping(min(ping_timeout_s, max(0.0, deadline - self.clock.now())))
            self.clock.sleep_until(min(self.clock.now() + spacing_s, deadline))
        got = self.sync_samples[start:]
        if len(got) < 2:
            raise BoardTimeout(f"clock sync failed: {len(got)} of {n} pongs came back "
                               f"within {budget_s:g} s")
        return estimate(got)

    def __enter__(self) -> BoardClient:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
