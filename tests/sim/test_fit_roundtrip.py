"""The thorough round trip (slow): 24 subjects drawn from the shipped population, simulated
through the full chain, fitted back; every fitted centre against the drawn subjects' own.

The truth is the drawn subjects' values (``study_subjects`` draws them again from the seed),
summarised as the fit summarises (mean for a normal key, geometric mean for a lognormal one),
so the tolerances are the fit's error, not the sampling of 24 people. ``TOLERANCE`` gives
each key's, relative unless marked, and why (ASSUMPTIONS.md, "Fitting a population", has the
biases): a key not listed is kept or unidentified here and must say so.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from batak.builtin import SUBJECTS_DIR
from batak.sim.demo import run_demo, study_subjects
from batak.sim.fit import fit_population
from batak.sim.fit_data import read_study
from batak.sim.population import POPULATION_FILE, load_population
from batak.store import open_store

N, SEED = 24, 1
ABSOLUTE = {
    # measured outright (the subjects' arm lengths are recorded), in m
    "anthropometrics.l1_m": 1e-4, "anthropometrics.upper_arm_m": 1e-4,
    "anthropometrics.forearm_m": 1e-4,
    # a share of practice: the 12 task-first subjects' joint curves, the rig's times in them
    "transfer.task_to_joint": 0.05,
}
TOLERANCE = {
    # onsets cut at motion onset: 120 a subject, the practice and fatigue left in them
    # taken at the base's centre (a few per cent either way), the trials' noise divided out
    "reaction.mu_s": 0.05, "reaction.sigma_s": 0.35, "reaction.tau_s": 0.25,
    "reaction.hick_b_s_per_bit": 0.08,
    # per-presentation counts: about 8 anticipations and 9 wrong targets a subject
    "reaction.anticipation_p": 0.35, "reaction.wrong_target_p": 0.35,
    # pooled over the subjects' 5 760 RxnS/RxnM onsets, about 35 lapses: on model draws
    # (24 subjects, 8 studies) the rate's sd_log is 0.24, the mean's 0.18; two and a half sd
    "reaction.lapse_p": 0.6, "reaction.lapse_mean_s": 0.45,
    # Fitts' a and b trade off over the human section's narrow span of difficulty (log2(D/W+1)
    # 2.3-3.4 bits): each alone within 40 %, the time they give for a stroke within 5 %
    "movement.fitts_a_s": 0.4, "movement.fitts_b_s_per_bit": 0.4,
    "movement.duration_cv": 0.15, "noise.trial_sd": 0.3, "noise.trial_rho": 0.5,
    # robot Seq curves: the rig's times (its teleop lag adds, its pace floor caps), so a gain
    # is the rig's, below the fist's, and a rate above it
    "learning.joint.gain": 0.45, "learning.task.gain": 0.45, "learning.joint.rate": 0.5,
    "task_over_joint_rate": 0.5,
}
TIME_TOLERANCE = 0.05  # a stroke's Fitts time at 2.8 bits (the middle of the span)


def truth(drawn, key: str, kind: str) -> float:
    """The drawn subjects' own value of ``key``, summarised as the fit does for ``kind``."""
    section, *rest = key.split(".")
    values = []
    for s in drawn:
        node = getattr(s, section)
        for part in rest:
            node = node.curve(part) if part in ("human", "joint", "task") else getattr(node, part)
        values.append(node)
    x = np.asarray(values, float)
    return float(np.exp(np.mean(np.log(x)))) if kind == "lognormal" else float(np.mean(x))


def compare(fitted, fits, drawn, base) -> list[tuple[str, str, float, float, float]]:
    """Rows (key, status, true, fitted, relative error) for every fitted key and effect."""
    rows = []
    for f in fits:
        if f.status == "kept":
            continue
        if f.key in base.params:
            true = truth(drawn, f.key, base.params[f.key].kind)
        else:
            ratio = [getattr(s.learning.task if f.key == "task_over_joint_rate"
                             else s.learning.joint, "rate" if "rate" in f.key else "asymptote")
                     / getattr(s.learning.joint if f.key == "task_over_joint_rate"
                               else s.learning.task, "rate" if "rate" in f.key else "asymptote")
                     for s in drawn]
            true = float(np.exp(np.mean(np.log(ratio))))
        rows.append((f.key, f.status, true, f.centre, f.centre / true - 1.0))
    return rows


def simulate_and_fit(where) -> tuple:
    db = str(where / "roundtrip.sqlite")
    run_demo(db, "wang2021", N, SEED, workers=2, population=POPULATION_FILE)
    store = open_store(db)
    try:
        store.record_unblinding("test", "round trip")
    finally:
        store.close()
    base = load_population()
    fitted, fits = fit_population(read_study(db), base, seed=0, n_boot=100)
    return fitted, fits, study_subjects(SUBJECTS_DIR, POPULATION_FILE, N, SEED), base


@pytest.mark.slow
def test_the_fit_recovers_a_simulated_population(tmp_path):
    """Every fitted key within its tolerance of the drawn subjects' own values, and the
    Fitts time of a middle stroke within 5 %: see the module doc and ``TOLERANCE``."""
    fitted, fits, drawn, base = simulate_and_fit(tmp_path)
    rows = compare(fitted, fits, drawn, base)
    bad = [(k, t, f) for k, _, t, f, _ in rows
           if abs(f - t) > ABSOLUTE.get(k, TOLERANCE.get(k, math.inf) * abs(t))]
    assert not bad, bad
    # in the surrogate's terms (over RIG_FACTOR): what batak power needs, not the subject
    # model's own number; the round trip found them 6 and 10 % off it
    unlisted = {k for k, *_ in rows} - set(TOLERANCE) - set(ABSOLUTE)
    assert unlisted <= {"learning.task.asymptote", "joint_over_task_asymptote"}, unlisted
    status = {f.key: f.status for f in fits}
    assert status["reaction.lapse_p"] == status["reaction.lapse_mean_s"] == "centre"
    assert status["fatigue.tau_h"] == "kept"
    a, b = (fitted.params[k].centre for k in ("movement.fitts_a_s", "movement.fitts_b_s_per_bit"))
    ta = truth(drawn, "movement.fitts_a_s", "normal")
    tb = truth(drawn, "movement.fitts_b_s_per_bit", "normal")
    assert math.isclose(a + 2.8 * b, ta + 2.8 * tb, rel_tol=TIME_TOLERANCE)
