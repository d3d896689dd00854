"""Power by simulated studies (issue 20 part 3): the tests' level, the analytic paired-t power,
the surrogate's own rules, and ``batak power`` / ``batak bench power`` on the CLI."""

import itertools
import json

import numpy as np
import pytest
from scipy import stats
from typer.testing import CliRunner

from batak.cli import app
from batak.engine.protocol import load_protocol
from batak.sim.population import draw_values, load_population
from batak.sim.power import Question, exchangeable, simulate_outcomes
from batak.sim.power_sweep import power_at, power_curve
from batak.sim.power_tests import analytic_t_power, p_values, sign_flip_p
from batak.sim.surrogate import design, simulate

PROTOCOL = load_protocol("wang2021")
DESIGN = design(PROTOCOL)
POP = load_population()
STUDIES = 2000
N = 8


def test_sign_flip_p_is_exact_and_vectorised():
    assert sign_flip_p(np.ones(6)) == pytest.approx(2 / 64)
    assert sign_flip_p(np.array([1.0, -1.0])) == 1.0
    rows = np.random.default_rng(0).normal(0.3, 1.0, (5, 7))
    np.testing.assert_array_equal(sign_flip_p(rows), [sign_flip_p(r) for r in rows])


def test_sign_flip_above_sixteen_subjects_draws_flips_close_to_the_t_test():
    d = np.random.default_rng(1).normal(0.5, 1.0, (3, 20))
    p = sign_flip_p(d, np.random.default_rng(2))
    p_t = stats.ttest_1samp(d, 0.0, axis=1).pvalue
    np.testing.assert_allclose(p, p_t, atol=0.02)


def test_the_t_and_wilcoxon_p_values_are_batak_reports():
    from batak.analysis.stats import paired_comparison

    a, b = np.random.default_rng(3).normal(1, 1, (2, 4, 9))
    for stat, key in (("t", "p_t"), ("wilcoxon", "p_wilcoxon")):
        got = p_values(a, b, stat, np.random.default_rng(0))
        assert list(got) == [paired_comparison(x, y, n_boot=1)[key]
                             for x, y in zip(a, b, strict=True)]


def test_the_t_test_is_the_only_test_computed_when_asked_for(monkeypatch):
    """batak power asks for one test a study: the exact rank tests are not run beside the t
    (they were half a power curve's CPU)."""
    def not_asked(*args, **kwargs):
        raise AssertionError("a test batak power did not ask for was computed")

    for name in ("wilcoxon", "mannwhitneyu"):
        monkeypatch.setattr(stats, name, not_asked)
    a, b = np.random.default_rng(6).normal(1, 1, (2, 30, 8))
    assert p_values(a, b, "t", np.random.default_rng(0)).shape == (30,)
    assert p_values(a, b[:, :5], "t", np.random.default_rng(0), paired=False).shape == (30,)


def _wilcoxon_size(n: int, alpha: float) -> float:
    """The exact Wilcoxon test's size at n: the share of the 2^n equally likely rank-sign
    patterns under no effect whose p is <= alpha."""
    ranks = np.arange(1.0, n + 1)
    ps = [stats.wilcoxon(ranks * s, method="exact").pvalue
          for s in itertools.product((1, -1), repeat=n)]
    return float(np.mean(np.array(ps) <= alpha))


@pytest.mark.parametrize("stat", ["t", "wilcoxon", "signflip"])
def test_with_no_effect_the_rejection_rate_is_at_most_the_tests_level(stat):
    q = Question(effect="stable", size=0.0, test="RxnS", stat=stat)
    pt = power_at(DESIGN, POP, q, N, STUDIES, seed=11)
    level = {"t": 0.05, "wilcoxon": _wilcoxon_size(N, 0.05),
             "signflip": np.floor(0.05 * 2 ** (N - 1)) / 2 ** (N - 1)}[stat]
    se = np.sqrt(level * (1 - level) / STUDIES)
    # Not above the level; somewhat below it: a subject's second mapping gains from the first
    # (transfer, practice) and the sequences are balanced exactly, so the period effect, which
    # cancels in the mean difference, still widens the paired differences' spread (measured
    # at 12,000 studies: paired t 0.040, about 0.8 of its level; ASSUMPTIONS.md)
    assert 0.8 * level - 3 * se < pt.power < level + 3 * se, (pt, level)


def test_with_a_known_effect_power_matches_the_analytic_paired_t():
    q = Question(effect="stable", size=0.06, test="RxnS", stat="t")
    a, b = simulate_outcomes(DESIGN, POP, q, N, STUDIES, np.random.default_rng(5))
    d = (a - b).ravel()
    dz = d.mean() / d.std(ddof=1)
    p = p_values(a, b, "t", np.random.default_rng(0))
    simulated = float(np.mean(p <= 0.05))
    analytic = analytic_t_power(N, dz)
    assert 0.2 < analytic < 0.9  # a power the test can tell apart from 0 and 1
    assert abs(simulated - analytic) < 3 * np.sqrt(analytic * (1 - analytic) / STUDIES) + 0.01


def test_analytic_t_power_at_no_effect_is_alpha():
    assert analytic_t_power(10, 0.0, 0.05) == pytest.approx(0.05)
    assert analytic_t_power(10, 1.0) > analytic_t_power(6, 1.0)


def test_power_grows_with_n_and_the_smallest_n_reaches_the_target():
    q = Question(effect="adaptation", size=None, test="Seq", stat="signflip")
    r = power_curve(PROTOCOL, POP, q, [4, 8, 12], 150, seed=0)
    powers = [p["power"] for p in r["points"]]
    assert powers == sorted(powers) and powers[-1] > 0.8
    assert r["smallest_n"] == min(p["n"] for p in r["points"] if p["power"] >= 0.8)
    for p in r["points"]:
        assert p["low"] <= p["power"] <= p["high"]
    assert power_curve(PROTOCOL, POP, q, [4, 8, 12], 150, seed=0) == r  # seeded


def test_exchangeable_mappings_draw_the_same_curves():
    v = draw_values(exchangeable(POP), 5, np.random.default_rng(0))
    np.testing.assert_array_equal(v["learning.joint.asymptote"], v["learning.task.asymptote"])
    np.testing.assert_array_equal(v["learning.joint.rate"], v["learning.task.rate"])


def test_the_surrogate_keeps_the_protocols_stop_rules_and_is_seeded():
    v = draw_values(POP, 300, np.random.default_rng(0))
    jf = np.arange(300) % 2 == 0
    r = simulate(DESIGN, v, jf, np.random.default_rng(4))
    again = simulate(DESIGN, v, jf, np.random.default_rng(4))
    for test in PROTOCOL.sections[1].tests:
        for m in ("joint", "task"):
            n = r.n_trials(test.name, m)
            assert n.min() >= test.stop.min_trials and n.max() <= test.stop.max_trials
            np.testing.assert_array_equal(r.means[(test.name, m)], again.means[(test.name, m)])
    assert np.nansum(r.errors[("Seq", "joint")]) == 0
    assert np.nanmean(r.errors[("RxnM", "task")]) > np.nanmean(r.errors[("RxnS", "task")])
    # the joint mapping, learnt more slowly, has more left to learn in its first ten
    assert r.first_gap("Seq", "joint").mean() > r.first_gap("Seq", "task").mean()


runner = CliRunner()


def test_batak_power_prints_json_and_a_figure(tmp_path):
    res = runner.invoke(app, ["power", "--n", "4,8", "--studies", "40", "--effect", "stable",
                              "--size", "0.1", "--test", "RxnM", "--stat", "wilcoxon", "--json",
                              "--figure", str(tmp_path / "curve.png")])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert [p["n"] for p in out["points"]] == [4, 8] and out["stat"] == "wilcoxon"
    assert out["stat_name"] == "exact Wilcoxon signed-rank"
    assert out["points"][1]["relative_difference"] > 0.05
    assert (tmp_path / "curve.png").stat().st_size > 0 and (tmp_path / "curve.svg").exists()


def test_batak_power_table_names_the_smallest_n():
    res = runner.invoke(app, ["power", "--n", "4..8:4", "--studies", "40"])
    assert res.exit_code == 0, res.output
    assert "smallest N with power >= 0.8:" in res.output and "assumptions" in res.output


@pytest.mark.parametrize("args, says", [
    (["--effect", "carryover"], "expected one of stable, adaptation, order"),
    (["--stat", "welch"], "expected one of t, wilcoxon, signflip"),
    (["--n", "1..4"], "every N must be at least 2"),
    (["--n", "four"], "expected FROM..TO[:STEP]"),
    (["--size", "-1"], "a rate ratio must be > 0"),
])
def test_batak_power_refuses_bad_options(args, says):
    res = runner.invoke(app, ["power", *args])
    assert res.exit_code == 2 and says in res.output, res.output


def test_batak_power_names_a_bad_population_file(tmp_path):
    bad = tmp_path / "pop.toml"
    bad.write_text("name = 'x'\n")
    res = runner.invoke(app, ["power", "--population", str(bad), "--studies", "20"])
    assert res.exit_code != 0
    assert f"{bad}: key 'anthropometrics': missing" in str(res.exception)


def test_batak_bench_power_reports_studies_per_second():
    res = runner.invoke(app, ["bench", "power", "--json", "--n", "4..6:2", "--studies", "20"])
    assert res.exit_code == 0, res.output
    figures = json.loads(res.output)
    assert figures["studies"] == 40 and figures["studies_per_s"] > 0


def test_stable_windows_is_the_stop_rules_check_for_many_windows():
    from batak.engine.stopping import is_stable, stable_windows

    y = 1.0 + np.random.default_rng(7).normal(0, 0.08, (400, 10)) + np.linspace(0, 0.1, 10)
    rows = stable_windows(y, 0.1, 0.08)
    assert 0 < rows.sum() < len(rows)
    for row, ok in zip(y, rows, strict=True):
        slope = np.polyfit(np.arange(10), row, 1)[0]
        cv = row.std(ddof=1) / row.mean()
        assert ok == (cv < 0.1 and abs(slope * 9) < 0.08 * row.mean()) == is_stable(
            list(row), 10, 0.1, 0.08)


def test_batak_power_refuses_a_protocol_it_cannot_run(tmp_path):
    res = runner.invoke(app, ["power", "--protocol", "short", "--studies", "20"])
    assert "compares the mappings joint and task, the protocol has joint, task, task3d" in str(
        res.exception)
    text = PROTOCOL.text
    few = text.replace('RxnS = { rule = "stable", min_trials = 12, max_trials = 30, window = 10, '
                       'max_cv = 0.15, max_trend = 0.10 }', 'RxnS = { rule = "fixed", trials = 8 }')
    assert few != text
    (tmp_path / "few.toml").write_text(few)
    res = runner.invoke(app, ["power", "--protocol", str(tmp_path / "few.toml")])
    assert "robot test RxnS runs at most 8 trials; a stable mean needs 10" in str(res.exception)
