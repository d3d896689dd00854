"""The tests ``batak power`` applies to each simulated study, and their analytic power.

Within subjects (``stable``, ``adaptation``: each subject's joint vs task outcome) the tests are
``batak report``'s paired ones (the tests ``analysis.stats.paired_comparison`` composes:
``paired_t``, ``paired_wilcoxon``, exact) or a sign-flip permutation test. Between subjects
(``order``: the joint-first group vs the task-first group) they are the report's two-group ones
(those ``analysis.stats.two_groups`` composes: ``pooled_t``, the pooled-variance t on n - 2 df,
the 2x2 crossover's test of a between-subject term; ``mann_whitney``, the exact U) or a
label-permutation test. Permutation p values are exact up to
``2 ** EXACT_FLIPS`` rearrangements, else seeded Monte-Carlo ((b + 1) / (B + 1), B = 20 000).
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np
from scipy import stats

from batak.analysis.stats import mann_whitney, paired_t, paired_wilcoxon, pooled_t

STATS = ("t", "wilcoxon", "signflip")
TEST_NAMES = {True: {"t": "paired t", "wilcoxon": "exact Wilcoxon signed-rank",
                     "signflip": "sign-flip permutation"},
              False: {"t": "two-sample t", "wilcoxon": "exact Mann-Whitney",
                      "signflip": "label permutation"}}
"""What ``--stat`` names, paired (True) and between two groups (False)."""
EXACT_FLIPS = 16
"""Up to this many subjects the sign-flip test enumerates all 2^n flips, and the label
permutation test all splits while there are at most 2^16 of them (N <= 18 in two halves);
above, they draw ``RANDOM_FLIPS`` of them (a seeded Monte-Carlo permutation p value)."""
RANDOM_FLIPS = 20_000
_TIE = 1e-12  # a rearrangement's statistic equal to the observed one (rounding) counts


def sign_flip_p(differences: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """Two-sided paired permutation p values of rows of differences (studies, n), or one row."""
    d = np.atleast_2d(np.asarray(differences, dtype=float))
    n = d.shape[1]
    if n < 1:
        raise ValueError("need at least one paired difference")
    if n <= EXACT_FLIPS:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=n)))
        p = np.mean(np.abs(signs @ d.T) >= np.abs(d.sum(axis=1)) - _TIE, axis=0)
    else:
        rng = rng or np.random.default_rng(0)
        signs = rng.choice((1.0, -1.0), size=(RANDOM_FLIPS, n))
        b = np.sum(np.abs(signs @ d.T) >= np.abs(d.sum(axis=1)) - _TIE, axis=0)
        p = (b + 1) / (RANDOM_FLIPS + 1)
    return p if np.ndim(differences) > 1 else float(p[0])


@functools.lru_cache(maxsize=32)
def _all_splits(n_a: int, n_b: int) -> np.ndarray:
    """Every split of n_a + n_b subjects into groups of n_a and n_b, as weight rows whose dot
    product with the outcomes is the difference of the group means."""
    n = n_a + n_b
    w = np.full((math.comb(n, n_a), n), -1.0 / n_b)
    for row, chosen in zip(w, itertools.combinations(range(n), n_a), strict=True):
        row[list(chosen)] = 1.0 / n_a
    return w


def label_permutation_p(a: np.ndarray, b: np.ndarray,
                        rng: np.random.Generator | None = None) -> np.ndarray:
    """Two-sided permutation p values of the difference of group means, per row (study) of the
    groups' outcomes a (studies, n_a) and b (studies, n_b), or of one pair of groups."""
    x = np.hstack([np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))])
    n_a, n_b = np.shape(np.atleast_2d(a))[1], np.shape(np.atleast_2d(b))[1]
    if n_a < 1 or n_b < 1:
        raise ValueError("need at least one subject in each group")
    observed = np.abs(x[:, :n_a].mean(axis=1) - x[:, n_a:].mean(axis=1))
    if math.comb(n_a + n_b, n_a) <= 2 ** EXACT_FLIPS:
        p = np.mean(np.abs(_all_splits(n_a, n_b) @ x.T) >= observed - _TIE, axis=0)
    else:
        rng = rng or np.random.default_rng(0)
        w = np.r_[np.full(n_a, 1.0 / n_a), np.full(n_b, -1.0 / n_b)]
        perms = rng.permuted(np.tile(w, (RANDOM_FLIPS, 1)), axis=1)
        b_count = np.sum(np.abs(perms @ x.T) >= observed - _TIE, axis=0)
        p = (b_count + 1) / (RANDOM_FLIPS + 1)
    return p if np.ndim(a) > 1 else float(p[0])


def p_values(a: np.ndarray, b: np.ndarray, stat: str, rng: np.random.Generator,
             paired: bool = True) -> np.ndarray:
    """Per study (rows), the two-sided p of the test ``stat`` of a vs b: paired (a and b the
    same subjects') or between two groups (a and b different subjects, sizes may differ).
    Only that test is computed, over all the rows at once (the function ``batak report``'s
    comparison composes)."""
    if stat == "signflip":
        return sign_flip_p(a - b, rng) if paired else label_permutation_p(a, b, rng)
    if paired:
        return paired_t(a - b)["p_t"] if stat == "t" else paired_wilcoxon(a - b)["p_wilcoxon"]
    return pooled_t(a, b)["p_t"] if stat == "t" else mann_whitney(a, b)["p_mannwhitney"]


def _nct_power(df: float, nc: float, alpha: float) -> float:
    crit = stats.t.ppf(1 - alpha / 2, df)
    return float(stats.nct.sf(crit, df, nc) + stats.nct.cdf(-crit, df, nc))


def analytic_t_power(n: int, dz: float, alpha: float = 0.05) -> float:
    """Power of the two-sided paired t test for a standardised effect d_z = mean / sd of the
    differences (noncentral t, noncentrality d_z sqrt(n), df n - 1)."""
    return _nct_power(n - 1, dz * math.sqrt(n), alpha)


def analytic_two_sample_t_power(n_a: int, n_b: int, d: float, alpha: float = 0.05) -> float:
    """Power of the two-sided pooled-variance two-sample t test for a standardised effect
    d = (mean_a - mean_b) / the common SD (noncentrality d sqrt(n_a n_b / (n_a + n_b)), df
    n_a + n_b - 2)."""
    return _nct_power(n_a + n_b - 2, d * math.sqrt(n_a * n_b / (n_a + n_b)), alpha)
