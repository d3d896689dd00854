"""The robot section as the 2x2 crossover it is: mapping, period and carry-over together.

Each subject used both mappings, one per period, in one of two sequences (half the subjects
each). Per test the subjects' stable means are fitted with a linear mixed model (statsmodels
``MixedLM``, REML): stable_mean ~ mapping + period + sequence, a random intercept per subject.
The mapping and period effects are estimated within subjects; the sequence effect, between
subjects, is the differential carry-over (in a 2x2 crossover it cannot be told apart from a
sequence x period interaction). Wald tests use t with n_subjects - 2 df, as the classical
2x2 analysis of period differences does (Hills and Armitage 1979), not the normal
approximation statsmodels prints, which is too liberal for six subjects.

The second-minus-first difference between the two sequence groups that batak once called an
"order effect" is, in a 2x2 crossover, the mapping effect under another name; it is gone.
What the paper reports as transfer is kept, for what it is (``second_mapping_gap``): how much
each sequence group had left to learn on its second mapping, compared between the groups
(``stats.two_groups``, the same test ``batak power --effect order`` plans for). In period 2 the
groups use different mappings, so the difference mixes the mapping's own effect with the
differential carry-over: it says which sequence adapts faster to its second mapping, not why.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
from scipy import stats
from statsmodels.regression.mixed_linear_model import MixedLM
from statsmodels.tools.sm_exceptions import ConvergenceWarning

from batak.analysis.stats import first_gap, two_groups
from batak.analysis.tables import usable_trials

TERMS = ("mapping", "period", "sequence")
LEVEL = 0.95


def periods(trials: pd.DataFrame) -> pd.DataFrame:
    """Per subject and robot mapping: its period (1, 2, ... in the order used) and the
    subject's sequence (the mappings in that order, e.g. "A-B")."""
    robot = usable_trials(trials)
    robot = robot[robot["section"] == "robot"]
    if not len(robot):
        return pd.DataFrame(columns=["subject", "mapping", "period", "sequence"])
    first = robot.groupby(["subject", "mapping"], as_index=False)["part"].min()
    first = first.sort_values(["subject", "part"])
    first["period"] = first.groupby("subject").cumcount() + 1
    seq = first.groupby("subject")["mapping"].agg("-".join)
    first["sequence"] = first["subject"].map(seq)
    return first[["subject", "mapping", "period", "sequence"]].reset_index(drop=True)


def design(stable: pd.DataFrame, trials: pd.DataFrame, value: str = "stable_mean_ms"
           ) -> pd.DataFrame:
    """The crossover's data: subject, test, mapping, period, sequence and ``value`` (robot)."""
    robot = stable[stable["section"] == "robot"][["subject", "mapping", "test", value]]
    return robot.merge(periods(trials), on=["subject", "mapping"]).dropna(subset=[value])


def _two_by_two(g: pd.DataFrame) -> bool:
    """Two mappings, two periods, two sequences, each subject seen in both periods."""
    both = g.groupby("subject")["period"].nunique() == 2
    g = g[g["subject"].isin(both[both].index)]
    return (g["mapping"].nunique() == 2 and g["period"].nunique() == 2
            and g["sequence"].nunique() == 2 and g["subject"].nunique() >= 3)


def crossover_model(stable: pd.DataFrame, trials: pd.DataFrame,
                    value: str = "stable_mean_ms", unit: str = "ms") -> pd.DataFrame:
    """Per test and term: estimate, SE, t, df, p and 95 % CI from the mixed model.

    mapping: second mapping (in code order) minus first; period: period 2 minus period 1;
    sequence: the second sequence group minus the first (carry-over). A test that is not a
    complete 2x2 crossover (one sequence group only, a subject with one period) is left out.
    ``unit`` names the columns in the data's unit.
    """
    rows = []
    for test, g in design(stable, trials, value).groupby("test", sort=True):
        done = g.groupby("subject")["period"].transform("nunique") == 2
        g = g[done & g["period"].isin([1, 2])]
        if not _two_by_two(g):
            continue
        maps, seqs = sorted(g["mapping"].unique()), sorted(g["sequence"].unique())
        exog = pd.DataFrame({
            "intercept": 1.0,
            "mapping": (g["mapping"] == maps[1]).astype(float),
            "period": (g["period"] == 2).astype(float),
            "sequence": (g["sequence"] == seqs[1]).astype(float),
        })
        n_sub = g["subject"].nunique()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            warnings.simplefilter("always", RuntimeWarning)
            fit = MixedLM(g[value].to_numpy(float), exog.to_numpy(), groups=g["subject"],
                          exog_re=np.ones((len(g), 1))).fit(reml=True)
        note = "; ".join(sorted({str(w.message).split("\n")[0] for w in caught}))
        df = n_sub - 2
        q = float(stats.t.ppf(0.5 + LEVEL / 2, df))
        contrast = {"mapping": f"{maps[1]} - {maps[0]}", "period": "2 - 1",
                    "sequence": f"{seqs[1]} - {seqs[0]}"}
        for i, term in enumerate(TERMS, start=1):
            est, se = float(fit.fe_params[i]), float(fit.bse_fe[i])
            t = est / se if se > 0 else math.nan
            rows.append({
                "test": test, "term": term, "contrast": contrast[term], "n_subjects": n_sub,
                f"estimate_{unit}": est, f"se_{unit}": se, "t": t, "df": float(df),
                "p": float(2 * stats.t.sf(abs(t), df)) if math.isfinite(t) else math.nan,
                f"ci_low_{unit}": est - q * se, f"ci_high_{unit}": est + q * se,
                f"subject_sd_{unit}": math.sqrt(max(float(np.asarray(fit.cov_re)[0, 0]), 0.0)),
                f"residual_sd_{unit}": math.sqrt(float(fit.scale)), "note": note,
            })
    return pd.DataFrame(rows)


def what_it_can_show(trials: pd.DataFrame) -> list[str]:
    """Sentences on what the sequence groups' sizes allow, from the counts themselves."""
    per = periods(trials).drop_duplicates("subject")
    sizes = per.groupby("sequence").size()
    n = int(sizes.sum())
    if len(sizes) < 2:
        return [f"Only one sequence group ({n} subjects): mapping and period cannot be told "
                "apart, and no carry-over can be estimated."]
    n1, n2 = (int(x) for x in sizes.iloc[:2])
    p_perm = 2 / math.comb(n1 + n2, n1) if n1 == n2 else 1 / math.comb(n1 + n2, n1)
    p_wil = 2 / 2 ** n
    return [
        f"Sequence groups of {n1} and {n2} subjects. Carry-over is a between-subject effect: "
        f"the smallest two-sided p any exact test of it can reach is {p_perm:.2g} (one of "
        f"{math.comb(n1 + n2, n1)} splits), so no carry-over can be shown, and its absence is "
        "not shown either.",
        f"Mapping and period are within-subject effects on {n} subjects ({n - 2} df): only "
        "an effect large against the subjects' spread of period differences can be shown. The "
        f"exact Wilcoxon test on {n} pairs reaches at best p = {p_wil:.3g}; a p above 0.05 "
        "is no evidence that the mappings are equal.",
    ]


def second_mapping_gap(trials: pd.DataFrame, n: int = 10) -> pd.DataFrame:
    """Per robot test: each subject's second mapping's first-ten gap (``stats.first_gap``: its
    first ten usable per-trial means over its last ten, minus 1), the two sequence groups
    compared by ``stats.two_groups`` (a: the first sequence in code order). A test without two
    sequence groups, or a subject with fewer than ``n`` such trials, is left out."""
    robot = usable_trials(trials)
    robot = robot[robot["section"] == "robot"]
    per = periods(trials)
    second = robot.merge(per[per["period"] == 2], on=["subject", "mapping"])
    rows = []
    for test, g in second.groupby("test", sort=True):
        subjects = [(x["sequence"].iloc[0], x["mean_ms"].to_numpy(float))
                    for _, x in g.groupby("subject", sort=True)]
        y = np.full((len(subjects), max(len(m) for _, m in subjects)), np.nan)
        for row, (_, means) in zip(y, subjects, strict=True):
            row[:len(means)] = means
        gap = pd.Series(first_gap(y, n), index=[seq for seq, _ in subjects]).dropna()
        seqs = sorted(set(gap.index))
        if len(seqs) != 2:
            continue
        a, b = gap[gap.index == seqs[0]], gap[gap.index == seqs[1]]
        rows.append({"test": test, "contrast": f"{seqs[0]} - {seqs[1]}",
                     "mean_gap_a": float(a.mean()), "mean_gap_b": float(b.mean())}
                    | two_groups(a, b, unit="gap"))
    return pd.DataFrame(rows)
