"""The teleop chain's stages over whole movements at once, for ``tracechain.TraceChain``
(the simulation driver's fast path).

The same stages as the 1 kHz ``TeleopLoop`` (mapping with bumpless blend -> velocity
approximator -> safety -> IK_phi_theta -> simulated robot), over arrays of ticks: the
stateless ones (IK, mappings, forward kinematics) as numpy batches, the robot side
(velocity approximator -> safety limiter -> transmission -> PD + friction dynamics ->
forward kinematics -> proximity switches) tick by tick in one compiled loop,
``kernels.robot_ticks``, which inlines each stage's one implementation (``batak.teleop``'s
``filters``, ``safety``, ``transmission``, ``robot_sim``; ``batak.board.proximity``). A
chunk with a non-finite command or under an e-stop runs the same stages one after the
other, with the real ``SafetyLayer.filter`` where it must (``RobotSide.staged``).

Everything is kept per tick in a sliding window, so the trace can be cut at any future tick
and recomputed from there when the subject changes its plan (a new stroke).
"""

from __future__ import annotations

import math

import numpy as np

from batak.board import proximity
from batak.sim import kernels
from batak.teleop import arm
from batak.teleop.filters import FilterTerms, approximate_rows
from batak.teleop.robot_sim import RobotTerms, integrate
from batak.teleop.safety import SafetyLayer


def safety_batch(layer: SafetyLayer, t: np.ndarray, cmd: np.ndarray, tdot: np.ndarray):
    """What ``layer.filter`` gives tick by tick, its limiter compiled (``kernels.limit_run``).

    Returns (theta (N, 4), theta_dot (N, 4), flags (N,), v_prev after each tick (N, 4)) and
    leaves ``layer`` in the state the sequential filter would. In simulation every command
    is fresh; a tick off that path (a non-finite command, an e-stop) runs the real
    ``filter``, and the compiled limiter takes over again after it.
    """
    n = len(cmd)
    out_th, out_td = np.empty((n, 4)), np.empty((n, 4))
    flags = np.zeros(n, np.uint32)
    vprev = np.empty((n, 4))
    cmd = np.ascontiguousarray(cmd, float)
    tdot = np.ascontiguousarray(tdot, float)
    p = 0
    while p < n:
        j = p
        if not layer.estopped:
            prev, vp = np.array(layer.prev, float), np.array(layer.v_prev, float)
            j = kernels.limit_run(layer.terms, cmd, tdot, p, prev, vp, out_th, out_td, flags,
                                  vprev)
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

    def __init__(self, rig, layer: SafetyLayer, robot: RobotTerms, approximator: FilterTerms,
                 z, phi, v) -> None:
        self.rig, self.layer, self.robot, self.approximator = rig, layer, robot, approximator
        self.tr = rig.transmission
        self.z, self.phi, self.v = (np.array(x, dtype=float) for x in (z, phi, v))
        g = rig.robot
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
            done = kernels.robot_ticks(
                cmd, self.z, self.approximator, prev, vp, layer.terms, self.tr.terms, self.phi,
                self.v, self.robot, self._geom, np.ascontiguousarray(targets, float),
                np.ascontiguousarray(radii, float),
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
        cmd = np.ascontiguousarray(cmd, dtype=float)
        tdot, z_before = approximate_rows(self.approximator, self.z, cmd)
        theta, theta_dot, flags, vprev = safety_batch(self.layer, t, cmd, tdot)
        pc = self.tr.phi_from_theta_batch(theta)
        pdc = self.tr.phi_dot_from_theta_dot_batch(theta_dot)
        phis, vs = integrate(self.robot, self.phi, self.v, pc, pdc)
        n = len(cmd)
        self.phi, self.v = phis[n].copy(), vs[n].copy()
        ree = arm.end_effector_batch(self.rig.robot, self.tr.theta_from_phi_batch(phis[:n]))
        return {"tdot": tdot, "z": z_before, "cmd": theta, "theta_dot": theta_dot,
                "vprev": vprev, "robot_ee": ree, "flags": flags, "phi": phis, "v": vs,
                "inside": inside_targets(targets, radii, ree)}


def inside_targets(positions: np.ndarray, radii_mm: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The board's proximity rule (``board.proximity``) over (N, 3) positions: (N, 6) bool."""
    return proximity.inside_rows(np.ascontiguousarray(positions, float),
                                 np.ascontiguousarray(radii_mm, float),
                                 np.ascontiguousarray(p, float))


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


__all__ = ["RobotSide", "inside_targets", "safety_batch", "switch_edges"]
