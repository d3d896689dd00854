"""The safety layer between the mapping and the robot (what the paper's subjects missed most).

Per 1 kHz step, in this order: e-stop (latched: hold), command watchdog (no fresh command within
``watchdog_s``: hold), non-finite rejection (NaN/inf never pass; the last good command is held;
the loop hands a non-finite linkage reading here as it is, before the mapping and the velocity
approximator, whose state it would poison; one that comes when nothing finite has come for more
than ``watchdog_s`` trips the e-stop, latched until the operator resets it: a linkage that
reads garbage that long is broken, not late, while a silent one is only held by the watchdog),
joint position limits (clamp), velocity and acceleration limits (a limiter that passes ordinary
motion untouched and, once engaged, brakes along the discrete stopping profile so it cannot
overshoot; slowing down is never limited, only speeding up), and the workspace
wall (no command puts the robot end-effector more than ``wall_margin`` beyond the target plane;
the command is cut back along the segment from the last safe command by bisection).

"Hold" means: the last safe command, zero velocity. Every intervention raises a flag for that step
(``SafetyFlag``, published with the samples) and, at its onset, one ``SafetyEvent`` with a reason
for the study log; ``counts`` tallies the steps each kind was active. A limit (joint, velocity,
acceleration, wall) that engages again within ``EPISODE_GAP_S`` of its last active step goes on
the same episode and logs no new event: braking drops the acceleration flag for a tick or two
and raises it again, which counted one braking as several interventions. The holds (non-finite,
watchdog) log every onset.

The limiter (joint, velocity, acceleration limits and the wall) is one function, ``limit_step``,
of a ``LimiterTerms`` and the limiter's state: ``SafetyLayer`` runs it in the interpreter each
tick of the 1 kHz loop, and the simulation's compiled loops (``batak.sim.kernels``) inline it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntFlag
from typing import NamedTuple

from numba.extending import register_jitable

from batak.errors import ConfigError
from batak.teleop.arm import ArmGeometry, end_effector_x
from batak.teleop.terms import floats

EPISODE_GAP_S = 0.05
"""A limit flag off for less than this between two active steps is one intervention."""


class SafetyFlag(IntFlag):
    NONE = 0
    NON_FINITE = 1
    JOINT_LIMIT = 2
    VELOCITY_LIMIT = 4
    ACCEL_LIMIT = 8
    WORKSPACE_WALL = 16
    WATCHDOG = 32
    ESTOP = 64


EPISODE_FLAGS = (SafetyFlag.JOINT_LIMIT | SafetyFlag.VELOCITY_LIMIT | SafetyFlag.ACCEL_LIMIT
                 | SafetyFlag.WORKSPACE_WALL)
"""The limits, whose re-engagements within ``EPISODE_GAP_S`` are one intervention."""


@dataclass(frozen=True)
class SafetyLimits:
    joint_min: tuple[float, float, float, float]
    joint_max: tuple[float, float, float, float]
    velocity: tuple[float, float, float, float]
    acceleration: tuple[float, float, float, float]
    target_plane_x: float
    wall_margin: float = 0.03
    watchdog_s: float = 0.010

    def __post_init__(self) -> None:
        for i in range(4):
            if not self.joint_min[i] < self.joint_max[i]:
                raise ConfigError(
                    f"joint {i + 1}: min {self.joint_min[i]} must be < max {self.joint_max[i]}")
            if self.velocity[i] <= 0 or self.acceleration[i] <= 0:
                raise ConfigError(f"joint {i + 1}: velocity and acceleration limits must be > 0")
        if self.wall_margin < 0 or self.watchdog_s <= 0:
            raise ConfigError("wall_margin must be >= 0 and watchdog_s > 0")


@dataclass(frozen=True)
class SafetyEvent:
    t: float
    kind: str
    joints: tuple[int, ...]
    reason: str


WALL_BISECT = 14
"""Bisection steps that cut a command back to the wall (1/16384 of the step)."""


class LimiterTerms(NamedTuple):
    """What the limiter reads (``limiter_terms``): the limits, the loop period, the wall
    and the robot's link lengths (for the end-effector's x)."""

    joint_min: tuple[float, float, float, float]
    joint_max: tuple[float, float, float, float]
    velocity: tuple[float, float, float, float]
    acceleration: tuple[float, float, float, float]
    period_s: float
    wall: float
    """x (m) no command may put the end-effector beyond: target plane + margin."""
    L1: float
    upper: float
    forearm: float


def limiter_terms(limits: SafetyLimits, robot: ArmGeometry, period_s: float) -> LimiterTerms:
    return LimiterTerms(floats(limits.joint_min), floats(limits.joint_max),
                        floats(limits.velocity), floats(limits.acceleration), float(period_s),
                        float(limits.target_plane_x + limits.wall_margin), float(robot.L1),
                        float(robot.upper), float(robot.forearm))


@register_jitable
def wall_x(q, t1, t2, t3, t4):
    """x of the robot end-effector (toward the target plane) for joint angles t1..t4: the
    arm's forward kinematics (``arm.end_effector_x``), not a copy of its x row."""
    return end_effector_x(q.L1, q.upper, q.forearm, t1, t2, t3, t4)


@register_jitable
def limit_step(q, theta_cmd, theta_dot_cmd, prev, vp, cand, tdot, joint_flags):
    """The limiter for one fresh finite command: joint, velocity and acceleration limits,
    then the workspace wall. Writes the safe command into ``cand`` and ``tdot`` and each
    joint's flags into ``joint_flags``, moves the state (``prev``, the last safe command;
    ``vp``, its velocity) on in place, and returns the flags."""
    T, jmin, jmax, vel, acc = q.period_s, q.joint_min, q.joint_max, q.velocity, q.acceleration
    flags = 0
    for i in range(4):
        jf = 0
        x = theta_cmd[i]
        lo_i, hi_i = jmin[i], jmax[i]
        if x < lo_i or x > hi_i:
            jf |= 2  # JOINT_LIMIT
            x = lo_i if x < lo_i else hi_i
        e = x - prev[i]
        v = e / T
        vmax, dv = vel[i], acc[i] * T
        if abs(v) > vmax or abs(v - vp[i]) > dv:
            if abs(v) > vmax:
                jf |= 4  # VELOCITY_LIMIT
            # fastest speed from which the discrete deceleration a T per step still stops
            # within |e|: a T^2 n (n + 1) / 2 <= |e|, v = a T n
            brake = dv * (math.sqrt(0.25 + 2.0 * abs(e) / (dv * T)) - 0.5)
            mag = min(vmax, brake, abs(v))
            v_lim = math.copysign(mag, e)
            slowing = v_lim * vp[i] >= 0.0 and abs(v_lim) <= abs(vp[i])
            if not slowing and (v_lim > vp[i] + dv or v_lim < vp[i] - dv):
                jf |= 8  # ACCEL_LIMIT
                # only speeding up is limited: a command that turns back stops the
                # joint (slowing) rather than carrying it on, past the command
                v_lim = max(vp[i] + dv, 0.0) if v_lim > vp[i] else min(vp[i] - dv, 0.0)
            elif v_lim != v and abs(v) <= vmax:
                jf |= 8  # braked below a command that speeds up or slows down too fast
            v = v_lim
            x = prev[i] + v * T
        cand[i] = x
        td = theta_dot_cmd[i]
        tdot[i] = vmax if td > vmax else max(td, -vmax)
        joint_flags[i] = jf
        flags |= jf
    if wall_x(q, cand[0], cand[1], cand[2], cand[3]) > q.wall:
        flags |= 16  # WORKSPACE_WALL: cut back along prev -> cand by bisection
        lo, hi = 0.0, 1.0
        if wall_x(q, prev[0], prev[1], prev[2], prev[3]) > q.wall:
            hi = 0.0
        for _ in range(WALL_BISECT if hi > 0 else 0):
            mid = 0.5 * (lo + hi)
            if wall_x(q, prev[0] + mid * (cand[0] - prev[0]), prev[1] + mid * (cand[1] - prev[1]),
                      prev[2] + mid * (cand[2] - prev[2]),
                      prev[3] + mid * (cand[3] - prev[3])) > q.wall:
                hi = mid
            else:
                lo = mid
        for i in range(4):
            cand[i] = prev[i] + lo * (cand[i] - prev[i])
            tdot[i] = 0.0
    for i in range(4):
        vp[i] = (cand[i] - prev[i]) / T
        prev[i] = cand[i]
    return flags


class SafetyLayer:
    """Stateful command filter; ``filter`` is pure ``math`` for the 1 kHz loop."""

    def __init__(self, limits: SafetyLimits, robot: ArmGeometry, period_s: float) -> None:
        self.limits = limits
        self.robot = robot
        self.T = period_s
        self.terms = limiter_terms(limits, robot, period_s)
        self.wall = self.terms.wall
        self._out = ([0.0] * 4, [0.0] * 4, [0] * 4)
        self.events: list[SafetyEvent] = []
        self.counts = {f.name.lower(): 0 for f in SafetyFlag if f is not SafetyFlag.NONE}
        self.reset((0.0, 0.0, 0.0, 0.0), 0.0)

    def reset(self, theta, t: float) -> None:
        """Start from a known safe command (the robot's present joint positions)."""
        self.prev = [float(v) for v in theta]
        self.v_prev = [0.0] * 4
        self.last_fresh_t = t
        self.estopped = False
        self.estop_reason = ""
        self._active = 0
        self._last_on: dict[SafetyFlag, float] = {}  # limit flag -> its last active step

    def estop(self, t: float, reason: str = "e-stop input") -> None:
        if not self.estopped:
            self.estopped = True
            self.estop_reason = reason
            self.events.append(SafetyEvent(t, "estop", (), reason))

    def reset_estop(self, t: float) -> None:
        if self.estopped:
            self.estopped = False
            self.last_fresh_t = t
            self.events.append(SafetyEvent(t, "estop_reset", (), "operator reset"))

    def drain_events(self) -> list[SafetyEvent]:
        out, self.events = self.events, []
        return out

    def wall_x(self, th) -> float:
        """x of the robot end-effector (toward the target plane) for joint angles th."""
        return wall_x(self.terms, th[0], th[1], th[2], th[3])

    # ------------------------------------------------------------------ the filter
    def filter(self, t: float, theta_cmd, theta_dot_cmd, fresh: bool = True):
        """Safe (theta, theta_dot, flags) for this step."""
        lim = self.limits
        flags = 0
        joints: dict[int, list[int]] = {}
        if fresh:
            ok = True
            for i in range(4):
                if not (math.isfinite(theta_cmd[i]) and math.isfinite(theta_dot_cmd[i])):
                    ok = False
            if ok:
                self.last_fresh_t = t
            else:
                flags |= SafetyFlag.NON_FINITE
                fresh = False
                if t - self.last_fresh_t > lim.watchdog_s:
                    self.estop(t, f"non-finite input for more than {lim.watchdog_s * 1e3:.0f} ms"
                                  " (a broken linkage reading or command); reset to go on")
        if self.estopped:
            flags |= SafetyFlag.ESTOP
        elif t - self.last_fresh_t > lim.watchdog_s:
            flags |= SafetyFlag.WATCHDOG
        if flags & (SafetyFlag.ESTOP | SafetyFlag.WATCHDOG) or not fresh:
            self.v_prev = [0.0] * 4
            return self._finish(t, tuple(self.prev), (0.0, 0.0, 0.0, 0.0), flags, joints, theta_cmd)

        cand, tdot, limited = self.limit(theta_cmd, theta_dot_cmd, joints)
        return self._finish(t, cand, tdot, flags | limited, joints, theta_cmd)

    def limit(self, theta_cmd, theta_dot_cmd, joints: dict | None = None):
        """``limit_step`` on this layer's state, for a fresh finite command. Returns (theta,
        theta_dot, flags as an int); ``joints`` (if given) collects the joints per flag."""
        cand, tdot, per_joint = self._out  # scratch: returned as tuples
        flags = limit_step(self.terms, theta_cmd, theta_dot_cmd, self.prev, self.v_prev, cand,
                           tdot, per_joint)
        if flags and joints is not None:
            for f in (_JOINT_F, _VEL_F, _ACC_F):
                js = [i for i in range(4) if per_joint[i] & f]
                if js:
                    joints[f] = js
        return tuple(cand), tuple(tdot), flags

    def _finish(self, t, theta, theta_dot, flags, joints, raw):
        if flags:
            onset = flags & ~self._active
            for f in SafetyFlag:
                if f is SafetyFlag.NONE or not flags & f:
                    continue
                self.counts[f.name.lower()] += 1
                if f & EPISODE_FLAGS:
                    last = self._last_on.get(f)
                    self._last_on[f] = t
                    if last is not None and t - last <= EPISODE_GAP_S:
                        continue  # the same episode
                if onset & f and f is not SafetyFlag.ESTOP:
                    js = tuple(joints.get(f, ()))
                    self.events.append(SafetyEvent(t, f.name.lower(), js, self._reason(f, js, raw)))
        self._active = flags
        return theta, theta_dot, int(flags)

    def _reason(self, f, js, raw) -> str:
        lim = self.limits
        if f is SafetyFlag.JOINT_LIMIT:
            return "; ".join(
                f"joint {i + 1} command {raw[i]:.3f} rad outside"
                f" [{lim.joint_min[i]:.3f}, {lim.joint_max[i]:.3f}]"
                for i in js
            )
        if f is SafetyFlag.VELOCITY_LIMIT:
            return "; ".join(f"joint {i + 1} command rate above {lim.velocity[i]:.2f} rad/s"
                             for i in js)
        if f is SafetyFlag.ACCEL_LIMIT:
            return "; ".join(
                f"joint {i + 1} command acceleration above {lim.acceleration[i]:.1f} rad/s^2"
                for i in js)
        if f is SafetyFlag.WORKSPACE_WALL:
            return (f"end-effector command beyond x = {self.wall:.3f} m (target plane + margin);"
                    " cut back")
        if f is SafetyFlag.WATCHDOG:
            return f"no fresh command for more than {lim.watchdog_s * 1e3:.0f} ms; holding position"
        if f is SafetyFlag.NON_FINITE:
            return f"non-finite input {tuple(raw)} rejected; holding the last good command"
        return f.name.lower()


_JOINT_F, _VEL_F, _ACC_F = SafetyFlag.JOINT_LIMIT, SafetyFlag.VELOCITY_LIMIT, SafetyFlag.ACCEL_LIMIT
