"""``batak sim fit``: its pieces, a small round trip through the full chain, its faults, and
``batak power`` on what it writes.

The round trip here is the fast one: four subjects drawn from a population with two planted
values far from the shipped population (reaction mu 0.215 s against 0.167 s, anticipations
5 % of presentations against 1.1 %), simulated through the full chain (``run_demo``: board,
engine, teleop chain), unblinded, fitted with the shipped population as --base. It fails if
the fit kept the base, or got either value wrong by more than its tolerance: mu within
15 ms (four subjects' between-subject sd of 10 ms gives a mean's sd of 5 ms, the onset
correction's bias is a few ms), anticipations within a factor 1.6 (about 30 events a subject:
a pooled rate's sd is about 10 %, four subjects' spread widens it). The thorough round trip,
every key over 24 subjects, is ``test_fit_roundtrip.py`` (slow).
"""

import json
import math
import shutil
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from batak.analysis import report_power
from batak.cli import app
from batak.sim import fit_data
from batak.sim.demo import run_demo
from batak.sim.fit_subject import ex_gaussian, lapses
from batak.sim.population import load_population, parse_population, population_text
from batak.sim.reaching import MinJerkPath
from batak.store import open_store

pytestmark = pytest.mark.xdist_group("fit")  # one worker: the studies are simulated once
runner = CliRunner()
PLANTED = {"reaction.mu_s": 0.215, "reaction.anticipation_p": 0.05}


def fails(*args):
    """Through the real entry point: one line on stderr, a non-zero exit."""
    proc = subprocess.run([sys.executable, "-m", "batak", *args], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode != 0, proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0], proc.stdout + proc.stderr


def unblind(db: str) -> None:
    store = open_store(db)
    try:
        store.record_unblinding("test", "fit the population")
    finally:
        store.close()


def test_a_stroke_is_cut_at_its_onset_and_timed_from_the_samples():
    """A minimum-jerk stroke sampled at 200 Hz (the log's rate): onset and duration come back
    within a millisecond, though the samples fall 5 ms apart and neither on the onset."""
    path = MinJerkPath(np.array([0.2, 0.0, -0.25]), np.array([0.45, 0.1, 0.0]), 0.3137)
    onset = 0.2123
    t = np.arange(0.0, 1.2, 0.005)
    xyz = path.position(np.clip(t - onset, 0.0, path.duration_s))
    hit = onset + 0.8 * path.duration_s
    got_onset, duration, distance = fit_data.stroke(t, xyz, hit)
    assert got_onset == pytest.approx(onset, abs=1e-3)
    assert duration == pytest.approx(path.duration_s, abs=1e-3)
    assert distance == pytest.approx(path.distance_m, rel=2e-3)  # rest: under 1 % of peak speed


def test_the_ex_gaussian_is_recovered_and_lapses_do_not_inflate_its_tail():
    rng = np.random.default_rng(3)
    x = rng.normal(0.17, 0.018, 3000) + rng.exponential(0.04, 3000)
    lapse = rng.random(3000) < 0.01
    x[lapse] += rng.exponential(0.45, lapse.sum())
    mu, sigma, tau, cut = ex_gaussian(x)
    assert mu == pytest.approx(0.17, abs=0.004)
    assert sigma == pytest.approx(0.018, rel=0.2)
    assert tau == pytest.approx(0.04, rel=0.12)
    assert (x > cut).sum() >= 0.5 * lapse.sum()


def test_a_written_population_reads_back_with_its_fit_record(tmp_path):
    import tomllib

    pop = load_population()
    fit = {"study": "s", "database": "d.sqlite", "base": "population.toml", "subjects": 4,
           "seed": 0, "bootstrap": 20,
           "param": {"reaction.mu_s": {"status": "fitted", "how": "x", "subjects": 4,
                                       "centre_95": [0.16, 0.17], "spread_95": [0.0, 0.02]}}}
    text = population_text(replace(pop, fit=fit), "a header")
    back = parse_population(tomllib.loads(text), tmp_path / "p.toml")
    assert back.params == pop.params and back.effects == pop.effects
    assert back.correlations == pop.correlations and back.curve_models == pop.curve_models
    assert back.fit["param"]["reaction.mu_s"]["centre_95"] == (0.16, 0.17)


def test_lapses_are_recovered_from_every_onset_pooled_over_subjects():
    """Twelve subjects of 240 onsets with 2 % lapses of mean 0.4 s (about 58 lapses): the
    mixture recovers both within 30 % (a rate's relative se here is about 1/sqrt(58), 13 %),
    and expects about as many lapses as were drawn."""
    rng = np.random.default_rng(5)
    onsets, fitted, drawn = [], [], 0
    for _ in range(12):
        mu, sigma, tau = rng.normal(0.17, 0.01), rng.normal(0.016, 0.002), rng.normal(0.04, 0.006)
        x = rng.normal(mu, sigma, 240) + rng.exponential(tau, 240)
        lapse = rng.random(240) < 0.02
        x[lapse] += rng.exponential(0.4, lapse.sum())
        drawn += lapse.sum()
        onsets.append(x)
        fitted.append(ex_gaussian(x)[:3])
    p, mean_s, expected = lapses(onsets, *np.array(fitted).T)
    assert p == pytest.approx(0.02, rel=0.3) and mean_s == pytest.approx(0.4, rel=0.3)
    assert expected == pytest.approx(drawn, rel=0.3)


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    """A four-subject study simulated from the planted population, unblinded; its fit."""
    where = tmp_path_factory.mktemp("fit")
    base = load_population()
    params = dict(base.params)
    for key, value in PLANTED.items():
        params[key] = replace(params[key], centre=value)
    planted_file = where / "planted.toml"
    planted_file.write_text(population_text(replace(base, params=params)))
    db = str(where / "study.sqlite")
    run_demo(db, "wang2021", 4, seed=3, workers=2, population=planted_file)
    unblind(db)
    out = where / "fitted.toml"
    result = runner.invoke(app, ["sim", "fit", "--db", db, "--out", str(out), "--bootstrap",
                                 "40"])
    assert result.exit_code == 0, (result.output, result.exception)
    return db, out, result.output


def test_the_fit_recovers_planted_values_the_base_does_not_have(planted):
    _, out, output = planted
    fitted = load_population(out)
    mu = fitted.params["reaction.mu_s"].centre
    anticipation = fitted.params["reaction.anticipation_p"].centre
    assert abs(mu - PLANTED["reaction.mu_s"]) < 0.015, mu
    assert 1 / 1.6 < anticipation / PLANTED["reaction.anticipation_p"] < 1.6, anticipation
    record = fitted.fit["param"]
    assert record["reaction.mu_s"]["status"] == "fitted"
    lo, hi = record["reaction.mu_s"]["centre_95"]
    assert lo < mu < hi
    kept = [k for k, r in record.items() if r["status"] == "kept"]
    assert "fatigue.tau_h" in kept and all(record[k]["how"] for k in kept)
    assert fitted.params["fatigue.tau_h"] == load_population().params["fatigue.tau_h"]
    assert "kept from the base population" in output
    # four subjects at the shipped 0.6 % have about 6 lapses in their 960 onsets: too few
    for key in ("reaction.lapse_p", "reaction.lapse_mean_s"):
        assert record[key]["status"] == "kept" and "lapses expected" in record[key]["how"]
        assert fitted.params[key] == load_population().params[key]


def test_power_answers_from_a_fitted_population(planted):
    _, out, _ = planted
    result = runner.invoke(app, ["power", "--population", str(out), "--n", "4,8",
                                 "--studies", "40", "--json"])
    assert result.exit_code == 0, (result.output, result.exception)
    answer = json.loads(result.output)
    assert answer["population"] == load_population(out).name
    assert [p["n"] for p in answer["points"]] == [4, 8]
    assert all(0.0 <= p["power"] <= 1.0 and p["low"] <= p["power"] <= p["high"]
               for p in answer["points"])
    assert "smallest_n" in answer


def test_a_missing_database_is_one_line_and_no_file(tmp_path):
    out = tmp_path / "p.toml"
    line, _ = fails("sim", "fit", "--db", str(tmp_path / "none.sqlite"), "--out", str(out))
    assert "database file not found" in line and not out.exists()


def test_a_file_that_is_not_a_batak_database_is_one_line_and_no_file(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database at all\n" * 40)
    out = tmp_path / "p.toml"
    line, _ = fails("sim", "fit", "--db", str(junk), "--out", str(out))
    assert line.startswith("error:") and not out.exists()


def test_an_empty_study_is_one_line_and_no_file(tmp_path):
    db = str(tmp_path / "s.sqlite")
    assert runner.invoke(app, ["init", "--protocol", "short", "--db", db]).exit_code == 0
    unblind(db)
    out = tmp_path / "p.toml"
    line, _ = fails("sim", "fit", "--db", db, "--out", str(out))
    assert "0 subject(s) completed" in line and not out.exists()
    empty = open_store(str(tmp_path / "e.sqlite"), create=True)
    empty.close()
    line, _ = fails("sim", "fit", "--db", str(tmp_path / "e.sqlite"), "--out", str(out))
    assert "holds no study" in line and not out.exists()


@pytest.fixture(scope="module")
def two_subjects(tmp_path_factory):
    db = str(tmp_path_factory.mktemp("two") / "two.sqlite")
    run_demo(db, "short", 2, seed=1)
    return db


def test_a_blinded_study_is_refused_without_naming_a_mapping(two_subjects, tmp_path):
    out = tmp_path / "p.toml"
    line, everything = fails("sim", "fit", "--db", two_subjects, "--out", str(out))
    assert "batak unblind" in line and not out.exists()
    assert not any(name in everything for name in ("joint", "task"))


@pytest.fixture
def two_unblinded(two_subjects, tmp_path):
    """A copy of the two-subject study, unblinded."""
    db = tmp_path / "copy.sqlite"
    shutil.copy(two_subjects, db)
    unblind(str(db))
    return db


def test_too_few_subjects_is_one_line_and_leaves_an_old_file_as_it_was(two_unblinded, tmp_path):
    db = two_unblinded
    out = tmp_path / "p.toml"
    out.write_text("an older file\n")
    line, _ = fails("sim", "fit", "--db", str(db), "--out", str(out))
    assert "2 subject(s) completed" in line and "at least 4" in line
    assert out.read_text() == "an older file\n"
    assert sorted(p.name for p in tmp_path.iterdir() if "sqlite" not in p.name) == ["p.toml"]


def test_the_default_demo_still_runs_the_subject_files():
    from batak.builtin import SUBJECTS_DIR
    from batak.sim.demo import study_subjects
    from batak.sim.subject_file import load_subjects

    assert study_subjects(SUBJECTS_DIR, None, 6, 0) == load_subjects(SUBJECTS_DIR)
    drawn = study_subjects(SUBJECTS_DIR, SUBJECTS_DIR / "population.toml", 9, 4)
    assert [p.code for p in drawn] == [f"P{i:03d}" for i in range(1, 10)]
    assert not math.isclose(drawn[0].reaction.mu_s, drawn[1].reaction.mu_s)


def test_the_report_of_an_unblinded_pilot_plans_the_next_study(planted, tmp_path):
    """``batak report`` on the four-subject pilot: the power part, its table and figures."""
    db, _, _ = planted
    out = tmp_path / "report"
    result = runner.invoke(app, ["report", "--db", db, "--out", str(out),
                                 "--power-studies", "20"])
    assert result.exit_code == 0, (result.output, result.exception)
    page = (out / "report.md").read_text()
    part = page[page.index("## Planning the next study"):]
    assert "these 4" in part and "20 simulated studies per N" in part
    rows = [line for line in part.splitlines() if line.startswith("| ") and "vs task" in line]
    assert [r.split(" | ")[1] for r in rows] == ["Seq", "Seq", "RxnS", "RxnM"], rows
    table = pd.read_csv(out / "tables" / "power.csv")
    assert set(table["n"]) == set(report_power.NS)
    assert (table["studies"] == 20).all() and table["power"].between(0, 1).all()
    for effect, test in report_power.QUESTIONS:
        assert (out / "figures" / f"power_{effect}_{test}.png").exists()


def test_the_stable_outcome_is_put_in_as_the_slowdown_that_reproduces_it():
    """A stable-mean ratio observed in a pilot is what the simulated studies then show (the
    lasting slowdown behind it is larger: it scales only part of a response)."""
    from batak.engine.protocol import load_protocol
    from batak.sim import surrogate as sg
    from batak.sim.power import Question
    from batak.sim.power_sweep import points, sweep, units

    design, pop = sg.design(load_protocol("wang2021")), load_population()
    slowdown = report_power.slowdown_for(design, pop, "RxnS", 0.03)
    assert slowdown > 0.03
    q = Question(effect="stable", test="RxnS", size=slowdown)
    [pt] = points(sweep(units(design, pop, q, [12], 300, seed=5)), q)
    assert abs(pt.relative_difference - 0.03) < 0.004, pt


def test_a_blinded_pilot_gets_no_power_part_and_names_no_mapping(two_subjects, tmp_path):
    out = tmp_path / "report"
    result = runner.invoke(app, ["report", "--db", two_subjects, "--out", str(out)])
    assert result.exit_code == 0, (result.output, result.exception)
    page = (out / "report.md").read_text()
    assert report_power.BLINDED in page and not (out / "tables" / "power.csv").exists()
    assert not any(name in page for name in ("joint", "task"))


def test_a_protocol_the_surrogate_does_not_cover_says_why_its_power_part_is_left_out(
        two_unblinded, tmp_path):
    out = tmp_path / "report"
    result = runner.invoke(app, ["report", "--db", str(two_unblinded), "--out", str(out)])
    assert result.exit_code == 0, (result.output, result.exception)
    part = (out / "report.md").read_text().split("## Planning the next study")[1]
    assert "_Left out:" in part  # the short protocol's three mappings are refused first
    assert "the protocol has joint, task, task3d" in part, part
    assert not (out / "tables" / "power.csv").exists()
