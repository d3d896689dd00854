"""What the compiled stages read: their terms' numbers as plain Python floats.

A stage's terms (``TransmissionTerms``, ``RobotTerms``, ``LimiterTerms``) are typed by numba
from their values: an int, a numpy scalar or a list among them would be another signature,
compiled again and cached again, or refused. So each builder passes its rig numbers through
``floats`` once, when the terms are made.
"""

from __future__ import annotations


def floats(xs) -> tuple[float, ...]:
    """``xs`` (any iterable of numbers) as a tuple of floats."""
    return tuple(float(x) for x in xs)
