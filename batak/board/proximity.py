"""The proximity rule of the board's targets: a switch is closed while the striker is within
the target's detection distance of its centre.

One implementation, ``inside``: the virtual board runs it in the interpreter
(``VirtualBoard.effector``), compiled loops inline it (``inside_rows`` here, the simulation's
``batak.sim.kernels``). The distance is summed as ``np.linalg.norm`` sums it.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from batak.jit import jit


@register_jitable
def inside(positions, radii_mm, x, y, z, out):
    """Into ``out[i]``: whether (x, y, z) (m) is within ``radii_mm[i]`` (mm, inclusive) of
    target i's centre ``positions[i]`` (m)."""
    for i in range(len(radii_mm)):
        dx = positions[i][0] - x
        dy = positions[i][1] - y
        dz = positions[i][2] - z
        out[i] = math.sqrt(dx * dx + dy * dy + dz * dz) * 1000.0 <= radii_mm[i]


@jit
def inside_rows(positions, radii_mm, p):  # pragma: no cover (compiled)
    """``inside`` for every row of p (N, 3): (N, targets) bool."""
    out = np.empty((p.shape[0], radii_mm.shape[0]), np.bool_)
    for k in range(p.shape[0]):
        inside(positions, radii_mm, p[k, 0], p[k, 1], p[k, 2], out[k])
    return out


__all__ = ["inside", "inside_rows"]
