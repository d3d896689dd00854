"""The teleop chain for whole movements at once: the simulation driver's fast path.

The same stages as the 1 kHz ``TeleopLoop`` (mapping with bumpless blend -> velocity
approximator -> safety -> IK_phi_theta -> simulated robot), evaluated over arrays of ticks:

* stateless stages (IK, mappings, transmission, forward kinematics) are numpy batches;
* the velocity approximator is its exact linear recursion run by ``scipy.signal.lfilter``;
* the safety layer is checked in batch for "passes untouched" and the real ``SafetyLayer``
  runs, step by step, only on the ticks where it intervenes;
* the robot's PD + friction dynamics (nonlinear, sequential) run per actuator in a tight
  scalar loop with the arithmetic of ``SimulatedRobot._substep``; stretches where an actuator
  sticks (friction holds it, which is most of the time at rest) are found in batch and skipped.

Everything is kept per tick in a sliding window, so the trace can be cut at any future tick
and recomputed from there when the subject changes its plan (a new stroke).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from batak.teleop import arm
from batak.teleop.safety import SafetyFlag, SafetyLayer

PASS_FLAGS = int(SafetyFlag.JOINT_LIMIT)
"""Flags the batch safety check can raise itself (a clamp); anything else runs the real layer."""
RESYNC_TICKS = 4
"""Clean ticks the real safety layer must see before the batch check takes over again."""


def phi_from_theta(tr, th: np.ndarray) -> np.ndarray:
    """``Transmission.phi_from_theta`` over (N, 4) with its scalar arithmetic (not a matmul)."""
    nd, s, o, ne, c = tr.differential_ratio, tr.signs, tr.offsets, tr.elbow_ratio, tr.elbow_coupling
    out = np.empty_like(th)
    out[:, 0] = s[0] * nd * (th[:, 0] + th[:, 1]) + o[0]
    out[:, 1] = s[1] * nd * (th[:, 0] - th[:, 1]) + o[1]
    out[:, 2] = s[2] * tr.pitch_ratio * th[:, 2] + o[2]
    out[:, 3] = s[3] * ne * (th[:, 3] + c * th[:, 2]) + o[3]
    return out


def phi_dot_from_theta_dot(tr, td: np.ndarray) -> np.ndarray:
    nd, s, ne, c = tr.differential_ratio, tr.signs, tr.elbow_ratio, tr.elbow_coupling
    out = np.empty_like(td)
    out[:, 0] = s[0] * nd * (td[:, 0] + td[:, 1])
    out[:, 1] = s[1] * nd * (td[:, 0] - td[:, 1])
    out[:, 2] = s[2] * tr.pitch_ratio * td[:, 2]
    out[:, 3] = s[3] * ne * (td[:, 3] + c * td[:, 2])
    return out


def theta_from_phi(tr, phi: np.ndarray) -> np.ndarray:
    nd, s, o = tr.differential_ratio, tr.signs, tr.offsets
    a = s[0] * (phi[:, 0] - o[0]) / nd
    b = s[1] * (phi[:, 1] - o[1]) / nd
    t3 = s[2] * (phi[:, 2] - o[2]) / tr.pitch_ratio
    t4 = s[3] * (phi[:, 3] - o[3]) / tr.elbow_ratio - tr.elbow_coupling * t3
    return np.stack([0.5 * (a + b), 0.5 * (a - b), t3, t4], axis=1)


class RobotIntegrator:
    """``SimulatedRobot``'s physics for arrays of held commands, one actuator at a time.

    The four actuators are independent (PD in actuator space, no coupling in the model), so
    each runs its own scalar recursion; an actuator at rest is checked in batch for how long
    friction keeps it stuck, and that stretch costs nothing.
    """

    def __init__(self, robot) -> None:
        ctl = robot.controller
        self.h = robot.h
        self.substeps = robot.substeps
        self.kp, self.kd = ctl.gains.kp, ctl.gains.kd
        acts = ctl.actuators
        self.lim = [a.torque_limit for a in acts]
        self.st = [a.stall_torque for a in acts]
        self.w0 = [a.no_load_speed for a in acts]
        self.J = [a.inertia for a in acts]
        self.b = [a.damping for a in acts]
        self.df = [self.h * a.coulomb / a.inertia for a in acts]

    def run(self, phi0, v0, pc: np.ndarray, pdc: np.ndarray):
        """States at the start of each of N periods and after the last: (N + 1, 4) twice."""
        n = len(pc)
        phis = np.empty((n + 1, 4))
        vs = np.empty((n + 1, 4))
        for i in range(4):
            p_out, v_out = self._one(i, float(phi0[i]), float(v0[i]), pc[:, i], pdc[:, i])
            phis[:, i] = p_out
            vs[:, i] = v_out
        return phis, vs

    def _stuck_until(self, i: int, phi: float, c: np.ndarray, cd: np.ndarray) -> int:
        """Periods from the start of ``c`` during which friction holds actuator i at ``phi``.

        At v = 0 one substep gives vf = h * tau / J with tau = clip(kp (c - phi) + kd cd);
        the actuator stays put exactly while |vf| <= h tau_c / J (the same test as the loop).
        """
        lo = max(-self.lim[i], self.st[i] * (-1.0 - 0.0))
        hi = min(self.lim[i], self.st[i] * (1.0 - 0.0))
        tau = self.kp[i] * (c - phi) + self.kd[i] * (cd - 0.0)
        tau = np.minimum(np.maximum(tau, lo), hi)
        vf = 0.0 + self.h * (tau - self.b[i] * 0.0) / self.J[i]
        moving = np.flatnonzero((vf > self.df[i]) | (vf < -self.df[i]))
        return int(moving[0]) if len(moving) else len(c)

    def _one(self, i, phi, v, c_arr, cd_arr):
        n = len(c_arr)
        c_l, cd_l = c_arr.tolist(), cd_arr.tolist()
        p_out = [0.0] * (n + 1)
        v_out = [0.0] * (n + 1)
        kp, kd, lim, st, w0 = self.kp[i], self.kd[i], self.lim[i], self.st[i], self.w0[i]
        J, b, df, h = self.J[i], self.b[i], self.df[i], self.h
        rk, nlim = range(self.substeps), -lim
        m = 0
        while m < n:
            if v == 0.0:
                run = self._stuck_until(i, phi, c_arr[m:], cd_arr[m:])
                if run:
                    for j in range(m, m + run):
                        p_out[j] = phi
                        v_out[j] = 0.0
                    m += run
                    continue
            p_out[m] = phi
            v_out[m] = v
            c, cd = c_l[m], cd_l[m]
            for _ in rk:
                # the arithmetic of PDController.torque + SimulatedRobot._substep, inlined
                # (comparisons instead of max/min: the same values, a third of the cost)
                tau = kp * (c - phi) + kd * (cd - v)
                w = v / w0
                lo = st * (-1.0 - w)
                if lo < nlim:
                    lo = nlim
                hi = st * (1.0 - w)
                if hi > lim:
                    hi = lim
                if tau < lo:
                    tau = lo
                if tau > hi:
                    tau = hi
                vf = v + h * (tau - b * v) / J
                v = vf - df if vf > df else (vf + df if vf < -df else 0.0)
                phi += h * v
            m += 1
        p_out[n] = phi
        v_out[n] = v
        return p_out, v_out


def wall_x_batch(robot: arm.ArmGeometry, th: np.ndarray) -> np.ndarray:
    """``SafetyLayer.wall_x`` over (N, 4)."""
    s1, c1 = np.sin(th[:, 0]), np.cos(th[:, 0])
    s2, c2 = np.sin(th[:, 1]), np.cos(th[:, 1])
    s3, c3 = np.sin(th[:, 2]), np.cos(th[:, 2])
    s34, c34 = np.sin(th[:, 2] + th[:, 3]), np.cos(th[:, 2] + th[:, 3])
    return (robot.L1 * c2 * s1 + robot.upper * (s3 * c1 + c3 * s1 * s2)
            + robot.forearm * (s34 * c1 + c34 * s1 * s2))


def safety_batch(layer: SafetyLayer, t: np.ndarray, cmd: np.ndarray, tdot: np.ndarray):
    """What ``layer.filter`` gives tick by tick, computed in batch wherever it passes.

    Returns (theta (N, 4), theta_dot (N, 4), flags (N,), v_prev after each tick (N, 4)) and
    leaves ``layer`` in the state the sequential filter would.
    """
    lim = layer.limits
    T = layer.T
    jmin, jmax = np.array(lim.joint_min), np.array(lim.joint_max)
    vmax = np.array(lim.velocity)
    dv = np.array(lim.acceleration) * T
    n = len(cmd)
    x = np.minimum(np.maximum(cmd, jmin), jmax)
    clamp = np.any((cmd < jmin) | (cmd > jmax), axis=1)
    td = np.minimum(np.maximum(tdot, -vmax), vmax)
    wall_bad = wall_x_batch(layer.robot, x) > layer.wall
    out_th, out_td = x.copy(), td.copy()
    flags = np.where(clamp, PASS_FLAGS, 0).astype(np.uint32)
    vprev = np.empty((n, 4))
    p = 0
    while p < n:
        prev = np.array(layer.prev)
        vp0 = np.array(layer.v_prev)
        xs = x[p:]
        prevs = np.vstack([prev[None], xs[:-1]])
        v = (xs - prevs) / T
        vps = np.vstack([vp0[None], v[:-1]])
        bad = np.any((np.abs(v) > vmax) | (np.abs(v - vps) > dv), axis=1) | wall_bad[p:]
        idx = np.flatnonzero(bad)
        j = p + (int(idx[0]) if len(idx) else len(xs))
        if j > p:
            vprev[p:j] = v[: j - p]
            layer.prev = x[j - 1].tolist()
            layer.v_prev = v[j - 1 - p].tolist()
            layer._active = int(flags[j - 1])
            layer.last_fresh_t = float(t[j - 1])
        if j >= n:
            break
        clean = 0
        k = j
        while k < n and clean < RESYNC_TICKS:
            th, tdd, f = layer.filter(float(t[k]), cmd[k].tolist(), tdot[k].tolist(), True)
            out_th[k], out_td[k], flags[k] = th, tdd, f
            vprev[k] = layer.v_prev
            clean = clean + 1 if not f & ~PASS_FLAGS else 0
            k += 1
        p = k
    return out_th, out_td, flags, vprev


class Blend:
    """``TeleopLoop``'s bumpless mapping switch over arrays: alpha rises by a step per tick
    (slower when the two commands are far apart), independent of alpha itself, so a cumsum."""

    def __init__(self, old, new, step: float, max_step: float, alpha: float = 0.0) -> None:
        self.old, self.new = old, new
        self.step, self.max_step = step, max_step
        self.alpha = alpha

    def commands(self, theta_h: np.ndarray):
        """Commands (N, 4), alpha before each tick (N,), and the tick where the blend ends."""
        a_cmd = self.old.command_batch(theta_h)
        b_cmd = self.new.command_batch(theta_h)
        gap = np.max(np.abs(b_cmd - a_cmd), axis=1)
        with np.errstate(divide="ignore"):
            step = np.where(gap * self.step <= self.max_step, self.step, self.max_step / gap)
        alpha_before = np.empty(len(gap))
        alpha = self.alpha
        # sequential sum to keep the loop's rounding (alpha = min(1, alpha + step))
        steps = step.tolist()
        end = len(gap)
        out = b_cmd.copy()
        for k, s in enumerate(steps):
            alpha_before[k] = alpha
            alpha = min(1.0, alpha + s)
            if alpha >= 1.0:
                end = k
                break
            out[k] = a_cmd[k] + alpha * (b_cmd[k] - a_cmd[k])
        alpha_before[end:] = 1.0
        self.alpha = alpha
        return out, alpha_before, end


def approximator_batch(a: float, gain: float, z0, x: np.ndarray):
    """Velocity approximator z[k+1] = a z[k] + (1 - a) x[k], v = gain (x - z).

    Returns (v, z before each tick, z after the last)."""
    z0 = np.asarray(z0, dtype=float)
    y, _ = lfilter([1.0 - a], [1.0, -a], x, axis=0, zi=(a * z0)[None, :])
    z_before = np.vstack([z0[None], y[:-1]])
    return gain * (x - z_before), z_before, y[-1].copy()


def inside_targets(positions: np.ndarray, radii_mm: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The virtual board's proximity rule over (N, 3) positions: (N, 6) bool."""
    d = np.linalg.norm(positions[None, :, :] - p[:, None, :], axis=2) * 1000.0
    return d <= radii_mm[None, :]


__all__ = ["Blend", "RobotIntegrator", "approximator_batch", "inside_targets", "math",
           "phi_dot_from_theta_dot", "phi_from_theta", "safety_batch", "theta_from_phi",
           "wall_x_batch"]
