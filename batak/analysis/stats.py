"""The comparisons of the paper's "Results & Discussion", as small tidy tables.

Six subjects is a small sample: across subjects (the unit of inference) we report the exact
Wilcoxon signed-rank test (zero differences dropped, no normal approximation) next to the paired
t test (df n - 1), the effect size in two common forms (Lakens 2013): Cohen's
d_z = mean(d) / SD(d), and Hedges' g_av = mean(d) / ((SD_a + SD_b) / 2) x J, SDs with n - 1 and
J = 1 - 3 / (4 (n - 1) - 1) the small-sample correction with df n - 1, and both a t interval
(mean(d) +- t(0.975, n - 1) SD(d) / sqrt(n)) and a seeded percentile-bootstrap interval (10 000
resamples of the subjects' differences) of the mean difference. Within a subject the last ten
per-trial means are compared with Welch's t: descriptive only (consecutive trials of one person
are not independent samples of the population), and Holm-adjusted over each table's rows.
Between subjects (two groups, e.g. the sequence groups) ``two_groups`` gives the pooled-variance
t on n_a + n_b - 2 df (the classical 2x2 crossover's test of a between-subject term, Hills and
Armitage 1979), Welch's t, the exact Mann-Whitney U and Hedges' g. Each test is one function
(``paired_t``, ``paired_wilcoxon``, ``bootstrap_ci``; ``pooled_t``, ``mann_whitney``) that
``paired_comparison`` and ``two_groups`` compose and ``batak power`` calls alone, over rows of
many studies at once. The crossover model is
``crossover``'s; adaptation detection and learning curves live in
``adaptation`` and ``learning`` and are re-exported here.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
from scipy import stats
from statsmodels.stats.multitest import multipletests

from batak.analysis.adaptation import Adaptation, detect_adaptation  # noqa: F401 - API
from batak.analysis.learning import CurveFit, fit_learning_curve  # noqa: F401 - API
from batak.analysis.load import HUMAN_MAPPING
from batak.analysis.tables import COMBO_KEYS, usable_trials

NAN = math.nan


def last_means(trials: pd.DataFrame, n_last: int = 10) -> pd.DataFrame:
    """The per-trial means of the last ``n_last`` usable trials of each combination."""
    return usable_trials(trials).groupby(COMBO_KEYS, sort=True).tail(n_last)


def welch(a, b) -> tuple[float, float, float]:
    """Welch's t, its Welch-Satterthwaite df and the two-sided p (NaN if a side has < 2)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) < 2 or len(b) < 2 or (np.var(a) == 0 and np.var(b) == 0):
        return NAN, NAN, NAN
    va, vb = np.var(a, ddof=1) / len(a), np.var(b, ddof=1) / len(b)
    t = (np.mean(a) - np.mean(b)) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    return float(t), float(df), float(2 * stats.t.sf(abs(t), df))


def holm(p) -> np.ndarray:
    """Holm-adjusted p values (Holm 1979) of a family; NaN entries stay NaN, left out."""
    p = np.asarray(p, dtype=float)
    out = np.full(len(p), NAN)
    ok = np.isfinite(p)
    if ok.any():
        out[ok] = multipletests(p[ok], method="holm")[1]
    return out


def _with_holm(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows)
    if len(df):
        df["p_holm"] = holm(df["p"])
    return df


def robot_vs_human(trials: pd.DataFrame, n_last: int = 10) -> pd.DataFrame:
    """Per subject, test and robot mapping: robot minus human on the last-ten trial means
    (Welch t, descriptive; ``p_holm`` adjusted over the whole table)."""
    last = last_means(trials, n_last)
    rows = []
    for (subject, test), g in last.groupby(["subject", "test"], sort=True):
        human = g[g["section"] == "human"]["mean_ms"].to_numpy(float)
        for mapping, r in g[g["section"] == "robot"].groupby("mapping", sort=True):
            robot = r["mean_ms"].to_numpy(float)
            t, df, p = welch(robot, human)
            hm = float(np.mean(human)) if len(human) else NAN
            rows.append(
                {
                    "subject": subject,
                    "test": test,
                    "mapping": mapping,
                    "human_mean_ms": hm,
                    "robot_mean_ms": float(np.mean(robot)),
                    "diff_ms": float(np.mean(robot)) - hm,
                    "ratio": float(np.mean(robot)) / hm if hm else NAN,
                    "t": t,
                    "df": df,
                    "p": p,
                }
            )
    return _with_holm(rows)


def _robot_pairs(labels) -> list[tuple[str, str]]:
    return list(itertools.combinations(sorted(set(labels)), 2))


def mappings_within_subject(trials: pd.DataFrame, n_last: int = 10) -> pd.DataFrame:
    """Per subject and test, each pair of mappings: Welch t on the last-ten trial means
    (descriptive; ``p_holm`` adjusted over the whole table)."""
    last = last_means(trials, n_last)
    robot = last[last["section"] == "robot"]
    rows = []
    for (subject, test), g in robot.groupby(["subject", "test"], sort=True):
        by = {m: x["mean_ms"].to_numpy(float) for m, x in g.groupby("mapping")}
        for a, b in _robot_pairs(by):
            t, df, p = welch(by[a], by[b])
            rows.append(
                {
                    "subject": subject,
                    "test": test,
                    "mapping_a": a,
                    "mapping_b": b,
                    "mean_a_ms": float(np.mean(by[a])),
                    "mean_b_ms": float(np.mean(by[b])),
                    "diff_ms": float(np.mean(by[a]) - np.mean(by[b])),
                    "t": t,
                    "df": df,
                    "p": p,
                }
            )
    return _with_holm(rows)


def _rows(x) -> np.ndarray:
    """Float rows, each contiguous: numpy sums a contiguous row pairwise, as it sums one
    study's values, so a row's test is that study's to the last bit (a column-major array,
    e.g. a boolean selection of columns, would be summed in another order)."""
    return np.ascontiguousarray(x, dtype=float)


def _mean_sd(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row (the last axis) the mean and the SD (n - 1) of differences; NaN SD below two."""
    n = d.shape[-1]
    mean = np.mean(d, axis=-1) if n else np.full(d.shape[:-1], NAN)
    sd = np.std(d, ddof=1, axis=-1) if n > 1 else np.full(d.shape[:-1], NAN)
    return mean, sd


def _floats(values: dict) -> dict:
    """One study's results as plain floats (a row of many is left an array)."""
    return {k: float(v) if np.ndim(v) == 0 else v for k, v in values.items()}


def paired_t(d, level: float = 0.95, unit: str = "ms") -> dict:
    """The paired t test of differences (one study's, or each row's of many: the last axis):
    t, df n - 1, the two-sided p and the t interval of the mean difference; NaN where a row
    has fewer than two differences or no spread (no test, as in ``paired_comparison``)."""
    d = _rows(d)
    n = d.shape[-1]
    names = ("t", "df", "p_t", f"ci_low_{unit}", f"ci_high_{unit}")
    if n < 2:
        return _floats(dict.fromkeys(names, np.full(d.shape[:-1], NAN)))
    mean, sd = _mean_sd(d)
    testable = sd > 0
    se = np.where(testable, sd, NAN) / math.sqrt(n)
    t = mean / se
    q = stats.t.ppf(0.5 + level / 2, n - 1)
    values = (t, np.where(testable, float(n - 1), NAN), 2 * stats.t.sf(np.abs(t), n - 1),
              mean - q * se, mean + q * se)
    return _floats(dict(zip(names, values, strict=True)))


def _flat(x: np.ndarray) -> np.ndarray:
    """Rows of a study (one row) or of many, as a 2-D array."""
    return x.reshape(math.prod(x.shape[:-1]), x.shape[-1])


def _rank_test(ok: np.ndarray, test, *groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A rank test's statistic and p per row of the 2-D ``groups``: scipy's ``test`` over the
    rows ``ok`` in one call (along the last axis), NaN in the others."""
    statistic, p = np.full(len(ok), NAN), np.full(len(ok), NAN)
    if ok.any():
        res = test(*(g[ok] for g in groups))
        statistic[ok], p[ok] = res.statistic, res.pvalue
    return statistic, p


def paired_wilcoxon(d) -> dict:
    """The exact Wilcoxon signed-rank test of differences (one study's, or each row's of many:
    the last axis), zero differences dropped, no normal approximation: W and the two-sided p;
    NaN where a row has fewer than two differences or no spread (no test, as in
    ``paired_comparison``). A row with zeros is tested alone, on its others."""
    d = _rows(d)
    if d.shape[-1] < 2:
        return _floats(dict.fromkeys(("w", "p_wilcoxon"), np.full(d.shape[:-1], NAN)))
    rows = _flat(d)
    testable = _mean_sd(rows)[1] > 0
    no_zero = testable & np.all(rows != 0, axis=-1)
    w, p = _rank_test(no_zero, lambda x: stats.wilcoxon(x, axis=-1, method="exact"), rows)
    for i in np.flatnonzero(testable & ~no_zero):
        res = stats.wilcoxon(rows[i][rows[i] != 0], method="exact")
        w[i], p[i] = res.statistic, res.pvalue
    return _floats({"w": w.reshape(d.shape[:-1]), "p_wilcoxon": p.reshape(d.shape[:-1])})


def bootstrap_ci(d, n_boot: int = 10_000, seed: int = 0, level: float = 0.95,
                 unit: str = "ms") -> dict[str, float]:
    """The seeded percentile-bootstrap interval of one study's mean difference (``n_boot``
    resamples of its differences)."""
    d = np.asarray(d, dtype=float)
    rng = np.random.default_rng(seed)
    boot = d[rng.integers(0, len(d), size=(n_boot, len(d)))].mean(axis=1)
    lo, hi = np.quantile(boot, [0.5 - level / 2, 0.5 + level / 2])
    return {f"boot_low_{unit}": float(lo), f"boot_high_{unit}": float(hi)}


def paired_comparison(
    a, b, n_boot: int = 10_000, seed: int = 0, level: float = 0.95, unit: str = "ms"
) -> dict[str, float]:
    """Paired a - b: t test, exact Wilcoxon, d_z, g_av, t and bootstrap CIs of the mean
    (formulas in the module's docstring); ``unit`` names the columns in the data's unit."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = a - b
    n = len(d)
    mean, sd = (float(x) for x in _mean_sd(d))
    out = {"n": n, f"mean_diff_{unit}": mean, f"sd_diff_{unit}": sd}
    names = ("t", "df", "p_t", "w", "p_wilcoxon", "dz", "g_av", f"ci_low_{unit}",
             f"ci_high_{unit}", f"boot_low_{unit}", f"boot_high_{unit}")
    if n < 2 or not sd > 0:
        return out | dict.fromkeys(names, NAN)
    sd_av = (np.std(a, ddof=1) + np.std(b, ddof=1)) / 2
    hedges = 1 - 3 / (4 * (n - 1) - 1)
    effect = {"dz": mean / sd, "g_av": float(mean / sd_av * hedges) if sd_av > 0 else NAN}
    found = (paired_t(d, level, unit) | paired_wilcoxon(d) | effect
             | bootstrap_ci(d, n_boot, seed, level, unit))
    return out | {k: found[k] for k in names}


def mappings_across_subjects(stable: pd.DataFrame, value: str = "stable_mean_ms",
                             **kw) -> pd.DataFrame:
    """Per test and mapping pair: paired comparison of the subjects' ``value``."""
    robot = stable[stable["section"] == "robot"]
    rows = []
    for test, g in robot.groupby("test", sort=True):
        wide = g.pivot_table(index="subject", columns="mapping", values=value)
        for a, b in _robot_pairs(wide.columns):
            both = wide[[a, b]].dropna()
            rows.append(
                {"test": test, "mapping_a": a, "mapping_b": b}
                | paired_comparison(both[a], both[b], **kw)
            )
    return pd.DataFrame(rows)


def robot_vs_human_across_subjects(stable: pd.DataFrame, value: str = "stable_mean_ms",
                                   **kw) -> pd.DataFrame:
    """Per test and robot mapping: paired robot - human of the subjects' ``value``."""
    rows = []
    for test, g in stable.groupby("test", sort=True):
        wide = g.pivot_table(index="subject", columns="mapping", values=value)
        if HUMAN_MAPPING not in wide:
            continue
        for m in sorted(c for c in wide.columns if c != HUMAN_MAPPING):
            both = wide[[m, HUMAN_MAPPING]].dropna()
            rows.append({"test": test, "mapping": m}
                        | paired_comparison(both[m], both[HUMAN_MAPPING], **kw))
    return pd.DataFrame(rows)


def _pooled(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Per row (the last axis) of two groups: the difference of the means, the pooled SD
    (NaN without a degree of freedom or any spread) and its df n_a + n_b - 2."""
    na, nb = a.shape[-1], b.shape[-1]
    df = na + nb - 2
    if na < 1 or nb < 1:
        return np.full(a.shape[:-1], NAN), np.full(a.shape[:-1], NAN), df
    ma, mb = np.mean(a, axis=-1), np.mean(b, axis=-1)
    if df < 1:
        return ma - mb, np.full(ma.shape, NAN), df
    ss = (np.sum((a - ma[..., None]) ** 2, axis=-1)
          + np.sum((b - mb[..., None]) ** 2, axis=-1))
    return ma - mb, np.sqrt(np.where(ss > 0, ss, NAN) / df), df


def pooled_t(a, b) -> dict:
    """The pooled-variance two-sample t test of a - b (one study's groups, or each row's of
    many: the last axis): t, df n_a + n_b - 2 and the two-sided p; NaN where a row has no
    degree of freedom or no spread (no test, as in ``two_groups``)."""
    a, b = _rows(a), _rows(b)
    mean, sd, df = _pooled(a, b)
    if df < 1 or min(a.shape[-1], b.shape[-1]) < 1:
        return _floats(dict.fromkeys(("t", "df", "p_t"), np.full(mean.shape, NAN)))
    t = mean / (sd * math.sqrt(1 / a.shape[-1] + 1 / b.shape[-1]))
    return _floats({"t": t, "df": np.where(np.isfinite(sd), float(df), NAN),
                    "p_t": 2 * stats.t.sf(np.abs(t), df)})


def mann_whitney(a, b) -> dict:
    """The exact Mann-Whitney U test of two groups (one study's, or each row's of many: the
    last axis; ties would make it approximate: they do not occur in continuous outcomes): U
    and the two-sided p; NaN where a row has no degree of freedom or no spread (no test, as
    in ``two_groups``)."""
    a, b = _rows(a), _rows(b)
    shape, a, b = a.shape[:-1], _flat(a), _flat(b)
    u, p = _rank_test(np.isfinite(_pooled(a, b)[1]),
                      lambda x, y: stats.mannwhitneyu(x, y, axis=-1, method="exact"), a, b)
    return _floats({"u": u.reshape(shape), "p_mannwhitney": p.reshape(shape)})


def two_groups(a, b, unit: str = "ms") -> dict[str, float]:
    """Two independent groups, a - b: pooled-variance t (df n_a + n_b - 2), Welch's t, the
    exact Mann-Whitney U, Hedges' g = (mean_a - mean_b) / pooled SD x J (J = 1 - 3 / (4 df -
    1))."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    mean, sd, df = (float(x) for x in _pooled(a, b))
    out = {"n_a": len(a), "n_b": len(b), f"mean_diff_{unit}": mean}
    names = ("t", "df", "p_t", "t_welch", "df_welch", "p_welch", "u", "p_mannwhitney", "g")
    if not np.isfinite(sd):
        return out | dict.fromkeys(names, NAN)
    welch_t = dict(zip(("t_welch", "df_welch", "p_welch"), welch(a, b), strict=True))
    found = (pooled_t(a, b) | welch_t | mann_whitney(a, b)
             | {"g": mean / sd * (1 - 3 / (4 * df - 1))})
    return out | {k: found[k] for k in names}


def last_n_means(means: np.ndarray, n: int = 10) -> np.ndarray:
    """Per row (one subject's per-trial means in trial order, NaN after its last trial): the
    mean of its last ``n`` trials (the stable mean); NaN for a row with fewer."""
    y = np.atleast_2d(np.asarray(means, dtype=float))
    count = np.isfinite(y).sum(axis=1)
    idx = np.clip(count[:, None] - n + np.arange(n)[None], 0, None)
    out = np.take_along_axis(y, idx, axis=1).mean(axis=1)
    return np.where(count >= n, out, NAN)


def first_gap(means: np.ndarray, n: int = 10) -> np.ndarray:
    """Per row (as ``last_n_means``): the mean of the first ``n`` trials over the mean of the
    last ``n``, minus 1: how much was left to learn (NaN for a row with fewer than n)."""
    y = np.atleast_2d(np.asarray(means, dtype=float))
    return np.nanmean(y[:, :n], axis=1) / last_n_means(y, n) - 1.0
