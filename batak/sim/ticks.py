"""The simulation's time grid: the chain's 1 kHz ticks and host times on it."""

from __future__ import annotations

import math

from batak.tomlread import expected, fault

RATE_HZ = 1000
"""Chain tick rate: the rig's ``[loop] rate_hz`` must be this one (``rate_of``)."""


def rate_of(rig) -> int:
    """The rig's loop rate, which the simulation ticks its chains at; a rig at another rate
    is refused in the rig file's wording (the subject's plans, the board's agenda and the
    chains count ticks of 1 / RATE_HZ s, so such a rig would be simulated at the wrong
    rate, its samples logged at the wrong times)."""
    if rig.loop.rate_hz != RATE_HZ:
        raise fault(rig.source, "loop.rate_hz",
                    expected(f"{RATE_HZ} Hz, the rate batak's simulation ticks the chain at",
                             rig.loop.rate_hz))
    return RATE_HZ


def tick_at_or_before(t: float) -> int:
    """The last tick k (time k / RATE_HZ) not after host time t."""
    k = math.floor(t * RATE_HZ)
    while (k + 1) / RATE_HZ <= t:
        k += 1
    while k / RATE_HZ > t:
        k -= 1
    return k


def tick_after(t: float) -> int:
    return tick_at_or_before(t) + 1


__all__ = ["RATE_HZ", "rate_of", "tick_after", "tick_at_or_before"]
