"""The population file and subjects drawn from it (issue 20, part 1)."""

from dataclasses import FrozenInstanceError

import numpy as np
import pytest

from batak.builtin import SUBJECTS_DIR
from batak.errors import ConfigError
from batak.sim import load_subjects
from batak.sim.behaviour import SimulatedSubject
from batak.sim.population import (
    POPULATION_FILE,
    draw_subjects,
    draw_values,
    load_population,
)
from batak.sim.subject_file import SubjectParams

TEXT = POPULATION_FILE.read_text()


def _write(tmp_path, text):
    p = tmp_path / "pop.toml"
    p.write_text(text)
    return p


def _error(path) -> str:
    with pytest.raises(ConfigError) as exc:
        load_population(path)
    return str(exc.value)


def test_the_shipped_population_loads_into_frozen_dataclasses():
    pop = load_population()
    assert pop.name == "wang2021"
    assert "reaction.mu_s" in pop.params and "fatigue.tau_h" in pop.params
    assert "learning.joint.asymptote" not in pop.params  # set by an effect
    with pytest.raises(FrozenInstanceError):
        pop.effects.task_over_joint_rate = 1.0


def test_the_six_subject_files_stay_the_subjects_directory():
    assert [s.code for s in load_subjects(SUBJECTS_DIR)] == [f"S0{i}" for i in range(1, 7)]


def test_drawing_is_a_pure_function_of_population_n_and_seed():
    pop = load_population()
    a, b = draw_subjects(pop, 5, seed=3), draw_subjects(pop, 5, seed=3)
    assert a == b and len(a) == 5
    assert all(isinstance(s, SubjectParams) for s in a)
    assert draw_subjects(pop, 5, seed=4) != a
    assert [s.code for s in a] == ["P001", "P002", "P003", "P004", "P005"]


def test_each_drawn_subject_runs_in_the_subject_model():
    pop = load_population()
    targets = {"TM": (0.45, 0.0, 0.15), "TL": (0.45, 0.25, 0.15)}
    for params in draw_subjects(pop, 20, seed=0):
        subject = SimulatedSubject(params, np.random.default_rng(0))
        subject.start_trial("RxnM", "robot", "joint")
        r = subject.respond("TM", targets, (0.25, 0.0, -0.3), 2, 0.03)
        assert r.reaction_s > 0


def test_draws_follow_the_distributions_effects_and_correlations():
    pop = load_population()
    v = draw_values(pop, 20_000, np.random.default_rng(1))
    assert np.mean(v["reaction.mu_s"]) == pytest.approx(0.167, abs=0.001)
    assert np.std(v["reaction.mu_s"]) == pytest.approx(0.010, rel=0.05)
    assert np.median(v["reaction.tau_s"]) == pytest.approx(0.038, rel=0.03)
    np.testing.assert_allclose(v["learning.joint.asymptote"],
                               np.clip(v["learning.task.asymptote"] * 0.92, 1.0, 3.0))
    np.testing.assert_allclose(v["learning.task.rate"], v["learning.joint.rate"] * 2.0)
    r = np.corrcoef(v["anthropometrics.upper_arm_m"], v["anthropometrics.forearm_m"])[0, 1]
    assert r == pytest.approx(0.8, abs=0.02)
    assert abs(np.corrcoef(v["reaction.mu_s"], v["fatigue.tau_h"])[0, 1]) < 0.03
    changed = draw_values(pop.with_effects(task_over_joint_rate=1.0), 10,
                          np.random.default_rng(1))
    np.testing.assert_allclose(changed["learning.task.rate"], changed["learning.joint.rate"])


def test_draws_stay_within_the_subject_files_ranges(tmp_path):
    wide = TEXT.replace('lapse_p = { dist = "lognormal", median = 0.006, sd_log = 0.4 }',
                        'lapse_p = { dist = "normal", mean = 0.19, sd = 0.2 }')
    pop = load_population(_write(tmp_path, wide))
    v = draw_values(pop, 2000, np.random.default_rng(0))
    assert v["reaction.lapse_p"].min() == 0.0 and v["reaction.lapse_p"].max() == 0.2
    draw_subjects(pop, 50, seed=0)  # each one passes the subject file's schema


@pytest.mark.parametrize("old, new, says", [
    ("mu_s = { dist = \"normal\", mean = 0.167", "mu_s = { dist = \"normal\", mean = 0.9",
     "key 'reaction.mu_s.mean': expected a number in [0.1, 0.4] s, got 0.9"),
    ("dist = \"normal\", mean = 0.167", "dist = \"gamma\", mean = 0.167",
     "key 'reaction.mu_s.dist': expected one of 'normal', 'lognormal', 'fixed'"),
    ("tau_h = { dist", "tau_hours = { dist", "key 'fatigue.tau_hours': not a known key"),
    ("task_over_joint_rate = 2.0", "", "key 'effects.task_over_joint_rate': missing"),
    ('between = ["reaction.mu_s", "reaction.tau_s"]',
     'between = ["reaction.mu_s", "reaction.tau"]',
     "key 'correlation[1].between[2]': not a drawn key"),
    ("r = 0.8", "r = -0.9", "key 'correlation': the correlations together are not a valid"),
    ('[learning.joint]  # joint-space teleoperation; its lasting slowdown is set by [effects]\n'
     'model = "exponential"', '[learning.joint]\nmodel = "power"',
     "key 'learning.joint.model': expected one of 'exponential', got 'power'"),
])
def test_a_bad_population_file_is_one_line_naming_the_key(tmp_path, old, new, says):
    assert old in TEXT
    path = _write(tmp_path, TEXT.replace(old, new, 1))
    line = _error(path)
    assert line.startswith(f"{path}: ") and says in line, line
    assert "\n" not in line


def test_a_missing_population_file_says_so(tmp_path):
    assert _error(tmp_path / "gone.toml") == f"{tmp_path / 'gone.toml'}: population file not found"
