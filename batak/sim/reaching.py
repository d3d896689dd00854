"""Reaching: minimum-jerk paths, Fitts' law durations, sphere entry times.

A punch from the start point to the target is modelled as a minimum-jerk movement
x(s) = x0 + D (10 s^3 - 15 s^4 + 6 s^5), s = t / T, whose duration T follows Fitts'
law. The proximity switch fires when the fist first comes within its detection
distance r of the target, so the hit time is the first t with |x(t) - c| <= r. A
straight path is traversed monotonically, so this reduces to a quadratic in the path
fraction u and one monotone quintic u(s) = u*, solved by bisection to 1e-12 of T:
the fast path and a 1 kHz (or 1 MHz) stepwise check agree, and
``first_sample_inside`` makes them agree sample for sample.

A path may also be curved (``via``: its points at equal steps of the path fraction u,
joined by a cubic spline) with the same minimum-jerk timing along it: a teleoperator's
fist whose mapped robot end-effector moves straight (``batak.sim.behaviour``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

PEAK_SPEED_FACTOR = 1.875
"""Minimum-jerk peak speed is 1.875 D / T, reached at s = 1/2."""


def as_point(p, name: str = "point") -> np.ndarray:
    """A finite 3-vector of floats, checked once at the boundary."""
    a = np.asarray(p, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers (metres), got {p!r}")
    return a


def min_jerk_shape(s):
    """Path fraction u(s) = 10 s^3 - 15 s^4 + 6 s^5 for s in [0, 1] (clamped outside)."""
    s = np.minimum(np.maximum(s, 0.0), 1.0)  # np.clip's values at a fraction of its cost
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))  # s * s * s: ** 3 is a pow() call


def min_jerk_shape_rate(s):
    """du/ds = 30 s^2 (1 - s)^2 (zero outside [0, 1])."""
    s = np.asarray(s, dtype=float)
    inside = (s >= 0.0) & (s <= 1.0)
    return np.where(inside, 30.0 * s**2 * (1.0 - s) ** 2, 0.0)


def fitts_duration(distance_m: float, width_m: float, a_s: float, b_s_per_bit: float) -> float:
    """Fitts' law (Shannon form) MT = a + b log2(D/W + 1), seconds."""
    if distance_m < 0 or width_m <= 0:
        raise ValueError(
            f"Fitts needs distance >= 0 and width > 0, got D={distance_m}, W={width_m}"
        )
    return a_s + b_s_per_bit * math.log2(distance_m / width_m + 1.0)


def _invert_shape(u_target: float) -> float:
    """The s in [0, 1] with u(s) = u_target; u is strictly increasing, so bisection."""
    if u_target <= 0.0:
        return 0.0
    if u_target >= 1.0:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(60):  # 2^-60: far below a microsecond for any human movement
        mid = 0.5 * (lo + hi)
        # min_jerk_shape(mid) in float arithmetic (same operations, same bits, no numpy
        # call per step); mid is in (0, 1), so the clamp is a no-op
        if mid * mid * mid * (10.0 + mid * (-15.0 + 6.0 * mid)) < u_target:
            lo = mid
        else:
            hi = mid
    return hi


def inside_sphere(position, center, radius_m: float) -> bool | np.ndarray:
    """The proximity rule shared by the fast path and any stepwise loop: |x - c| <= r."""
    d = np.asarray(position, dtype=float) - np.asarray(center, dtype=float)
    return np.sum(d * d, axis=-1) <= radius_m * radius_m


ENTRY_GRID = 128
"""Steps of the path fraction at which a curved path is searched for its first entry into a
sphere, before bisection: finer than any sphere the path could cross between two steps."""


@dataclass(frozen=True, eq=False)
class MinJerkPath:
    """A minimum-jerk movement from ``start`` to ``end`` taking ``duration_s``: straight, or
    along the curve through ``via`` ((K + 1, 3) points at u = 0, 1/K, .., 1, first and last
    ``start`` and ``end``; a cubic spline in u between them).

    Time t is measured from movement onset; before onset the point is at ``start``,
    after ``duration_s`` it rests at ``end``.
    """

    start: np.ndarray
    end: np.ndarray
    duration_s: float
    via: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", as_point(self.start, "start"))
        object.__setattr__(self, "end", as_point(self.end, "end"))
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise ValueError(f"duration_s must be positive, got {self.duration_s}")
        if self.via is not None:
            via = np.array(self.via, dtype=float)
            if via.ndim != 2 or via.shape[1] != 3 or len(via) < 3 or \
                    not np.all(np.isfinite(via)):
                raise ValueError(f"via must be (K + 1, 3) finite points, K >= 2, got {via.shape}")
            if not (np.array_equal(via[0], self.start) and np.array_equal(via[-1], self.end)):
                raise ValueError("via must begin at start and end at end")
            object.__setattr__(self, "via", via)
            object.__setattr__(self, "_curve",
                               CubicSpline(np.linspace(0.0, 1.0, len(via)), via, axis=0))

    def timed(self, duration_s: float) -> MinJerkPath:
        """The same path taking ``duration_s``."""
        return MinJerkPath(self.start, self.end, duration_s, self.via)

    def along(self, u):
        """Point(s) at path fraction(s) u in [0, 1]: (3,) or (len(u), 3)."""
        u = np.asarray(u, dtype=float)
        if self.via is None:
            return self.start + np.multiply.outer(u, self.displacement)
        out = self._curve(u)
        # the ends exactly (a spline's value at a knot is its polynomial's, within rounding)
        return np.where((u <= 0.0)[..., None], self.start,
                        np.where((u >= 1.0)[..., None], self.end, out))

    @property
    def displacement(self) -> np.ndarray:
        return self.end - self.start

    @property
    def distance_m(self) -> float:
        return float(np.linalg.norm(self.displacement))

    @property
    def peak_speed(self) -> float:
        return PEAK_SPEED_FACTOR * self.distance_m / self.duration_s

    def position(self, t):
        """Position(s) at time(s) t (s from onset): shape (3,) or (len(t), 3)."""
        return self.along(min_jerk_shape(np.asarray(t, dtype=float) / self.duration_s))

    def velocity(self, t):
        """Velocity (m/s) at time(s) t."""
        t = np.asarray(t, dtype=float)
        du = min_jerk_shape_rate(t / self.duration_s) / self.duration_s
        if self.via is None:
            return np.multiply.outer(du, self.displacement)
        tangent = self._curve(min_jerk_shape(t / self.duration_s), 1)
        return du[..., None] * tangent

    def sample_times(self, rate_hz: float, t0: float = 0.0) -> np.ndarray:
        """Loop tick times k / rate (absolute, in the caller's time base) covering the movement.

        ``t0`` is the onset in that time base; ticks run from the first at or after t0
        to the first at or after the end, so a 1 kHz loop sees exactly these samples.
        """
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        k0 = math.ceil(t0 * rate_hz - 1e-9)
        k1 = math.ceil((t0 + self.duration_s) * rate_hz - 1e-9)
        return np.arange(k0, k1 + 1) / rate_hz

    def sample(self, rate_hz: float, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The whole movement at a loop rate in one vectorised call: (times, positions (N, 3))."""
        times = self.sample_times(rate_hz, t0)
        return times, self.position(times - t0)

    def entry_time(self, center, radius_m: float) -> float | None:
        """First time after onset (s) with |x(t) - c| <= r, or None if the path never enters.

        |p + u d|^2 = r^2 with p = start - c, d = end - start is quadratic in u; the
        smaller root in [0, 1] is the entry fraction, then u(s) is inverted exactly. A
        curved path: the first of ENTRY_GRID steps of u inside, bisected to 1e-12 in u.
        """
        c = as_point(center, "center")
        if radius_m < 0:
            raise ValueError(f"radius_m must be >= 0, got {radius_m}")
        if self.via is not None:
            u = self._curved_entry(c, radius_m)
            return None if u is None else _invert_shape(u) * self.duration_s
        p = self.start - c
        d = self.displacement
        cc = float(p @ p) - radius_m * radius_m
        if cc <= 0.0:
            return 0.0
        aa = float(d @ d)
        bb = 2.0 * float(p @ d)
        if aa == 0.0:
            return None
        disc = bb * bb - 4.0 * aa * cc
        if disc < 0.0:
            return None
        # Numerically stable smaller root (cc > 0 means both roots share a sign).
        q = -0.5 * (bb + math.copysign(math.sqrt(disc), bb))
        roots = sorted(r for r in (q / aa, cc / q if q != 0.0 else math.inf) if math.isfinite(r))
        u = next((r for r in roots if 0.0 <= r <= 1.0), None)
        if u is None:
            return None
        return _invert_shape(u) * self.duration_s

    def _curved_entry(self, c: np.ndarray, radius_m: float) -> float | None:
        grid = np.linspace(0.0, 1.0, ENTRY_GRID + 1)
        inside = inside_sphere(self.along(grid), c, radius_m)
        if not inside.any():
            return None
        i = int(np.argmax(inside))
        if i == 0:
            return 0.0
        lo, hi = float(grid[i - 1]), float(grid[i])
        while hi - lo > 1e-12:
            mid = 0.5 * (lo + hi)
            if inside_sphere(self.along(mid), c, radius_m):
                hi = mid
            else:
                lo = mid
        return hi

    def first_sample_inside(
        self, center, radius_m: float, rate_hz: float, t0: float = 0.0
    ) -> float | None:
        """The first loop tick k/rate (caller's time base, onset at t0) whose sampled
        position is inside the sphere: what a stepwise loop at ``rate_hz`` would report.

        The analytic entry time picks the candidate tick; the neighbours are then
        checked with the same ``inside_sphere`` rule the stepwise loop uses, so both
        agree even when the entry falls within rounding of a tick.
        """
        te = self.entry_time(center, radius_m)
        if te is None:
            return None
        c = as_point(center, "center")
        k = math.ceil((t0 + te) * rate_hz)
        k_min = math.ceil(t0 * rate_hz - 1e-9)
        k = max(k, k_min)
        while k > k_min and inside_sphere(self.position((k - 1) / rate_hz - t0), c, radius_m):
            k -= 1
        for _ in range(3):
            if inside_sphere(self.position(k / rate_hz - t0), c, radius_m):
                return k / rate_hz
            k += 1
        return None  # grazing contact between ticks: a sampled loop never sees it
