"""The order effect of ``batak power`` (issue 20 part 3): the paper's transfer finding, joint-first
against task-first subjects on the second mapping's first-ten gap, by the report's two-group
tests (``analysis.stats.two_groups``) or a label permutation; its level, its analytic power."""

import itertools
import json
import math

import numpy as np
import pytest
from scipy import stats
from typer.testing import CliRunner

from batak.analysis.stats import first_gap, last_n_means, two_groups
from batak.cli import app
from batak.engine.protocol import load_protocol
from batak.sim.population import draw_values, load_population
from batak.sim.power import Question, exchangeable, joint_first, simulate_outcomes
from batak.sim.power_sweep import power_at
from batak.sim.power_tests import analytic_two_sample_t_power, label_permutation_p, p_values
from batak.sim.surrogate import design

DESIGN = design(load_protocol("wang2021"))
POP = load_population()
STUDIES = 2000


def test_two_groups_is_scipys_pooled_and_welch_t_and_exact_mann_whitney():
    a, b = np.random.default_rng(0).normal(0, 1, 7) + 0.8, np.random.default_rng(1).normal(0, 2, 5)
    r = two_groups(a, b)
    pooled, wel = stats.ttest_ind(a, b), stats.ttest_ind(a, b, equal_var=False)
    assert (r["n_a"], r["n_b"], r["df"]) == (7, 5, 10.0)
    assert r["t"] == pytest.approx(pooled.statistic) and r["p_t"] == pytest.approx(pooled.pvalue)
    assert r["p_welch"] == pytest.approx(wel.pvalue)
    assert r["p_mannwhitney"] == pytest.approx(stats.mannwhitneyu(a, b, method="exact").pvalue)
    assert r["mean_diff_ms"] == pytest.approx(a.mean() - b.mean())
    assert math.isnan(two_groups([1.0], [2.0])["p_t"])


def test_label_permutation_p_is_exact_and_vectorised():
    # the most extreme split of 3 + 3 is one of the 20 splits, and so is its mirror image
    assert label_permutation_p(np.array([4.0, 5, 6]), np.array([1.0, 2, 3])) == pytest.approx(
        2 / 20)
    rows = np.random.default_rng(2).normal(0, 1, (4, 9))
    p = label_permutation_p(rows[:, :5], rows[:, 5:])
    np.testing.assert_array_equal(p, [label_permutation_p(r[:5], r[5:]) for r in rows])
    assert np.all((p > 0) & (p <= 1))


def test_label_permutation_above_the_exact_limit_draws_splits_close_to_the_t_test():
    x = np.random.default_rng(3).normal(0, 1, (3, 20)) + np.r_[np.full(10, 0.7), np.zeros(10)]
    p = label_permutation_p(x[:, :10], x[:, 10:], np.random.default_rng(4))
    np.testing.assert_allclose(p, stats.ttest_ind(x[:, :10], x[:, 10:], axis=1).pvalue,
                               atol=0.02)


def test_first_gap_and_last_means_read_rows_padded_with_nan():
    y = np.array([[2.0] * 10 + [1.0] * 10 + [np.nan] * 5, [3.0] * 10 + [1.5] * 10 + [np.nan] * 5,
                  [1.0] * 9 + [np.nan] * 16])
    np.testing.assert_array_equal(last_n_means(y)[:2], [1.0, 1.5])
    np.testing.assert_array_equal(first_gap(y)[:2], [1.0, 1.0])
    assert np.isnan(first_gap(y)[2])  # fewer than ten trials: no gap


def test_the_groups_are_the_joint_first_and_task_first_subjects_balanced_for_odd_n():
    assert joint_first(6).sum() == 3 and joint_first(7).sum() == 4
    q = Question(effect="order", size=0.3, test="Seq")
    a, b = simulate_outcomes(DESIGN, POP, q, 7, 5, np.random.default_rng(0))
    assert a.shape == (5, 4) and b.shape == (5, 3)


def test_between_subject_p_values_are_two_groups():
    a, b = np.random.default_rng(5).normal(0, 1, (2, 6, 4))
    for stat, key in (("t", "p_t"), ("wilcoxon", "p_mannwhitney")):
        got = p_values(a, b[:, :3], stat, np.random.default_rng(0), paired=False)
        assert list(got) == [two_groups(x, y)[key] for x, y in zip(a, b[:, :3], strict=True)]


def _mann_whitney_size(n_a: int, n_b: int, alpha: float) -> float:
    """The exact Mann-Whitney test's size: the share of the equally likely rank splits under no
    effect whose p is <= alpha."""
    ranks = np.arange(1.0, n_a + n_b + 1)
    ps = [stats.mannwhitneyu(ranks[list(c)], np.delete(ranks, list(c)), method="exact").pvalue
          for c in itertools.combinations(range(n_a + n_b), n_a)]
    return float(np.mean(np.array(ps) <= alpha))


@pytest.mark.parametrize("stat, n", [("t", 8), ("t", 7), ("wilcoxon", 8), ("signflip", 8)])
def test_with_no_transfer_asymmetry_the_rejection_rate_is_the_tests_level(stat, n):
    q = Question(effect="order", size=0.0, test="Seq", stat=stat)
    pt = power_at(DESIGN, POP, q, n, STUDIES, seed=21)
    splits = math.comb(8, 4)  # each split's mirror image has the same |difference|
    level = {"t": 0.05, "wilcoxon": _mann_whitney_size(4, 4, 0.05),
             "signflip": 2 * np.floor(0.05 * splits / 2) / splits}[stat]
    se = np.sqrt(level * (1 - level) / STUDIES)
    assert abs(pt.power - level) < 3 * se, (pt, level)


def test_with_a_known_asymmetry_power_matches_the_analytic_two_sample_t():
    q = Question(effect="order", size=0.4, test="Seq", stat="t")
    a, b = simulate_outcomes(DESIGN, POP, q, 8, STUDIES, np.random.default_rng(6))
    pooled_sd = np.sqrt((a.var(axis=1, ddof=1).mean() + b.var(axis=1, ddof=1).mean()) / 2)
    d = (a.mean() - b.mean()) / pooled_sd
    p = p_values(a, b, "t", np.random.default_rng(0), paired=False)
    simulated = float(np.mean(p <= 0.05))
    analytic = analytic_two_sample_t_power(4, 4, d)
    assert 0.2 < analytic < 0.9
    assert abs(simulated - analytic) < 3 * np.sqrt(analytic * (1 - analytic) / STUDIES) + 0.01


def test_analytic_two_sample_power_at_no_effect_is_alpha():
    assert analytic_two_sample_t_power(5, 4, 0.0) == pytest.approx(0.05)
    assert analytic_two_sample_t_power(6, 6, 1.0) > analytic_two_sample_t_power(3, 3, 1.0)


def test_the_asymmetry_moves_only_the_task_to_joint_share():
    v = draw_values(exchangeable(POP), 4000, np.random.default_rng(0))
    q = Question(effect="order", size=0.3)
    from batak.sim.power import hypothesis

    w = draw_values(hypothesis(POP, q)[0], 4000, np.random.default_rng(0))
    assert abs(v["transfer.task_to_joint"].mean() - w["transfer.task_to_joint"].mean()
               - 0.3) < 0.02
    for key in ("transfer.joint_to_task", "learning.joint.rate", "learning.task.gain"):
        np.testing.assert_array_equal(v[key], w[key])


def test_the_population_as_it_is_has_joint_first_subjects_adapt_faster():
    q = Question(effect="order", test="Seq")
    a, b = simulate_outcomes(DESIGN, POP, q, 8, 50, np.random.default_rng(7))
    assert a.mean() < b.mean()  # joint-first subjects' second (task) mapping: less left


runner = CliRunner()


def test_batak_power_order_prints_json():
    res = runner.invoke(app, ["power", "--effect", "order", "--size", "0.5", "--n", "6,9",
                              "--studies", "40", "--stat", "signflip", "--workers", "1",
                              "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["effect"] == "order" and [p["n"] for p in out["points"]] == [6, 9]
    assert out["stat_name"] == "label permutation"
    assert out["points"][1]["mean_difference"] < 0
    assert out["points"][1]["relative_difference"] is None


def test_batak_power_order_refuses_a_share_out_of_range():
    res = runner.invoke(app, ["power", "--effect", "order", "--size", "1.2"])
    assert res.exit_code == 2 and "a difference of shares must be in (-1, 1)" in res.output
