"""Compiled loops of the fast path: the 1 kHz chain's scalar arithmetic, tick by tick.

Each function restates one stage of the stepwise loop with the same operations in the same
order (IEEE doubles, no fast-math), so it gives the stepwise code's bits:

* ``approximate``: ``VelocityApproximator.update``;
* ``limit_tick`` / ``limit_run``: ``SafetyLayer.limit`` (``wall_x`` is ``SafetyLayer.wall_x``);
* ``actuator_tick`` / ``integrate``: ``PDController.torque`` + ``SimulatedRobot._substep``;
* ``robot_ticks``: all of them and the robot's forward kinematics and the board's proximity
  rule, fused for a chunk of ticks (one call instead of a dozen numpy passes).

Constants travel as flat float arrays (layouts in ``batak.sim.batchstages``, which builds them).
``tests/simdriver/test_batchstages.py`` checks each stage against the code it restates.
"""

from __future__ import annotations

import math

import numpy as np

from batak.jit import jit
from batak.teleop import arm
from batak.teleop.safety import _WALL_BISECT

_jit = jit

# limiter constants k: joint_min[0:4], joint_max[4:8], velocity[8:12], acceleration[12:16],
# T 16, wall 17, robot L1 18, upper 19, forearm 20
# actuator params p (8, 4): kp, kd, torque limit, stall torque, no-load speed, J, b, df
# transmission tr: differential ratio 0, signs 1:5, offsets 5:9, pitch ratio 9,
# elbow ratio 10, elbow coupling 11


@_jit
def approximate(x, z, a, g, out_v, out_zb):  # pragma: no cover (compiled)
    """``VelocityApproximator.update`` over the rows of x; z (4) is updated in place."""
    for m in range(x.shape[0]):
        for i in range(4):
            out_zb[m, i] = z[i]
            e = x[m, i] - z[i]
            out_v[m, i] = g * e
            z[i] = x[m, i] - a * e


@_jit
def wall_x(c, L1, upper, forearm):  # pragma: no cover (compiled)
    """``SafetyLayer.wall_x``."""
    s1, c1 = math.sin(c[0]), math.cos(c[0])
    s2, c2 = math.sin(c[1]), math.cos(c[1])
    s3, c3 = math.sin(c[2]), math.cos(c[2])
    s34, c34 = math.sin(c[2] + c[3]), math.cos(c[2] + c[3])
    return (L1 * c2 * s1 + upper * (s3 * c1 + c3 * s1 * s2)
            + forearm * (s34 * c1 + c34 * s1 * s2))


@_jit
def limit_tick(x_cmd, td_cmd, prev, vp, k, cand, td_out, mixed):  # pragma: no cover
    """One ``SafetyLayer.limit`` for a finite command: writes cand / td_out, updates the
    limiter state prev / vp in place, returns the flags."""
    T, wall, L1, upper, forearm = k[16], k[17], k[18], k[19], k[20]
    f = 0
    for i in range(4):
        jmin, jmax, vmax, acc = k[i], k[4 + i], k[8 + i], k[12 + i]
        x = x_cmd[i]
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
                v_lim = max(vp[i] + dv, 0.0) if v_lim > vp[i] else min(vp[i] - dv, 0.0)
            elif v_lim != v and abs(v) <= vmax:
                f |= 8
            v = v_lim
            x = prev[i] + v * T
        cand[i] = x
        td = td_cmd[i]
        td_out[i] = vmax if td > vmax else max(td, -vmax)
    if wall_x(cand, L1, upper, forearm) > wall:
        f |= 16
        lo, hi = 0.0, 1.0
        if wall_x(prev, L1, upper, forearm) > wall:
            hi = 0.0
        for _ in range(_WALL_BISECT if hi > 0 else 0):
            mid = 0.5 * (lo + hi)
            for i in range(4):
                mixed[i] = prev[i] + mid * (cand[i] - prev[i])
            if wall_x(mixed, L1, upper, forearm) > wall:
                hi = mid
            else:
                lo = mid
        for i in range(4):
            cand[i] = prev[i] + lo * (cand[i] - prev[i])
            td_out[i] = 0.0
    for i in range(4):
        vp[i] = (cand[i] - prev[i]) / T
        prev[i] = cand[i]
    return f


@_jit
def finite_row(a, m):  # pragma: no cover (compiled)
    for i in range(a.shape[1]):
        if not math.isfinite(a[m, i]):
            return False
    return True


@_jit
def limit_run(cmd, tdot, p, prev, vp, k, out_th, out_td, flags, vprev):  # pragma: no cover
    """``limit_tick`` from tick p on, until the end or a non-finite command (returned: the
    first tick not done)."""
    cand, td_out, mixed = np.empty(4), np.empty(4), np.empty(4)
    for m in range(p, cmd.shape[0]):
        if not (finite_row(cmd, m) and finite_row(tdot, m)):
            return m
        flags[m] = limit_tick(cmd[m], tdot[m], prev, vp, k, cand, td_out, mixed)
        for i in range(4):
            out_th[m, i] = cand[i]
            out_td[m, i] = td_out[i]
            vprev[m, i] = vp[i]
    return cmd.shape[0]


@_jit
def actuator_tick(phi, v, c, cd, p, i, h, substeps):  # pragma: no cover (compiled)
    """One control period of actuator i, substep by substep: (phi, v) after it."""
    kp, kd, lim, st = p[0, i], p[1, i], p[2, i], p[3, i]
    w0, J, b, df = p[4, i], p[5, i], p[6, i], p[7, i]
    for _ in range(substeps):
        tau = kp * (c - phi) + kd * (cd - v)
        w = v / w0
        lo = max(st * (-1.0 - w), -lim)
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
    return phi, v


@_jit
def integrate(phi0, v0, pc, pdc, p, h, substeps):  # pragma: no cover (compiled)
    """``actuator_tick`` over every tick and actuator: states (N + 1, 4) twice."""
    n = pc.shape[0]
    phis = np.empty((n + 1, 4))
    vs = np.empty((n + 1, 4))
    for i in range(4):
        phi, v = phi0[i], v0[i]
        for m in range(n):
            phis[m, i] = phi
            vs[m, i] = v
            phi, v = actuator_tick(phi, v, pc[m, i], pdc[m, i], p, i, h, substeps)
        phis[n, i] = phi
        vs[n, i] = v
    return phis, vs


@_jit
def inside_point(positions, radii_mm, x, y, z, out, k):  # pragma: no cover (compiled)
    """The virtual board's proximity rule for one point, into ``out[k]`` (the distance as
    ``np.linalg.norm`` sums it, in mm, ``<=`` the radius)."""
    for i in range(positions.shape[0]):
        dx = positions[i, 0] - x
        dy = positions[i, 1] - y
        dz = positions[i, 2] - z
        out[k, i] = math.sqrt(dx * dx + dy * dy + dz * dz) * 1000.0 <= radii_mm[i]


@_jit
def inside_rows(positions, radii_mm, p):  # pragma: no cover (compiled)
    """``inside_point`` for every row of p (N, 3): (N, targets) bool."""
    out = np.empty((p.shape[0], positions.shape[0]), np.bool_)
    for k in range(p.shape[0]):
        inside_point(positions, radii_mm, p[k, 0], p[k, 1], p[k, 2], out, k)
    return out


@_jit
def robot_ticks(cmd, z, a, g, prev, vp, k, tr, phi, v, p, h, substeps, geom, targets, radii,
                o_tdot, o_zb, o_th, o_td, o_flags, o_vprev, o_phi, o_v, o_ree, o_inside
                ):  # pragma: no cover (compiled)
    """The robot side of the loop for a chunk of mapped commands: approximator -> limiter ->
    transmission -> robot dynamics, with the robot's end-effector (at the start of each
    tick, as the loop reads it) and the proximity switches. State (z, prev, vp, phi, v)
    is updated in place; stops before a non-finite command or approximator state (returns
    the ticks done).

    A tick is a pure function of the state and the command, so once a tick leaves the
    state unchanged (to the bit: a settled robot under a resting arm), every following
    tick with the same command bits repeats it: its rows are copied, not recomputed."""
    n = cmd.shape[0]
    nd, pr, ne, cpl = tr[0], tr[9], tr[10], tr[11]
    cand, td_out, mixed = np.empty(4), np.empty(4), np.empty(4)
    tdot = np.empty(4)
    cmd_bits = cmd.view(np.int64)
    state = (z.view(np.int64), prev.view(np.int64), vp.view(np.int64),
             phi.view(np.int64), v.view(np.int64))
    before = np.empty((5, 4), np.int64)
    before_phi = np.empty(4, np.int64)  # phi at the start of the previous tick
    m = 0
    while m < n:
        # a non-finite command, or a filter state made non-finite by one (so the velocity
        # would be): the real filter's case, not this loop's
        if not (finite_row(cmd, m) and math.isfinite(z[0]) and math.isfinite(z[1])
                and math.isfinite(z[2]) and math.isfinite(z[3])):
            return m
        for j in range(5):
            for i in range(4):
                before[j, i] = state[j][i]
        for i in range(4):  # VelocityApproximator.update
            o_zb[m, i] = z[i]
            e = cmd[m, i] - z[i]
            tdot[i] = g * e
            o_tdot[m, i] = tdot[i]
            z[i] = cmd[m, i] - a * e
        o_flags[m] = limit_tick(cmd[m], tdot, prev, vp, k, cand, td_out, mixed)
        for i in range(4):
            o_th[m, i] = cand[i]
            o_td[m, i] = td_out[i]
            o_vprev[m, i] = vp[i]
        # Transmission.phi_from_theta / phi_dot_from_theta_dot
        pc0 = tr[1] * nd * (cand[0] + cand[1]) + tr[5]
        pc1 = tr[2] * nd * (cand[0] - cand[1]) + tr[6]
        pc2 = tr[3] * pr * cand[2] + tr[7]
        pc3 = tr[4] * ne * (cand[3] + cpl * cand[2]) + tr[8]
        pd0 = tr[1] * nd * (td_out[0] + td_out[1])
        pd1 = tr[2] * nd * (td_out[0] - td_out[1])
        pd2 = tr[3] * pr * td_out[2]
        pd3 = tr[4] * ne * (td_out[3] + cpl * td_out[2])
        for i in range(4):
            o_phi[m, i] = phi[i]
            o_v[m, i] = v[i]
        if m and state[3][0] == before_phi[0] and state[3][1] == before_phi[1] \
                and state[3][2] == before_phi[2] and state[3][3] == before_phi[3]:
            # the actuators stood still last tick (friction holds a resting robot while the
            # approximator still converges): the same pose, the same end-effector
            for i in range(3):
                o_ree[m, i] = o_ree[m - 1, i]
            for i in range(o_inside.shape[1]):
                o_inside[m, i] = o_inside[m - 1, i]
        else:
            # Transmission.theta_from_phi of the state the loop reads, then the robot's FK
            aa = tr[1] * (phi[0] - tr[5]) / nd
            bb = tr[2] * (phi[1] - tr[6]) / nd
            t3 = tr[3] * (phi[2] - tr[7]) / pr
            t4 = tr[4] * (phi[3] - tr[8]) / ne - cpl * t3
            W = arm._forward(geom[0], geom[1], geom[2], 0.5 * (aa + bb), 0.5 * (aa - bb),
                             t3, t4)[2]
            o_ree[m, 0], o_ree[m, 1], o_ree[m, 2] = W[0], W[1], W[2]
            inside_point(targets, radii, W[0], W[1], W[2], o_inside, m)
        for i in range(4):
            before_phi[i] = state[3][i]
        phi[0], v[0] = actuator_tick(phi[0], v[0], pc0, pd0, p, 0, h, substeps)
        phi[1], v[1] = actuator_tick(phi[1], v[1], pc1, pd1, p, 1, h, substeps)
        phi[2], v[2] = actuator_tick(phi[2], v[2], pc2, pd2, p, 2, h, substeps)
        phi[3], v[3] = actuator_tick(phi[3], v[3], pc3, pd3, p, 3, h, substeps)
        settled = True
        for j in range(5):
            for i in range(4):
                if state[j][i] != before[j, i]:
                    settled = False
        while settled and m + 1 < n and cmd_bits[m + 1, 0] == cmd_bits[m, 0] \
                and cmd_bits[m + 1, 1] == cmd_bits[m, 1] and cmd_bits[m + 1, 2] == cmd_bits[m, 2] \
                and cmd_bits[m + 1, 3] == cmd_bits[m, 3]:
            _repeat_row(m, o_tdot, o_zb, o_th, o_td, o_flags, o_vprev, o_phi, o_v, o_ree,
                        o_inside)
            m += 1
        m += 1
    for i in range(4):
        o_phi[n, i] = phi[i]
        o_v[n, i] = v[i]
    return n


@_jit
def _repeat_row(m, o_tdot, o_zb, o_th, o_td, o_flags, o_vprev, o_phi, o_v, o_ree, o_inside
                ):  # pragma: no cover (compiled)
    """Tick m + 1's outputs are tick m's (see ``robot_ticks``)."""
    for i in range(4):
        o_tdot[m + 1, i] = o_tdot[m, i]
        o_zb[m + 1, i] = o_zb[m, i]
        o_th[m + 1, i] = o_th[m, i]
        o_td[m + 1, i] = o_td[m, i]
        o_vprev[m + 1, i] = o_vprev[m, i]
        o_phi[m + 1, i] = o_phi[m, i]
        o_v[m + 1, i] = o_v[m, i]
    for i in range(3):
        o_ree[m + 1, i] = o_ree[m, i]
    for i in range(o_inside.shape[1]):
        o_inside[m + 1, i] = o_inside[m, i]
    o_flags[m + 1] = o_flags[m]
