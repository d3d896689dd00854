"""Rotation matrices and the extraction of (theta_H1, theta_H2) from a measured orientation.

The paper defines the deltoid frame by ``Rz(theta_H1) Rx(-theta_H2) = R_HOD``. A real linkage
never gives a matrix exactly of that two-angle form (strap slip, encoder noise, misaligned axes), so
``angles_from_rotation`` returns the *least-squares* pair: the (a, b) that minimise the Frobenius
distance ``|R - Rz(a) Rx(-b)|``, equivalently maximise ``trace(R^T Rz(a) Rx(-b))``. The map
(a, b) -> Rz(a) Rx(-b) has rank 2 everywhere (column 0 depends on a alone), so there is no gimbal
lock in the family itself; the closed-form start below is well defined for any rotation and exact
coordinate ascent refines it. Every function accepts one matrix (3, 3) or a stack (..., 3, 3).
"""

from __future__ import annotations

import numpy as np

_ASCENT_ITERS = 6


def rx(angle):
    """Rotation about x by ``angle`` (scalar or array) -> (..., 3, 3)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((*a.shape, 3, 3))
    out[..., 0, 0] = 1.0
    out[..., 1, 1] = c
    out[..., 1, 2] = -s
    out[..., 2, 1] = s
    out[..., 2, 2] = c
    return out


def ry(angle):
    """Rotation about y by ``angle`` -> (..., 3, 3)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((*a.shape, 3, 3))
    out[..., 1, 1] = 1.0
    out[..., 0, 0] = c
    out[..., 0, 2] = s
    out[..., 2, 0] = -s
    out[..., 2, 2] = c
    return out


def rz(angle):
    """Rotation about z by ``angle`` -> (..., 3, 3)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((*a.shape, 3, 3))
    out[..., 2, 2] = 1.0
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    return out


def rotation_about(axis, angle):
    """Rodrigues: rotation by ``angle`` about the unit ``axis`` (3,) -> (..., 3, 3)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    a = np.asarray(angle, dtype=float)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    s = np.sin(a)[..., None, None]
    c = np.cos(a)[..., None, None]
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def rotation_from_rpy(rpy):
    """Fixed-axis roll, pitch, yaw (radians): Rz(yaw) Ry(pitch) Rx(roll); for rig mounting data."""
    r, p, y = (float(v) for v in rpy)
    return rz(y) @ ry(p) @ rx(r)


def rotation_from_angles(yaw, roll):
    """The deltoid orientation of the topological arm: ``Rz(yaw) Rx(-roll)`` (paper eq. 1)."""
    return rz(yaw) @ rx(-np.asarray(roll, dtype=float))


def angles_from_rotation(R):
    """Least-squares ``(yaw, roll)`` with ``Rz(yaw) Rx(-roll)`` closest to ``R`` (..., 3, 3).

    Start: yaw from column 0 (x_D = (cos a, sin a, 0)), roll from row 2 ((0, -sin b, cos b)); both
    exact for matrices of the family. Then alternate the exact one-dimensional maximisers of the
    trace, which never decrease it and keep an exact input exact. atan2(0, 0) = 0, so no NaN.
    """
    R = np.asarray(R, dtype=float)
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r21, r22 = R[..., 2, 1], R[..., 2, 2]
    a = np.arctan2(r10, r00)
    b = np.arctan2(-r21, r22)
    for _ in range(_ASCENT_ITERS):
        cb, sb = np.cos(b), np.sin(b)
        a = np.arctan2(r10 - r01 * cb - r02 * sb, r00 + r11 * cb + r12 * sb)
        ca, sa = np.cos(a), np.sin(a)
        b = np.arctan2(r12 * ca - r02 * sa - r21, r11 * ca - r01 * sa + r22)
    return a, b


def projection_residual(R):
    """Frobenius distance from ``R`` to its projection; large values flag a slipped strap."""
    a, b = angles_from_rotation(R)
    return np.linalg.norm(np.asarray(R) - rotation_from_angles(a, b), axis=(-2, -1))


def so3_log(R):
    """Rotation vector (axis * angle) of R (..., 3, 3); robust near 0 and near pi."""
    R = np.asarray(R, dtype=float)
    cos_t = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos_t)
    w = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin_t = np.sin(theta)
    small = sin_t < 1e-6
    scale = np.where(small, 0.5, theta / (2.0 * np.where(small, 1.0, sin_t)))
    out = w * scale[..., None]
    near_pi = small & (cos_t < 0.0)
    if np.any(near_pi):
        # Near pi the antisymmetric part vanishes: take the axis from the symmetric part.
        B = (R[near_pi] + np.eye(3)) / 2.0
        idx = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        col = np.take_along_axis(B, idx[:, None, None].repeat(3, axis=1), axis=2)[..., 0]
        axis = col / np.linalg.norm(col, axis=-1, keepdims=True)
        out[near_pi] = axis * theta[near_pi][..., None]
    return out
