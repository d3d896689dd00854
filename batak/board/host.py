"""The host side of the board protocol as a pure state machine (no I/O, no clock).

``HostProtocol`` numbers outgoing frames, tracks the one command in flight and
resends it, reassembles the board's sequenced frames in order (asking for resends
across gaps, dropping duplicates), and unwraps 32-bit board times. It notices a board
reset however it shows (``ResetSeen``) and keeps what the board was last told to do
(``BoardSettings``), so the caller can shake hands again and restore it. The caller
gives it bytes and the host time ``now`` (seconds) and sends whatever bytes it returns.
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


@dataclass(frozen=True, slots=True)
class ResetSeen:
    """The board rebooted: frames from it are ignored until the next HelloReply.

    ``how`` is what showed it: 'not_ready' (a NACK(NOT_READY) after the handshake),
    'sequence' (a heartbeat or pong whose seq went back, or a frame older than the
    ring), 'boot_count' (a HelloReply with another boot count, asked for or not)."""

    how: str


@dataclass(slots=True)
class BoardSettings:
    """What the board was told and acknowledged: LEDs, armed targets, proximity distances.

    LEDs lit by an onset are not kept (an onset belongs to the trial a reset ends); a
    watchdog trip clears LEDs and arming, as the board does."""

    leds: int = 0
    armed: int = 0
    proximity_mm: dict[int, int] = field(default_factory=dict)

    def apply(self, msg: m.Message) -> None:
        if isinstance(msg, m.SetLeds):
            self.leds = msg.mask
        elif isinstance(msg, m.Arm):
            self.armed = msg.mask
        elif isinstance(msg, m.SetProximity):
            self.proximity_mm[msg.target] = msg.distance_mm

    def commands(self) -> list[m.Message]:
        """The commands that put a freshly booted board back in this state."""
        return [*(m.SetProximity(t, mm) for t, mm in sorted(self.proximity_mm.items())),
                m.Arm(self.armed), m.SetLeds(self.leds)]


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
    """Extends 32-bit board times to 64 bits against the last time seen.

    ``offset`` is added to every time: 0 until a board reset, then where the new boot's
    zero falls on the session's board-time axis, so times stay in order across it."""

    __slots__ = ("last", "offset")

    def __init__(self) -> None:
        self.last: int | None = None
        self.offset = 0

    def __call__(self, t32: int) -> int:
        if self.last is None:
            self.last = t32
            return t32 + self.offset
        d = (t32 - self.last) & 0xFFFFFFFF
        if d & 0x8000_0000:
            d -= 1 << 32
        t = self.last + d
        if d > 0:
            self.last = t
        return t + self.offset


@dataclass(slots=True)
class _Pending:
    seq: int
    msg: m.Message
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
        self.resets = 0  # board reboots seen
        self.settings = BoardSettings()
        self._last_board: tuple[int, float] | None = None  # last unwrapped time, host time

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
            self._command = _Pending(seq, msg, wire, now)
        elif isinstance(msg, (m.Hello, m.StatusRequest)):
            self._query = _Pending(seq, msg, wire, now)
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

    def check_command(self, ans: m.Message | None = None) -> None:
        """Raise ``BoardNack`` if the last command (or the one ``ans`` answers) was refused."""
        ans = self.command_answer() if ans is None else ans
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
    def receive(self, data: bytes, now: float
                ) -> tuple[list[Received | FramesLost | ResetSeen], bytes]:
        """Board bytes in; messages delivered in seq order, and bytes to send back."""
        out: list[Received | FramesLost | ResetSeen] = []
        for frame in self._decoder.feed(data):
            self.stats.frames += 1
            msg = frame.msg
            if not isinstance(msg, m.BOARD_MESSAGES):
                self._decoder.rejects["wrong_direction"] += 1
            elif isinstance(msg, m.HelloReply):
                if self._handshake(msg, frame.seq, now, out):
                    out.append(Received(frame.seq, msg, self._time(msg, now)))
                elif self._expected is not None:
                    self._sequenced(frame, out, now)
            elif self._expected is None:
                continue  # before the handshake, or after a reset until the next one
            elif self._went_back(frame):
                self._lost_board("not_ready" if isinstance(msg, m.Nack) else "sequence", out)
            elif not msg.SEQUENCED:
                self._saw(frame.seq)
                out.append(Received(frame.seq, msg, self._time(msg, now)))
            else:
                self._sequenced(frame, out, now)
        self.stats.rejects = dict(self._decoder.rejects)
        return out, self._ask_gap(now)

    def _went_back(self, frame: Frame) -> bool:
        """Whether this frame can only come from a board that rebooted since the handshake:
        a NACK(NOT_READY), an unsequenced frame whose seq is behind one already seen (it
        repeats the board's latest seq and the line keeps order), or a frame older than
        anything the ring could resend."""
        msg = frame.msg
        if isinstance(msg, m.Nack) and msg.code == m.NackCode.NOT_READY:
            return True
        behind = (self._known_last - frame.seq) & 0xFFFF if self._known_last is not None else 0
        if behind >= 0x8000:
            return False
        return behind > 0 if not msg.SEQUENCED else behind > 64

    def _lost_board(self, how: str, out: list) -> None:
        """The board rebooted: its frames mean nothing until it is greeted again."""
        self.resets += 1
        self._expected = None
        self._held.clear()
        self._gap_asked_at = None
        self._command = self._query = None  # the caller asks again after the handshake
        out.append(ResetSeen(how))

    def _handshake(self, msg: m.HelloReply, seq: int, now: float, out: list) -> bool:
        """Match a HelloReply; True when it starts a new sequence (first contact or reset)."""
        if self._query is not None and self._query.answer is None:
            self._query.answer = msg
        previous, self.hello = self.hello, msg
        if previous is not None and previous.boot_count == msg.boot_count \
                and self._expected is not None:
            return False  # same boot: recover what was sent while we were away
        if previous is not None and previous.boot_count != msg.boot_count \
                and self._expected is not None:
            self.resets += 1  # a reboot seen first in this reply
            out.append(ResetSeen("boot_count"))
        if previous is not None and self._last_board is not None:
            # The new boot's zero on the session's axis: the last board time seen, moved
            # on by the host time since, less the time the board has been up.
            last_us, last_host = self._last_board
            self.unwrap.offset = max(last_us + round((now - last_host) * 1e6), last_us + 1) \
                - msg.time_us
        self._expected = (seq + 1) & 0xFFFF
        self._known_last = seq
        self._held.clear()
        self._gap_asked_at = None
        self.unwrap.last = None
        return True

    def _sequenced(self, frame: Frame, out: list, now: float) -> None:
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
                    if isinstance(msg, m.Ack):
                        self.settings.apply(p.msg)
        elif isinstance(msg, m.Status) and self._query and self._query.answer is None:
            self._query.answer = msg
        elif isinstance(msg, m.Fault) and msg.code == m.FaultCode.WATCHDOG:
            self.settings.leds = self.settings.armed = 0  # the board put them out
        self._held[frame.seq] = frame
        if isinstance(msg, m.Nack) and msg.code == m.NackCode.GONE:
            out.extend(self._skip_gap())
        out.extend(self._deliver(now))
        if len(self._held) > MAX_WINDOW:
            out.extend(self._skip_gap())

    def _saw(self, seq: int) -> None:
        if self._known_last is None or (seq - self._known_last) & 0xFFFF < 0x8000:
            self._known_last = seq

    def _deliver(self, now: float) -> list[Received | FramesLost]:
        out: list[Received | FramesLost] = []
        while self._expected in self._held:
            frame = self._held.pop(self._expected)
            self._expected = (self._expected + 1) & 0xFFFF
            self._gap_asked_at = None  # progress: a remaining gap is asked for at once
            out.append(Received(frame.seq, frame.msg, self._time(frame.msg, now)))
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

    def _time(self, msg: m.Message, now: float) -> int | None:
        t = getattr(msg, "time_us", None)
        if t is None and isinstance(msg, m.Pong):
            t = msg.rx_time_us
        if t is None:
            return None
        full = self.unwrap(t)
        if self._last_board is None or full >= self._last_board[0]:
            self._last_board = (full, now)
        return full
