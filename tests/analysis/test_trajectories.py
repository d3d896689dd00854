"""Path shape, orientation offsets and step responses."""

import math

import numpy as np
import pandas as pd
import pytest

from batak.analysis import tables as T
from batak.analysis import trajectories as TJ
from batak.analysis.load import load_samples, load_study
from batak.analysis.samples_table import samples_table
from batak.teleop.rig import load_rig
from tests.analysis.known import ANGLE_DEG, L_H, L_R


def test_straightness_and_height_by_hand():
    corner = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], dtype=float)
    assert TJ.straightness(corner) == pytest.approx(2 / math.sqrt(2))
    assert TJ.straightness(corner, cuts=[1]) == pytest.approx(1.0)  # two straight movements
    assert math.isnan(TJ.straightness(corner[:1]))
    assert TJ.path_length(corner) == 2.0


def test_strokes_are_cut_where_the_path_comes_to_rest():
    """Out to a target, a pause, back home, a pause (as in RxnS): two straight strokes, however
    far apart the strikes, and an overshoot past the target counts in its own stroke."""
    t = np.arange(0.0, 2.0, 0.005)
    def stroke(t0):
        s = np.clip((t - t0) / 0.4, 0, 1)
        return s * s * s * (10 - 15 * s + 6 * s * s)

    u = stroke(0.2) - 0.95 * stroke(1.0)  # out 0.2-0.6 s, back (nearly home) 1.0-1.4 s
    out_and_back = np.column_stack([0.3 * u, 0.1 * u, 0 * u])
    cuts = TJ.rest_cuts(t, out_and_back)
    assert len(cuts) == 1 and 0.6 <= t[cuts[0]] <= 1.0
    assert TJ.straightness(out_and_back, cuts) == pytest.approx(1.0)
    assert TJ.straightness(out_and_back) > 10  # one chord home to home
    bump = out_and_back.copy()
    bump[:, 0] += 0.03 * np.exp(-((t - 0.65) / 0.05) ** 2)  # past the target and back
    assert TJ.straightness(bump, TJ.rest_cuts(t, bump)) > 1.05
    assert len(TJ.rest_cuts(t, np.zeros((len(t), 3)))) == 0  # never moved


def test_orientation_offset_is_sign_free():
    s = np.linspace(0, 1, 20)
    a = np.column_stack([s, np.zeros_like(s)])
    for deg in (0, 30, 60, 90, 150):
        r = math.radians(deg)
        b = np.column_stack([s * math.cos(r), s * math.sin(r)])
        assert TJ.orientation_offset_deg(a, b) == pytest.approx(min(deg, 180 - deg), abs=1e-6)
    assert math.isnan(TJ.orientation_offset_deg(a, np.zeros((5, 2))))


def test_default_robot_length_is_the_rigs():
    rig = load_rig()
    assert TJ.default_robot_length() == pytest.approx(rig.robot.upper + rig.robot.forearm)


def test_metrics_on_known_samples(known):
    store, _ = known
    data = load_study(store)
    trials = T.trials_table(data)
    samples = samples_table(load_samples(store, data), data, L_R)
    last = TJ.last_trials(samples, trials=trials)
    assert sorted(last["trial"].unique()) == [12]  # trial 7 is not among the last five
    m = TJ.trajectory_metrics(samples, trials=trials)
    assert len(m) == 1
    row = m.iloc[0]
    assert (row.subject, row.mapping, row.test, row.trial) == ("S01", "A", "Seq", 12)
    assert row.human_straightness == pytest.approx(1.0)
    assert row.robot_straightness == pytest.approx(1.0)
    assert row.human_peak_height_ndl == pytest.approx(0.1 / L_H["S01"], rel=1e-6)
    assert row.robot_peak_height_ndl == pytest.approx(0.05 / L_R, rel=1e-6)
    assert row.offset_frontal_deg == pytest.approx(ANGLE_DEG, abs=1e-3)
    assert math.isnan(row.offset_sagittal_deg)  # the human path is a point in x-z


def synthetic_last(segments):
    """Samples of one trial (S01 robot A RxnM, trial 1): each segment (t0, t1, n, start,
    end) a straight ndl path at constant speed, human and robot alike (robot shifted by 1)."""
    rows = []
    for t0, t1, n, p0, p1 in segments:
        for s in np.linspace(0, 1, n):
            p = np.asarray(p0) + s * (np.asarray(p1) - np.asarray(p0))
            row = {"subject": "S01", "section": "robot", "mapping": "A", "test": "RxnM",
                   "part": 1, "trial": 1, "session_id": "s1", "t_s": t0 + s * (t1 - t0)}
            row |= dict(zip(TJ.ndl_columns("human"), p, strict=True))
            row |= dict(zip(TJ.ndl_columns("robot"), p + 1, strict=True))
            rows.append(row)
    return pd.DataFrame(rows).astype({"part": "Int64", "trial": "Int64"})


def test_mean_paths_average_movements_in_their_own_time():
    last = synthetic_last([(0.0, 0.4, 40, (0, 0, 0), (0, 1, 0)),  # toward TR, slow
                           (1.0, 1.2, 9, (0, 0, 0), (0, 1, 0)),  # toward TR, fast
                           (2.0, 2.3, 30, (0, 0, 0), (0, 0, 1)),  # toward TM
                           (3.0, 3.001, 1, (0, 0, 0), (0, 0, 1))])  # one sample: skipped
    moves = pd.DataFrame({"subject": "S01", "section": "robot", "mapping": "A",
                          "test": "RxnM", "part": [1] * 4, "trial": [1] * 4,
                          "session_id": "s1", "target": ["TR", "TR", "TM", "TM"],
                          "start_s": [0.0, 1.0, 2.0, 3.0], "end_s": [0.4, 1.2, 2.3, 3.001]})
    moves = moves.astype({"part": "Int64", "trial": "Int64"})
    paths = TJ.mean_paths(last, moves, n_points=11)
    tr = paths[paths["target"] == "TR"].sort_values("point")
    assert len(tr) == 11 and (tr["n_moves"] == 2).all()
    np.testing.assert_allclose(tr["human_ee_y_ndl"], np.linspace(0, 1, 11), atol=1e-12)
    np.testing.assert_allclose(tr["robot_ee_y_ndl"], np.linspace(1, 2, 11), atol=1e-12)
    tm = paths[paths["target"] == "TM"]
    assert (tm["n_moves"] == 1).all() and tm["human_ee_z_ndl"].max() == pytest.approx(1.0)
    assert TJ.mean_paths(last.iloc[:0], moves).empty


def test_movements_run_from_hit_minus_time_to_the_hit():
    hits = pd.DataFrame({"subject": "S01", "section": "robot", "mapping": "A", "test": "RxnM",
                         "part": [1, 1, 1], "trial": [1, 1, 1], "session_id": "s1",
                         "target": ["TR", "TM", "BL"], "valid": [True, True, False],
                         "rt_ms": [250.0, np.nan, 300.0],
                         "board_us": [2_000_000, 3_000_000, 4_000_000]})
    mv = TJ.movements(hits, lambda sid, b: b / 1e6)
    assert len(mv) == 1 and mv["target"].iloc[0] == "TR"
    assert (mv["start_s"].iloc[0], mv["end_s"].iloc[0]) == pytest.approx((1.75, 2.0))
