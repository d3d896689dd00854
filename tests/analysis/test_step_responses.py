"""Step responses cut on the movement (issue 15.1): a subject slower than 600 ms included."""

import math

import numpy as np
import pandas as pd
import pytest

from batak.analysis import step_responses as SR
from batak.teleop.rig import load_rig
from batak.teleop.step_response import robot_step_responses


def min_jerk(s):
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _min_jerk_rise():
    s = np.linspace(0, 1, 200001)
    x = min_jerk(s)
    return s[np.searchsorted(x, 0.9)] - s[np.searchsorted(x, 0.1)]


def slow_subject(rts=(0.72, 0.81, 0.94, 1.05), T=0.3, dwell=0.2, rate=200.0):
    """Samples and onsets of RxnM hits whose reaction times all exceed 600 ms: still until
    the movement starts (at rt - 0.8 T: the hit comes at 80 % of it), a min-jerk reach of
    duration T, a dwell on the target, a min-jerk return."""
    steps = np.array([0.4, -0.2, 0.9, -0.6])
    rows, onsets, t0 = [], [], 100.0
    for k, rt in enumerate(rts):
        start = t0 + rt - 0.8 * T  # the hit comes when 80 % of the movement time has passed
        t = np.arange(t0, start + T + dwell + T + 0.1, 1 / rate)
        out = min_jerk((t - start) / T) - min_jerk((t - start - T - dwell) / T)
        y = np.outer(out, steps * (1 + 0.1 * k)) + np.array([0.1, 0.2, 0.3, 1.0])
        rows.append(pd.DataFrame({"session_id": "s", "t_s": t,
                                  **{f"theta_h{i + 1}": y[:, i] for i in range(4)}}))
        onsets.append({"session_id": "s", "onset_s": t0, "hit_s": t0 + rt,
                       "start": start})
        t0 = t[-1] + 1 / rate
    return pd.concat(rows, ignore_index=True), pd.DataFrame(onsets), T


def test_a_slow_subjects_responses_are_whole_movements_aligned_at_onset():
    samples, onsets, T = slow_subject()
    assert ((onsets["hit_s"] - onsets["onset_s"]) > 0.6).all()
    curves = SR.human_step_curves(samples, onsets)
    assert sorted({c.dof for c in curves}) == sorted(SR.DOF_NAMES)
    assert len(curves) == 4 * len(onsets)
    for c in curves:
        moving = c.t[(c.z > 0.02) & (c.t < T)]
        assert 0.0 <= moving[0] < 0.04  # t = 0 is motion onset (5 % of the peak speed)
        assert c.t[-1] > T * 0.85  # the whole movement (5 % to 1 % of peak speed), past the hit
        assert c.z[-1] == pytest.approx(1.0)
        # a min-jerk reach of duration T: rise = 0.51 T, no overshoot, settling < T
        assert c.metrics.rise_time == pytest.approx(_min_jerk_rise() * T, rel=0.05)
        assert c.metrics.overshoot < 0.01
        assert 0.5 * T < c.metrics.settling_time < T
    table = SR.compare_steps(SR.robot_step_curves(like=curves), curves).set_index("dof")
    assert (table["human_n"] == len(onsets)).all()
    for _, row in table.iterrows():
        assert row["robot_step_rad"] == pytest.approx(row["human_median_step_rad"])
        assert row["robot_matches_or_beats"] == (row["robot_rise_s"]
                                                 <= row["human_fastest_rise_s"])
    assert table["robot_matches_or_beats"].all()  # 170 ms human rises: the robot is faster


def test_a_movement_not_at_rest_in_the_samples_is_left_out():
    samples, onsets, _ = slow_subject(rts=(0.8,))
    cut = samples[samples["t_s"] < onsets["hit_s"].iloc[0] + 0.02]  # logging stopped at the hit
    assert SR.human_step_curves(cut, onsets) == []
    still = samples.assign(theta_h1=0.1, theta_h2=0.2, theta_h3=0.3, theta_h4=1.0)
    assert SR.human_step_curves(still, onsets) == []


def test_human_steps_from_samples():
    t = np.arange(0, 1.0, 0.005)
    y = np.where(t < 0.1, 0.0, 0.5 * (1 - np.exp(-(t - 0.1) / 0.05)))
    samples = pd.DataFrame({"session_id": "s", "t_s": 10 + t, "theta_h1": y, "theta_h2": 0.0,
                            "theta_h3": 0.0, "theta_h4": 0.0})
    onsets = pd.DataFrame({"session_id": ["s"], "onset_s": [10.0], "hit_s": [10.2]})
    curves = SR.human_step_curves(samples, onsets)
    assert [c.dof for c in curves] == ["yaw"]  # the others did not move
    assert curves[0].metrics.rise_time == pytest.approx(0.05 * math.log(9), rel=0.05)
    table = SR.compare_steps(SR.robot_step_curves(), curves).set_index("dof")
    assert table.loc["yaw", "human_n"] == 1 and table.loc["roll", "human_n"] == 0
    assert table.loc["roll", "robot_matches_or_beats"] is None


def test_median_curve_and_its_band():
    t = np.linspace(0, 1, 11)
    curves = [SR.StepCurve("yaw", t, np.clip(t * k, 0, 1), None) for k in (1.0, 2.0, 4.0)]
    q25, q50, q75 = SR.median_curve(curves, np.array([-0.1, 0.25, 2.0]))
    np.testing.assert_allclose(q50, [0.0, 0.5, 1.0])
    assert q25[1] <= q50[1] <= q75[1]


def test_robot_step_curves_match_the_teleop_metrics():
    rig = load_rig()
    curves = SR.robot_step_curves(rig)
    ref = robot_step_responses(rig)
    assert [c.dof for c in curves] == list(ref)
    for c in curves:
        assert c.metrics.rise_time == pytest.approx(ref[c.dof].rise_time, rel=1e-6)
        assert c.z[0] == 0.0 and c.z[-1] == pytest.approx(1.0, abs=0.05)


def test_robot_steady_state_error_is_the_friction_deadband():
    """Yaw and roll share the differential: identical by symmetry, and each stops short of
    its target by no more than Coulomb friction over the PD gain allows."""
    rig = load_rig()
    m = robot_step_responses(rig)
    for field in ("rise_time", "overshoot", "settling_time", "steady_state_error"):
        assert getattr(m["yaw"], field) == pytest.approx(getattr(m["roll"], field), rel=1e-9)
    act = rig.actuators[0]
    deadband = act.coulomb / rig.gains.kp[0] / rig.transmission.differential_ratio
    assert 0.0 < m["yaw"].steady_state_error <= deadband / m["yaw"].amplitude + 1e-9
    assert m["yaw"].steady_state_error > 0.005  # reported, not hidden in a 2 % band
