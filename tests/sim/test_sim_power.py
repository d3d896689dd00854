"""The power-analysis helper: exact sign-flip test and seeded simulated studies."""

from pathlib import Path

import numpy as np
import pytest

from batak.sim import load_subjects
from batak.sim.power import power, sign_flip_p, simulate_stable_means

SUBJECTS = Path(__file__).resolve().parents[2] / "subjects"


def test_sign_flip_p_is_exact():
    assert sign_flip_p(np.ones(6)) == pytest.approx(2 / 64)
    assert sign_flip_p(np.array([1.0, -1.0])) == 1.0


def test_simulated_studies_are_seeded_and_shaped():
    subjects = load_subjects(SUBJECTS)
    orders = [("joint", "task")] * 3 + [("task", "joint")] * 3
    a = simulate_stable_means(subjects, orders, "RxnS", 12, 2, np.random.default_rng(1))
    b = simulate_stable_means(subjects, orders, "RxnS", 12, 2, np.random.default_rng(1))
    assert a.shape == (2, 6, 2)
    np.testing.assert_array_equal(a, b)
    assert np.all((a > 0.2) & (a < 2.0))
    assert 0.0 <= power(a) <= 1.0
