"""The board's protocol logic as a pure state machine: the firmware's model.

``BoardCore`` takes host bytes, switch edges and the board time (integer
microseconds) and produces wire bytes. It does no I/O and reads no clock; the
virtual board drives it from an injected clock, and the C firmware implements the
same logic (PROTOCOL.md is the contract both follow).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

from batak.board import messages as m
from batak.board.codec import FrameDecoder, encode

RING_SIZE = 64
DEBOUNCE_US = 20_000
STUCK_US = 5_000_000
BOOT_HEARTBEAT_US = 1000 * m.Hello().heartbeat_ms
"""Heartbeat period from boot until a HELLO sets another (PROTOCOL.md section 4): HELLO's
own default, so the two cannot differ (firmware: DEFAULT_HEARTBEAT_MS)."""
U32 = 0xFFFFFFFF


@dataclass(frozen=True, slots=True)
class Firmware:
    """What a board says about itself in HELLO_REPLY."""

    board_id: int = 0x0000_0B47
    version: tuple[int, int, int] = (1, 0, 0)
    n_targets: int = m.N_TARGETS


@dataclass(slots=True)
class _Target:
    closed: dict[int, int] = field(default_factory=dict)  # source -> closed since (us)
    armed: bool = False
    in_hit: bool = False  # a hit was reported and the switches have not yet reopened
    open_since: int = 0
    stuck: bool = False
    proximity_mm: int = 50


class BoardCore:
    """The protocol state of one board; times are board microseconds (unbounded ints)."""

    def __init__(self, firmware: Firmware = Firmware(), boot_count: int = 1,
                 boot_us: int = 0) -> None:
        self.firmware = firmware
        self.boot_count = boot_count
        self._decoder = FrameDecoder()
        self._out = bytearray()
        self._ring: OrderedDict[int, bytes] = OrderedDict()
        self._seq = 0  # seq of the last sequenced frame sent
        self.ring_wrapped = False
        self.targets = [_Target() for _ in range(firmware.n_targets)]
        self.leds = 0
        self.pending: tuple[int, int] | None = None  # (target, board time)
        self.last_hit_us = 0
        self.ready = False
        self.watchdog_us = 0
        self.heartbeat_us = BOOT_HEARTBEAT_US
        self.last_host_us = 0
        self.next_heartbeat_us = boot_us + BOOT_HEARTBEAT_US
        self.watchdog_tripped = False  # since the last HELLO
        self._awaiting_host = False  # tripped and no host frame since
        self.last_cmd: tuple[int, m.Message] | None = None  # (seq, answer) of last command
        self.rx_frames = 0
        self.trace: Callable[[m.Message, int], None] | None = None
        """Called with each event sent and its full board time (virtual ground truth)."""

    # ------------------------------------------------------------------ output
    def outgoing(self) -> bytes:
        """Bytes queued for the wire since the last call."""
        out, self._out = bytes(self._out), bytearray()
        return out

    def _send(self, msg: m.Message) -> None:
        if msg.SEQUENCED:
            self._seq = (self._seq + 1) & 0xFFFF
            wire = encode(self._seq, msg)
            self._ring[self._seq] = wire
            if len(self._ring) > RING_SIZE:
                self._ring.popitem(last=False)
                self.ring_wrapped = True
        else:
            wire = encode(self._seq, msg)
        self._out += wire

    def _event(self, msg: m.Message, at_us: int) -> None:
        self._send(msg)
        if self.trace is not None:
            self.trace(msg, at_us)

    # ------------------------------------------------------------------- input
    def receive(self, data: bytes, now_us: int) -> None:
        """Host bytes arrived at ``now_us``."""
        self.step(now_us)
        for frame in self._decoder.feed(data):
            self.rx_frames += 1
            self.last_host_us = now_us
            if self._awaiting_host:
                self._awaiting_host = False
                self._send(m.Fault(m.FaultCode.HOST_RETURNED, m.NO_TARGET, now_us & U32))
            self._handle(frame.seq, frame.msg, now_us)

    @property
    def rx_errors(self) -> int:
        return self._decoder.errors

    def _handle(self, seq: int, msg: m.Message, now_us: int) -> None:
        if isinstance(msg, m.Hello):
            self._hello(msg, now_us)
        elif isinstance(msg, m.Ping):
            self._send(m.Pong(msg.token, now_us & U32, now_us & U32))
        elif isinstance(msg, m.HostHeartbeat):
            pass
        elif isinstance(msg, m.StatusRequest):
            self._send(self.status(now_us))
        elif isinstance(msg, m.Resend):
            self._resend(seq, msg)
        elif isinstance(msg, m.COMMANDS):
            if self.last_cmd is not None and self.last_cmd[0] == seq:
                self._send(self.last_cmd[1])  # a resent command: answer again, do not redo
                return
            answer = self._command(seq, msg, now_us)
            self.last_cmd = (seq, answer)
            self._send(answer)
        else:
            self._send(m.Nack(seq, m.NackCode.BAD_TYPE))

    def _hello(self, msg: m.Hello, now_us: int) -> None:
        self.ready = True
        self.watchdog_us = msg.watchdog_ms * 1000
        self.heartbeat_us = msg.heartbeat_ms * 1000
        self.next_heartbeat_us = now_us + self.heartbeat_us
        self.watchdog_tripped = False
        self.last_cmd = None
        fw = self.firmware
        self._send(m.HelloReply(m.PROTOCOL_VERSION, *fw.version, fw.board_id, fw.n_targets,
                                1_000_000, self.boot_count & 0xFFFF, now_us & U32))

    def _resend(self, seq: int, msg: m.Resend) -> None:
        """The requested frames still held, byte for byte, then one NACK(GONE) if any
        was not (PROTOCOL.md section 3)."""
        if not 1 <= msg.count <= RING_SIZE:
            self._send(m.Nack(seq, m.NackCode.BAD_ARG))
            return
        gone = False
        for i in range(msg.count):
            wire = self._ring.get((msg.first_seq + i) & 0xFFFF)
            if wire is None:
                gone = True
            else:
                self._out += wire
        if gone:
            self._send(m.Nack(seq, m.NackCode.GONE))

    def _command(self, seq: int, msg: m.Message, now_us: int) -> m.Message:
        n = self.firmware.n_targets
        if not self.ready:
            return m.Nack(seq, m.NackCode.NOT_READY)
        if isinstance(msg, m.SetLeds):
            if msg.mask >> n:
                return m.Nack(seq, m.NackCode.BAD_TARGET)
            self.leds = msg.mask
        elif isinstance(msg, m.ScheduleOnset):
            if msg.target >= n:
                return m.Nack(seq, m.NackCode.BAD_TARGET)
            if msg.mode == m.OnsetMode.AT:
                due = now_us + _signed32((msg.time_us - now_us) & U32)
            elif msg.mode == m.OnsetMode.AFTER_HIT:
                due = self.last_hit_us + msg.time_us
            elif msg.mode == m.OnsetMode.AFTER_NOW:
                due = now_us + msg.time_us
            else:
                return m.Nack(seq, m.NackCode.BAD_ARG)
            self.pending = (msg.target, max(due, now_us))
        elif isinstance(msg, m.CancelOnset):
            self.pending = None
        elif isinstance(msg, m.Arm):
            if msg.mask >> n:
                return m.Nack(seq, m.NackCode.BAD_TARGET)
            for i, t in enumerate(self.targets):
                t.armed = bool(msg.mask >> i & 1)
        elif isinstance(msg, m.SetProximity):
            if msg.target >= n:
                return m.Nack(seq, m.NackCode.BAD_TARGET)
            if not 1 <= msg.distance_mm <= 1000:
                return m.Nack(seq, m.NackCode.BAD_ARG)
            self.targets[msg.target].proximity_mm = msg.distance_mm
        return m.Ack(seq)

    def status(self, now_us: int) -> m.Status:
        armed = sum(1 << i for i, t in enumerate(self.targets) if t.armed)
        stuck = sum(1 << i for i, t in enumerate(self.targets) if t.stuck)
        flags = (m.StatusFlag.WATCHDOG_TRIPPED if self.watchdog_tripped else 0) | (
            m.StatusFlag.RING_WRAPPED if self.ring_wrapped else 0)
        target, due = self.pending if self.pending else (m.NO_TARGET, 0)
        return m.Status(now_us & U32, self.leds, armed, target, due & U32, flags, stuck,
                        self.rx_frames & 0xFFFF, self.rx_errors & 0xFFFF)

    # ------------------------------------------------------------------ switches
    def switch(self, target: int, source: int, closed: bool, at_us: int) -> None:
        """A switch edge at board time ``at_us`` (stamped there, like the pin ISR)."""
        self.step(at_us)
        t = self.targets[target]
        if closed:
            if source in t.closed:
                return
            t.closed[source] = at_us
            if t.armed and not t.in_hit and not t.stuck:
                t.in_hit = True
                self.last_hit_us = at_us
                self._event(m.Hit(target, source, at_us & U32), at_us)
            elif not t.in_hit:
                t.in_hit = True  # a press on a disarmed target still needs a release
        else:
            if t.closed.pop(source, None) is None:
                return
            if not t.closed:
                t.open_since = at_us
                if t.stuck:
                    t.stuck = False
                    self._send(m.Fault(m.FaultCode.SWITCH_RELEASED, target, at_us & U32))

    # ---------------------------------------------------------------------- time
    def next_deadline(self) -> int | None:
        """The next board time at which ``step`` has something to do."""
        best = self.pending[1] if self.pending else None  # the earliest of these (hot path)
        if self.heartbeat_us and (best is None or self.next_heartbeat_us < best):
            best = self.next_heartbeat_us
        if self.ready:
            if self.watchdog_us and not self._awaiting_host:
                due = self.last_host_us + self.watchdog_us
                if best is None or due < best:
                    best = due
        for t in self.targets:
            if t.closed:
                if t.stuck:
                    continue
                due = min(t.closed.values()) + STUCK_US
            elif t.in_hit:
                due = t.open_since + DEBOUNCE_US
            else:
                continue
            if best is None or due < best:
                best = due
        return best

    def step(self, now_us: int) -> None:
        """Do what is due up to ``now_us``, each thing stamped at the time it was due."""
        while True:
            due = self.next_deadline()
            if due is None or due > now_us:
                return
            self._fire(due)

    def _fire(self, due: int) -> None:
        if self.pending and self.pending[1] == due:
            target = self.pending[0]
            self.pending = None
            self.leds |= 1 << target
            self._event(m.Onset(target, due & U32), due)
            return
        if self.ready and self.watchdog_us and not self._awaiting_host and \
                self.last_host_us + self.watchdog_us == due:
            self.leds = 0
            self.pending = None
            for t in self.targets:
                t.armed = False
            self.watchdog_tripped = True
            self._awaiting_host = True
            self._send(m.Fault(m.FaultCode.WATCHDOG, m.NO_TARGET, due & U32))
            return
        for i, t in enumerate(self.targets):
            if t.closed and not t.stuck and min(t.closed.values()) + STUCK_US == due:
                t.stuck = True
                self._send(m.Fault(m.FaultCode.STUCK_SWITCH, i, due & U32))
                return
            if t.in_hit and not t.closed and t.open_since + DEBOUNCE_US == due:
                t.in_hit = False
                return
        if self.heartbeat_us and self.next_heartbeat_us == due:
            self._send(m.Heartbeat(due & U32))
            self.next_heartbeat_us = due + self.heartbeat_us
            return
        raise AssertionError(f"no action due at {due}")  # pragma: no cover


def _signed32(x: int) -> int:
    return x - (1 << 32) if x & 0x8000_0000 else x
