"""One adapter for the two boards the end-to-end tests run against, both behind a pty
that the real ``BoardClient`` opens like a serial device:

- ``virtual``: ``batak board virtual`` in its own process (ground truth from its stdout);
- ``firmware``: the C firmware in simavr, paced to the wall clock (ground truth: the
  exact cycle of every LED and switch edge, from the harness).

Link faults (latency, jitter, corruption, drops, a start just before the 32-bit wrap)
can be injected only into the virtual board; the emulated UART is a clean line.
"""

from __future__ import annotations

import threading

import pytest

from batak.board import messages as m
from batak.errors import BoardError
from tests.board.virtual_process import VirtualBoardProcess

BOARDS = ("virtual", "firmware")


class VirtualAdapter:
    name = "virtual"
    rt_tolerance_us = 0  # the virtual board's clock is the ground truth's clock
    faults = True  # jitter, corruption, drops, start time can be injected

    def __init__(self, *args: str) -> None:
        self.vb = VirtualBoardProcess(*args)
        self.path = self.vb.path

    def react(self, delay_us: int) -> None:
        """The subject presses each lit target ``delay_us`` after its onset."""
        self.vb.say(f"reflex {delay_us}")
        self.vb.expect("ok")

    def next_onset(self) -> tuple[str, float]:
        _, name, t = self.vb.expect("onset")
        return name, float(t)

    def next_hit(self) -> tuple[str, float]:
        _, name, _, t = self.vb.expect("hit")
        return name, float(t)

    def reset(self) -> None:
        self.vb.say("reset")
        self.vb.expect("reset")

    def close(self) -> None:
        self.vb.close()


class FirmwareAdapter:
    name = "firmware"
    rt_tolerance_us = 1.0  # board stamps are whole us from 0.5 us ticks: +-0.75 us
    faults = False

    def __init__(self, *args: str) -> None:
        if args:
            raise ValueError(f"link faults cannot be injected into the emulated firmware: {args}")
        from batak.board.emulated import EmulatedBoard, ScriptedPresser

        self.board = EmulatedBoard(free=False)
        self.path = self.board.start()
        self._presser: ScriptedPresser | None = None
        self._stop = threading.Event()
        self._leds = 0
        self._ins = 0

    def react(self, delay_us: int) -> None:
        from batak.board.emulated import CYCLES_PER_US, ScriptedPresser

        self._presser = ScriptedPresser(self.board, delay_us * CYCLES_PER_US,
                                        hold_cycles=20_000 * CYCLES_PER_US)
        self._presser._arm()
        threading.Thread(target=self._rearm, daemon=True).start()

    def _rearm(self) -> None:
        """Arm the next press of a target as soon as the last one was let go."""
        while not self._stop.is_set():
            n = len(self.board.input_edges)
            try:
                self.board.wait_for(
                    lambda: self._stop.is_set() or len(self.board.input_edges) != n,  # noqa: B023
                    timeout=0.5)
                if not self._stop.is_set() and self.board.proc is not None:
                    self._presser._arm()
            except (BoardError, OSError, ValueError):
                pass

    def _next(self, edges, cursor: str) -> tuple[int, int]:
        i = getattr(self, cursor)
        e = self.board.wait_for(lambda: [e for e in edges()[i:] if e.value == 1])[0]
        setattr(self, cursor, edges().index(e) + 1)
        return e.target, e.cycle

    def next_onset(self) -> tuple[str, float]:
        from batak.board.emulated import CYCLES_PER_US

        t, c = self._next(lambda: self.board.led_edges, "_leds")
        return m.TARGETS[t], c / CYCLES_PER_US

    def next_hit(self) -> tuple[str, float]:
        from batak.board.emulated import CYCLES_PER_US

        t, c = self._next(lambda: self.board.input_edges, "_ins")
        return m.TARGETS[t], c / CYCLES_PER_US

    def reset(self) -> None:
        self.board.reset()

    def close(self) -> None:
        self._stop.set()
        self.board.stop()


def open_board(kind: str, *virtual_args: str):
    """The adapter for ``kind``; the firmware is skipped (with why) without avr-gcc/simavr.
    ``virtual_args`` (link faults) apply to the virtual board only."""
    if kind == "virtual":
        return VirtualAdapter(*virtual_args)
    from batak.board.emulated import missing_tools

    missing = missing_tools()
    if missing:
        pytest.skip(f"avr-gcc/simavr not installed (missing: {', '.join(missing)})")
    return FirmwareAdapter()
