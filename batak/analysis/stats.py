"""The comparisons of the paper's "Results & Discussion", as small tidy tables.

Six subjects is a small sample: across subjects we report the exact Wilcoxon signed-rank test
(no normal approximation) next to the paired t test, the effect size in two common forms
(Cohen's d_z on the differences, Hedges' g_av on the average SD; Lakens 2013) and both a t and a
seeded percentile-bootstrap confidence interval of the mean difference. Within a subject,
mappings are compared with Welch's t on the last ten per-trial means. Adaptation detection and
learning curves live in ``learning`` and are re-exported here.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
from scipy import stats

from batak.analysis.learning import (  # noqa: F401 - part of this module's API
    Adaptation,
    CurveFit,
    detect_adaptation,
    fit_learning_curve,
)
from batak.analysis.tables import COMBO_KEYS, usable_trials, windows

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


def robot_vs_human(trials: pd.DataFrame, n_last: int = 10) -> pd.DataFrame:
    """Per subject, test and robot mapping: robot minus human on the last-ten trial means."""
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
    return pd.DataFrame(rows)


def _robot_pairs(labels) -> list[tuple[str, str]]:
    return list(itertools.combinations(sorted(set(labels)), 2))


def mappings_within_subject(trials: pd.DataFrame, n_last: int = 10) -> pd.DataFrame:
    """Per subject and test, each pair of mappings: Welch t on the last-ten trial means."""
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
    return pd.DataFrame(rows)


def paired_comparison(
    a, b, n_boot: int = 10_000, seed: int = 0, level: float = 0.95
) -> dict[str, float]:
    """Paired a - b: t test, exact Wilcoxon, d_z, g_av, t and bootstrap CIs of the mean."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = a - b
    n = len(d)
    out = {
        "n": n,
        "mean_diff_ms": float(np.mean(d)) if n else NAN,
        "sd_diff_ms": float(np.std(d, ddof=1)) if n > 1 else NAN,
    }
    sd = out["sd_diff_ms"]
    if n < 2 or not sd > 0:
        return out | dict.fromkeys(
            (
                "t",
                "df",
                "p_t",
                "w",
                "p_wilcoxon",
                "dz",
                "g_av",
                "ci_low_ms",
                "ci_high_ms",
                "boot_low_ms",
                "boot_high_ms",
            ),
            NAN,
        )
    se = sd / math.sqrt(n)
    t = out["mean_diff_ms"] / se
    q = stats.t.ppf(0.5 + level / 2, n - 1)
    nonzero = d[d != 0]
    if len(nonzero):
        res = stats.wilcoxon(nonzero, method="exact")
        w, p_w = float(res.statistic), float(res.pvalue)
    else:
        w, p_w = NAN, NAN
    sd_av = (np.std(a, ddof=1) + np.std(b, ddof=1)) / 2
    hedges = 1 - 3 / (4 * (n - 1) - 1) if n > 1 else NAN
    rng = np.random.default_rng(seed)
    boot = d[rng.integers(0, n, size=(n_boot, n))].mean(axis=1)
    lo, hi = np.quantile(boot, [0.5 - level / 2, 0.5 + level / 2])
    return out | {
        "t": float(t),
        "df": float(n - 1),
        "p_t": float(2 * stats.t.sf(abs(t), n - 1)),
        "w": w,
        "p_wilcoxon": p_w,
        "dz": float(out["mean_diff_ms"] / sd),
        "g_av": float(out["mean_diff_ms"] / sd_av * hedges) if sd_av > 0 else NAN,
        "ci_low_ms": float(out["mean_diff_ms"] - q * se),
        "ci_high_ms": float(out["mean_diff_ms"] + q * se),
        "boot_low_ms": float(lo),
        "boot_high_ms": float(hi),
    }


def mappings_across_subjects(stable: pd.DataFrame, **kw) -> pd.DataFrame:
    """Per test and mapping pair: paired comparison of the subjects' stable means."""
    robot = stable[stable["section"] == "robot"]
    rows = []
    for test, g in robot.groupby("test", sort=True):
        wide = g.pivot_table(index="subject", columns="mapping", values="stable_mean_ms")
        for a, b in _robot_pairs(wide.columns):
            both = wide[[a, b]].dropna()
            rows.append(
                {"test": test, "mapping_a": a, "mapping_b": b}
                | paired_comparison(both[a], both[b], **kw)
            )
    return pd.DataFrame(rows)


def order_table(trials: pd.DataFrame) -> pd.DataFrame:
    """Per subject and test: the first two robot mappings and what the switch cost.

    transfer_ms = mean of the second mapping's first ten trials minus the mean of the first
    mapping's last ten (positive: slower after the switch); second_minus_first_ms compares
    the two stable (last-ten) means.
    """
    ok = usable_trials(trials)
    robot = ok[ok["section"] == "robot"]
    rows = []
    for (subject, test), g in robot.groupby(["subject", "test"], sort=True):
        parts = g.sort_values("part")["mapping"].drop_duplicates().tolist()
        if len(parts) < 2:
            continue
        first, second = (g[g["mapping"] == m] for m in parts[:2])
        w1, w2 = windows(first), windows(second)
        rows.append(
            {
                "subject": subject,
                "test": test,
                "first_mapping": parts[0],
                "second_mapping": parts[1],
                "transfer_ms": w2["first10"]["mean_ms"].mean() - w1["last10"]["mean_ms"].mean(),
                "second_minus_first_ms": w2["last10"]["mean_ms"].mean()
                - w1["last10"]["mean_ms"].mean(),
            }
        )
    return pd.DataFrame(rows)


def order_effect(trials: pd.DataFrame) -> pd.DataFrame:
    """Compare subjects grouped by their first mapping: exact Mann-Whitney U and Welch t."""
    per = order_table(trials)
    rows = []
    if not len(per):
        return pd.DataFrame(rows)
    for (test, metric), g in per.melt(
        id_vars=["subject", "test", "first_mapping"],
        value_vars=["transfer_ms", "second_minus_first_ms"],
        var_name="metric",
    ).groupby(["test", "metric"], sort=True):
        by = {m: x["value"].dropna().to_numpy(float) for m, x in g.groupby("first_mapping")}
        for a, b in itertools.combinations(sorted(by), 2):
            xa, xb = by[a], by[b]
            if len(xa) and len(xb):
                res = stats.mannwhitneyu(xa, xb, method="exact")
                u, p_u = float(res.statistic), float(res.pvalue)
            else:
                u, p_u = NAN, NAN
            t, df, p = welch(xa, xb)
            rows.append(
                {
                    "test": test,
                    "metric": metric,
                    "first_a": a,
                    "first_b": b,
                    "n_a": len(xa),
                    "n_b": len(xb),
                    "mean_a_ms": float(np.mean(xa)) if len(xa) else NAN,
                    "mean_b_ms": float(np.mean(xb)) if len(xb) else NAN,
                    "u": u,
                    "p_mannwhitney": p_u,
                    "t": t,
                    "df": df,
                    "p_welch": p,
                }
            )
    return pd.DataFrame(rows)
