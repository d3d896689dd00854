"""The report page's text: numbers rounded to their precision, Markdown tables, the methods.

Rounding follows what a number can carry, read from the column's name: times in ms to 0.1 ms
(the board resolves 1 us, but a mean of a few noisy strikes is not better than that), p values
to three decimals ("<0.001" below), test statistics and effect sizes to two, rates in percent
to 0.1, slopes per trial to 0.01, degrees to 0.1, seconds to 1 ms, nondimensional lengths and
fractions of a step to three decimals.
"""

from __future__ import annotations

import math

import pandas as pd

DIGITS = (  # (column-name test, decimals), the first match wins
    (lambda c: c in ("p", "p_t", "p_wilcoxon", "p_holm", "p_mannwhitney", "p_welch"), "p"),
    (lambda c: c.startswith("n_") or c in ("n", "trials"), 0),
    (lambda c: c.endswith("_per_trial"), 2),
    (lambda c: c.endswith(("_ms", "_pct", "_deg")) or c == "df", 1),
    (lambda c: c.endswith("_s"), 3),
    (lambda c: c.endswith(("_ndl", "_cv", "_drift", "overshoot", "steady_state_error")), 3),
    (lambda c: c.startswith("half"), 1),
    (lambda c: c in ("t", "w", "dz", "g_av", "g", "ratio") or c.endswith("straightness"), 2),
    (lambda c: c.endswith("_gap") or c.startswith("mean_gap"), 3),
)


def _decimals(column: str):
    for test, digits in DIGITS:
        if test(column):
            return digits
    return None


def cell(v, column: str = "") -> str:
    """One value as the page shows it (empty for a missing one)."""
    if v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        digits = _decimals(column)
        if digits == "p":
            return "<0.001" if v < 0.001 else f"{v:.3f}"
        if digits is None:
            return f"{v:.3g}"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.{digits}f}"
    return str(v).replace("|", "\\|")


def md_table(df: pd.DataFrame | None) -> str:
    """A DataFrame as a Markdown table, each number rounded by its column (``DIGITS``)."""
    if df is None or not len(df):
        return "_(no rows)_\n"
    cols = [str(c) for c in df.columns]
    head = "| " + " | ".join(cols) + " |"
    rule = "|" + "|".join("---" for _ in cols) + "|"
    body = ["| " + " | ".join(cell(v, c) for v, c in zip(row, cols, strict=True)) + " |"
            for row in df.astype(object).values]
    return "\n".join([head, rule, *body]) + "\n"


METHODS = """\
## Statistics used

- **Unit of inference: the subject.** Across subjects each comparison pairs the subjects'
  stable means (mean of the last ten usable per-trial means of a testing combination).
- **Paired t**: t = mean(d) / (SD(d) / sqrt(n)), d = a - b per subject, SD with n - 1, df n - 1.
  **95 % CI**: mean(d) +- t(0.975, n - 1) SD(d) / sqrt(n); **bootstrap CI**: 2.5th-97.5th
  percentiles of the mean of 10 000 resamples of the subjects' d (seed 0).
- **Exact Wilcoxon signed-rank** (zero differences dropped): W = the smaller rank sum, exact
  null distribution; with six pairs the smallest two-sided p is 2 / 64 = 0.031.
- **Effect sizes** (Lakens 2013): d_z = mean(d) / SD(d); Hedges' g_av = mean(d) /
  ((SD_a + SD_b) / 2) x J, SD_a and SD_b the SDs (n - 1) of the two conditions across subjects,
  J = 1 - 3 / (4 (n - 1) - 1) the small-sample correction with df n - 1.
- **Crossover model** (robot section): per test, stable mean ~ mapping + period + sequence with
  a random intercept per subject (linear mixed model, REML, statsmodels MixedLM); Wald t with
  n_subjects - 2 df. Sequence = differential carry-over, a between-subject effect.
- **Per-subject Welch t** on the last ten per-trial means: descriptive only (trials of one
  person are not a sample of subjects); p Holm-adjusted over each table's rows (p_holm).
- **Adaptation**: Theil-Sen slopes with 95 % intervals; verdicts as defined under Adaptation.
- **Learning curves**: exponential and power law by bounded least squares, the lower AIC kept;
  95 % Wald intervals from s^2 (J'J)^-1 with n - 3 df; undetermined fits are not quoted.
- **Error rates**: events / attempts over the last ten usable trials (an attempt is a stimulus
  in RxnS and RxnM, a strike in Seq), in percent; compared as the times are (paired, across
  subjects), differences in percentage points (_pct).
"""


def key_text(data) -> str:
    """"A = joint, B = task3d": the codes beside the names, only once unblinded."""
    if data.key is None:
        return ""
    return ", ".join(f"{c} = {data.key.get(c, c)}" for c in data.codes)


# -- tables shaped for the page ------------------------------------------------------------

def stable_wide(stable: pd.DataFrame, labels: list[str] = ()) -> pd.DataFrame:
    """Stable means, one row per subject, one column per test / mapping (the human section,
    then ``labels``, the robot mappings in code order), and a mean row."""
    if not len(stable):
        return stable
    wide = stable.pivot_table(index="subject", columns=["test", "mapping"],
                              values="stable_mean_ms")
    rank = {m: i for i, m in enumerate(["none", *labels])}
    wide = wide.reindex(sorted(wide.columns, key=lambda c: (TEST_ORDER.get(c[0], 9),
                                                            rank.get(c[1], 99), c[1])), axis=1)
    wide.loc["mean"] = wide.mean()
    wide.columns = [f"{test} / {m}_ms" for test, m in wide.columns]
    return wide.reset_index()


TEST_ORDER = {"Seq": 0, "RxnS": 1, "RxnM": 2}
RATE_NAMES = {"wrong_target_rate": "wrong_target", "anticipation_rate": "anticipation",
              "miss_rate": "miss"}


def percent_rates(errors: pd.DataFrame) -> pd.DataFrame:
    """The error-rate table with each rate in percent (columns <event>_pct)."""
    out = errors.copy()
    for rate, name in RATE_NAMES.items():
        out[f"{name}_pct"] = 100 * out[rate].astype(float)
    return out


def per_rate(pct: pd.DataFrame, compare) -> pd.DataFrame:
    """``compare`` (a paired comparison of the stable table's shape) run on each error rate."""
    frames = []
    for name in RATE_NAMES.values():
        if not len(pct):
            break
        df = compare(pct, value=f"{name}_pct", unit="pct")
        if len(df):
            frames.append(df.assign(event=name))
    if not frames:
        return pd.DataFrame()
    out = pd.concat(frames, ignore_index=True)
    return out[["event", *[c for c in out.columns if c != "event"]]]


PAIRED = ["n", "t", "df", "p_t", "p_wilcoxon", "dz", "g_av"]


def _paired_view(df: pd.DataFrame, keys: list[str], unit: str = "ms") -> pd.DataFrame:
    """The columns a reader quotes; rows with no difference at all (no events in either
    condition, for a rate) left out: their CSV keeps them."""
    if not len(df):
        return df
    sd = df[f"sd_diff_{unit}"]
    df = df[~((df[f"mean_diff_{unit}"] == 0) & ((sd == 0) | sd.isna()))]
    cols = [*keys, "n", f"mean_diff_{unit}", f"ci_low_{unit}", f"ci_high_{unit}",
            f"boot_low_{unit}", f"boot_high_{unit}", *PAIRED[1:]]
    return df[[c for c in cols if c in df]]


def speed_and_accuracy(t: dict) -> list[str]:
    """Robot vs human and mapping vs mapping across subjects, for times and error rates."""
    errors = percent_rates(t["error_rates"])
    mean_rates = (errors.groupby(["section", "mapping", "test"], sort=True)
                  [[f"{n}_pct" for n in RATE_NAMES.values()]].mean().reset_index()
                  if len(errors) else errors)
    return [
        "## Robot vs human across subjects (stable means, paired)\n",
        "Robot mapping minus human section, per test; n = subjects with both.\n",
        md_table(_paired_view(t["robot_vs_human_across_subjects"], ["test", "mapping"])),
        "## Mapping vs mapping across subjects (stable means, paired)\n",
        md_table(_paired_view(t["mappings_across_subjects"],
                              ["test", "mapping_a", "mapping_b"])),
        "## Accuracy: wrong-target, anticipation and miss rates\n",
        "Mean over subjects of each subject's rate (percent of attempts, last ten usable "
        "trials). Per subject: `tables/error_rates.csv`.\n",
        md_table(mean_rates),
        "Robot mapping minus human section (percentage points, paired across subjects; "
        "comparisons with no difference at all, e.g. no misses in either, are left out):\n",
        md_table(_paired_view(t["errors_robot_vs_human"], ["event", "test", "mapping"],
                              "pct")),
        "Mapping vs mapping (percentage points, paired across subjects):\n",
        md_table(_paired_view(t["errors_mappings_across_subjects"],
                              ["event", "test", "mapping_a", "mapping_b"], "pct")),
    ]


def crossover_section(model: pd.DataFrame, caveats: list[str]) -> list[str]:
    cols = ["test", "term", "contrast", "n_subjects", "estimate_ms", "ci_low_ms", "ci_high_ms",
            "t", "df", "p", "subject_sd_ms", "residual_sd_ms", "note"]
    shown = model[[c for c in cols if c in model]] if len(model) else model
    return [
        "## The crossover: mapping, period and carry-over\n",
        "Robot-section stable means, per test: mixed model stable mean ~ mapping + period + "
        "sequence, random intercept per subject. The paired tests above compare mappings "
        "ignoring period; this model separates them.\n",
        md_table(shown),
        *[f"- {c}\n" for c in caveats],
    ]


def second_mapping_section(gaps: pd.DataFrame) -> list[str]:
    cols = ["test", "contrast", "n_a", "n_b", "mean_gap_a", "mean_gap_b", "mean_diff_gap", "t",
            "df", "p_t", "p_mannwhitney", "g"]
    return [
        "## Adapting to the second mapping, by sequence\n",
        "Robot section, per test: each subject's second mapping's first ten per-trial means "
        "over its last ten, minus 1 (how much was left to learn), sequence group a against b: "
        "pooled t (n - 2 df) and exact Mann-Whitney, between subjects. The groups' second "
        "mappings differ, so this mixes the mapping's effect with the carry-over (the "
        "sequence term above).\n",
        md_table(gaps[[c for c in cols if c in gaps]] if len(gaps) else gaps),
    ]


def per_subject_section(t: dict) -> list[str]:
    """The per-subject Welch tests, demoted to a count and their files."""
    lines = ["## Per-subject tests (descriptive)\n"]
    for name, what in (("robot_vs_human_per_subject", "robot vs human"),
                       ("mappings_within_subject", "mapping vs mapping")):
        df = t[name]
        if not len(df):
            continue
        n = int(df["p"].notna().sum())
        k = int((df["p_holm"] < 0.05).sum())
        lines.append(f"- {what}: {k} of {n} Welch tests on a subject's last ten per-trial "
                     f"means have a Holm-adjusted p < 0.05 (`tables/{name}.csv`).\n")
    lines.append("These tests treat a subject's trials as independent samples: they describe "
                 "one subject, they do not generalise to subjects.\n")
    return lines


def adaptation_section(summary: pd.DataFrame) -> list[str]:
    from batak.analysis.adaptation import VERDICTS

    text = [
        "Adapted (the paper: per-trial means and SDs decrease and converge): the Theil-Sen "
        "trend of all per-trial means is below 0 (95 % interval), that of the SDs not above 0, "
        "and the last ten per-trial means converged: CV < 10 % and no significant trend that "
        "moves them by 10 % or more. Verdicts: adapted; settled (converged with no decrease: "
        "flat from the start, counted as adapted); still_falling; rising; worsened (converged, "
        "but means or SDs rose); unsettled (CV >= 10 %); too_few (< 10 trials). Per "
        "combination: `tables/adaptation_summary.csv`; windows: `tables/adaptation.csv`.\n",
    ]
    if not len(summary):
        return [*text, "_(no rows)_\n"]
    counts = (summary.groupby(["section", "mapping", "test", "verdict"]).size()
              .unstack(fill_value=0).reset_index())
    counts = counts[["section", "mapping", "test", *[v for v in VERDICTS if v in counts]]]
    counts.columns = [c if c in ("section", "mapping", "test") else f"n_{c}"
                      for c in counts.columns]
    fitted = summary[summary["curve_status"] == "fitted"]
    n_und = int(summary["curve_status"].str.startswith("undetermined").sum())
    fit_cols = [*COMBO, "curve_model", "curve_asymptote_ms", "curve_asymptote_low_ms",
                "curve_asymptote_high_ms", "curve_trials_to_half", "curve_trials_to_half_low",
                "curve_trials_to_half_high"]
    renamed = fitted[fit_cols].rename(columns=lambda c: c.replace("curve_", "")).rename(
        columns={"trials_to_half": "half_trials", "trials_to_half_low": "half_low",
                 "trials_to_half_high": "half_high"})
    return [
        *text,
        "Combinations per verdict:\n",
        md_table(counts),
        f"Learning curves: {len(fitted)} of {len(summary)} combinations have a determined fit; "
        f"{n_und} are undetermined (a parameter at a bound of the fit, half of the initial "
        "excess not gone by the last trial, or a rate whose interval reaches 0) and are not "
        "quoted. Determined fits, with 95 % intervals (half_trials: the trial by which half of "
        "the initial excess is gone):\n",
        md_table(renamed),
    ]


COMBO = ["subject", "section", "mapping", "test"]


def trajectory_section(metrics: pd.DataFrame) -> list[str]:
    if not len(metrics):
        return ["_(no trajectory metrics)_\n"]
    value_cols = [c for c in metrics.columns if c not in (*COMBO, "part", "trial")]
    means = metrics.groupby(["section", "mapping", "test"], sort=True)[value_cols].mean()
    means.insert(0, "n_trials", metrics.groupby(["section", "mapping", "test"]).size())
    return ["Means over the last five trials of all subjects (per trial: "
            "`tables/trajectory_metrics.csv`):\n", md_table(means.reset_index())]
