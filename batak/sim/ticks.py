"""The simulation's time grid: the chain's 1 kHz ticks and host times on it."""

from __future__ import annotations

import math

RATE_HZ = 1000
"""Chain tick rate (the teleop loop's)."""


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


__all__ = ["RATE_HZ", "tick_after", "tick_at_or_before"]
