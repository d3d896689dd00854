"""Property tests of the safety layer: whatever goes in, what comes out is safe.

The layer stands between the mapping and a real robot next to a person, so its guarantees
are checked on every path that limits commands: ``SafetyLayer.filter`` (what the 1 kHz
``TeleopLoop`` calls), the loop itself (its scheduler skips late ticks), and the compiled
limiter compiled into the simulation's loops (``kernels.limit_run``, and the fused
``RobotSide.run`` with its fall-back through ``batchstages.safety_batch``): the same
``safety.limit_step``, interpreted and compiled. Inputs are random limits, start poses,
commands (jumps, runs at and above the velocity limit, reversals, NaN, inf, huge values),
stale ticks, watchdog expiry, e-stops and resets at any tick, and gaps of skipped ticks.

Per step, with ``prev`` the previous output and ``vp`` its velocity, the output:

* is finite, and each joint lies between ``prev`` and the joint-limited command (it never
  overshoots, moves away from the command, or leaves ``[joint_min, joint_max]``; a start
  outside the limits only moves back toward them);
* moves at most ``velocity * T`` a tick, and speeds up by at most ``acceleration * T`` a tick
  (slowing down is never limited: the docstring of ``batak.teleop.safety``);
* never puts the end-effector (``arm.end_effector``, not the layer's own ``wall_x``) beyond
  the wall, ``target_plane_x + wall_margin``, or further beyond it than it was;
* holds (the previous output, zero velocity) on e-stop, watchdog, a stale or non-finite
  command; passes a fresh command unchanged unless a flag says why not; trips the e-stop on a
  non-finite command that comes when nothing finite has come within the watchdog;
* raises the documented flags, and logs one event per flag at its onset.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from batak.clock import VirtualClock
from batak.sim import batchstages as bs
from batak.sim import kernels
from batak.teleop import arm
from batak.teleop.chain import build_loop, build_robot
from batak.teleop.filters import filter_terms
from batak.teleop.rig import load_rig
from batak.teleop.safety import (
    EPISODE_FLAGS,
    EPISODE_GAP_S,
    SafetyFlag,
    SafetyLayer,
    SafetyLimits,
    limiter_terms,
)

RIG = load_rig()
GEOM = RIG.robot

POS_TOL = 1e-12
"""rad (and m for the wall): rounding of prev + lo (cand - prev)."""
VEL_TOL = 1e-9
"""rad/s: rounding of a step of ~1e-3 rad divided by T."""

HOLDING = SafetyFlag.ESTOP | SafetyFlag.WATCHDOG | SafetyFlag.NON_FINITE
LIMITING = (SafetyFlag.JOINT_LIMIT | SafetyFlag.VELOCITY_LIMIT | SafetyFlag.ACCEL_LIMIT
            | SafetyFlag.WORKSPACE_WALL)
SPECIAL = (math.nan, math.inf, -math.inf, 1e300, -1e300, 5e-324)


def profile(examples: int) -> settings:
    """Deterministic for CI (the same examples every run, no example database), a few
    seconds a test, and no wall-time deadline on a busy machine."""
    return settings(derandomize=True, database=None, deadline=None, max_examples=examples)


# ------------------------------------------------------------------ strategies
@st.composite
def limits(draw) -> SafetyLimits:
    jmin = tuple(draw(st.floats(-2.0, 0.5)) for _ in range(4))
    span = tuple(draw(st.floats(0.2, 3.0)) for _ in range(4))
    return SafetyLimits(
        joint_min=jmin,
        joint_max=tuple(a + s for a, s in zip(jmin, span, strict=True)),
        velocity=tuple(draw(st.floats(0.3, 25.0)) for _ in range(4)),
        acceleration=tuple(draw(st.floats(5.0, 600.0)) for _ in range(4)),
        target_plane_x=draw(st.floats(0.05, 0.35)),
        wall_margin=draw(st.floats(0.0, 0.05)),
        watchdog_s=draw(st.sampled_from([0.002, 0.010, 0.05])),
    )


any_limits = st.one_of(st.just(RIG.safety), limits())
periods = st.sampled_from([0.001, 0.001, 0.0005, 0.002])
fractions = st.lists(st.floats(-0.6, 1.6), min_size=4, max_size=4)
"""A pose as fractions of each joint's range: below 0 and above 1 lie outside the limits."""
start_pose = st.lists(st.floats(-0.1, 1.1), min_size=4, max_size=4)
direction = st.lists(st.sampled_from([-1.0, 0.0, 1.0]), min_size=4, max_size=4)
gaps = st.sampled_from([1, 1, 1, 1, 1, 1, 1, 2, 3, 12])
"""Ticks from one filter call to the next: the loop skips ticks it is late for."""

# What one drawn step does (expanded into ticks by ``Commands.ticks``):
jump = st.tuples(st.just("jump"), fractions, fractions)  # position, velocity (x 2 vmax)
run = st.tuples(st.just("run"), st.integers(1, 120), direction, st.floats(0.3, 1.3),
                st.booleans())  # n ticks toward s * vmax; at once, or within the limits
stale = st.tuples(st.just("stale"), st.integers(1, 30), fractions)
bad = st.tuples(st.just("bad"), fractions, st.integers(0, 7), st.sampled_from(SPECIAL))
steps = st.lists(
    st.tuples(gaps, st.sampled_from([None] * 12 + ["estop", "reset"]),
              st.one_of(jump, jump, run, run, run, stale, bad)),
    min_size=1, max_size=30)


def _pose(lim: SafetyLimits, frac) -> list[float]:
    return [lim.joint_min[i] + f * (lim.joint_max[i] - lim.joint_min[i])
            for i, f in enumerate(frac)]


class Commands:
    """A pilot's commands from drawn steps: jumps, runs (the command's own velocity goes to
    s * vmax either at once or at 0.9 times the acceleration limit, so the layer passes it
    untouched), stale ticks and non-finite or huge values."""

    def __init__(self, lim: SafetyLimits, T: float, start) -> None:
        self.lim, self.T = lim, T
        self.last = _pose(lim, start)
        self.v = [0.0] * 4

    def ticks(self, step):
        """(fresh, theta_cmd, theta_dot_cmd) for each tick of one drawn step."""
        lim, kind = self.lim, step[0]
        if kind == "jump":
            _, pos, vel = step
            self.last, self.v = _pose(lim, pos), [0.0] * 4
            yield True, self.last, [2 * f * lim.velocity[i] for i, f in enumerate(vel)]
        elif kind == "run":
            _, n, d, s, at_once = step
            for _ in range(n):
                for i in range(4):
                    dv = lim.acceleration[i] * self.T * 0.9
                    want = d[i] * s * lim.velocity[i]
                    self.v[i] = want if at_once else self.v[i] + min(max(want - self.v[i], -dv),
                                                                     dv)
                self.last = [self.last[i] + self.v[i] * self.T for i in range(4)]
                yield True, self.last, list(self.v)
        elif kind == "stale":
            _, n, pos = step
            for _ in range(n):
                yield False, _pose(lim, pos), [0.0] * 4
        else:
            _, pos, where, value = step
            cmd, tdot = _pose(lim, pos), [0.0] * 4
            (cmd if where < 4 else tdot)[where % 4] = value
            yield True, cmd, tdot


# ------------------------------------------------------------------ the invariants
def check_motion(lim: SafetyLimits, T: float, prev, vp, out, cmd=None) -> list[float]:
    """The limits for one step from prev (moving at vp) to out; returns out's velocity.
    With ``cmd`` (a fresh, finite command), out also lies between prev and it, limited."""
    wall = lim.target_plane_x + lim.wall_margin
    v = []
    for i in range(4):
        x, p = out[i], prev[i]
        assert math.isfinite(x), f"joint {i + 1}: output {x}"
        lo, hi = min(lim.joint_min[i], p), max(lim.joint_max[i], p)
        assert lo - POS_TOL <= x <= hi + POS_TOL, \
            f"joint {i + 1}: {x} outside [{lim.joint_min[i]}, {lim.joint_max[i]}] (from {p})"
        if cmd is not None:
            c = min(max(cmd[i], lim.joint_min[i]), lim.joint_max[i])
            assert min(p, c) - POS_TOL <= x <= max(p, c) + POS_TOL, \
                f"joint {i + 1}: {x} not between {p} and the command {c}"
        vi = (x - p) / T
        vmax, dv = lim.velocity[i], lim.acceleration[i] * T
        assert abs(vi) <= vmax + VEL_TOL, f"joint {i + 1}: {vi} rad/s above {vmax}"
        slowing = vi * vp[i] >= 0.0 and abs(vi) <= abs(vp[i]) + VEL_TOL
        assert slowing or abs(vi - vp[i]) <= dv + VEL_TOL, \
            f"joint {i + 1}: {vp[i]} -> {vi} rad/s in one tick, more than {dv}"
        v.append(vi)
    x_prev, x_out = arm.end_effector(GEOM, prev)[0], arm.end_effector(GEOM, out)[0]
    assert x_out <= max(wall, x_prev) + POS_TOL, \
        f"end-effector x {x_out} beyond the wall {wall} (was {x_prev})"
    return v


def _near(a, b) -> bool:
    """Equal but for the rounding of prev + (e / T) T, where the limiter looked and let be."""
    return all(abs(a[i] - b[i]) <= POS_TOL for i in range(4))


class Model:
    """What the docstring of ``batak.teleop.safety`` says the flags and events are."""

    def __init__(self, lim: SafetyLimits, T: float, theta0, t0: float) -> None:
        self.lim, self.T = lim, T
        self.prev, self.vp = list(theta0), [0.0] * 4
        self.last_fresh = t0
        self.estopped = False
        self.active = 0
        self.last_on: dict = {}  # limit flag -> its last active step (one episode)
        self.steps = {f: 0 for f in SafetyFlag if f is not SafetyFlag.NONE}
        self.events: list[tuple] = []

    def _new_episode(self, f, t: float) -> bool:
        """A limit engaged with no active step of it within EPISODE_GAP_S: a new one."""
        last = self.last_on.get(f)
        self.last_on[f] = t
        return last is None or t - last > EPISODE_GAP_S

    def estop(self, t: float) -> None:
        if not self.estopped:
            self.events.append((t, "estop", ()))
        self.estopped = True

    def reset_estop(self, t: float) -> None:
        if self.estopped:
            self.events.append((t, "estop_reset", ()))
            self.last_fresh = t
        self.estopped = False

    def step(self, t, fresh, cmd, tdot, got) -> None:
        lim = self.lim
        theta, theta_dot, flags = got
        finite = all(math.isfinite(x) for x in (*cmd, *tdot))
        if fresh and finite:
            self.last_fresh = t
        elif fresh and t - self.last_fresh > lim.watchdog_s:
            self.estop(t)  # non-finite input when nothing finite came within the watchdog: trip
        want = 0
        if fresh and not finite:
            want |= SafetyFlag.NON_FINITE
        if self.estopped:
            want |= SafetyFlag.ESTOP
        elif t - self.last_fresh > lim.watchdog_s:
            want |= SafetyFlag.WATCHDOG
        assert flags & HOLDING == want, (SafetyFlag(flags), SafetyFlag(want))
        if want or not fresh:
            assert list(theta) == self.prev and list(theta_dot) == [0.0] * 4, "not held"
            assert not flags & LIMITING
            v = [0.0] * 4
        else:
            v = check_motion(lim, self.T, self.prev, self.vp, theta, cmd)
            out_of_range = tuple(i for i in range(4)
                                 if not lim.joint_min[i] <= cmd[i] <= lim.joint_max[i])
            assert bool(flags & SafetyFlag.JOINT_LIMIT) == bool(out_of_range)
            c = [min(max(cmd[i], lim.joint_min[i]), lim.joint_max[i]) for i in range(4)]
            if any(abs(c[i] - self.prev[i]) / self.T > lim.velocity[i] for i in range(4)):
                assert flags & SafetyFlag.VELOCITY_LIMIT
            if not flags & (LIMITING & ~SafetyFlag.JOINT_LIMIT):
                assert _near(theta, c), "the command was changed and no flag says why"
            if flags & SafetyFlag.WORKSPACE_WALL:
                assert list(theta_dot) == [0.0] * 4
            else:
                assert list(theta_dot) == [min(max(tdot[i], -lim.velocity[i]),
                                               lim.velocity[i]) for i in range(4)]
            if out_of_range and self._new_episode(SafetyFlag.JOINT_LIMIT, t):
                self.events.append((t, "joint_limit", out_of_range))
        for f in self.steps:
            if flags & f:
                self.steps[f] += 1
                if f & EPISODE_FLAGS:
                    onset = f is not SafetyFlag.JOINT_LIMIT and self._new_episode(f, t)
                else:
                    onset = not self.active & f
                if onset and f not in (SafetyFlag.ESTOP, SafetyFlag.JOINT_LIMIT):
                    self.events.append((t, f.name.lower(), None))
        self.active = int(flags)
        self.prev, self.vp = list(theta), v


def _same_events(got, want) -> None:
    """Events in order, with their times and kinds (and the joints where the model says)."""
    assert [(e.t, e.kind) for e in got] == [(t, k) for t, k, _ in want]
    for e, (_, _, joints) in zip(got, want, strict=True):
        if joints is not None:
            assert e.joints == joints, e
        assert e.reason


# ------------------------------------------------------------------ the loop's filter
def run_filter(lim, T, start, t0, program):
    """Drive ``SafetyLayer.filter`` through a program and check every tick."""
    layer = SafetyLayer(lim, GEOM, T)
    theta0 = _pose(lim, start)
    layer.reset(theta0, t0)
    model = Model(lim, T, theta0, t0)
    commands = Commands(lim, T, start)
    k = 0
    for gap, action, step in program:
        for fresh, cmd, tdot in commands.ticks(step):
            k += gap
            t = t0 + k * T  # the loop's due times, from its start
            if action == "estop":
                layer.estop(t, "e-stop input")
                model.estop(t)
            elif action == "reset":
                layer.reset_estop(t)
                model.reset_estop(t)
            action = None
            model.step(t, fresh, cmd, tdot, layer.filter(t, cmd, tdot, fresh))
    _same_events(layer.drain_events(), model.events)
    assert layer.counts == {f.name.lower(): n for f, n in model.steps.items()}
    return model


REVERSE_FROM = [0.5, 0.26, 0.34, 0.43]
REVERSAL = [(1, None, ("run", 120, [1.0, 0.0, 0.0, 0.0], 0.95, False))] * 3 + [
    (1, None, ("run", 94, [1.0, 0.0, 0.0, 0.0], 0.95, False)),
    (1, None, ("run", 60, [-1.0, 0.0, 0.0, 0.0], 0.95, True))]
"""Joint 1 runs toward its upper limit at 0.95 of the velocity limit (the layer passes the
command untouched), then the command turns back at once, 1.6 mrad short of the limit: the
layer limited the turn as an acceleration and kept going up, 0.065 rad past the limit."""


@profile(150)
@given(any_limits, periods, start_pose, st.floats(0.0, 1e5), steps)
@example(RIG.safety, 0.001, REVERSE_FROM, 0.0, REVERSAL)
@example(RIG.safety, 0.001, [0.0, 0.0, 0.0, 1.0], 0.0,  # braked below it, and no flag said so
         [(1, None, ("run", 10, [-1.0, -1.0, -1.0, -1.0], 1.0, True))])
def test_filter_output_is_safe_whatever_goes_in(lim, T, start, t0, program):
    run_filter(lim, T, start, t0, program)


legs = st.tuples(st.integers(1, 500), direction, st.floats(0.8, 1.0), st.integers(1, 80))


@profile(40)
@given(start_pose, st.lists(legs, min_size=1, max_size=6))
def test_reversals_at_speed_stay_inside_the_joint_limits(start, program):
    """Runs that the layer passes untouched, toward the joint limits at up to the velocity
    limit, each turned back at once after a while: the turns near a limit are the risk."""
    steps = []
    for n, d, s, back in program:
        steps.append((1, None, ("run", n, d, s, False)))
        steps.append((1, None, ("run", back, [-x for x in d], s, True)))
    run_filter(RIG.safety, RIG.loop.period_s, start, 0.0, steps)


# ------------------------------------------------------------------ the loop
class ScriptedPilot:
    """A source that gives the next scripted theta_H (or None: nothing new) at each read."""

    def __init__(self, script) -> None:
        self.script = list(script)

    def read(self, t: float):
        return self.script.pop(0) if self.script else None


class RecordingRobot:
    """The simulated robot, keeping what the loop sent it."""

    def __init__(self, robot) -> None:
        self.robot = robot
        self.sent: list[tuple] = []

    def send(self, t, theta, theta_dot) -> None:
        self.sent.append((t, tuple(theta), tuple(theta_dot)))
        self.robot.send(t, theta, theta_dot)

    def read(self, t):
        return self.robot.read(t)


@profile(40)
@given(start_pose, steps)
@example(REVERSE_FROM, REVERSAL)
def test_loop_sends_the_robot_only_safe_commands(start, program):
    """The real ``TeleopLoop`` (pilot -> joint mapping -> approximator -> safety -> robot) on
    a virtual clock, fed the drawn commands as theta_H (None on a stale tick); a step's gap
    makes the clock late after its first tick (the next tick comes late, or the scheduler
    skips ticks); e-stops and resets come between ticks, from the engine's side."""
    lim, T = RIG.safety, RIG.loop.period_s
    clock = VirtualClock()
    robot = RecordingRobot(build_robot(RIG, _pose(lim, start)))
    script, after = [], []  # theta_H per tick; what happens after that tick
    commands = Commands(lim, T, start)
    for gap, action, step in program:
        for n, (fresh, cmd, _) in enumerate(commands.ticks(step)):
            script.append(tuple(cmd) if fresh else None)
            after.append((gap - 0.5 if n == 0 and gap > 1 else 0.0, action if n == 0 else None))
    loop = build_loop(RIG, "joint", ScriptedPilot(script), clock, robot=robot)
    state = {"k": 0}

    def between():
        late, action = after[state["k"]] if state["k"] < len(after) else (0.0, None)
        state["k"] += 1
        clock.advance(late * T)
        if action == "estop":
            loop.estop()
        elif action == "reset":
            loop.reset_estop()

    loop.run(len(script) + 20, between=between)
    vp = [0.0] * 4
    prev = list(RIG.transmission.theta_from_phi(build_robot(RIG, _pose(lim, start)).phi))
    times = [t for t, _, _ in robot.sent]
    assert all(b > a for a, b in itertools.pairwise(times))
    for _, theta, theta_dot in robot.sent:
        vp = check_motion(lim, T, prev, vp, theta)
        assert all(abs(theta_dot[i]) <= lim.velocity[i] for i in range(4))
        prev = list(theta)


# ------------------------------------------------------------------ the simulation's limiter
def _open_loop(lim: SafetyLimits, T: float, start, program) -> tuple[np.ndarray, np.ndarray]:
    """Commands for a whole chunk at once (the compiled path takes arrays); a stale tick
    repeats the last command (the simulation has no stale ticks)."""
    cmds, tdots = [], []
    commands = Commands(lim, T, start)
    for _, _, step in program:
        for fresh, cmd, tdot in commands.ticks(step):
            cmds.append(cmd if fresh else commands.last)
            tdots.append(tdot)
    return np.array(cmds, float), np.array(tdots, float)


finite_steps = st.lists(st.tuples(st.just(1), st.none(), st.one_of(jump, run, run, stale)),
                        min_size=1, max_size=30)


@profile(100)
@given(any_limits, periods, start_pose, finite_steps)
@example(RIG.safety, 0.001, REVERSE_FROM, REVERSAL)
def test_compiled_limiter_output_is_safe(lim, T, start, program):
    """``kernels.limit_run`` (the simulation's ``SafetyLayer.limit``) on finite commands."""
    cmd, tdot = _open_loop(lim, T, start, program)
    n = len(cmd)
    prev = np.array(_pose(lim, start))
    vp = np.zeros(4)
    th, td = np.empty((n, 4)), np.empty((n, 4))
    flags, vprev = np.zeros(n, np.uint32), np.empty((n, 4))
    assert kernels.limit_run(limiter_terms(lim, GEOM, T), cmd, tdot, 0, prev, vp, th, td,
                             flags, vprev) == n
    p, v = _pose(lim, start), [0.0] * 4
    for m in range(n):
        v = check_motion(lim, T, p, v, th[m].tolist(), cmd[m].tolist())
        np.testing.assert_allclose(vprev[m], v, rtol=0, atol=VEL_TOL)
        c = np.clip(cmd[m], lim.joint_min, lim.joint_max)
        f = SafetyFlag(int(flags[m]))
        assert bool(f & SafetyFlag.JOINT_LIMIT) == bool(np.any(c != cmd[m]))
        if not f & (LIMITING & ~SafetyFlag.JOINT_LIMIT):
            assert _near(th[m], c), (m, "changed with no flag")
        assert np.all(np.abs(td[m]) <= lim.velocity)
        if f & SafetyFlag.WORKSPACE_WALL:
            assert np.all(td[m] == 0.0)
        p = th[m].tolist()


@profile(60)
@given(start_pose, steps)
@example(REVERSE_FROM, REVERSAL)
def test_simulation_robot_side_output_is_safe(start, program):
    """``RobotSide.run``: the fused compiled loop the simulation runs (approximator ->
    limiter -> dynamics), falling back to the real filter from a non-finite command on, and
    holding through an e-stop. The commands go in up to four chunks (the state carries on);
    chunk j is e-stopped when step j's action is "estop"."""
    lim, T = RIG.safety, RIG.loop.period_s
    robot = build_robot(RIG, _pose(lim, start))
    layer = SafetyLayer(lim, GEOM, T)
    theta_r = RIG.transmission.theta_from_phi(robot.phi)
    layer.reset(theta_r, 0.0)
    side = bs.RobotSide(RIG, layer, robot.terms, filter_terms(RIG.loop.velocity_cutoff_hz, T),
                        theta_r, robot.phi, np.zeros(4))
    cmd, _ = _open_loop(lim, T, start, program)
    targets = np.array(list(RIG.robot_targets.centres().values()), float)
    radii = np.full(len(targets), 50.0)
    prev, vp = list(theta_r), [0.0] * 4
    for j, chunk in enumerate(np.array_split(np.arange(len(cmd)), min(len(program), 4))):
        if program[j][1] == "estop":
            layer.estop(float(chunk[0]) * T)
        elif layer.estopped:
            layer.reset_estop(float(chunk[0]) * T)
        out = side.run((chunk + 1) * T, cmd[chunk], targets, radii)
        for m, row in enumerate(cmd[chunk].tolist()):
            theta = out["cmd"][m].tolist()
            if out["flags"][m] & HOLDING:  # an e-stop, the test's or a trip mid-chunk
                assert theta == prev and np.all(out["theta_dot"][m] == 0.0)
                vp = check_motion(lim, T, prev, vp, theta)
            else:
                vp = check_motion(lim, T, prev, vp, theta, row)
            assert np.all(np.abs(out["theta_dot"][m]) <= lim.velocity)
            prev = theta
