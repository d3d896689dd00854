"""Practice curves, order-dependent transfer, fatigue and trial noise."""

from dataclasses import replace

import numpy as np
import pytest

from batak.sim.learning import (
    LearningState,
    fatigue_factor,
    next_trial_noise,
    practice_factor,
)
from batak.sim.subject_file import (
    CurveParams,
    FatigueParams,
    LearningParams,
    NoiseParams,
    TransferParams,
)

POWER = CurveParams(model="power", gain=1.2, asymptote=1.15, alpha=0.35, offset=0.5)
EXPO = CurveParams(model="exponential", gain=1.0, asymptote=1.10, rate=0.12)
HUMAN = CurveParams(model="power", gain=0.2, asymptote=1.0, alpha=0.3, offset=1.0)


def learning(joint=POWER, task=POWER, cross_test=0.5):
    return LearningParams(
        human=HUMAN, joint=joint, task=task, cross_test=cross_test, reaction_share=0.4
    )


@pytest.mark.parametrize("curve", [POWER, EXPO, HUMAN])
def test_learning_curves_decrease_and_converge(curve):
    n = np.arange(0, 201)
    f = practice_factor(curve, n)
    assert f[0] == pytest.approx(curve.asymptote * (1 + curve.gain))
    assert np.all(np.diff(f) < 0)
    assert np.all(f > curve.asymptote)
    assert practice_factor(curve, 1e6) == pytest.approx(curve.asymptote, rel=0.02)
    # Diminishing returns: each step gains less than the one before.
    assert np.all(np.diff(f, 2) > 0)


def test_power_curve_is_A_plus_B_n_plus_E_to_minus_alpha():
    n = np.array([0.0, 3.0, 10.0, 40.0])
    a, e, alpha = POWER.asymptote, POWER.offset, POWER.alpha
    b = a * POWER.gain * e**alpha
    np.testing.assert_allclose(practice_factor(POWER, n), a + b * (n + e) ** -alpha)


def run_block(state, skill, tests, n):
    factors = []
    for _ in range(n):
        for test in tests:
            factors.append(state.factor(skill, "Seq"))
            state.record_trial(skill, test)
    return factors


def second_mapping_curve(order, transfer):
    state = LearningState(learning(), transfer)
    run_block(state, order[0], ["Seq"], 30)
    return run_block(state, order[1], ["Seq"], 30)


def test_transfer_is_asymmetric_so_order_matters():
    """Joint first, then task: the task curve starts lower than joint after task."""
    transfer = TransferParams(joint_to_task=0.6, task_to_joint=0.1)
    task_second = second_mapping_curve(("joint", "task"), transfer)
    joint_second = second_mapping_curve(("task", "joint"), transfer)
    # Same curve parameters for both mappings, so any difference is the order.
    assert task_second[0] < joint_second[0]
    assert np.all(np.array(task_second) <= np.array(joint_second))
    fresh = practice_factor(POWER, 0)
    assert joint_second[0] < fresh  # some transfer, but little
    assert task_second[0] == pytest.approx(practice_factor(POWER, 0.6 * 30))


def test_symmetric_transfer_removes_the_order_effect():
    transfer = TransferParams(joint_to_task=0.3, task_to_joint=0.3)
    a = second_mapping_curve(("joint", "task"), transfer)
    b = second_mapping_curve(("task", "joint"), transfer)
    np.testing.assert_allclose(a, b)


def test_no_transfer_from_the_human_section_and_partial_across_tests():
    state = LearningState(learning(cross_test=0.5), TransferParams(0.5, 0.5))
    run_block(state, "human", ["Seq", "RxnS", "RxnM"], 20)
    assert state.effective_practice("joint", "Seq") == 0.0
    for _ in range(10):
        state.record_trial("joint", "Seq")
    assert state.effective_practice("joint", "Seq") == 10
    assert state.effective_practice("joint", "RxnS") == pytest.approx(5.0)
    assert state.effective_practice("task", "Seq") == pytest.approx(5.0)
    assert state.trials("human", "RxnM") == 20


def test_fatigue_drifts_slowly_and_saturates():
    p = FatigueParams(max_slowdown=0.15, tau_h=2.0)
    t = np.array([0, 600, 3600, 3 * 3600, 6 * 3600, 100 * 3600])
    f = [fatigue_factor(p, x) for x in t]
    assert f[0] == 1.0
    assert np.all(np.diff(f) > 0)
    assert f[1] - 1 < 0.015  # ten minutes in: barely noticeable
    assert f[-1] == pytest.approx(1.15, abs=1e-6)


def test_trial_noise_has_the_stated_sd_and_correlation():
    p = NoiseParams(trial_sd=0.06, trial_rho=0.5)
    rng = np.random.default_rng(11)
    z = [0.0]
    for _ in range(60_000):
        z.append(next_trial_noise(z[-1], p, rng))
    z = np.array(z[1000:])
    assert z.std() == pytest.approx(0.06, rel=0.03)
    assert np.corrcoef(z[:-1], z[1:])[0, 1] == pytest.approx(0.5, abs=0.02)


def test_unknown_skill_or_test_raises():
    state = LearningState(learning(), TransferParams(0.5, 0.1))
    with pytest.raises(ValueError):
        state.record_trial("robot", "Seq")
    with pytest.raises(ValueError):
        state.record_trial("joint", "RxnX")
    with pytest.raises(ValueError):
        learning().curve("both")
    assert replace(POWER, gain=0.0) != POWER
