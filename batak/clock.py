"""Injected clocks: everything time-driven takes one, so simulations never sleep.

``now()`` is host time in seconds (float). ``sleep_until`` is how a real-time loop
waits; on a ``VirtualClock`` it simply moves time forward, so the same loop code
runs a simulation at full speed and a real session on the wall clock.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class WallClock:
    """Monotonic wall time. ``sleep_until`` sleeps, then spins the last 0.2 ms."""

    SPIN_S = 0.0002

    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t: float) -> None:
        remaining = t - time.perf_counter()
        if remaining > self.SPIN_S:
            time.sleep(remaining - self.SPIN_S)
        while time.perf_counter() < t:
            pass


class VirtualClock:
    """Time that moves only when told to; for tests and simulations."""

    __slots__ = ("_t",)

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> None:
        if dt < 0:
            raise ValueError(f"virtual time cannot go back (dt={dt})")
        self._t += dt

    def sleep_until(self, t: float) -> None:
        if t > self._t:
            self._t = float(t)
