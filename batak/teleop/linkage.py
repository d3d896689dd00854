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
    so3_log,
)

_TWO_PI = 2.0 * math.pi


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

    def inverse(self, theta_h, q0=None, iterations: int = 25, tol: float = 1e-12):
        """Joint angles q (..., 7) whose forward kinematics give theta_H (..., 4) exactly.

        ``q0`` (same leading shape) warm-starts the solver, e.g. with the previous sample of a
        trajectory; by default it starts at the nominal posture with q1, q2 = theta_H1, theta_H2.
        """
        th = np.asarray(theta_h, dtype=float)
        single = th.ndim == 1
        th = np.atleast_2d(th)
        target = rotation_from_angles(th[:, 0], th[:, 1])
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
