"""The report's tests one by one (``paired_t``, ``paired_wilcoxon``, ``pooled_t``,
``mann_whitney``): each is what ``paired_comparison`` / ``two_groups`` report, and over rows of
many studies (``batak power``) each gives every study's numbers to the last bit."""

import math

import numpy as np
import pytest
from scipy import stats

from batak.analysis import stats as S

T_KEYS = ("t", "df", "p_t", "ci_low_ms", "ci_high_ms")
PAIRED_KEYS = (*T_KEYS, "w", "p_wilcoxon")


def _paired_rows(n: int) -> tuple[np.ndarray, np.ndarray]:
    """60 studies of n subjects, the first with no spread, the second with zero differences."""
    a, b = np.random.default_rng(n).normal(300, 40, (2, 60, n))
    b[0] = a[0] - 5.0
    b[1, : n // 2] = a[1, : n // 2]
    return a, b


@pytest.mark.parametrize("n", [2, 3, 5, 8, 13, 24])
def test_paired_tests_over_rows_are_each_studys_paired_comparison_to_the_last_bit(n):
    a, b = _paired_rows(n)
    rows = S.paired_t(a - b) | S.paired_wilcoxon(a - b)
    for key in PAIRED_KEYS:
        each = [S.paired_comparison(x, y, n_boot=1)[key] for x, y in zip(a, b, strict=True)]
        np.testing.assert_array_equal(rows[key], each, err_msg=key)
    assert np.isnan(rows["p_t"][0]) and np.isnan(rows["p_wilcoxon"][0])  # no spread: no test
    if n > 2:  # a row with zero differences is tested on the others
        assert rows["p_wilcoxon"][1] == S.paired_wilcoxon((a - b)[1, n // 2:])["p_wilcoxon"]
    # a column-major array (a boolean selection of columns is one) gives the same numbers
    f = np.asfortranarray(a - b)
    np.testing.assert_array_equal(S.paired_t(f)["p_t"], rows["p_t"])
    np.testing.assert_array_equal(S.paired_wilcoxon(f)["p_wilcoxon"], rows["p_wilcoxon"])


def test_paired_t_is_scipys_paired_t():
    a, b = np.random.default_rng(1).normal(0, 1, (2, 40, 9))
    a += 0.5
    ref = stats.ttest_rel(a, b, axis=1)
    got = S.paired_t(a - b, level=0.9)
    np.testing.assert_allclose(got["t"], ref.statistic, rtol=1e-12)
    np.testing.assert_allclose(got["p_t"], ref.pvalue, rtol=1e-12)
    ci = ref.confidence_interval(0.9)
    np.testing.assert_allclose(got["ci_low_ms"], ci.low, rtol=1e-12)
    np.testing.assert_allclose(got["ci_high_ms"], ci.high, rtol=1e-12)


def test_one_studys_tests_are_floats_and_nan_without_a_test():
    one = S.paired_t([1.0, 3.0, 4.0])
    assert all(type(v) is float for v in one.values()) and one["df"] == 2.0
    assert all(math.isnan(v) for v in S.paired_t([2.0]).values())
    assert all(type(v) is float for v in S.paired_wilcoxon([1.0, 3.0, 4.0]).values())
    assert all(type(v) is float for v in S.mann_whitney([1.0, 3.0], [4.0]).values())
    assert all(math.isnan(v) for v in S.paired_wilcoxon([0.0, 0.0, 0.0]).values())
    assert all(math.isnan(v) for v in S.paired_wilcoxon([2.0, 2.0, 2.0]).values())
    assert S.paired_wilcoxon([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])["p_wilcoxon"] == pytest.approx(2 / 64)
    assert all(math.isnan(v) for v in S.pooled_t([1.0], [2.0]).values())
    assert all(math.isnan(v) for v in S.pooled_t([], [2.0, 3.0]).values())
    assert all(math.isnan(v) for v in S.mann_whitney([1.0, 1.0], [1.0, 1.0]).values())


def test_paired_comparison_reports_its_tests():
    a, b = np.random.default_rng(2).normal(0, 1, (2, 7))
    r, d = S.paired_comparison(a, b, n_boot=500, seed=3), a - b
    assert {k: r[k] for k in T_KEYS} == S.paired_t(d)
    assert (r["w"], r["p_wilcoxon"]) == tuple(S.paired_wilcoxon(d).values())
    assert (r["boot_low_ms"], r["boot_high_ms"]) == tuple(S.bootstrap_ci(d, 500, 3).values())


@pytest.mark.parametrize("n_a, n_b", [(1, 1), (1, 2), (2, 2), (4, 3), (10, 10), (12, 12)])
def test_pooled_t_over_rows_is_each_studys_two_groups_to_the_last_bit(n_a, n_b):
    x = np.random.default_rng(n_a + n_b).normal(1.0, 0.3, (60, n_a + n_b))
    x[0] = 0.5  # no spread
    first = np.arange(n_a + n_b) < n_a
    a, b = x[:, first], x[:, ~first]  # column-major, as batak power's groups are
    rows = S.pooled_t(a, b) | S.mann_whitney(a, b)
    for key in ("t", "df", "p_t", "u", "p_mannwhitney"):
        each = [S.two_groups(p, q)[key] for p, q in zip(a, b, strict=True)]
        np.testing.assert_array_equal(rows[key], each, err_msg=key)
    assert np.isnan(rows["p_t"][0]) and np.isnan(rows["p_mannwhitney"][0])


def test_two_groups_reports_its_tests():
    a, b = np.random.default_rng(4).normal(0, 1, 6) + 1.0, np.random.default_rng(5).normal(0, 1, 5)
    r = S.two_groups(a, b)
    assert {k: r[k] for k in ("t", "df", "p_t")} == S.pooled_t(a, b)
    assert (r["u"], r["p_mannwhitney"]) == tuple(S.mann_whitney(a, b).values())
    ref = stats.ttest_ind(a[None], b[None], axis=1)
    assert S.pooled_t(a[None], b[None])["p_t"] == pytest.approx(ref.pvalue)
