"""Serve a virtual board behind a real pseudo-terminal, on the wall clock.

The host opens the pty's path like any serial device, so the real serial path
(pyserial, termios, the OS) is exercised end to end. A control channel on standard
input scripts the world; standard output reports what the board did, as ground truth:

    stdout: ``pty <path>`` first, then ``onset <target> <board_us>``,
            ``hit <target> <source> <board_us>``, ``reset <boot_count>``, ``ok``/``error ...``
    stdin:  ``press <target> [<board_us>]``   button press now or at a board time
            ``prox <target> on|off``          proximity switch edge now
            ``reflex <us>|off``               press each lit target <us> after its onset
            ``stick <target>`` / ``unstick <target>``
            ``reset``                         power cycle (boot counter + 1, clock from 0)
            ``quit``

The board serves until ``quit`` or a signal: the end of standard input (a script that
has said all it had to, a service with no input) only ends the control channel.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import tty
from typing import TextIO

from batak.board import messages as m
from batak.board.virtual import BoardWorld, VirtualBoard
from batak.clock import WallClock


def open_raw_pty() -> tuple[int, int, str]:
    """A pseudo-terminal in raw mode without echo: (master fd, slave fd, slave path)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    attrs = termios.tcgetattr(slave)
    attrs[3] &= ~termios.ECHO
    termios.tcsetattr(slave, termios.TCSANOW, attrs)
    return master, slave, os.ttyname(slave)


class PtyBoard:
    """A ``VirtualBoard`` on the wall clock with its link on a pty master."""

    def __init__(self, world: BoardWorld, out: TextIO = sys.stdout) -> None:
        self.clock = WallClock()
        self.board = VirtualBoard(self.clock, world)
        self.master, self.slave, self.path = open_raw_pty()
        self.out = out
        self.reflex_us: int | None = None
        self.board.listeners.append(self._on_leds)
        self.board.tracers.append(self._on_event)
        self._leds = 0
        self.running = True

    def _say(self, line: str) -> None:
        self.out.write(line + "\n")
        self.out.flush()

    def _on_leds(self, host_t: float, board_us: int, leds: int) -> None:
        new = leds & ~self._leds
        self._leds = leds
        for i in range(m.N_TARGETS):
            if new >> i & 1:
                self._say(f"onset {m.TARGETS[i]} {board_us}")
                if self.reflex_us is not None:
                    self.board.press(i, board_us + self.reflex_us)

    def control(self, line: str) -> None:
        """Apply one control-channel command."""
        words = line.split()
        if not words:
            return
        cmd, args = words[0], words[1:]
        b = self.board
        try:
            if cmd == "press":
                at = int(args[1]) if len(args) > 1 else b.board_us(self.clock.now())
                b.press(m.target_index(args[0]), at)
            elif cmd == "prox":
                b.hold(m.target_index(args[0]), m.Source.PROXIMITY, args[1] == "on",
                       b.board_us(self.clock.now()))
            elif cmd == "reflex":
                self.reflex_us = None if args[0] == "off" else int(args[0])
            elif cmd in ("stick", "unstick"):
                b.hold(m.target_index(args[0]), m.Source.BUTTON, cmd == "stick",
                       b.board_us(self.clock.now()))
            elif cmd == "reset":
                b.reset()
            elif cmd == "quit":
                self.running = False
            else:
                raise ValueError(f"unknown command {cmd!r}")
        except (ValueError, IndexError) as exc:
            self._say(f"error {exc}")
            return
        self._say("ok")

    def _on_event(self, msg: m.Message, board_us: int) -> None:
        if isinstance(msg, m.Hit):
            source = m.Source(msg.source).name.lower()
            self._say(f"hit {m.TARGETS[msg.target]} {source} {board_us}")

    def serve(self, stdin: TextIO | None = sys.stdin) -> None:
        """Serve until ``quit`` (or a signal); the pty path is the first line out. At the
        end of input the board goes on serving, without a control channel."""
        self._say(f"pty {self.path}")
        boot = self.board.core.boot_count
        while self.running:
            nt = self.board.next_time()
            timeout = 0.05 if nt is None else min(0.05, max(0.0, nt - self.clock.now()))
            inputs = [self.master] if stdin is None else [self.master, stdin]
            ready, _, _ = select.select(inputs, [], [], timeout)
            if self.master in ready:
                try:
                    self.board.host_write(os.read(self.master, 4096))
                except OSError:
                    pass
            if stdin is not None and stdin in ready:
                line = stdin.readline()
                if line:
                    self.control(line)
                else:
                    stdin = None  # input closed: keep serving
            self.board.advance_to(self.clock.now())
            if self.board.core.boot_count != boot:
                boot = self.board.core.boot_count
                self._say(f"reset {boot}")
            out = self.board.host_read()
            if out:
                try:
                    os.write(self.master, out)
                except OSError:
                    pass
        os.close(self.master)
        os.close(self.slave)
