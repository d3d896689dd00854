import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from batak.teleop import arm
from batak.teleop.arm import ArmGeometry
from batak.teleop.rotations import (
    angles_from_rotation,
    rotation_about,
    rotation_from_angles,
    so3_log,
)

HUMAN = ArmGeometry(0.05, 0.30, 0.34, math.radians(150))
ROBOT = ArmGeometry(0.045, 0.19, 0.16, math.radians(140))

yaw = st.floats(-2.5, 2.5)
roll = st.floats(-1.4, 1.4)
pitch = st.floats(-0.8, 2.6)
elbow = st.floats(0.05, 2.5)


@given(yaw, st.floats(-1.55, 1.55))
def test_extraction_inverts_rz_rx(a, b):
    a2, b2 = angles_from_rotation(rotation_from_angles(a, b))
    assert abs(a2 - a) < 1e-9 and abs(b2 - b) < 1e-9


@given(yaw, roll, st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3))
def test_extraction_is_least_squares_projection(a, b, noise):
    """A perturbed matrix projects to the closest family member: no nearby pair is closer."""
    R = rotation_from_angles(a, b) @ rotation_about(np.array(noise) + np.array([1e-9, 0, 0]),
                                                    np.linalg.norm(noise))
    a2, b2 = angles_from_rotation(R)
    best = np.linalg.norm(R - rotation_from_angles(a2, b2))
    for da in (-1e-3, 0, 1e-3):
        for db in (-1e-3, 0, 1e-3):
            assert best <= np.linalg.norm(R - rotation_from_angles(a2 + da, b2 + db)) + 1e-12
    assert abs(a2 - a) < 0.2 and abs(b2 - b) < 0.2


def test_extraction_near_singular_roll_is_finite():
    for b in (math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-9):
        R = rotation_from_angles(0.7, b)
        a2, b2 = angles_from_rotation(R)
        assert np.allclose(rotation_from_angles(a2, b2), R, atol=1e-9)
    # a matrix far from the family still gives finite angles
    a2, b2 = angles_from_rotation(rotation_about([0, 1, 0], math.pi))
    assert math.isfinite(a2) and math.isfinite(b2)


@settings(max_examples=300)
@given(yaw, roll, pitch, elbow)
def test_fk_ik_round_trip_with_swivel(t1, t2, t3, t4):
    for geom in (HUMAN, ROBOT):
        th = (t1, t2, t3, min(t4, geom.elbow_max))
        _, E, W = arm.forward(geom, th)
        if math.sqrt(sum(w * w for w in W)) ** 2 - geom.L1**2 < geom.reach_min**2:
            continue
        th2 = arm.ik_position(geom, W, arm.swivel_of(E, W), 1.0, t1)
        _, E2, W2 = arm.forward(geom, th2)
        assert np.allclose(W2, W, atol=1e-9) and np.allclose(E2, E, atol=1e-9)


@given(yaw, roll, pitch, elbow)
def test_batch_kinematics_match_scalar(t1, t2, t3, t4):
    th = np.array([[t1, t2, t3, t4]])
    D, E, W = arm.forward(HUMAN, th[0])
    Db, Eb, Wb = arm.forward_batch(HUMAN, th)
    assert np.allclose(Db[0], D) and np.allclose(Eb[0], E) and np.allclose(Wb[0], W)
    assert math.isclose(arm.swivel_angle_batch(HUMAN, th)[0], arm.swivel_angle(HUMAN, th[0]),
                        abs_tol=1e-9)
    sw = arm.swivel_angle(HUMAN, th[0])
    assert np.allclose(arm.ik_position_batch(HUMAN, Wb, [sw], [t4], [t1])[0],
                       arm.ik_position(HUMAN, W, sw, t4, t1), atol=1e-9)


def test_workplane_invariants():
    rng = np.random.default_rng(3)
    th = rng.uniform([-1, -0.3, -0.5, 0], [1, 1.5, 2.5, 2.5], (500, 4))
    D, E, W = arm.forward_batch(HUMAN, th)
    n = D / HUMAN.L1
    # W lies in the plane through D normal to OD
    assert np.allclose(np.sum(n * W, axis=1), HUMAN.L1)
    assert np.allclose(np.sum(n * E, axis=1), HUMAN.L1)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    for th in rng.uniform([-1, -0.3, -0.5, 0], [1, 1.5, 2.5, 2.5], (50, 4)):
        J = arm.jacobian(HUMAN, th)
        h = 1e-6
        num = np.stack([(np.array(arm.end_effector(HUMAN, th + h * e))
                         - arm.end_effector(HUMAN, th - h * e)) / (2 * h)
                        for e in np.eye(4)], axis=1)
        assert np.allclose(J, num, atol=1e-7)


def test_frame_convention_zero_pose_and_signs():
    D, E, W = arm.forward(HUMAN, (0, 0, 0, 0))
    # hanging, right side
    assert np.allclose(D, (0, -0.05, 0)) and np.allclose(W, (0, -0.05, -0.64))
    assert arm.end_effector(HUMAN, (0, 0, math.pi / 2, 0))[0] > 0.6  # pitch forward
    assert arm.end_effector(HUMAN, (0, math.pi / 2, 0, 0))[1] < -0.6  # roll raises sideways (right)


@given(st.floats(0.0, 3.0), st.floats(-math.pi, math.pi))
def test_planar_ik_clamps_to_boundary_never_nan(r, ang):
    X, Y = r * math.cos(ang), r * math.sin(ang)
    t3, t4 = arm.planar_ik(ROBOT, X, Y, 1.0)
    assert math.isfinite(t3) and math.isfinite(t4)
    Xr, Yr = arm.workplane_point(ROBOT, t3, t4)
    rr = math.hypot(Xr, Yr)
    expected = min(max(r, ROBOT.reach_min), ROBOT.reach_max)
    assert math.isclose(rr, expected, abs_tol=1e-9)
    if r > 1e-6:
        assert np.allclose((Xr / rr, Yr / rr), (math.cos(ang), math.sin(ang)), atol=1e-7)


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_ik_position_any_target_is_finite_and_on_the_shell(x, y, z):
    th = arm.ik_position(ROBOT, (x, y, z), 0.3)
    assert all(math.isfinite(v) for v in th)
    W = arm.end_effector(ROBOT, th)
    r = math.sqrt(max(sum(w * w for w in W) - ROBOT.L1**2, 0))
    assert ROBOT.reach_min - 1e-9 <= r <= ROBOT.reach_max + 1e-9


def test_ik_fixed_roll_reaches_and_keeps_roll():
    th = arm.ik_fixed_roll(HUMAN, arm.end_effector(HUMAN, (0.3, 0.7, 0.9, 1.1)), 0.7, 1.0, 0.3)
    assert math.isclose(th[1], 0.7)
    assert np.allclose(arm.end_effector(HUMAN, th), arm.end_effector(HUMAN, (0.3, 0.7, 0.9, 1.1)),
                       atol=1e-9)


def test_so3_log_round_trip():
    rng = np.random.default_rng(2)
    for _ in range(200):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = rng.uniform(0, math.pi - 1e-3)
        assert np.allclose(so3_log(rotation_about(axis, ang)), axis * ang, atol=1e-8)


def test_linkage_inverse_round_trip(rig):
    rng = np.random.default_rng(4)
    th = rng.uniform([-1, -0.2, 0, 0], [1, 1.5, 2, 2.4], (300, 4))
    q = rig.linkage.inverse(th)
    assert np.allclose(rig.linkage.theta_h(q), th, atol=1e-9)
    # through 14-bit encoder counts: within quantisation
    th_c = rig.linkage.theta_h_from_counts(rig.linkage.counts_from_q(q))
    assert np.max(np.abs(th_c - th)) < 5 * 2 * math.pi / rig.linkage.counts_per_rev


def test_human_geometry_from_anthropometrics():
    g = ArmGeometry.from_height(1.75)
    assert g.forearm > g.upper  # fist beyond the wrist: every subject's forearm is longer
    assert 0.5 < g.length < 0.75
