"""The 9-DoF motion-capture linkage: encoder readings q1..q7 -> theta_H, and back.

Seven joints carry magnetic encoders; the two DoFs at the forearm cuff are unsensed. q1..q5 form a
serial chain whose end frame is the deltoid frame, so R_HOD(q1..q5) = R_base * prod_k
Rot(a_k, q_k) * R_cuff (rig data: axes, base and cuff mountings). theta_H1, theta_H2 are the
least-squares solution of Rz(theta_H1) Rx(-theta_H2) = R_HOD (``rotations.angles_from_rotation``);
q6 and q7 are aligned with the human's pitch and elbow axes, so theta_H3 = q6, theta_H4 = q7.

Encoders report raw angles; calibrated joint angles are q = sign * (raw - zero), wrapped to
(-pi, pi]. The chain has five joints for a two-parameter orientation family, so its inverse
(``inverse``: theta_H -> q, for simulated pilots that drive the real chain) is redundant: it is
solved by damped least squares on SO(3) with the nullspace pulled to the rig's nominal posture,
warm-startable along a trajectory, and vectorised over N samples.

What the linkage's D frame is, for a given arm pose, is its mechanism's business, not eq. 1's. The
pitch encoder q6 is aligned with the human's pitch axis n, so the D frame always holds n; its twist
about n is set by the shoulder gimbal (``GIMBALS``). With a yaw-over-roll gimbal (the topological
arm's own order) the D frame is Rz(theta_H1) Rx(-theta_H2) and eq. 1 is exact. With a
roll-over-yaw gimbal, Rx(-b) Rz(a), the frame is twisted about n by c (zero when theta_H1 = 0 or
theta_H2 = 0, growing with both); q6 reads the upper arm against the twisted frame, so theta_H3 =
q6 = theta_3 + c, and eq. 1's least-squares fit spreads the rest of the twist into theta_H1 and
theta_H2. That is the paper's "linkage capturing theta_H3 more sensitively when theta_H2 is large"
(``encoder_angles``; batak/teleop/OFFSETS.md has the numbers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from batak.teleop.rotations import (
    angles_from_rotation,
    rotation_about,
    rotation_from_angles,
    rotation_from_rpy,
    rx,
    rz,
    so3_log,
)

_TWO_PI = 2.0 * math.pi

GIMBALS = ("yaw_roll", "roll_yaw")
"""Shoulder gimbal orders of a linkage: which D frame it takes for the arm's pitch axis n."""


def d_frame(theta, gimbal: str = "yaw_roll"):
    """The linkage's D frame (N, 3, 3) and its twist about the pitch axis c (N,) for arm poses
    theta (N, >=2), the pitch axis being the arm's n = Rz(t1) Rx(-t2) (0, -1, 0) either way.

    ``yaw_roll``: Rz(t1) Rx(-t2), c = 0 (eq. 1's assumption). ``roll_yaw``: Rx(-b) Rz(a) with
    the same n, i.e. sin a = cos t2 sin t1, tan b = tan t2 / cos t1.
    """
    th = np.atleast_2d(np.asarray(theta, dtype=float))
    t1, t2 = th[:, 0], th[:, 1]
    ideal = rotation_from_angles(t1, t2)
    if gimbal == "yaw_roll":
        return ideal, np.zeros(len(th))
    if gimbal != "roll_yaw":
        raise ValueError(f"unknown gimbal {gimbal!r}; allowed: {', '.join(GIMBALS)}")
    a = np.arcsin(np.clip(np.cos(t2) * np.sin(t1), -1.0, 1.0))
    b = np.arctan2(np.sin(t2), np.cos(t2) * np.cos(t1))
    frame = rx(-b) @ rz(a)
    rel = np.swapaxes(ideal, -1, -2) @ frame  # Ry(c): a twist about the shared y axis (-n)
    return frame, np.arctan2(rel[:, 0, 2], rel[:, 0, 0])


def wrap(a):
    """Angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), _TWO_PI)


@dataclass(frozen=True)
class Linkage:
    axes: tuple[tuple[float, float, float], ...]  # five unit axes
    signs: tuple[float, ...]  # seven encoder signs
    zeros: tuple[float, ...]  # seven encoder zeros (rad)
    nominal: tuple[float, ...]  # seven nominal joint angles (rad)
    base_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    cuff_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    counts_per_rev: int = 16384

    @property
    def R_base(self) -> np.ndarray:
        return rotation_from_rpy(self.base_rpy)

    @property
    def R_cuff(self) -> np.ndarray:
        return rotation_from_rpy(self.cuff_rpy)

    # ------------------------------------------------------------------ encoders
    def q_from_raw(self, raw):
        """Calibrated joint angles (..., 7) from raw encoder angles (rad)."""
        return wrap(np.asarray(self.signs)
                    * (np.asarray(raw, dtype=float) - np.asarray(self.zeros)))

    def raw_from_q(self, q):
        return np.mod(np.asarray(q, dtype=float) * np.asarray(self.signs)
                      + np.asarray(self.zeros), _TWO_PI)

    def q_from_counts(self, counts):
        return self.q_from_raw(np.asarray(counts, dtype=float) * (_TWO_PI / self.counts_per_rev))

    def counts_from_q(self, q):
        c = np.rint(self.raw_from_q(q) * (self.counts_per_rev / _TWO_PI)).astype(np.int64)
        return np.mod(c, self.counts_per_rev)

    # ------------------------------------------------------------------ kinematics
    def _chain(self, q5):
        """R_HOD and the world axes of the five joints for q (..., 5)."""
        q5 = np.asarray(q5, dtype=float)
        R = np.broadcast_to(self.R_base, (*q5.shape[:-1], 3, 3))
        axes = []
        for k in range(5):
            a = np.asarray(self.axes[k], dtype=float)
            axes.append(R @ a)
            R = R @ rotation_about(a, q5[..., k])
        return R @ self.R_cuff, np.stack(axes, axis=-2)

    def r_hod(self, q):
        """Deltoid orientation R_HOD(q1..q5) for q (..., >=5)."""
        return self._chain(np.asarray(q, dtype=float)[..., :5])[0]

    def theta_h(self, q):
        """theta_H (..., 4) from calibrated joint angles q (..., 7) (paper eq. 1)."""
        q = np.asarray(q, dtype=float)
        a, b = angles_from_rotation(self.r_hod(q))
        return np.stack([a, b, q[..., 5], q[..., 6]], axis=-1)

    def theta_h_from_counts(self, counts):
        return self.theta_h(self.q_from_counts(counts))

    def inverse(self, theta_h, q0=None, iterations: int = 25, tol: float = 1e-12, target=None):
        """Joint angles q (..., 7) whose forward kinematics give theta_H (..., 4) exactly.

        ``q0`` (same leading shape) warm-starts the solver, e.g. with the previous sample of a
        trajectory; by default it starts at the nominal posture with q1, q2 = theta_H1, theta_H2.
        ``target`` (..., 3, 3): the D frame to reach instead of Rz(theta_H1) Rx(-theta_H2).
        """
        th = np.asarray(theta_h, dtype=float)
        single = th.ndim == 1
        th = np.atleast_2d(th)
        target = (rotation_from_angles(th[:, 0], th[:, 1]) if target is None
                  else np.asarray(target, dtype=float).reshape(-1, 3, 3))
        nom = np.asarray(self.nominal[:5], dtype=float)
        if q0 is None:
            q = np.broadcast_to(nom, (len(th), 5)).copy()
        else:
            q = np.atleast_2d(np.asarray(q0, dtype=float))[:, :5].copy()
        lam2 = 1e-6
        eye3 = np.eye(3)
        polish = min(6, iterations // 2)
        for it in range(iterations):
            R, axes = self._chain(q)
            e = so3_log(target @ np.swapaxes(R, -1, -2))
            # The nullspace pull is second-order in the orientation; the last steps go without it.
            k_null = 0.5 if it < iterations - polish else 0.0
            if k_null == 0.0 and np.max(np.abs(e)) < tol:
                break
            J = np.swapaxes(axes, -1, -2)  # (N, 3, 5)
            JT = axes  # (N, 5, 3)
            A = J @ JT + lam2 * eye3
            Jpinv = JT @ np.linalg.inv(A)  # (N, 5, 3)
            dq = (Jpinv @ e[..., None])[..., 0]
            null = np.eye(5) - Jpinv @ J
            dq += (null @ (k_null * (nom - q))[..., None])[..., 0]
            q = q + dq
        out = np.concatenate([wrap(q), th[:, 2:4]], axis=-1)
        return out[0] if single else out

    def inverse_trajectory(self, theta_h):
        """``inverse`` along a trajectory (N, 4), each sample warm-started from the previous one."""
        th = np.asarray(theta_h, dtype=float)
        out = np.empty((len(th), 7))
        q = None
        for k in range(len(th)):
            q = self.inverse(th[k], q0=q, iterations=10 if q is not None else 25)
            out[k] = q
        return out

    def encoder_angles(self, theta, gimbal: str = "yaw_roll"):
        """What the linkage's encoders read (calibrated q, (N, 7)) while the arm moves through
        the topological poses theta (N, 4): q1..q5 hold the gimbal's D frame (``d_frame``), q6 the
        pitch against it (theta_3 + c), q7 the elbow. ``theta_h`` of these is what eq. 1 makes
        of the movement."""
        th = np.atleast_2d(np.asarray(theta, dtype=float))
        frames, twist = d_frame(th, gimbal)
        q = self.inverse(th, target=frames)  # every sample from the nominal posture
        q[:, 5] = wrap(th[:, 2] + twist)
        return q
