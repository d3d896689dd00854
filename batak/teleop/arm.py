"""The topological arm model shared by the human and the robot (paper, "Topological Arm Model").

Frames (right arm; both systems use the same ones, only link lengths differ)::

             z (up)
             |     target board: vertical plane x = const, in front of the shoulder
             |    /
             O---------> x (forward, out toward the target plane)
            /|
   y (left)/ |  D = L1 * n     n = Rz(t1) Rx(-t2) (0,-1,0): lateral axis of the deltoid frame,
             |                 which is also the shoulder-pitch and elbow axis
             E                 E = D + Lu * (sin t3 x_D - cos t3 z_D)
              \\               W = E + Lf * (sin(t3+t4) x_D - cos(t3+t4) z_D)
               W (fist)

O is the shoulder (inertial origin). theta = (t1 yaw about z, t2 roll = abduction, t3 pitch =
flexion, t4 elbow flexion). R_OD = Rz(t1) Rx(-t2); its columns are x_D, y_D = -n, z_D. At theta = 0
the arm hangs straight down and D sits L1 to the right of O. t3 > 0 swings the arm forward, t2 > 0
raises it sideways, t4 > 0 bends the elbow (the human's branch). The *workplane* is the plane
through D spanned by x_D and z_D; it is perpendicular to OD, so every point W satisfies n . W = L1
and |W - D|^2 = |W|^2 - L1^2. That is why a 3-D target fixes the elbow angle and leaves one free
parameter, the swivel of the elbow about the line O-W.

Swivel angle: the angle of E about the axis w = W/|W|, measured from the downward direction
projected perpendicular to w (forward when w is vertical), positive by the right-hand rule about w.
Scalar functions use ``math`` (the 1 kHz loop); ``*_batch`` functions take (N, 4) / (N, 3) arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from batak.errors import ConfigError
from batak.jit import jit

_jit = jit
"""The scalar kinematics are compiled (``batak.jit``): the 1 kHz loop calls them one by
one, the batch forms loop over rows in compiled code, and both give the same bits. The
forward kinematics is one ``register_jitable`` core, ``arm_points``: compiled loops (the
simulation's kernels, the safety layer's limiter there) inline it, and ``_forward`` and
``end_effector_x`` are its compiled entries for interpreted callers."""

_EPS = 1e-9
_PITCH_LO = -0.5 * math.pi
"""Pitch angles are returned in [-pi/2, 3pi/2): extension to overhead flexion without a 2 pi
jump."""


@dataclass(frozen=True)
class ArmGeometry:
    """Link lengths (m): L1 = |OD|, upper arm |DE|, forearm |EW| (to the fist); elbow_max (rad)."""

    L1: float
    upper: float
    forearm: float
    elbow_max: float = math.pi

    def __post_init__(self) -> None:
        if not (self.L1 >= 0 and self.upper > 0 and self.forearm > 0):
            raise ConfigError(f"arm lengths must be L1 >= 0, upper > 0, forearm > 0; got {self}")
        if not 0 < self.elbow_max <= math.pi:
            raise ConfigError(f"elbow_max must be in (0, pi], got {self.elbow_max}")

    @property
    def length(self) -> float:
        """Arm length L = upper arm + forearm (the paper's L_i, used to nondimensionalise)."""
        return self.upper + self.forearm

    @property
    def reach_min(self) -> float:
        """Smallest D-W distance the elbow range allows (inner workplane boundary)."""
        u, f = self.upper, self.forearm
        return math.sqrt(max(u * u + f * f + 2 * u * f * math.cos(self.elbow_max), 0.0))

    @property
    def reach_max(self) -> float:
        return self.upper + self.forearm

    @classmethod
    def from_anthropometrics(
        cls, upper_arm_m: float, forearm_m: float, hand_m: float = 0.0,
        deltoid_offset_m: float = 0.05,
    ) -> ArmGeometry:
        """A human arm: the end-effector is the fist centre, half a hand beyond the wrist."""
        return cls(deltoid_offset_m, upper_arm_m, forearm_m + 0.5 * hand_m, math.radians(150.0))

    @classmethod
    def from_height(cls, height_m: float) -> ArmGeometry:
        """Segment lengths from stature with Winter's ratios (upper .186 H, forearm .146 H,
        hand .108 H)."""
        return cls.from_anthropometrics(
            0.186 * height_m, 0.146 * height_m, 0.108 * height_m, 0.03 * height_m
        )


# ---------------------------------------------------------------- scalar (math) kinematics


@register_jitable
def frame_vectors(t1: float, t2: float):
    """n (pitch axis, unit OD), x_D, z_D for yaw t1 and roll t2 (tuples)."""
    c1, s1, c2, s2 = math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2)
    return (c2 * s1, -c2 * c1, s2), (c1, s1, 0.0), (-s1 * s2, c1 * s2, c2)


def forward(geom: ArmGeometry, theta) -> tuple[tuple, tuple, tuple]:
    """Positions of D, E, W (tuples of 3) for joint angles theta (4)."""
    t1, t2, t3, t4 = theta
    return _forward(geom.L1, geom.upper, geom.forearm, float(t1), float(t2), float(t3),
                    float(t4))


@register_jitable
def arm_points(L1, Lu, Lf, t1, t2, t3, t4):
    """D, E, W (tuples of 3) for links L1, Lu, Lf and joint angles t1..t4: the one
    forward-kinematics formula."""
    n, xd, zd = frame_vectors(t1, t2)
    s3, c3 = math.sin(t3), math.cos(t3)
    s34, c34 = math.sin(t3 + t4), math.cos(t3 + t4)
    D = (L1 * n[0], L1 * n[1], L1 * n[2])
    E = (D[0] + Lu * (s3 * xd[0] - c3 * zd[0]), D[1] + Lu * (s3 * xd[1] - c3 * zd[1]),
         D[2] + Lu * (s3 * xd[2] - c3 * zd[2]))
    W = (E[0] + Lf * (s34 * xd[0] - c34 * zd[0]), E[1] + Lf * (s34 * xd[1] - c34 * zd[1]),
         E[2] + Lf * (s34 * xd[2] - c34 * zd[2]))
    return D, E, W


_forward = _jit(arm_points)
"""``arm_points`` compiled: one dispatch from the interpreter, not the interpreted formula."""


@_jit
def end_effector_x(L1, Lu, Lf, t1, t2, t3, t4):
    """x of W (forward, toward the target plane), what the safety layer's wall reads:
    compiled, since a dispatch costs the interpreted limiter less than the formula does."""
    return arm_points(L1, Lu, Lf, t1, t2, t3, t4)[2][0]


def end_effector(geom: ArmGeometry, theta) -> tuple[float, float, float]:
    return forward(geom, theta)[2]


def workplane_point(geom: ArmGeometry, t3: float, t4: float) -> tuple[float, float]:
    """p_DW in workplane coordinates (X along -z_D, Y along x_D): the planar 2-link FK."""
    Lu, Lf = geom.upper, geom.forearm
    return (
        Lu * math.cos(t3) + Lf * math.cos(t3 + t4),
        Lu * math.sin(t3) + Lf * math.sin(t3 + t4),
    )


def planar_ik(geom: ArmGeometry, X: float, Y: float, branch: float) -> tuple[float, float]:
    """(t3, t4) reaching (X, Y) in the workplane; out-of-reach points go to the nearest boundary.

    The distance is clamped into [reach_min, reach_max] keeping the direction, so the result is
    always finite; ``branch`` >= 0 gives t4 >= 0 (the human's elbow), < 0 the mirrored branch.
    """
    Lu, Lf = geom.upper, geom.forearm
    r = math.hypot(X, Y)
    r_c = min(max(r, geom.reach_min), geom.reach_max)
    c4 = (r_c * r_c - Lu * Lu - Lf * Lf) / (2.0 * Lu * Lf)
    t4 = math.acos(min(1.0, max(-1.0, c4)))
    if branch < 0:
        t4 = -t4
    t3 = math.atan2(Y, X) - math.atan2(Lf * math.sin(t4), Lu + Lf * math.cos(t4))
    return _wrap_pitch(t3), t4


@_jit
def _wrap_pitch(t3: float) -> float:
    return (t3 - _PITCH_LO) % (2.0 * math.pi) + _PITCH_LO


def swivel_basis(w):
    """Unit w and the reference pair (e1, e2) perpendicular to it used for the swivel angle."""
    return _swivel_basis(float(w[0]), float(w[1]), float(w[2]))


@_jit
def _swivel_basis(w0, w1, w2):
    w = (w0, w1, w2)
    wn = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if wn < _EPS:
        return (1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0), 0.0
    u = (w[0] / wn, w[1] / wn, w[2] / wn)
    ref = (0.0, 0.0, -1.0) if abs(u[2]) < 0.99 else (1.0, 0.0, 0.0)
    d = ref[0] * u[0] + ref[1] * u[1] + ref[2] * u[2]
    e1 = (ref[0] - d * u[0], ref[1] - d * u[1], ref[2] - d * u[2])
    en = math.sqrt(e1[0] ** 2 + e1[1] ** 2 + e1[2] ** 2)
    e1 = (e1[0] / en, e1[1] / en, e1[2] / en)
    e2 = (u[1] * e1[2] - u[2] * e1[1], u[2] * e1[0] - u[0] * e1[2], u[0] * e1[1] - u[1] * e1[0])
    return u, e1, e2, wn


def swivel_of(E, W) -> float:
    """Swivel angle of elbow E about the O-W axis (see the module docstring)."""
    _, e1, e2, _ = swivel_basis(W)
    return math.atan2(
        E[0] * e2[0] + E[1] * e2[1] + E[2] * e2[2], E[0] * e1[0] + E[1] * e1[1] + E[2] * e1[2]
    )


def swivel_angle(geom: ArmGeometry, theta) -> float:
    _, E, W = forward(geom, theta)
    return swivel_of(E, W)


def clamp_reach(geom: ArmGeometry, W):
    """Scale W along its direction into the reachable shell; returns (W, |W|, planar distance r)."""
    return _clamp_reach(geom.L1, geom.reach_min, geom.reach_max, float(W[0]), float(W[1]),
                        float(W[2]))


@_jit
def _clamp_reach(L1, reach_min, reach_max, w0, w1, w2):
    W = (w0, w1, w2)
    wn = math.sqrt(W[0] * W[0] + W[1] * W[1] + W[2] * W[2])
    r = math.sqrt(max(wn * wn - L1 * L1, 0.0))
    r_c = min(max(r, reach_min), reach_max)
    wn_c = math.sqrt(r_c * r_c + L1 * L1)
    if wn < _EPS:
        W, wn = (0.0, 0.0, -1.0), 1.0
    k = wn_c / wn
    return (W[0] * k, W[1] * k, W[2] * k), wn_c, r_c


def ik_position(geom: ArmGeometry, W, swivel: float, branch: float = 1.0, yaw_hint: float = 0.0):
    """Joint angles putting the end-effector at W (3) with the elbow at ``swivel``.

    The target is first clamped into the reachable shell (direction kept). The pitch axis n must
    lie on the cone n . w = L1/|W| about w; the elbow's swivel is the cone angle of n plus a shape
    offset psi0 that depends only on |W| and the link lengths (closed form below), so n follows from
    the requested swivel and t3, t4 from the planar IK in the resulting workplane. ``yaw_hint``
    picks the 2 pi branch of t1 nearest to it.
    """
    return _ik_position(geom.L1, geom.upper, geom.forearm, geom.reach_min, geom.reach_max,
                        float(W[0]), float(W[1]), float(W[2]), float(swivel), float(branch),
                        float(yaw_hint))


@_jit
def _ik_position(L1, Lu, Lf, reach_min, reach_max, w0, w1, w2, swivel, branch, yaw_hint):
    W, wn, r = _clamp_reach(L1, reach_min, reach_max, w0, w1, w2)
    u, e1, e2, _ = _swivel_basis(W[0], W[1], W[2])
    c4 = (r * r - Lu * Lu - Lf * Lf) / (2.0 * Lu * Lf)
    t4 = math.acos(min(1.0, max(-1.0, c4)))
    if branch < 0:
        t4 = -t4
    g = math.atan2(Lf * math.sin(t4), Lu + Lf * math.cos(t4))
    cb = L1 / wn
    sb = r / wn
    psi0 = math.atan2(Lu * math.sin(g), L1 * sb * (1.0 - Lu * math.cos(g) / r) if r > _EPS else 1.0)
    phi = swivel - psi0
    cp, sp = math.cos(phi), math.sin(phi)
    n = (cb * u[0] + sb * (cp * e1[0] + sp * e2[0]), cb * u[1] + sb * (cp * e1[1] + sp * e2[1]),
         cb * u[2] + sb * (cp * e1[2] + sp * e2[2]))
    t2 = math.asin(min(1.0, max(-1.0, n[2])))
    t1 = math.atan2(n[0], -n[1])
    t1 += 2.0 * math.pi * _round_half_even((yaw_hint - t1) / (2.0 * math.pi))
    _, xd, zd = frame_vectors(t1, t2)
    p = (W[0] - L1 * n[0], W[1] - L1 * n[1], W[2] - L1 * n[2])
    X = -(p[0] * zd[0] + p[1] * zd[1] + p[2] * zd[2])
    Y = p[0] * xd[0] + p[1] * xd[1] + p[2] * xd[2]
    t3 = _wrap_pitch(math.atan2(Y, X) - g)
    return (t1, t2, t3, t4)


@_jit
def _round_half_even(x: float) -> float:
    """Python's ``round(x)`` (ties to even), as a float."""
    f = math.floor(x)
    d = x - f
    if d > 0.5 or (d == 0.5 and f % 2.0 != 0.0):
        f += 1.0
    return f


def ik_fixed_roll(geom: ArmGeometry, W, roll: float, branch: float = 1.0, yaw_hint: float = 0.0):
    """Joint angles reaching W with the roll t2 held at ``roll`` (the paper's sweep experiment).

    n . W = L1 with n_z = sin(roll) gives A sin t1 + B cos t1 = C; the root nearest ``yaw_hint``
    is taken; if W cannot be reached at that roll, the closest yaw (the boundary) is used.
    """
    c2, s2 = math.cos(roll), math.sin(roll)
    A, B = c2 * W[0], -c2 * W[1]
    C = geom.L1 - s2 * W[2]
    R = math.hypot(A, B)
    delta = math.atan2(A, B)  # A sin t + B cos t = R cos(t - delta)
    ratio = min(1.0, max(-1.0, C / R)) if R > _EPS else 1.0
    off = math.acos(ratio)
    best = None
    for cand in (delta + off, delta - off):
        cand += 2.0 * math.pi * round((yaw_hint - cand) / (2.0 * math.pi))
        if best is None or abs(cand - yaw_hint) < abs(best - yaw_hint):
            best = cand
    t1 = best
    n, xd, zd = frame_vectors(t1, roll)
    L1 = geom.L1
    p = (W[0] - L1 * n[0], W[1] - L1 * n[1], W[2] - L1 * n[2])
    X = -(p[0] * zd[0] + p[1] * zd[1] + p[2] * zd[2])
    Y = p[0] * xd[0] + p[1] * xd[1] + p[2] * xd[2]
    t3, t4 = planar_ik(geom, X, Y, branch)
    return (t1, roll, t3, t4)


# ---------------------------------------------------------------- batch (numpy) kinematics


def frame_vectors_batch(t1, t2):
    """n, x_D, z_D for arrays of yaw and roll -> three (N, 3) arrays."""
    c1, s1, c2, s2 = np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2)
    z = np.zeros_like(c1)
    n = np.stack([c2 * s1, -c2 * c1, s2], axis=-1)
    xd = np.stack([c1, s1, z], axis=-1)
    zd = np.stack([-s1 * s2, c1 * s2, c2], axis=-1)
    return n, xd, zd


def forward_batch(geom: ArmGeometry, theta):
    """D, E, W as (N, 3) arrays for theta (N, 4)."""
    th = np.asarray(theta, dtype=float)
    t1, t2, t3, t4 = th[..., 0], th[..., 1], th[..., 2], th[..., 3]
    n, xd, zd = frame_vectors_batch(t1, t2)
    D = geom.L1 * n
    E = D + geom.upper * (np.sin(t3)[..., None] * xd - np.cos(t3)[..., None] * zd)
    t34 = t3 + t4
    W = E + geom.forearm * (np.sin(t34)[..., None] * xd - np.cos(t34)[..., None] * zd)
    return D, E, W


def end_effector_batch(geom: ArmGeometry, theta):
    """``end_effector`` over theta (N, 4) -> (N, 3): the scalar code, compiled, per row."""
    th = np.ascontiguousarray(theta, dtype=float)
    if th.ndim != 2:
        return forward_batch(geom, th)[2]
    return _end_effector_rows(geom.L1, geom.upper, geom.forearm, th)


@_jit
def _end_effector_rows(L1, Lu, Lf, th):  # pragma: no cover (compiled)
    out = np.empty((th.shape[0], 3))
    for k in range(th.shape[0]):
        if k and th[k, 0] == th[k - 1, 0] and th[k, 1] == th[k - 1, 1] \
                and th[k, 2] == th[k - 1, 2] and th[k, 3] == th[k - 1, 3]:
            out[k] = out[k - 1]  # a resting arm repeats its row: same input, same output
            continue
        W = _forward(L1, Lu, Lf, th[k, 0], th[k, 1], th[k, 2], th[k, 3])[2]
        out[k, 0], out[k, 1], out[k, 2] = W[0], W[1], W[2]
    return out


def jacobian(geom: ArmGeometry, theta):
    """dW/dtheta (..., 3, 4): yaw about z through O, roll about -x_D through O, pitch and elbow
    about n through D and E."""
    th = np.asarray(theta, dtype=float)
    n, xd, _ = frame_vectors_batch(th[..., 0], th[..., 1])
    _, E, W = forward_batch(geom, th)
    D = geom.L1 * n
    zhat = np.broadcast_to(np.array([0.0, 0.0, 1.0]), W.shape)
    cols = [np.cross(zhat, W), np.cross(-xd, W), np.cross(n, W - D), np.cross(n, W - E)]
    return np.stack(cols, axis=-1)


def planar_ik_batch(geom: ArmGeometry, X, Y, branch):
    """Vectorised ``planar_ik``; ``branch`` broadcastable sign array."""
    Lu, Lf = geom.upper, geom.forearm
    r = np.clip(np.hypot(X, Y), geom.reach_min, geom.reach_max)
    c4 = np.clip((r * r - Lu * Lu - Lf * Lf) / (2.0 * Lu * Lf), -1.0, 1.0)
    t4 = np.where(np.asarray(branch) < 0, -1.0, 1.0) * np.arccos(c4)
    t3 = np.arctan2(Y, X) - np.arctan2(Lf * np.sin(t4), Lu + Lf * np.cos(t4))
    return np.mod(t3 - _PITCH_LO, 2.0 * np.pi) + _PITCH_LO, t4


def swivel_basis_batch(W):
    W = np.asarray(W, dtype=float)
    wn = np.linalg.norm(W, axis=-1)
    degenerate = wn < _EPS
    u = np.where(degenerate[..., None], np.array([1.0, 0.0, 0.0]),
                 W / np.where(degenerate, 1.0, wn)[..., None])
    vertical = np.abs(u[..., 2]) >= 0.99
    ref = np.where(vertical[..., None], np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]))
    e1 = ref - np.sum(ref * u, axis=-1, keepdims=True) * u
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(u, e1)
    return u, e1, e2, wn


def swivel_angle_batch(geom: ArmGeometry, theta):
    _, E, W = forward_batch(geom, theta)
    _, e1, e2, _ = swivel_basis_batch(W)
    return np.arctan2(np.sum(E * e2, axis=-1), np.sum(E * e1, axis=-1))


def ik_position_batch(geom: ArmGeometry, W, swivel, branch=1.0, yaw_hint=0.0):
    """``ik_position`` over W (N, 3) with swivel, branch and yaw_hint per row or shared:
    the scalar code, compiled, per row (so the two agree to the bit)."""
    W = np.ascontiguousarray(W, dtype=float).reshape(-1, 3)
    n = len(W)
    # fresh writable arrays: a read-only view would be a second compiled signature
    sw, br, yh = (np.full(n, float(a)) if np.ndim(a) == 0
                  else np.array(np.broadcast_to(np.asarray(a, dtype=float), (n,)))
                  for a in (swivel, branch, yaw_hint))
    return _ik_position_rows(geom.L1, geom.upper, geom.forearm, geom.reach_min,
                             geom.reach_max, W, sw, br, yh)


@_jit
def _ik_position_rows(L1, Lu, Lf, reach_min, reach_max, W, swivel, branch, yaw_hint
                      ):  # pragma: no cover (compiled)
    out = np.empty((W.shape[0], 4))
    for k in range(W.shape[0]):
        if k and W[k, 0] == W[k - 1, 0] and W[k, 1] == W[k - 1, 1] and W[k, 2] == W[k - 1, 2] \
                and swivel[k] == swivel[k - 1] and branch[k] == branch[k - 1] \
                and yaw_hint[k] == yaw_hint[k - 1]:
            out[k] = out[k - 1]  # a resting arm repeats its row: same input, same output
            continue
        t = _ik_position(L1, Lu, Lf, reach_min, reach_max, W[k, 0], W[k, 1], W[k, 2],
                         swivel[k], branch[k], yaw_hint[k])
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = t[0], t[1], t[2], t[3]
    return out
