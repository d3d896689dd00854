"""The offset experiment read through the linkage (batak/teleop/OFFSETS.md)."""

import math

import numpy as np

from batak.analysis.fig_offsets import arm_heights
from batak.teleop.linkage import d_frame
from batak.teleop.offset import frontal_sweep, orientation_offsets
from batak.teleop.rotations import angles_from_rotation, rotation_from_angles, ry


def _table(rig):
    rows = orientation_offsets(rig.human, rig.robot, rig.linkage, mappings=("joint", "task"))
    return {(r["linkage"], r["theta_h2_deg"], r["mapping"]): r for r in rows}


def test_an_ideal_linkage_reports_the_pose_to_its_encoder_resolution(rig):
    th = frontal_sweep(rig.human, math.radians(45.0), n=41)
    L = rig.linkage
    th_h = L.theta_h_from_counts(L.counts_from_q(L.encoder_angles(th, "yaw_roll")))
    assert np.max(np.abs(th_h - th)) < math.radians(0.05)


def test_roll_yaw_frame_keeps_the_pitch_axis_and_the_upper_arm(rig):
    rng = np.random.default_rng(3)
    th = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-0.2, 1.3, 50),
                          rng.uniform(-0.5, 2, 50), rng.uniform(0, 2, 50)])
    ideal = rotation_from_angles(th[:, 0], th[:, 1])
    frame, c = d_frame(th, "roll_yaw")
    np.testing.assert_allclose(frame[:, :, 1], ideal[:, :, 1], atol=1e-12)  # n shared
    q = rig.linkage.encoder_angles(th, "roll_yaw")
    np.testing.assert_allclose(rig.linkage.r_hod(q), frame, atol=1e-9)
    # the upper arm the linkage holds is the arm's: R_D Ry(-q6) = R_OD Ry(-theta_3)
    np.testing.assert_allclose(frame @ ry(-q[:, 5]), ideal @ ry(-th[:, 2]), atol=1e-9)
    # no twist with the arm in yaw 0 or roll 0: eq. 1 exact there
    for col in (0, 1):
        flat = th.copy()
        flat[:, col] = 0.0
        assert np.max(np.abs(d_frame(flat, "roll_yaw")[1])) < 1e-12
    a, b = angles_from_rotation(frame)
    assert np.max(np.abs(a - th[:, 0])) > 0.01  # eq. 1 moves part of the twist into theta_H1


def test_ideal_linkage_task_offset_is_the_deltoid_ratio_times_cos_theta_h2(rig):
    t = _table(rig)
    at0, at45 = t[("yaw_roll", 0.0, "task")], t[("yaw_roll", 45.0, "task")]
    assert abs(at0["offset_frontal_deg"]) < 0.05 and abs(at45["offset_frontal_deg"]) < 0.05
    ratio = at45["offset_top_deg"] / at0["offset_top_deg"]
    assert math.isclose(ratio, math.cos(math.radians(45.0)), rel_tol=0.02)
    k = rig.robot.L1 / rig.robot.length - rig.human.L1 / rig.human.length
    assert math.isclose(at0["max_gap_nd"], k, rel_tol=0.02)
    # the model's own sweep: theta_1 moves five times more than theta_3 at either roll
    for roll in (0.0, 45.0):
        r = t[("yaw_roll", roll, "task")]
        assert r["d_theta_h1_deg"] > 4 * r["d_theta_h3_deg"]


def test_a_twisting_linkage_reproduces_the_papers_explanation(rig):
    t = _table(rig)
    for m in ("joint", "task"):
        at45, at0 = t[("roll_yaw", 45.0, m)], t[("roll_yaw", 0.0, m)]
        # pronounced at 45 deg, small at 0 deg, in the frontal view, for both mappings
        assert abs(at45["offset_frontal_deg"]) > 10.0
        assert at45["offset_3d_deg"] > 3 * at0["offset_3d_deg"]
        assert abs(at0["offset_frontal_deg"]) < 2.0
    r45, r0 = t[("roll_yaw", 45.0, "task")], t[("roll_yaw", 0.0, "task")]
    # theta_H1 and theta_H3 change by similar amounts at 45 deg, theta_H1 far more at 0 deg
    assert 0.7 < r45["d_theta_h3_deg"] / r45["d_theta_h1_deg"] < 1.4
    assert r0["d_theta_h1_deg"] > 4 * r0["d_theta_h3_deg"]


def test_subjects_reach_higher_under_the_joint_mapping(rig):
    h = arm_heights(rig, rig.human)
    assert len(h) == 6
    np.testing.assert_allclose(h["human_height_task_ndl"], h["robot_height_ndl"], atol=2e-3)
    assert (h["human_height_joint_ndl"] > h["robot_height_ndl"] + 0.03).all()
