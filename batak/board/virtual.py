"""The virtual board: ``BoardCore`` in a simulated world, behind a simulated link.

The world has a board clock (offset and drift against the host clock), targets with
3-D positions, buttons pressed by a script or a simulated subject, proximity switches
that see an end-effector position, stuck switches and resets. The link delays,
jitters, corrupts and drops frames (seeded). Everything runs on an injected clock:
``advance_to(t)`` does, in time order, whatever the world holds up to host time t.

``VirtualPort`` gives the board a pyserial-like face in-process; ``batak board
virtual`` puts the same board behind a real pseudo-terminal (``batak.board.pty``).
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from batak.board import messages as m
from batak.board import proximity
from batak.board.core import BoardCore, Firmware
from batak.clock import Clock


@dataclass(frozen=True, slots=True)
class LinkModel:
    """One direction of the serial link."""

    latency_s: float = 0.0005
    jitter_s: float = 0.0  # extra delay uniform in [0, jitter_s], order preserved
    corrupt: float = 0.0  # probability that a frame has one byte flipped
    drop: float = 0.0  # probability that a frame is lost


@dataclass(frozen=True, slots=True)
class BoardWorld:
    """How the simulated board and its link behave."""

    firmware: Firmware = field(default_factory=Firmware)
    boot_count: int = 1
    start_us: int = 0  # board time at host time 0 (set near 2**32 to test the wrap)
    drift_ppm: float = 0.0
    down: LinkModel = LinkModel()  # board -> host
    up: LinkModel = LinkModel()  # host -> board
    seed: int = 0
    positions: tuple[tuple[float, float, float], ...] = ()  # target centres (m), TL..BR


Listener = Callable[[float, int, int], None]
"""Called as ``listener(host_t, board_us, leds)`` whenever the LEDs change."""


class _Link:
    """A FIFO of frames in flight with latency, jitter, corruption and loss."""

    def __init__(self, model: LinkModel, rng: np.random.Generator) -> None:
        self.model = model
        self.rng = rng
        self.queue: list[tuple[float, bytes]] = []
        self._last = 0.0
        self.sent = self.dropped = self.corrupted = 0

    def push(self, t: float, data: bytes) -> None:
        mdl = self.model
        frames = [f + b"\x00" for f in data.split(b"\x00")[:-1]]
        if data and not data.endswith(b"\x00"):
            frames.append(data.rsplit(b"\x00", 1)[-1])
        for frame in frames:
            self.sent += 1
            if mdl.drop and self.rng.random() < mdl.drop:
                self.dropped += 1
                continue
            if mdl.corrupt and self.rng.random() < mdl.corrupt and len(frame) > 1:
                i = int(self.rng.integers(0, len(frame) - 1))
                flipped = frame[i] ^ int(self.rng.integers(1, 256))
                frame = frame[:i] + bytes([flipped]) + frame[i + 1:]
                self.corrupted += 1
            delay = mdl.latency_s + (self.rng.random() * mdl.jitter_s if mdl.jitter_s else 0.0)
            self._last = max(self._last, t + delay)
            self.queue.append((self._last, frame))

    def due(self, t: float) -> bytes:
        out = bytearray()
        while self.queue and self.queue[0][0] <= t:
            out += self.queue.pop(0)[1]
        return bytes(out)

    def next_time(self) -> float | None:
        return self.queue[0][0] if self.queue else None


class VirtualBoard:
    """A board, its inputs and its link, advanced along an injected clock."""

    def __init__(self, clock: Clock, world: BoardWorld = BoardWorld()) -> None:
        self.clock = clock
        self.world = world
        rng = np.random.default_rng(world.seed)
        self._down = _Link(world.down, rng)
        self._up = _Link(world.up, np.random.default_rng(world.seed + 1))
        self._agenda: list[tuple[float, int, Callable[[], None]]] = []  # (t, order, action)
        self._order = itertools.count()
        self._boot_host_t = clock.now()
        self._start_us = world.start_us
        self.listeners: list[Listener] = []
        self.setting_listeners: list[Callable[[float], None]] = []
        """Called with the host time at which a host command changed a detection distance."""
        self.tracers: list[Callable[[m.Message, int], None]] = []
        """Called with every hit and onset the board stamps, and its full board time."""
        self.core = self._boot(world.boot_count)
        self.positions = np.array(world.positions, float) if world.positions else None
        self._inside = [False] * world.firmware.n_targets
        self._leds = 0
        self._t = clock.now()
        self.powered = True

    # ------------------------------------------------------------- time bases
    def board_us(self, host_t: float) -> int:
        """The board's clock reading at host time ``host_t``."""
        scale = 1.0 + self.world.drift_ppm * 1e-6
        return self._start_us + round((host_t - self._boot_host_t) * 1e6 * scale)

    def host_t(self, board_us: int) -> float:
        scale = 1.0 + self.world.drift_ppm * 1e-6
        return self._boot_host_t + (board_us - self._start_us) / (1e6 * scale)

    # --------------------------------------------------------------- the host
    def host_write(self, data: bytes) -> None:
        self.advance_to(self.clock.now())
        self._up.push(self.clock.now(), data)

    def host_read(self) -> bytes:
        self.advance_to(self.clock.now())
        return self._down.due(self.clock.now())

    @property
    def link_stats(self) -> dict[str, int]:
        return {"down_dropped": self._down.dropped, "down_corrupted": self._down.corrupted,
                "up_dropped": self._up.dropped, "up_corrupted": self._up.corrupted}

    # ------------------------------------------------------------------ inputs
    def at(self, host_t: float, action: Callable[[], None]) -> None:
        """Run ``action`` when the world reaches host time ``host_t``."""
        heapq.heappush(self._agenda, (host_t, next(self._order), action))

    def press(self, target: int, at_board_us: int, hold_us: int = 80_000,
              source: int = m.Source.BUTTON) -> None:
        """Close a switch at a board time and open it ``hold_us`` later."""
        self.hold(target, source, True, at_board_us)
        self.hold(target, source, False, at_board_us + hold_us)

    def hold(self, target: int, source: int, closed: bool, at_board_us: int) -> None:
        """One switch edge at a board time (a stuck switch is a close with no open). An
        edge planned before a reset happens at its host time, on the new boot's clock."""
        host_t, boot = self.host_t(at_board_us), self.core

        def edge() -> None:
            at = at_board_us if self.core is boot else self.board_us(host_t)
            self._edge(target, source, closed, at)

        self.at(host_t, edge)

    def effector(self, position, host_t: float) -> None:
        """The end-effector is at ``position`` at ``host_t``: proximity edges follow."""
        if self.positions is None:
            return
        p = [float(v) for v in position]
        targets = self.core.targets
        now = [False] * len(targets)
        proximity.inside(self.positions, [t.proximity_mm for t in targets], p[0], p[1], p[2],
                         now)
        b = self.board_us(host_t)
        for i, inside in enumerate(now):
            if inside != self._inside[i]:
                self._inside[i] = inside
                self.at(host_t, lambda i=i, inside=inside, b=b: self._edge(
                    i, m.Source.PROXIMITY, inside, b))
        self.advance_to(host_t)

    def reset(self, host_t: float | None = None) -> None:
        """A power cycle: new boot count, board clock from zero, state lost."""
        t = self.clock.now() if host_t is None else host_t

        def boot() -> None:
            self._boot_host_t = t
            self._start_us = 0
            self.core = self._boot(self.core.boot_count + 1)
            self._inside = [False] * self.world.firmware.n_targets
            self._notify(t)

        self.at(t, boot)

    def _settings(self) -> tuple[int, ...]:
        return tuple(t.proximity_mm for t in self.core.targets)

    def _boot(self, boot_count: int) -> BoardCore:
        core = BoardCore(self.world.firmware, boot_count, self._start_us)
        core.trace = self._trace
        return core

    def _trace(self, msg: m.Message, board_us: int) -> None:
        for fn in self.tracers:
            fn(msg, board_us)

    def _edge(self, target: int, source: int, closed: bool, board_us: int) -> None:
        self.core.switch(target, source, closed, board_us)
        self._flush(self.host_t(board_us))

    # -------------------------------------------------------------- the world
    def next_time(self) -> float | None:
        """The next host time at which something happens, if anything is scheduled."""
        times = [self._agenda[0][0]] if self._agenda else []
        due = self.core.next_deadline()
        if due is not None:
            times.append(self.host_t(due))
        for link in (self._up, self._down):
            nt = link.next_time()
            if nt is not None:
                times.append(nt)
        return min(times) if times else None

    def advance_to(self, t: float) -> None:
        """Do everything the world holds up to host time ``t``, in time order."""
        while True:
            # the earliest of: the agenda (0), a frame from the host (1), the board's own
            # deadline (2); a tie goes to the lower kind
            kind, nt = -1, 0.0
            if self._agenda:
                kind, nt = 0, self._agenda[0][0]
            up = self._up.next_time()
            if up is not None and (kind < 0 or up < nt):
                kind, nt = 1, up
            due = self.core.next_deadline()
            if due is not None:
                at = self.host_t(due)
                if kind < 0 or at < nt:
                    kind, nt = 2, at
            if kind < 0 or nt > t:
                break
            if kind == 0:
                heapq.heappop(self._agenda)[2]()
            elif kind == 1:
                before = self._settings()
                self.core.receive(self._up.due(nt), self.board_us(nt))
                self._flush(nt)
                if self.setting_listeners and self._settings() != before:
                    for fn in self.setting_listeners:
                        fn(nt)
            else:
                self.core.step(due)
                self._flush(nt)
        self._t = max(self._t, t)

    def _flush(self, t: float) -> None:
        out = self.core.outgoing()
        if out:
            self._down.push(t, out)
        self._notify(t)

    def _notify(self, t: float) -> None:
        if self.core.leds != self._leds:
            self._leds = self.core.leds
            for fn in self.listeners:
                fn(t, self.board_us(t), self._leds)


class VirtualPort:
    """A pyserial-like port onto a ``VirtualBoard``; reads move a virtual clock on.

    ``read`` returns what has arrived; when nothing has, it advances the clock to the
    next thing the world does (or to the timeout) - exactly what a blocking read on a
    real port does with wall time.
    """

    def __init__(self, board: VirtualBoard, clock) -> None:
        self.board = board
        self.clock = clock
        self.timeout: float | None = 0.0
        self.is_open = True

    @property
    def in_waiting(self) -> int:
        return 0

    def write(self, data: bytes) -> int:
        self.board.host_write(bytes(data))
        return len(data)

    def read(self, size: int = 1) -> bytes:
        deadline = self.clock.now() + (self.timeout or 0.0)
        while True:
            data = self.board.host_read()
            if data or self.clock.now() >= deadline:
                return data
            nt = self.board.next_time()
            wake = deadline if nt is None else min(max(nt, self.clock.now()), deadline)
            self.clock.sleep_until(wake)

    def reset_input_buffer(self) -> None:
        self.board.host_read()

    def close(self) -> None:
        self.is_open = False
