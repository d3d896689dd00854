import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from batak.errors import ConfigError
from batak.teleop import arm
from batak.teleop.mappings import MAPPINGS, JointMapping, Task3DMapping, TaskMapping, make_mapping
from batak.teleop.rotations import rotation_from_angles

theta = st.tuples(st.floats(-1.0, 1.0), st.floats(-0.2, 1.4), st.floats(-0.5, 2.4),
                  st.floats(0.05, 2.4))


def workplane_of(geom, th):
    """p_DW in workplane coordinates from the 3-D FK (independent of the mapping's shortcut)."""
    D, _, W = arm.forward(geom, th)
    R = rotation_from_angles(th[0], th[1])
    p = R.T @ (np.array(W) - np.array(D))  # in the deltoid frame: (x_D, y_D, z_D)
    assert abs(p[1]) < 1e-9  # W lies in the workplane
    return np.array([-p[2], p[0]])


@given(theta)
def test_joint_mapping_is_identity(rig, th):
    m = JointMapping(rig.human, rig.robot)
    assert m.command(th) == tuple(th)
    assert np.array_equal(m.command_batch(np.array([th])), np.array([th]))


@given(theta)
def test_hybrid_mapping_is_the_papers_equations(rig, th):
    """theta_cmd1,2 = theta_H1,2; the robot workplane point = (L_R/L_H) p_HDW when reachable."""
    h, r = rig.human, rig.robot
    cmd = TaskMapping(h, r).command(th)
    assert cmd[:2] == th[:2]
    target = (r.length / h.length) * workplane_of(h, th)
    reached = workplane_of(r, cmd)
    dist = np.linalg.norm(target)
    if r.reach_min + 1e-9 < dist < r.reach_max - 1e-9:
        assert np.allclose(reached, target, atol=1e-9)
    else:  # clamped onto the boundary along the same direction
        assert math.isclose(np.linalg.norm(reached), min(max(dist, r.reach_min), r.reach_max),
                            abs_tol=1e-9)
        assert np.allclose(reached / np.linalg.norm(reached), target / dist, atol=1e-7)
    assert (cmd[3] >= 0) == (th[3] >= 0)  # elbow branch follows the human's


def test_scaling_by_arm_length_ratio(rig):
    """Same proportions (robot = human scaled): the task mapping is then the joint mapping."""
    h = rig.human
    small = arm.ArmGeometry(h.L1 * 0.5, h.upper * 0.5, h.forearm * 0.5, h.elbow_max)
    rng = np.random.default_rng(0)
    th = rng.uniform([-1, 0, 0, 0.1], [1, 1.3, 2, 2.4], (200, 4))
    for cls in (TaskMapping, Task3DMapping):
        assert np.allclose(cls(h, small).command_batch(th), th, atol=1e-9)
    W_h = arm.end_effector_batch(h, th)
    W_r = arm.end_effector_batch(rig.robot, Task3DMapping(h, rig.robot).command_batch(th))
    ok = np.linalg.norm(W_r, axis=1) > 0  # reachable ones: exact scaling
    s = rig.robot.length / h.length
    reach = np.sqrt(np.sum((s * W_h) ** 2, axis=1) - rig.robot.L1**2)
    ok &= (reach > rig.robot.reach_min + 1e-6) & (reach < rig.robot.reach_max - 1e-6)
    assert ok.sum() > 100
    assert np.allclose(W_r[ok], s * W_h[ok], atol=1e-9)


@given(theta)
def test_task3d_keeps_swivel_and_scaled_position(rig, th):
    h, r = rig.human, rig.robot
    cmd = Task3DMapping(h, r).command(th)
    _, E, W = arm.forward(h, th)
    s = r.length / h.length
    Wt = np.array(W) * s
    reach = math.sqrt(max(Wt @ Wt - r.L1**2, 0))
    if r.reach_min + 1e-6 < reach < r.reach_max - 1e-6:
        assert np.allclose(arm.end_effector(r, cmd), Wt, atol=1e-9)
        assert math.isclose(
            math.remainder(arm.swivel_angle(r, cmd) - arm.swivel_of(E, W), 2 * math.pi), 0,
            abs_tol=1e-7)
    assert all(math.isfinite(v) for v in cmd)


@given(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)))
def test_every_mapping_is_finite_and_batch_equals_scalar(rig, th):
    for name, cls in MAPPINGS.items():
        m = cls(rig.human, rig.robot)
        c = m.command(th)
        assert all(math.isfinite(v) for v in c), name
        # atol 1e-7, not 1e-9: at a straight elbow the IK's acos turns one ulp of difference
        # between numpy's and math's rounding into sqrt(2 ulp) ~ 1.5e-8 rad (hypothesis found
        # theta = (0, 0, 2.7658, 0): task differed by 1.4e-8)
        assert np.allclose(m.command_batch(np.array([th]))[0], c, atol=1e-7), name


def test_unreachable_targets_clamp_not_nan(rig):
    # a fully stretched human arm asks for more than the elbow range allows, and vice versa
    th = np.array([[0.2, 0.5, 1.0, 0.0], [0.2, 0.5, 1.0, 2.6], [0.0, 0.0, 0.0, math.pi]])
    for cls in (TaskMapping, Task3DMapping):
        cmd = cls(rig.human, rig.robot).command_batch(th)
        assert np.all(np.isfinite(cmd))
        assert np.all(np.abs(cmd[:, 3]) <= rig.robot.elbow_max + 1e-9)


def test_registry_and_errors(rig):
    assert set(MAPPINGS) == {"joint", "task", "task3d"}
    assert make_mapping("task3d", rig.human, rig.robot).name == "task3d"
    with pytest.raises(ConfigError, match="allowed"):
        make_mapping("cartesian", rig.human, rig.robot)


def test_targets_board_reachable_within_robot_limits(rig):
    """Every target centre is reachable by the robot with a natural swivel inside its joint
    limits."""
    lo, hi = np.array(rig.safety.joint_min), np.array(rig.safety.joint_max)
    for name, c in rig.robot_targets.centres().items():
        ok = False
        for sw in np.linspace(-1.2, 0.3, 31):
            th = np.array(arm.ik_position(rig.robot, c, sw, 1.0))
            if (np.allclose(arm.end_effector(rig.robot, th), c, atol=1e-9)
                    and np.all((th >= lo) & (th <= hi))):
                ok = True
                break
        assert ok, name
