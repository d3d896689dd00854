"""The fast path's batch stages against the scalar code they replace."""

import numpy as np

from batak.sim import batchstages as bs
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


def test_compiled_robot_dynamics_are_the_scalar_recursion():
    rig = load_rig()
    rng = np.random.default_rng(3)
    for trial in range(4):
        robot = build_robot(rig, (0.0, 0.0, 0.0, 0.0))
        it = bs.RobotIntegrator(robot)
        c, cd = _commands(rng)
        phi0 = np.array(robot.phi) if trial else c[0]
        v0 = np.zeros(4) if trial < 2 else rng.uniform(-1, 1, 4)
        p_fast, v_fast = it.run(phi0, v0, c, cd)
        p_ref, v_ref = it.run_scalar(phi0, v0, c, cd)
        # to the bit: the same operations in the same order, no fast-math
        np.testing.assert_array_equal(p_fast, p_ref)
        np.testing.assert_array_equal(v_fast, v_ref)
        # the commands reach the clamps and friction's stick and slip
        assert np.any(v_ref == 0.0) and np.any(np.abs(v_ref) > 1.0)
    # the scalar reference is SimulatedRobot's own substep
    robot = build_robot(rig, (0.0, 0.0, 0.0, 0.0))
    it = bs.RobotIntegrator(robot)
    c, cd = _commands(np.random.default_rng(4), 800)
    p_ref, v_ref = it.run_scalar(np.array(robot.phi), np.zeros(4), c, cd)
    for k in range(len(c)):
        assert robot.phi == p_ref[k].tolist() and robot.phi_dot == v_ref[k].tolist()
        robot.phi_cmd, robot.phi_dot_cmd = c[k].tolist(), cd[k].tolist()
        for _ in range(robot.substeps):
            robot._substep(robot.h)


def test_compiled_limiter_is_the_safety_layer():
    rig = load_rig()
    a = SafetyLayer(rig.safety, rig.robot, rig.loop.period_s)
    b = SafetyLayer(rig.safety, rig.robot, rig.loop.period_s)
    rng = np.random.default_rng(1)
    n = 4000
    th0 = np.array([0.2, 0.4, 0.6, 0.8])
    steps = rng.normal(0, 0.004, (n, 4)) + (rng.random((n, 4)) < 0.01) * rng.normal(0, 0.3, (n, 4))
    cmd = th0 + np.cumsum(steps, axis=0)
    # and a slow push through the workspace wall and back (the wall's bisection)
    far = np.array([0.29, 0.92, 1.35, -0.03])  # wall_x about 0.35 m, beyond the 0.29 m wall
    ramp = np.sin(np.linspace(0.0, np.pi, 1000))[:, None]
    cmd[2500:3500] = cmd[2500] + ramp * (far - cmd[2500])
    tdot = rng.normal(0, 5.0, (n, 4))
    cmd[1500, 2] = np.nan  # off the fast path: the real filter takes that tick
    t = np.arange(1, n + 1) * 1e-3
    a.reset(th0.tolist(), 0.0)
    b.reset(th0.tolist(), 0.0)
    th_b, td_b, fl_b, vp_b = bs.safety_batch(b, t, cmd, tdot)
    flags = 0
    for k in range(n):
        th_a, td_a, fl_a = a.filter(float(t[k]), cmd[k].tolist(), tdot[k].tolist(), True)
        assert (list(th_a), list(td_a), int(fl_a)) == (th_b[k].tolist(), td_b[k].tolist(),
                                                       int(fl_b[k])), k
        assert a.v_prev == vp_b[k].tolist()
        flags |= fl_a
    assert (a.prev, a.v_prev, int(a._active), a.last_fresh_t) == \
        (b.prev, b.v_prev, int(b._active), b.last_fresh_t)
    assert flags & SafetyFlag.ACCEL_LIMIT and flags & SafetyFlag.VELOCITY_LIMIT \
        and flags & SafetyFlag.JOINT_LIMIT and flags & SafetyFlag.NON_FINITE
    assert np.count_nonzero(fl_b & SafetyFlag.WORKSPACE_WALL) > 50


def test_batch_proximity_rule_is_the_virtual_boards():
    rng = np.random.default_rng(7)
    targets = rng.normal(0, 0.3, (6, 3))
    radii = rng.uniform(10, 60, 6)
    # points on and around each sphere, where a different rounding would flip the answer
    pts = []
    for i in range(6):
        d = rng.normal(size=(3000, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        r = radii[i] / 1000.0 * (1 + rng.normal(0, 1e-15, 3000))
        pts.append(targets[i] + d * r[:, None])
    pts = np.concatenate(pts)
    got = bs.inside_targets(targets, radii, pts)
    want = np.array([np.linalg.norm(targets - q, axis=1) * 1000.0 <= radii for q in pts])
    np.testing.assert_array_equal(got, want)
    assert 0 < got.sum() < got.size


def _robot_side(rig):
    from batak.teleop.filters import VelocityApproximator

    robot = build_robot(rig, (0.1, 0.2, 0.3, 0.4))
    layer = SafetyLayer(rig.safety, rig.robot, rig.loop.period_s)
    theta_r = rig.transmission.theta_from_phi(robot.phi)
    layer.reset(theta_r, 0.0)
    va = VelocityApproximator(rig.loop.velocity_cutoff_hz, rig.loop.period_s)
    return bs.RobotSide(rig, layer, bs.RobotIntegrator(robot), va.a, va.gain, theta_r,
                        robot.phi, np.zeros(4))


def test_fused_robot_loop_is_the_stages_one_by_one():
    """kernels.robot_ticks (one compiled pass) == approximator -> limiter -> transmission ->
    dynamics -> FK -> proximity run stage by stage, to the bit, and so is its state; a
    chunk with a non-finite command goes through the real filter from that tick on."""
    rig = load_rig()
    rng = np.random.default_rng(11)
    c, _ = _commands(rng, 3000)
    cmd = c * 0.5 + np.array([0.1, 0.2, 0.3, 0.4])
    t = np.arange(1, len(cmd) + 1) * 1e-3
    targets = rng.normal(0, 0.25, (6, 3))
    radii = np.full(6, 80.0)
    fused, staged = _robot_side(rig), _robot_side(rig)
    got = {}
    for lo, hi in ((0, 1200), (1200, 3000)):  # chunks carry the state on
        a = fused.run(t[lo:hi], cmd[lo:hi], targets, radii)
        b = staged.staged(t[lo:hi], cmd[lo:hi], targets, radii)
        for key, arr in a.items():
            want = b[key][:hi - lo] if key in ("phi", "v") else b[key]
            np.testing.assert_array_equal(arr, want, err_msg=key)
            got.setdefault(key, []).append(arr)
    for x in ("z", "phi", "v"):
        np.testing.assert_array_equal(getattr(fused, x), getattr(staged, x))
    assert fused.layer.prev == staged.layer.prev and fused.layer.v_prev == staged.layer.v_prev
    flags = np.concatenate(got["flags"])
    assert np.any(flags)  # the limiter intervened somewhere
    bad = cmd[:800].copy()
    bad[250, 1] = np.nan
    fused, staged = _robot_side(rig), _robot_side(rig)
    for lo, hi in ((0, 400), (400, 800)):  # the chunk after the NaN carries its effects on
        a = fused.run(t[lo:hi], bad[lo:hi], targets, radii)
        b = staged.staged(t[lo:hi], bad[lo:hi], targets, radii)
        for key, arr in a.items():
            want = b[key][:hi - lo] if key in ("phi", "v") else b[key]
            np.testing.assert_array_equal(arr, want, err_msg=f"{key} {lo}")
        if lo == 0:
            assert a["flags"][250] & SafetyFlag.NON_FINITE
            assert not a["flags"][249] & SafetyFlag.NON_FINITE
        assert np.all(np.isfinite(a["cmd"]))


def test_fused_loop_repeats_a_settled_robot_to_the_bit():
    """Long rests settle the robot (a tick that leaves the state unchanged), where the fused
    loop copies rows instead of computing them; the result is still the stages' own."""
    rig = load_rig()
    rng = np.random.default_rng(5)
    c, _ = _commands(rng, 2500)
    cmd = np.concatenate([c[:1500] * 0.5, np.repeat(c[1499:1500] * 0.5, 2500, axis=0),
                          c[1500:] * 0.5, np.repeat(c[-1:] * 0.5, 2000, axis=0)])
    cmd = cmd + np.array([0.1, 0.2, 0.3, 0.4])
    cmd[4200] = np.nextafter(cmd[4200], np.inf)  # a one-ulp nudge in the middle of a rest
    t = np.arange(1, len(cmd) + 1) * 1e-3
    targets = rng.normal(0, 0.25, (6, 3))
    radii = np.full(6, 80.0)
    fused, staged = _robot_side(rig), _robot_side(rig)
    for lo, hi in ((0, 3000), (3000, len(cmd))):
        a = fused.run(t[lo:hi], cmd[lo:hi], targets, radii)
        b = staged.staged(t[lo:hi], cmd[lo:hi], targets, radii)
        for key, arr in a.items():
            want = b[key][:hi - lo] if key in ("phi", "v") else b[key]
            np.testing.assert_array_equal(arr, want, err_msg=key)
        still = np.all(b["z"][1:] == b["z"][:-1], axis=1) & np.all(b["phi"][1:hi - lo]
                                                                   == b["phi"][:hi - lo - 1],
                                                                   axis=1)
        assert still.sum() > 20  # the settled case was exercised
    for x in ("z", "phi", "v"):
        np.testing.assert_array_equal(getattr(fused, x), getattr(staged, x))
