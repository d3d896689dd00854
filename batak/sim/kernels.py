"""The simulation's compiled loop: the robot side of the 1 kHz chain, tick by tick.

``robot_ticks`` composes the teleop stages, each one implementation owned by its module and
inlined here: ``filters.approximate`` (velocity approximator) -> ``safety.limit_step``
(limiter) -> ``transmission.phi_from_theta`` -> ``robot_sim.actuator_substeps`` (PD +
friction dynamics), with the robot's forward kinematics (``arm.arm_points``) and the board's
proximity rule (``board.proximity.inside``), for a chunk of ticks in one call instead of a
dozen numpy passes. ``limit_run`` is the limiter alone over a chunk.
"""

from __future__ import annotations

import math

import numpy as np

from batak.board.proximity import inside
from batak.jit import jit
from batak.teleop import arm
from batak.teleop.filters import approximate
from batak.teleop.robot_sim import actuator_substeps
from batak.teleop.safety import limit_step
from batak.teleop.transmission import phi_dot_from_theta_dot, phi_from_theta, theta_from_phi

_jit = jit


@_jit
def finite_row(a, m):  # pragma: no cover (compiled)
    for i in range(a.shape[1]):
        if not math.isfinite(a[m, i]):
            return False
    return True


@_jit
def limit_run(lq, cmd, tdot, p, prev, vp, out_th, out_td, flags, vprev):  # pragma: no cover
    """``limit_step`` from tick p on, until the end or a non-finite command (returned: the
    first tick not done); the state (prev, vp) is moved on in place."""
    cand, td_out, jflags = np.empty(4), np.empty(4), np.empty(4, np.int64)
    for m in range(p, cmd.shape[0]):
        if not (finite_row(cmd, m) and finite_row(tdot, m)):
            return m
        flags[m] = limit_step(lq, cmd[m], tdot[m], prev, vp, cand, td_out, jflags)
        for i in range(4):
            out_th[m, i] = cand[i]
            out_td[m, i] = td_out[i]
            vprev[m, i] = vp[i]
    return cmd.shape[0]


@_jit
def robot_ticks(cmd, z, fq, prev, vp, lq, tq, phi, v, rq, geom, targets, radii,
                o_tdot, o_zb, o_th, o_td, o_flags, o_vprev, o_phi, o_v, o_ree, o_inside
                ):  # pragma: no cover (compiled)
    """The robot side of the loop for a chunk of mapped commands: approximator (terms fq)
    -> limiter (lq) -> transmission (tq) -> robot dynamics (rq), with the robot's
    end-effector (links ``geom``; at the start of each tick, as the loop reads it) and the
    proximity switches. State (z, prev, vp, phi, v) is updated in place; stops before a
    non-finite command or approximator state (returns the ticks done).

    A tick is a pure function of the state and the command, so once a tick leaves the
    state unchanged (to the bit: a settled robot under a resting arm), every following
    tick with the same command bits repeats it: its rows are copied, not recomputed."""
    n = cmd.shape[0]
    cand, td_out, tdot = np.empty(4), np.empty(4), np.empty(4)
    jflags = np.empty(4, np.int64)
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
        o_zb[m] = z
        approximate(fq, z, cmd[m], tdot)
        o_tdot[m] = tdot
        o_flags[m] = limit_step(lq, cmd[m], tdot, prev, vp, cand, td_out, jflags)
        for i in range(4):
            o_th[m, i] = cand[i]
            o_td[m, i] = td_out[i]
            o_vprev[m, i] = vp[i]
        pc = phi_from_theta(tq, cand)
        pd = phi_dot_from_theta_dot(tq, td_out)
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
            # the joints of the state the loop reads, then the robot's FK
            th = theta_from_phi(tq, phi)
            W = arm.arm_points(geom[0], geom[1], geom[2], th[0], th[1], th[2], th[3])[2]
            o_ree[m, 0], o_ree[m, 1], o_ree[m, 2] = W[0], W[1], W[2]
            inside(targets, radii, W[0], W[1], W[2], o_inside[m])
        for i in range(4):
            before_phi[i] = state[3][i]
            phi[i], v[i] = actuator_substeps(rq, i, phi[i], v[i], pc[i], pd[i], rq.substeps)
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
