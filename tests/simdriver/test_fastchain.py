"""The fast path's batch stages against the scalar code they replace."""

import numpy as np

from batak.sim import fastchain as fc
from batak.teleop.chain import build_robot
from batak.teleop.rig import load_rig
from batak.teleop.safety import SafetyFlag, SafetyLayer


def _commands(rng, n=6000):
    """Held actuator commands: rests, minimum-jerk moves of several sizes and speeds (free
    stretches, friction reversals, sticking) and a few steps (torque and speed clamps)."""
    c = np.zeros((n, 4))
    k = 0
    level = rng.uniform(-0.5, 0.5, 4)
    while k < n:
        rest = int(rng.integers(50, 400))
        c[k:k + rest] = level
        k += rest
        dur = int(rng.integers(80, 900))
        goal = level + rng.uniform(-1.2, 1.2, 4) * (rng.random(4) < 0.8)
        s = np.linspace(0.0, 1.0, dur)[:, None]
        shape = 10 * s**3 - 15 * s**4 + 6 * s**5 if rng.random() < 0.8 else np.ones_like(s)
        c[k:k + dur] = (level + (goal - level) * shape)[: max(0, n - k)]
        k += dur
        level = goal
    cd = np.gradient(c, 1e-3, axis=0) * (rng.random() < 0.7)
    return c, cd


def test_regime_wise_robot_dynamics_match_the_scalar_recursion():
    rig = load_rig()
    rng = np.random.default_rng(3)
    for trial in range(4):
        robot = build_robot(rig, (0.0, 0.0, 0.0, 0.0))
        it = fc.RobotIntegrator(robot)
        c, cd = _commands(rng)
        phi0 = np.array(robot.phi) if trial else c[0]
        v0 = np.zeros(4) if trial < 2 else rng.uniform(-1, 1, 4)
        p_fast, v_fast = it.run(phi0, v0, c, cd)
        p_ref, v_ref = it.run_scalar(phi0, v0, c, cd)
        np.testing.assert_allclose(p_fast, p_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(v_fast, v_ref, rtol=0, atol=1e-8)
        # most ticks are batched, and the regime changes ran the scalar recursion
        st = it.stats
        assert st["free_ticks"] > 5 * st["scalar_ticks"] > 0
    # the scalar reference is SimulatedRobot's own substep
    robot = build_robot(rig, (0.0, 0.0, 0.0, 0.0))
    it = fc.RobotIntegrator(robot)
    c, cd = _commands(np.random.default_rng(4), 800)
    p_ref, v_ref = it.run_scalar(np.array(robot.phi), np.zeros(4), c, cd)
    for k in range(len(c)):
        assert robot.phi == p_ref[k].tolist() and robot.phi_dot == v_ref[k].tolist()
        robot.phi_cmd, robot.phi_dot_cmd = c[k].tolist(), cd[k].tolist()
        for _ in range(robot.substeps):
            robot._substep(robot.h)


def test_lean_safety_filter_is_the_safety_layer():
    rig = load_rig()
    a = SafetyLayer(rig.safety, rig.robot, rig.loop.period_s)
    b = SafetyLayer(rig.safety, rig.robot, rig.loop.period_s)
    rng = np.random.default_rng(1)
    th = np.array([0.2, 0.4, 0.6, 0.8])
    a.reset(th.tolist(), 0.0)
    b.reset(th.tolist(), 0.0)
    flags = 0
    for k in range(1, 4000):
        th = th + rng.normal(0, 0.004, 4) + (rng.random(4) < 0.01) * rng.normal(0, 0.3, 4)
        td = rng.normal(0, 5.0, 4)
        t = k * 1e-3
        ra = a.filter(t, th.tolist(), td.tolist(), True)
        rb = fc.filter_fresh(b, t, th.tolist(), td.tolist())
        assert ra == rb
        assert (a.prev, a.v_prev, int(a._active), a.last_fresh_t) == \
            (b.prev, b.v_prev, b._active, b.last_fresh_t)
        flags |= ra[2]
    assert flags & SafetyFlag.ACCEL_LIMIT and flags & SafetyFlag.VELOCITY_LIMIT \
        and flags & SafetyFlag.JOINT_LIMIT
