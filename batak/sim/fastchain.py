"""The teleop chain for whole movements at once: the simulation driver's fast path.

The same stages as the 1 kHz ``TeleopLoop`` (mapping with bumpless blend -> velocity
approximator -> safety -> IK_phi_theta -> simulated robot), evaluated over arrays of ticks:

* stateless stages (IK, mappings, transmission, forward kinematics) are numpy batches;
* the velocity approximator is its exact linear recursion run by ``scipy.signal.lfilter``;
* the safety layer's limiter (``SafetyLayer.limit``) runs tick by tick, compiled by numba
  (``_limit_run``, the same operations in the same order), the real ``filter`` for
  anything unusual (a non-finite command, an e-stop);
* the robot's PD + friction dynamics run the loop's own scalar recursion, compiled by
  numba (``RobotIntegrator``): clamps and friction are branches, which batches cannot be.

Shared with the stepwise reference (``stepchain``: the real ``TeleopLoop``, ``SafetyLayer``
and ``SimulatedRobot``): the mappings, IK and forward kinematics, the transmission's
formulas and the model's parameters. Not shared: the batch forms above, which restate the
loop's arithmetic (the velocity filter, the limiter, the robot's substep); the fast==stepwise
test in ``tests/simdriver`` checks them end to end, ``test_fastchain`` stage by stage.

Everything is kept per tick in a sliding window, so the trace can be cut at any future tick
and recomputed from there when the subject changes its plan (a new stroke).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.signal import lfilter

from batak.teleop import safety as safety_module
from batak.teleop.safety import SafetyLayer

_WALL_BISECT = safety_module._WALL_BISECT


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
    """``SimulatedRobot``'s physics for arrays of held commands.

    The loop's own scalar recursion (the arithmetic of ``PDController.torque`` +
    ``SimulatedRobot._substep``, substep by substep, clamps and Coulomb friction as the loop
    evaluates them), compiled by numba (``_integrate``): IEEE double arithmetic in the same
    order as the Python code, no fast-math, so it is the stepwise robot to the last bit
    (``tests/simdriver/test_fastchain.py`` compares it with ``SimulatedRobot`` itself), at
    a few nanoseconds a substep. An earlier version solved free stretches in batch with
    ``lfilter`` and ran the regime changes in Python: ~40 lines longer, ~1e-13 rad off,
    and mostly the per-regime overhead of numpy calls.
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
        self._params = np.array([self.kp, self.kd, self.lim, self.st, self.w0, self.J, self.b,
                                 self.df], dtype=float)

    def run(self, phi0, v0, pc: np.ndarray, pdc: np.ndarray):
        """States at the start of each of N periods and after the last: (N + 1, 4) twice."""
        return _integrate(np.asarray(phi0, float), np.asarray(v0, float),
                          np.ascontiguousarray(pc, float), np.ascontiguousarray(pdc, float),
                          self._params, self.h, self.substeps)

    def run_scalar(self, phi0, v0, pc: np.ndarray, pdc: np.ndarray):
        """The same recursion in plain Python (the reference ``run`` is tested against)."""
        n = len(pc)
        phis = np.empty((n + 1, 4))
        vs = np.empty((n + 1, 4))
        for i in range(4):
            phi, v = float(phi0[i]), float(v0[i])
            c_l, cd_l = pc[:, i].tolist(), pdc[:, i].tolist()
            p_out, v_out = [0.0] * (n + 1), [0.0] * (n + 1)
            for m in range(n):
                p_out[m], v_out[m] = phi, v
                phi, v = self._scalar_tick(i, phi, v, c_l[m], cd_l[m])
            p_out[n], v_out[n] = phi, v
            phis[:, i], vs[:, i] = p_out, v_out
        return phis, vs

    def _scalar_tick(self, i: int, phi: float, v: float, c: float, cd: float):
        """One control period of actuator i, substep by substep, as the stepwise robot."""
        kp, kd, lim, st, w0 = self.kp[i], self.kd[i], self.lim[i], self.st[i], self.w0[i]
        J, b, df, h = self.J[i], self.b[i], self.df[i], self.h
        nlim = -lim
        for _ in range(self.substeps):
            # the arithmetic of PDController.torque + SimulatedRobot._substep, inlined
            # (comparisons instead of max/min: the same values, a third of the cost)
            tau = kp * (c - phi) + kd * (cd - v)
            w = v / w0
            lo = st * (-1.0 - w)
            if lo < nlim:  # noqa: PLR1730 (faster than min/max, same values)
                lo = nlim
            hi = st * (1.0 - w)
            if hi > lim:  # noqa: PLR1730 (faster than min/max, same values)
                hi = lim
            if tau < lo:  # noqa: PLR1730 (faster than min/max, same values)
                tau = lo
            if tau > hi:  # noqa: PLR1730 (faster than min/max, same values)
                tau = hi
            vf = v + h * (tau - b * v) / J
            v = vf - df if vf > df else (vf + df if vf < -df else 0.0)
            phi += h * v
        return phi, v


@numba.njit(cache=True, nogil=True)
def _integrate(phi0, v0, pc, pdc, params, h, substeps):  # pragma: no cover (compiled)
    """``RobotIntegrator._scalar_tick`` over every tick and actuator (see there)."""
    n = pc.shape[0]
    phis = np.empty((n + 1, 4))
    vs = np.empty((n + 1, 4))
    for i in range(4):
        kp, kd, lim, st = params[0, i], params[1, i], params[2, i], params[3, i]
        w0, J, b, df = params[4, i], params[5, i], params[6, i], params[7, i]
        nlim = -lim
        phi, v = phi0[i], v0[i]
        for m in range(n):
            phis[m, i] = phi
            vs[m, i] = v
            c, cd = pc[m, i], pdc[m, i]
            for _ in range(substeps):
                tau = kp * (c - phi) + kd * (cd - v)
                w = v / w0
                lo = max(st * (-1.0 - w), nlim)
                hi = min(st * (1.0 - w), lim)
                tau = min(max(tau, lo), hi)
                vf = v + h * (tau - b * v) / J
                if vf > df:
                    v = vf - df
                elif vf < -df:
                    v = vf + df
                else:
                    v = 0.0
                phi += h * v
        phis[n, i] = phi
        vs[n, i] = v
    return phis, vs


def safety_batch(layer: SafetyLayer, t: np.ndarray, cmd: np.ndarray, tdot: np.ndarray):
    """What ``layer.filter`` gives tick by tick, with ``SafetyLayer.limit`` compiled.

    Returns (theta (N, 4), theta_dot (N, 4), flags (N,), v_prev after each tick (N, 4)) and
    leaves ``layer`` in the state the sequential filter would. In simulation every command
    is fresh; a tick off that path (a non-finite command, an e-stop) runs the real
    ``filter``, and the compiled limiter takes over again after it.
    """
    n = len(cmd)
    out_th, out_td = np.empty((n, 4)), np.empty((n, 4))
    flags = np.zeros(n, np.uint32)
    vprev = np.empty((n, 4))
    lim, g = layer.limits, layer.robot
    consts = np.array([*lim.joint_min, *lim.joint_max, *lim.velocity, *lim.acceleration,
                       layer.T, layer.wall, g.L1, g.upper, g.forearm], float)
    cmd = np.ascontiguousarray(cmd, float)
    tdot = np.ascontiguousarray(tdot, float)
    p = 0
    while p < n:
        j = p
        if not layer.estopped:
            prev, vp = np.array(layer.prev, float), np.array(layer.v_prev, float)
            j = _limit_run(cmd, tdot, p, prev, vp, consts, out_th, out_td, flags, vprev)
            if j > p:
                layer.prev, layer.v_prev = prev.tolist(), vp.tolist()
                layer._active = int(flags[j - 1])
                layer.last_fresh_t = float(t[j - 1])
        if j >= n:
            break
        th, tdd, f = layer.filter(float(t[j]), cmd[j].tolist(), tdot[j].tolist(), True)
        out_th[j], out_td[j], flags[j] = th, tdd, f
        vprev[j] = layer.v_prev
        p = j + 1
    return out_th, out_td, flags, vprev


@numba.njit(cache=True, nogil=True)
def _wall_x(c, L1, upper, forearm):  # pragma: no cover (compiled)
    """``SafetyLayer.wall_x``."""
    s1, c1 = math.sin(c[0]), math.cos(c[0])
    s2, c2 = math.sin(c[1]), math.cos(c[1])
    s3, c3 = math.sin(c[2]), math.cos(c[2])
    s34, c34 = math.sin(c[2] + c[3]), math.cos(c[2] + c[3])
    return (L1 * c2 * s1 + upper * (s3 * c1 + c3 * s1 * s2)
            + forearm * (s34 * c1 + c34 * s1 * s2))


@numba.njit(cache=True, nogil=True)
def _limit_run(cmd, tdot, p, prev, vp, k, out_th, out_td, flags, vprev):  # pragma: no cover
    """``SafetyLayer.limit`` (same operations, same order) from tick p on, until the end or
    a non-finite command (returned: the first tick not done). ``prev``/``vp`` are the
    limiter's state, updated in place; ``k`` its constants (see ``safety_batch``)."""
    n = cmd.shape[0]
    T, wall, L1, upper, forearm = k[16], k[17], k[18], k[19], k[20]
    cand = np.empty(4)
    td_out = np.empty(4)
    mixed = np.empty(4)
    for m in range(p, n):
        for i in range(4):
            if not (math.isfinite(cmd[m, i]) and math.isfinite(tdot[m, i])):
                return m
        f = 0
        for i in range(4):
            jmin, jmax, vmax, acc = k[i], k[4 + i], k[8 + i], k[12 + i]
            x = cmd[m, i]
            if x < jmin or x > jmax:
                f |= 2
                x = jmin if x < jmin else jmax
            e = x - prev[i]
            v = e / T
            dv = acc * T
            if abs(v) > vmax or abs(v - vp[i]) > dv:
                if abs(v) > vmax:
                    f |= 4
                brake = dv * (math.sqrt(0.25 + 2.0 * abs(e) / (dv * T)) - 0.5)
                mag = min(vmax, brake, abs(v))
                v_lim = math.copysign(mag, e)
                slowing = v_lim * vp[i] >= 0.0 and abs(v_lim) <= abs(vp[i])
                if not slowing and (v_lim > vp[i] + dv or v_lim < vp[i] - dv):
                    f |= 8
                    v_lim = vp[i] + dv if v_lim > vp[i] else vp[i] - dv
                v = v_lim
                x = prev[i] + v * T
            cand[i] = x
            td = tdot[m, i]
            td_out[i] = vmax if td > vmax else max(td, -vmax)
        if _wall_x(cand, L1, upper, forearm) > wall:
            f |= 16
            lo, hi = 0.0, 1.0
            if _wall_x(prev, L1, upper, forearm) > wall:
                hi = 0.0
            for _ in range(_WALL_BISECT if hi > 0 else 0):
                mid = 0.5 * (lo + hi)
                for i in range(4):
                    mixed[i] = prev[i] + mid * (cand[i] - prev[i])
                if _wall_x(mixed, L1, upper, forearm) > wall:
                    hi = mid
                else:
                    lo = mid
            for i in range(4):
                cand[i] = prev[i] + lo * (cand[i] - prev[i])
                td_out[i] = 0.0
        for i in range(4):
            vp[i] = (cand[i] - prev[i]) / T
            prev[i] = cand[i]
            out_th[m, i] = cand[i]
            out_td[m, i] = td_out[i]
            vprev[m, i] = vp[i]
        flags[m] = f
    return n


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
    """The virtual board's proximity rule (``VirtualBoard.effector``: the distance as
    ``np.linalg.norm`` sums it, in mm, ``<=`` the radius) over (N, 3) positions: (N, 6) bool."""
    return _inside_rows(np.ascontiguousarray(positions, float),
                        np.ascontiguousarray(radii_mm, float), np.ascontiguousarray(p, float))


@numba.njit(cache=True, nogil=True)
def _inside_rows(positions, radii_mm, p):  # pragma: no cover (compiled)
    n, m = p.shape[0], positions.shape[0]
    out = np.empty((n, m), np.bool_)
    for k in range(n):
        for i in range(m):
            dx = positions[i, 0] - p[k, 0]
            dy = positions[i, 1] - p[k, 1]
            dz = positions[i, 2] - p[k, 2]
            out[k, i] = math.sqrt(dx * dx + dy * dy + dz * dz) * 1000.0 <= radii_mm[i]
    return out


__all__ = ["Blend", "RobotIntegrator", "approximator_batch", "inside_targets",
           "phi_dot_from_theta_dot", "phi_from_theta", "safety_batch", "theta_from_phi"]
