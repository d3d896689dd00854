"""The velocity approximator of the paper: first order, 3 Hz cutoff, exact for the loop period.

Continuous model: a low-pass state z with dz/dt = w_c (x - z); the velocity estimate is dz/dt, so
the transfer function from position to velocity is H(s) = s w_c / (s + w_c): the ideal
differentiator below w_c, -3 dB at w_c. Discretised exactly for a zero-order-held input over the
period T: z[k+1] = a z[k] + (1 - a) x[k] with a = exp(-w_c T), and the velocity is the exact mean
of dz/dt over the period, (z[k+1] - z[k]) / T = (1 - a) (x[k] - z[k]) / T.

One implementation, ``approximate`` (one period of every joint, state in place): the 1 kHz
loop runs it in the interpreter, compiled loops inline it (``approximate_rows`` here, the
simulation's ``batak.sim.kernels``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from batak.jit import jit


class FilterTerms(NamedTuple):
    """The discretised filter: z <- a z + (1 - a) x, velocity = gain (x - z)."""

    a: float
    gain: float


def filter_terms(cutoff_hz: float, period_s: float) -> FilterTerms:
    if cutoff_hz <= 0 or period_s <= 0:
        raise ValueError(f"cutoff and period must be > 0, got {cutoff_hz}, {period_s}")
    a = math.exp(-2.0 * math.pi * cutoff_hz * period_s)
    return FilterTerms(a, (1.0 - a) / period_s)


@register_jitable
def approximate(q, z, x, out):
    """One period: the velocity estimate of each joint into ``out``, z updated in place."""
    a, g = q  # (a, gain): one unpacking, cheaper than field look-ups interpreted
    for i in range(len(z)):
        e = x[i] - z[i]
        out[i] = g * e
        z[i] = x[i] - a * e  # = a z + (1 - a) x


@jit
def approximate_rows(q, z, x):  # pragma: no cover (compiled)
    """``approximate`` over the rows of x (N, k), z (k) carried in place: the velocities
    and z before each row, (N, k) each."""
    v = np.empty_like(x)
    zb = np.empty_like(x)
    for m in range(x.shape[0]):
        zb[m] = z
        approximate(q, z, x[m], v[m])
    return v, zb


class VelocityApproximator:
    """Per-joint filtered derivative, with its state."""

    __slots__ = ("n", "primed", "terms", "z")

    def __init__(self, cutoff_hz: float, period_s: float, n: int = 4) -> None:
        self.terms = filter_terms(cutoff_hz, period_s)
        self.n = n
        self.z = [0.0] * n
        self.primed = False

    @property
    def a(self) -> float:
        return self.terms.a

    @property
    def gain(self) -> float:
        return self.terms.gain

    def reset(self, x) -> None:
        """Start at rest at x, so the first command does not produce a velocity spike."""
        self.z = [float(v) for v in x]
        self.primed = True

    def update(self, x) -> list[float]:
        if not self.primed:
            self.reset(x)
        out = [0.0] * self.n
        approximate(self.terms, self.z, x, out)
        return out

    def filter_batch(self, x):
        """Velocities for a whole (N, k) array, state carried in."""
        x = np.ascontiguousarray(x, dtype=float)
        if not self.primed:
            self.reset(x[0])
        z = np.array(self.z, dtype=float)
        v, _ = approximate_rows(self.terms, z, x)
        self.z = z.tolist()
        return v
