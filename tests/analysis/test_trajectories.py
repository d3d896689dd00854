"""Path shape, orientation offsets and step responses."""

import math

import numpy as np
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
