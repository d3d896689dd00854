"""The host side of the board protocol as a pure state machine (no I/O, no clock).

``HostProtocol`` numbers outgoing frames, tracks the one command in flight and
resends it, reassembles the board's sequenced frames in order (asking for resends
across gaps, dropping duplicates), and unwraps 32-bit board times. The caller gives
it bytes and the host time ``now`` (seconds) and sends whatever bytes it returns.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from batak.board import messages as m
from batak.board.codec import Frame, FrameDecoder, encode
from batak.errors import BoardNack, BoardTimeout

COMMAND_TIMEOUT_S = 0.05
COMMAND_RETRIES = 40
RESEND_TIMEOUT_S = 0.05
MAX_WINDOW = 4096
"""Sequenced frames held for reassembly; beyond this the gap is declared lost."""


@dataclass(frozen=True, slots=True)
class Received:
    """A board message delivered in sequence order, with its board time unwrapped (us)."""

    seq: int
    msg: m.Message
    board_us: int | None


@dataclass(frozen=True, slots=True)
class FramesLost:
    """Frames the board no longer had when the host asked for them again."""

    first_seq: int
    count: int


@dataclass(slots=True)
class LinkStats:
    frames: int = 0
    duplicates: int = 0
    resend_requests: int = 0
    command_retries: int = 0
    frames_lost: int = 0
    rejects: dict[str, int] = field(default_factory=dict)

    @property
    def frame_errors(self) -> int:
        return sum(self.rejects.values())


class Unwrapper:
    """Extends 32-bit board times to 64 bits against the last time seen."""

    __slots__ = ("last",)

    def __init__(self) -> None:
        self.last: int | None = None

    def __call__(self, t32: int) -> int:
        if self.last is None:
            self.last = t32
            return t32
        d = (t32 - self.last) & 0xFFFFFFFF
        if d & 0x8000_0000:
            d -= 1 << 32
        t = self.last + d
        if d > 0:
            self.last = t
        return t


@dataclass(slots=True)
class _Pending:
    seq: int
    wire: bytes
    sent_at: float
    tries: int = 1
    answer: m.Message | None = None


class HostProtocol:
    """Sans-I/O host end of one board link."""

    def __init__(self) -> None:
        self._decoder = FrameDecoder()
        self._seq = 0
        self._expected: int | None = None  # next board seq to deliver
        self._known_last: int | None = None  # highest board seq known to exist
        self._held: dict[int, Frame] = {}  # frames ahead of a gap, waiting for it to fill
        self._gap_asked_at: float | None = None
        self._command: _Pending | None = None
        self._query: _Pending | None = None
        self.unwrap = Unwrapper()
        self.stats = LinkStats()
        self.hello: m.HelloReply | None = None
        self.resets = 0  # board reboots seen (boot count changed between handshakes)

    # ----------------------------------------------------------------- sending
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFF
        return self._seq

    def send(self, msg: m.Message, now: float) -> bytes:
        """Bytes for one host message; commands and queries are tracked for resend."""
        seq = self._next_seq()
        wire = encode(seq, msg)
        if isinstance(msg, m.COMMANDS):
            if self.command_pending:
                raise RuntimeError("one command at a time: the previous one is unanswered")
            self._command = _Pending(seq, wire, now)
        elif isinstance(msg, (m.Hello, m.StatusRequest)):
            self._query = _Pending(seq, wire, now)
        return wire

    @property
    def command_pending(self) -> bool:
        return self._command is not None and self._command.answer is None

    def command_answer(self) -> m.Message | None:
        """The Ack/Nack of the last command, once it has arrived."""
        return self._command.answer if self._command else None

    def query_answer(self) -> m.Message | None:
        """The HelloReply/Status answering the last query, once it has arrived."""
        return self._query.answer if self._query else None

    def check_command(self) -> None:
        """Raise ``BoardNack`` if the last command was refused."""
        ans = self.command_answer()
        if isinstance(ans, m.Nack):
            try:
                code = m.NackCode(ans.code).name
            except ValueError:
                code = str(ans.code)
            raise BoardNack(f"board refused command seq {ans.host_seq}: {code}", ans.code)

    def next_deadline(self) -> float | None:
        """Host time of the next resend this protocol will want (``poll`` then)."""
        times = [p.sent_at + COMMAND_TIMEOUT_S for p in (self._command, self._query)
                 if p is not None and p.answer is None]
        if self._gap_asked_at is not None:
            times.append(self._gap_asked_at + RESEND_TIMEOUT_S)
        return min(times) if times else None

    def poll(self, now: float) -> bytes:
        """What is due at ``now``: a resend of the command or query in flight, a gap request."""
        out = b""
        for p in (self._command, self._query):
            # the same expression as next_deadline: due then, whatever the float rounding
            if p is not None and p.answer is None and now >= p.sent_at + COMMAND_TIMEOUT_S:
                if p.tries > COMMAND_RETRIES:
                    raise BoardTimeout(f"board did not answer seq {p.seq} after {p.tries} tries")
                p.tries += 1
                p.sent_at = now
                self.stats.command_retries += 1
                out += p.wire
        if self._gap_asked_at is not None and now >= self._gap_asked_at + RESEND_TIMEOUT_S:
            self._gap_asked_at = None
        return out + self._ask_gap(now)

    # --------------------------------------------------------------- receiving
    def receive(self, data: bytes, now: float) -> tuple[list[Received | FramesLost], bytes]:
        """Board bytes in; messages delivered in seq order, and bytes to send back."""
        out: list[Received | FramesLost] = []
        for frame in self._decoder.feed(data):
            self.stats.frames += 1
            msg = frame.msg
            if not isinstance(msg, m.BOARD_MESSAGES):
                self._decoder.rejects["wrong_direction"] += 1
            elif not msg.SEQUENCED:
                self._saw(frame.seq)
                out.append(Received(frame.seq, msg, self._time(msg)))
            elif isinstance(msg, m.HelloReply) and self._handshake(msg, frame.seq):
                out.append(Received(frame.seq, msg, self._time(msg)))
            elif self._expected is not None:
                self._sequenced(frame, out)
        self.stats.rejects = dict(self._decoder.rejects)
        return out, self._ask_gap(now)

    def _handshake(self, msg: m.HelloReply, seq: int) -> bool:
        """Match a HelloReply; True when it starts a new sequence (first contact or reset)."""
        if self._query is not None and self._query.answer is None:
            self._query.answer = msg
        previous, self.hello = self.hello, msg
        if previous is not None and previous.boot_count == msg.boot_count \
                and self._expected is not None:
            return False  # same boot: recover what was sent while we were away
        if previous is not None:
            self.resets += 1
        self._expected = (seq + 1) & 0xFFFF
        self._known_last = seq
        self._held.clear()
        self._gap_asked_at = None
        self.unwrap.last = None
        return True

    def _sequenced(self, frame: Frame, out: list[Received | FramesLost]) -> None:
        ahead = (frame.seq - self._expected) & 0xFFFF
        if ahead >= 0x8000 or frame.seq in self._held:
            self.stats.duplicates += 1
            return
        self._saw(frame.seq)
        msg = frame.msg
        # Answers are matched on arrival, so a gap never stalls a command.
        if isinstance(msg, (m.Ack, m.Nack)):
            for p in (self._command, self._query):
                if p is not None and p.seq == msg.host_seq and p.answer is None:
                    p.answer = msg
        elif isinstance(msg, m.Status) and self._query and self._query.answer is None:
            self._query.answer = msg
        self._held[frame.seq] = frame
        if isinstance(msg, m.Nack) and msg.code == m.NackCode.GONE:
            out.extend(self._skip_gap())
        out.extend(self._deliver())
        if len(self._held) > MAX_WINDOW:
            out.extend(self._skip_gap())

    def _saw(self, seq: int) -> None:
        if self._known_last is None or (seq - self._known_last) & 0xFFFF < 0x8000:
            self._known_last = seq

    def _deliver(self) -> list[Received | FramesLost]:
        out: list[Received | FramesLost] = []
        while self._expected in self._held:
            frame = self._held.pop(self._expected)
            self._expected = (self._expected + 1) & 0xFFFF
            self._gap_asked_at = None  # progress: a remaining gap is asked for at once
            out.append(Received(frame.seq, frame.msg, self._time(frame.msg)))
        return out

    def _missing(self) -> int:
        """How many seqs from ``_expected`` on are missing before the next one we hold."""
        if self._expected is None or self._known_last is None:
            return 0
        ahead = (self._known_last - self._expected) & 0xFFFF
        if ahead >= 0x8000:
            return 0
        first = self._expected
        held = [(s - first) & 0xFFFF for s in self._held]
        return min(held) if held else ahead + 1

    def _ask_gap(self, now: float) -> bytes:
        count = self._missing()
        if not count or self._gap_asked_at is not None:
            return b""
        self._gap_asked_at = now
        self.stats.resend_requests += 1
        return encode(self._next_seq(), m.Resend(self._expected, min(count, 64)))

    def _skip_gap(self) -> list[Received | FramesLost]:
        """The board cannot resend the gap: skip to the next frame we hold and say so."""
        count = self._missing()
        if not count or not self._held:
            return []
        first = self._expected
        self._expected = (first + count) & 0xFFFF
        self._gap_asked_at = None
        self.stats.frames_lost += count
        return [FramesLost(first, count)]

    def _time(self, msg: m.Message) -> int | None:
        t = getattr(msg, "time_us", None)
        if t is None and isinstance(msg, m.Pong):
            t = msg.rx_time_us
        return None if t is None else self.unwrap(t)
