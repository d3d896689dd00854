"""The teleop chain's stages over whole movements at once, for ``tracechain.TraceChain``
(the simulation driver's fast path).

The same stages as the 1 kHz ``TeleopLoop`` (mapping with bumpless blend -> velocity
approximator -> safety -> IK_phi_theta -> simulated robot), evaluated over arrays of ticks:

* stateless stages (IK, mappings, transmission, forward kinematics) are numpy batches;
* the robot side (velocity approximator -> safety limiter -> transmission -> PD + friction
  dynamics -> forward kinematics -> proximity switches) runs tick by tick in one compiled
  loop, ``kernels.robot_ticks``, with the stepwise code's arithmetic: its recursions and
  branches (clamps, friction) do not batch. A chunk with a non-finite command runs the same
  stages one after the other, with the real ``SafetyLayer.filter`` where it must
  (``RobotSide.staged``).

Shared with the stepwise reference (``stepchain``: the real ``TeleopLoop``, ``SafetyLayer``
and ``SimulatedRobot``): the mappings, IK and forward kinematics, the transmission's
formulas and the model's parameters. Not shared: the batch forms above, which restate the
loop's arithmetic (the velocity filter, the limiter, the robot's substep); the fast==stepwise
test in ``tests/simdriver`` checks them end to end, ``test_batchstages`` stage by stage.

Everything is kept per tick in a sliding window, so the trace can be cut at any future tick
and recomputed from there when the subject changes its plan (a new stroke).
"""

from __future__ import annotations

import math

import numpy as np

from batak.sim import kernels
from batak.teleop import arm
from batak.teleop.safety import SafetyLayer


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
    evaluates them), compiled by numba (``kernels.integrate``): IEEE double arithmetic in the same
    order as the Python code, no fast-math, so it is the stepwise robot to the last bit
    (``tests/simdriver/test_batchstages.py`` compares it with ``SimulatedRobot`` itself), at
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
        return kernels.integrate(np.asarray(phi0, float), np.asarray(v0, float),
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
            j = kernels.limit_run(cmd, tdot, p, prev, vp, consts, out_th, out_td, flags, vprev)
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


class RobotSide:
    """The robot half of the chain over a chunk of mapped commands, with its state.

    State: the approximator's z, the limiter (a private ``SafetyLayer``), the actuators'
    phi and v. ``run`` is the fused compiled loop; ``staged`` the same stages one by one
    (for chunks with a non-finite command, which the real ``filter`` must see).
    """

    def __init__(self, rig, layer: SafetyLayer, integrator: RobotIntegrator, a: float,
                 gain: float, z, phi, v) -> None:
        self.rig, self.layer, self.integrator = rig, layer, integrator
        self.tr = rig.transmission
        self.a, self.gain = a, gain
        self.z, self.phi, self.v = (np.array(x, dtype=float) for x in (z, phi, v))
        tr, lim, g = self.tr, layer.limits, rig.robot
        self._tr = np.array([tr.differential_ratio, *tr.signs, *tr.offsets, tr.pitch_ratio,
                             tr.elbow_ratio, tr.elbow_coupling], float)
        self._lim = np.array([*lim.joint_min, *lim.joint_max, *lim.velocity,
                              *lim.acceleration, layer.T, layer.wall, g.L1, g.upper,
                              g.forearm], float)
        self._geom = np.array([g.L1, g.upper, g.forearm], float)

    def run(self, t: np.ndarray, cmd: np.ndarray, targets: np.ndarray, radii: np.ndarray):
        """Outputs per tick (dict of arrays) for commands cmd (N, 4) at times t."""
        n = len(cmd)
        cmd = np.ascontiguousarray(cmd, dtype=float)
        o = {k: np.empty((n, w)) for k, w in (("tdot", 4), ("z", 4), ("cmd", 4),
                                               ("theta_dot", 4), ("vprev", 4),
                                               ("robot_ee", 3))}
        flags = np.zeros(n, np.uint32)
        phis, vs = np.empty((n + 1, 4)), np.empty((n + 1, 4))
        inside = np.empty((n, len(targets)), bool)
        layer = self.layer
        done = 0
        if not layer.estopped:
            prev, vp = np.array(layer.prev, float), np.array(layer.v_prev, float)
            it = self.integrator
            done = kernels.robot_ticks(
                cmd, self.z, self.a, self.gain, prev, vp, self._lim, self._tr, self.phi,
                self.v, it._params, it.h, it.substeps, self._geom,
                np.ascontiguousarray(targets, float), np.ascontiguousarray(radii, float),
                o["tdot"], o["z"], o["cmd"], o["theta_dot"], flags, o["vprev"], phis, vs,
                o["robot_ee"], inside)
            if done:
                layer.prev, layer.v_prev = prev.tolist(), vp.tolist()
                layer._active = int(flags[done - 1])
                layer.last_fresh_t = float(t[done - 1])
        if done < n:
            rest = self.staged(t[done:], cmd[done:], targets, radii)
            for key, arr in o.items():
                arr[done:] = rest[key]
            flags[done:], inside[done:] = rest["flags"], rest["inside"]
            phis[done:], vs[done:] = rest["phi"], rest["v"]
        o.update(flags=flags, inside=inside, phi=phis[:n], v=vs[:n])
        return o

    def staged(self, t: np.ndarray, cmd: np.ndarray, targets: np.ndarray, radii: np.ndarray):
        """The same as ``run``, stage by stage (``phi``/``v`` with the state after the last)."""
        tdot, z_before, self.z = approximator_batch(self.a, self.gain, self.z, cmd)
        theta, theta_dot, flags, vprev = safety_batch(self.layer, t, cmd, tdot)
        pc = phi_from_theta(self.tr, theta)
        pdc = phi_dot_from_theta_dot(self.tr, theta_dot)
        phis, vs = self.integrator.run(self.phi, self.v, pc, pdc)
        n = len(cmd)
        self.phi, self.v = phis[n].copy(), vs[n].copy()
        ree = arm.end_effector_batch(self.rig.robot, theta_from_phi(self.tr, phis[:n]))
        return {"tdot": tdot, "z": z_before, "cmd": theta, "theta_dot": theta_dot,
                "vprev": vprev, "robot_ee": ree, "flags": flags, "phi": phis, "v": vs,
                "inside": inside_targets(targets, radii, ree)}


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
    """``VelocityApproximator.update`` over the rows of x (its arithmetic, compiled).

    Returns (v, z before each tick, z after the last)."""
    z = np.array(z0, dtype=float)
    x = np.ascontiguousarray(x, dtype=float)
    v, zb = np.empty_like(x), np.empty_like(x)
    kernels.approximate(x, z, a, gain, v, zb)
    return v, zb, z


def inside_targets(positions: np.ndarray, radii_mm: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The virtual board's proximity rule (``VirtualBoard.effector``: the distance as
    ``np.linalg.norm`` sums it, in mm, ``<=`` the radius) over (N, 3) positions: (N, 6) bool."""
    return kernels.inside_rows(np.ascontiguousarray(positions, float),
                        np.ascontiguousarray(radii_mm, float), np.ascontiguousarray(p, float))


def switch_edges(board, k: int, rate: float, before: np.ndarray, inside: np.ndarray,
                 prev, cur) -> list[tuple[int, bool, int]]:
    """The proximity edges between tick k - 1 and tick k, each stamped when it happens.

    ``before``/``inside``: the switches at the two ticks; ``prev``/``cur``: the striker there
    (``prev`` None: no earlier tick, the edge is stamped at tick k). A real board samples its
    switches far faster than the chain's 1 kHz and stamps an edge in microseconds, so the
    moment is where the straight segment between the two positions crosses the detection
    sphere, rounded to the board's microsecond: (target, closed, board_us) in target order.
    """
    out = []
    t1 = k / rate
    for c in np.flatnonzero(before != inside).tolist():
        closed = bool(inside[c])
        frac = 1.0 if prev is None else crossing_fraction(
            prev, cur, board.positions[c], board.core.targets[c].proximity_mm / 1000.0, closed)
        out.append((c, closed, board.board_us(t1 - (1.0 - frac) / rate)))
    return out


def crossing_fraction(p0, p1, centre, radius_m: float, entering: bool) -> float:
    """Where (0..1] on the segment p0 -> p1 it enters (or leaves) the sphere: the root of
    |p0 + s (p1 - p0) - centre| = radius nearest the side it ends on."""
    a = np.asarray(p0, float) - np.asarray(centre, float)
    d = np.asarray(p1, float) - np.asarray(p0, float)
    qa, qb, qc = float(d @ d), 2.0 * float(a @ d), float(a @ a) - radius_m * radius_m
    disc = qb * qb - 4.0 * qa * qc
    if qa <= 0.0 or disc < 0.0:
        return 1.0
    root = math.sqrt(disc)
    s = (-qb - root) / (2.0 * qa) if entering else (-qb + root) / (2.0 * qa)
    return min(1.0, max(s, 1e-6))


__all__ = ["Blend", "RobotIntegrator", "RobotSide", "approximator_batch", "inside_targets",
           "phi_dot_from_theta_dot", "phi_from_theta", "safety_batch", "switch_edges",
           "theta_from_phi"]
