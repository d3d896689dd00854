"""The fast path's fused robot loop (``kernels.robot_ticks``: one compiled pass, rows of a
settled robot copied) against the same stages run one after the other."""

import numpy as np

from batak.sim import batchstages as bs
from batak.teleop.chain import build_robot
from batak.teleop.filters import filter_terms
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


def _robot_side(rig):
    robot = build_robot(rig, (0.1, 0.2, 0.3, 0.4))
    layer = SafetyLayer(rig.safety, rig.robot, rig.loop.period_s)
    theta_r = rig.transmission.theta_from_phi(robot.phi)
    layer.reset(theta_r, 0.0)
    return bs.RobotSide(rig, layer, robot.terms,
                        filter_terms(rig.loop.velocity_cutoff_hz, rig.loop.period_s), theta_r,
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
