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
Armitage 1979), Welch's t, the exact Mann-Whitney U and Hedges' g. The crossover model is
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


def paired_comparison(
    a, b, n_boot: int = 10_000, seed: int = 0, level: float = 0.95, unit: str = "ms"
) -> dict[str, float]:
    """Paired a - b: t test, exact Wilcoxon, d_z, g_av, t and bootstrap CIs of the mean
    (formulas in the module's docstring); ``unit`` names the columns in the data's unit."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = a - b
    n = len(d)
    mean = float(np.mean(d)) if n else NAN
    sd = float(np.std(d, ddof=1)) if n > 1 else NAN
    out = {"n": n, f"mean_diff_{unit}": mean, f"sd_diff_{unit}": sd}
    names = ("t", "df", "p_t", "w", "p_wilcoxon", "dz", "g_av", f"ci_low_{unit}",
             f"ci_high_{unit}", f"boot_low_{unit}", f"boot_high_{unit}")
    if n < 2 or not sd > 0:
        return out | dict.fromkeys(names, NAN)
    se = sd / math.sqrt(n)
    t = mean / se
    q = stats.t.ppf(0.5 + level / 2, n - 1)
    nonzero = d[d != 0]
    if len(nonzero):
        res = stats.wilcoxon(nonzero, method="exact")
        w, p_w = float(res.statistic), float(res.pvalue)
    else:
        w, p_w = NAN, NAN
    sd_av = (np.std(a, ddof=1) + np.std(b, ddof=1)) / 2
    hedges = 1 - 3 / (4 * (n - 1) - 1)
    rng = np.random.default_rng(seed)
    boot = d[rng.integers(0, n, size=(n_boot, n))].mean(axis=1)
    lo, hi = np.quantile(boot, [0.5 - level / 2, 0.5 + level / 2])
    values = (float(t), float(n - 1), float(2 * stats.t.sf(abs(t), n - 1)), w, p_w,
              mean / sd, float(mean / sd_av * hedges) if sd_av > 0 else NAN,
              float(mean - q * se), float(mean + q * se), float(lo), float(hi))
    return out | dict(zip(names, values, strict=True))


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


def two_groups(a, b, unit: str = "ms") -> dict[str, float]:
    """Two independent groups, a - b: pooled-variance t (df n_a + n_b - 2), Welch's t, the
    exact Mann-Whitney U (ties would make it approximate: they do not occur in continuous
    outcomes), Hedges' g = (mean_a - mean_b) / pooled SD x J (J = 1 - 3 / (4 df - 1))."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    na, nb = len(a), len(b)
    mean = float(np.mean(a) - np.mean(b)) if na and nb else NAN
    out = {"n_a": na, "n_b": nb, f"mean_diff_{unit}": mean}
    names = ("t", "df", "p_t", "t_welch", "df_welch", "p_welch", "u", "p_mannwhitney", "g")
    df = na + nb - 2
    ss = float(np.sum((a - a.mean()) ** 2) + np.sum((b - b.mean()) ** 2)) if na and nb else NAN
    if na < 1 or nb < 1 or df < 1 or not ss > 0:
        return out | dict.fromkeys(names, NAN)
    sd = math.sqrt(ss / df)
    t = mean / (sd * math.sqrt(1 / na + 1 / nb))
    mw = stats.mannwhitneyu(a, b, method="exact")
    values = (t, float(df), float(2 * stats.t.sf(abs(t), df)), *welch(a, b),
              float(mw.statistic), float(mw.pvalue), mean / sd * (1 - 3 / (4 * df - 1)))
    return out | dict(zip(names, values, strict=True))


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
