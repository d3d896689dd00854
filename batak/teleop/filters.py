"""The velocity approximator of the paper: first order, 3 Hz cutoff, exact for the loop period.

Continuous model: a low-pass state z with dz/dt = w_c (x - z); the velocity estimate is dz/dt, so
the transfer function from position to velocity is H(s) = s w_c / (s + w_c): the ideal
differentiator below w_c, -3 dB at w_c. Discretised exactly for a zero-order-held input over the
period T: z[k+1] = a z[k] + (1 - a) x[k] with a = exp(-w_c T), and the velocity is the exact mean
of dz/dt over the period, (z[k+1] - z[k]) / T = (1 - a) (x[k] - z[k]) / T.
"""

from __future__ import annotations

import math

import numpy as np

_BLOCK = 256


class VelocityApproximator:
    """Per-joint filtered derivative; ``update`` is scalar math, ``filter_batch`` vectorised."""

    __slots__ = ("a", "gain", "n", "primed", "z")

    def __init__(self, cutoff_hz: float, period_s: float, n: int = 4) -> None:
        if cutoff_hz <= 0 or period_s <= 0:
            raise ValueError(f"cutoff and period must be > 0, got {cutoff_hz}, {period_s}")
        self.a = math.exp(-2.0 * math.pi * cutoff_hz * period_s)
        self.gain = (1.0 - self.a) / period_s
        self.n = n
        self.z = [0.0] * n
        self.primed = False

    def reset(self, x) -> None:
        """Start at rest at x, so the first command does not produce a velocity spike."""
        self.z = [float(v) for v in x]
        self.primed = True

    def update(self, x) -> list[float]:
        if not self.primed:
            self.reset(x)
        a, g, z = self.a, self.gain, self.z
        out = [0.0] * self.n
        for i in range(self.n):
            e = x[i] - z[i]
            out[i] = g * e
            z[i] = x[i] - a * e  # = a z + (1 - a) x
        return out

    def filter_batch(self, x):
        """Velocities for a whole (N, k) array, state carried in; blockwise closed-form
        recursion."""
        x = np.asarray(x, dtype=float)
        if not self.primed:
            self.reset(x[0])
        a = self.a
        z0 = np.array(self.z, dtype=float)
        zs = np.empty_like(x)  # zs[k] = z[k] before the update at sample k
        powers = a ** np.arange(_BLOCK + 1, dtype=float)
        for start in range(0, len(x), _BLOCK):
            blk = x[start : start + _BLOCK]
            m = len(blk)
            # z[k] = a^k z0 + (1-a) sum_{j<k} a^(k-1-j) x[j]; computed as a scaled cumsum.
            inv = powers[m - 1 :: -1][:m] if m else powers[:0]  # a^(m-1-j)
            acc = np.cumsum((1.0 - a) * blk * inv[:, None], axis=0)  # sum_{j<=k} a^(m-1-j) x_j
            zk = np.empty_like(blk)
            zk[0] = z0
            if m > 1:
                zk[1:] = powers[1:m, None] * z0 + acc[:-1] / powers[m - 1 : 0 : -1][: m - 1, None]
            zs[start : start + m] = zk
            z0 = a * zk[-1] + (1.0 - a) * blk[-1]
        self.z = z0.tolist()
        return self.gain * (x - zs)

    def gain_at(self, freq_hz: float, period_s: float) -> complex:
        """Discrete frequency response at ``freq_hz`` (velocity per unit position amplitude)."""
        zinv = complex(math.cos(2 * math.pi * freq_hz * period_s),
                       -math.sin(2 * math.pi * freq_hz * period_s))
        return self.gain * (1 - zinv) / (1 - self.a * zinv)
