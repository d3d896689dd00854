"""Column schemas of the tidy tables: type and meaning of every exported column.

One place for both: exports cast to these types (so CSV, parquet and JSON read back equal)
and write the descriptions into their metadata, and the BIDS sidecars reuse them. Kind
``value`` is a logged sample value: float32 when the store holds it as float32 (sample layout
v1-f4, the default), else float64; exports list the float32 ones in their provenance.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

DTYPES = {
    "str": pd.StringDtype(),
    "int": pd.Int64Dtype(),
    "float": "float64",
    "value": "float64",  # float32 instead when the store holds the column as float32
    "bool": pd.BooleanDtype(),
}
FLOAT32 = np.dtype(np.float32)
FLOAT64 = np.dtype(np.float64)

CONTEXT = [
    ("subject", "str", "subject code"),
    ("section", "str", "human (alone, wearing the linkage) or robot (teleoperating)"),
    ("part", "int", "part of the section, from 1 (one mapping per robot part)"),
    (
        "mapping",
        "str",
        "none in the human section; the blinded mapping code in the robot "
        "section until the study is unblinded, then the mapping's name",
    ),
    ("test", "str", "Seq (sequential striking), RxnS (single-target), RxnM (multi-target)"),
    ("trial", "int", "trial within subject, section, part and test, from 1"),
]
COMBO = [c for c in CONTEXT if c[0] not in ("part", "trial")]

COLUMNS: dict[str, list[tuple[str, str, str]]] = {
    "hits": [
        *CONTEXT,
        ("hit", "int", "hit record within the trial, from 1"),
        ("target", "str", "target struck (TL TM TR over BL BM BR); the lit one for a miss"),
        ("delay_ms", "float", "planned delay before the onset (reaction tests; empty in Seq)"),
        (
            "rt_ms",
            "float",
            "reaction tests: onset to hit; Seq: time since the previous hit "
            "(empty for the trial's first hit and for misses)",
        ),
        ("source", "str", "switch that fired: button or proximity (empty for a miss)"),
        ("valid", "bool", "a valid strike: no flag and not excluded by a correction"),
        (
            "flag",
            "str",
            "anticipation, wrong_target, miss, stray, excluded or "
            "incomplete_trial; empty for a valid hit of a complete trial",
        ),
        ("excluded", "bool", "excluded by a correction (of the hit or its trial)"),
        ("trial_complete", "bool", "the trial ended complete"),
        ("board_us", "int", "board time of the hit (us)"),
        ("onset_board_us", "int", "board time of the stimulus onset (us; reaction tests)"),
        ("session_id", "str", "session id in the study database"),
    ],
    "trials": [
        *CONTEXT,
        ("n_times", "int", "valid reaction times in the trial"),
        ("mean_ms", "float", "mean of the trial's valid reaction times"),
        ("sd_ms", "float", "sample SD (n-1) of the trial's valid reaction times"),
        ("n_anticipations", "int", "hits flagged anticipation"),
        ("n_errors", "int", "hits flagged wrong_target"),
        ("n_misses", "int", "stimuli flagged miss (no strike within the timeout)"),
        ("complete", "bool", "the trial ended complete"),
        ("n_stray", "int", "hits flagged stray"),
        ("excluded", "bool", "excluded by a correction"),
        ("reason", "str", "why an incomplete trial ended"),
        ("trial_id", "str", "trial id in the study database"),
        ("session_id", "str", "session id in the study database"),
        (
            "console_trial",
            "int",
            "the trial's number as the console showed it (its number in the database); "
            "it differs from trial where a resumed session re-ran or skipped numbers",
        ),
    ],
    "stable": [
        *COMBO,
        ("n_trials", "int", "trials used: the last ten complete trials (fewer if not available)"),
        ("stable_mean_ms", "float", "mean of the per-trial means of those trials"),
        ("stable_sd_ms", "float", "SD (n-1) of the per-trial means of those trials"),
        ("mean_trial_sd_ms", "float", "mean of the per-trial SDs of those trials"),
        ("first_trial", "int", "first trial used"),
        ("last_trial", "int", "last trial used"),
    ],
    "adaptation": [
        *COMBO,
        (
            "window",
            "str",
            "first10 (trials 1-10), second10 (11-20) or last10 (the last ten) usable trials; "
            "windows are whole and never overlap: last10 from 10 usable trials, first10 from "
            "20, second10 from 30; empty when the combination has fewer than 10",
        ),
        ("mean_ms", "float", "mean of the window's per-trial means"),
        ("mean_trial_sd_ms", "float", "mean of the window's per-trial SDs"),
        ("n_trials", "int", "trials in the window (10, or 0 when there is no window)"),
        ("first_trial", "int", "first trial of the window"),
        ("last_trial", "int", "last trial of the window"),
        ("sd_of_means_ms", "float", "SD (n-1) of the window's per-trial means"),
        (
            "curve_model",
            "str",
            "learning curve fitted to all per-trial means: exp, power, "
            "loglinear (fallback) or none",
        ),
        ("curve_status", "str", "fitted, undetermined: <why> (curve numbers left empty), "
         "or too few trials"),
        ("curve_asymptote_ms", "float", "fitted asymptote"),
        ("curve_asymptote_low_ms", "float", "95 % Wald interval of the asymptote, low end"),
        ("curve_asymptote_high_ms", "float", "95 % Wald interval of the asymptote, high end"),
        ("curve_amplitude_ms", "float", "fitted initial excess over the asymptote"),
        ("curve_rate_per_trial", "float", "exp model: the rate r of exp(-r (k - 1)); empty for "
         "other models"),
        ("curve_exponent", "float", "power model: the exponent r of k**-r; empty for other "
         "models"),
        ("curve_trials_to_half", "float", "trial at which half the initial excess is gone"),
        ("curve_trials_to_half_low", "float", "95 % interval of trials to half, low end"),
        ("curve_trials_to_half_high", "float", "95 % interval of trials to half, high end"),
        ("curve_rmse_ms", "float", "root-mean-square residual of the fit"),
        ("mean_slope_ms_per_trial", "float", "Theil-Sen slope of the per-trial means"),
        ("mean_slope_low_ms_per_trial", "float", "its 95 % interval, low end (ms per trial)"),
        ("mean_slope_high_ms_per_trial", "float", "its 95 % interval, high end (ms per trial)"),
        ("sd_slope_ms_per_trial", "float", "Theil-Sen slope of the per-trial SDs"),
        ("sd_slope_low_ms_per_trial", "float", "its 95 % interval, low end (ms per trial)"),
        ("sd_slope_high_ms_per_trial", "float", "its 95 % interval, high end (ms per trial)"),
        ("last10_slope_ms_per_trial", "float", "Theil-Sen slope of the last ten per-trial means "
         "(ms per trial)"),
        ("last10_cv", "float", "coefficient of variation of the last ten per-trial means"),
        (
            "last10_drift",
            "float",
            "change over the last ten trials by their trend, relative to their mean",
        ),
        ("verdict", "str", "adapted, settled, still_falling, rising, worsened, unsettled or "
         "too_few (batak.analysis.adaptation)"),
        ("adapted", "bool", "verdict adapted (means fell, then converged) or settled "
         "(converged from the start)"),
        ("n_combination_trials", "int", "usable trials of the combination"),
    ],
    "samples": [
        ("session_id", "str", "session id in the study database"),
        *CONTEXT[:5],
        ("trial", "int", "trial the sample falls in (empty between trials)"),
        ("t_s", "float", "host time (s)"),
        *[(f"theta_h{i}", "value", "human topological arm angle (rad)") for i in range(1, 5)],
        *[
            (
                f"human_ee_{a}",
                "value",
                "human end-effector (m; x forward, y left, z up, origin at the shoulder)",
            )
            for a in "xyz"
        ],
        *[(f"theta_cmd{i}", "value", "commanded robot arm angle (rad)") for i in range(1, 5)],
        *[
            (f"theta_dot_cmd{i}", "value", "commanded robot arm angular velocity (rad/s)")
            for i in range(1, 5)
        ],
        *[(f"phi{i}", "value", "robot actuator position (rad)") for i in range(1, 5)],
        *[(f"robot_ee_{a}", "value", "robot end-effector (m, same frame)") for a in "xyz"],
        ("flags", "int", "teleop loop flag bits"),
        *[
            (f"human_ee_{a}_ndl", "value", "human end-effector / subject arm length L_H")
            for a in "xyz"
        ],
        *[
            (f"robot_ee_{a}_ndl", "value", "robot end-effector / robot arm length L_R")
            for a in "xyz"
        ],
    ],
}
TABLE_NAMES = tuple(COLUMNS)


def float32_columns(df: pd.DataFrame, name: str) -> list[str]:
    """The table's ``value`` columns that ``df`` holds as float32 (exports record them)."""
    return [c for c, k, _ in COLUMNS[name] if k == "value" and c in df and df[c].dtype == FLOAT32]


def conform(df: pd.DataFrame, name: str, float32: tuple[str, ...] | list[str] = ()) -> pd.DataFrame:
    """The table's columns in schema order and types (extra columns are dropped).

    ``value`` columns stay float32 when they are float32 (or are named in ``float32``, as
    when reading an export back), else float64. Columns already of their type are kept
    as they are, without a copy.
    """
    n = len(df)
    out: dict[str, object] = {}
    for col, kind, _ in COLUMNS[name]:
        values = df[col].reset_index(drop=True) if col in df else pd.Series([None] * n)
        if kind in ("float", "value"):
            want = FLOAT32 if kind == "value" and (values.dtype == FLOAT32 or col in float32) \
                else FLOAT64
            if values.dtype != want:
                values = pd.to_numeric(values, errors="coerce").astype(want)
            values = values.to_numpy()
        elif kind == "int":
            if not isinstance(values.dtype, pd.Int64Dtype):
                values = pd.array(pd.to_numeric(values, errors="coerce"), dtype="Int64")
            else:
                values = values.array
        elif kind == "bool":
            if not isinstance(values.dtype, pd.BooleanDtype):
                values = pd.array(values.astype(object).where(values.notna(), None),
                                  dtype="boolean")
            else:
                values = values.array
        elif values.dtype == DTYPES["str"]:
            values = values.array
        elif isinstance(values.dtype, pd.StringDtype):  # already text: a vectorised cast
            values = values.astype(DTYPES["str"]).array
        else:
            values = pd.array(values.astype(object).where(values.notna(), None), dtype="string")
        out[col] = values
    return pd.DataFrame(out, index=pd.RangeIndex(n), copy=False)


#: The order exports are written in: the same study gives the same files row for row,
#: whichever order its sessions were run or stored in. Samples are built in that order
#: (``load_study`` orders sessions by subject, section, then start; a session's samples
#: are in time order), so their 2 million rows are not sorted again.
ORDER = {
    "hits": ["subject", "section", "part", "test", "trial", "hit"],
    "trials": ["subject", "section", "part", "test", "trial"],
    "stable": ["subject", "section", "mapping", "test"],
    "adaptation": ["subject", "section", "mapping", "test", "window"],
    "samples": [],
}


def export_order(df: pd.DataFrame, name: str) -> pd.DataFrame:
    """``df`` sorted by ``ORDER[name]`` (missing values last; ties keep their order),
    without a copy when it is sorted already."""
    keys = [k for k in ORDER[name] if k in df]
    if not keys or len(df) < 2:
        return df
    order = df.sort_values(keys, kind="stable", na_position="last").index
    if order.equals(df.index):
        return df
    return df.loc[order].reset_index(drop=True)


#: Units the name's suffix does not give (or gives wrongly), by column name.
UNITS = {
    "curve_rate_per_trial": "1/trial", "curve_exponent": "1",
    "curve_trials_to_half": "trial", "last10_cv": "1", "last10_drift": "1",
    "flags": "bit field",
    **{f"theta_h{i}": "rad" for i in range(1, 5)},
    **{f"theta_cmd{i}": "rad" for i in range(1, 5)},
    **{f"theta_dot_cmd{i}": "rad/s" for i in range(1, 5)},
    **{f"phi{i}": "rad" for i in range(1, 5)},
    **{f"{w}_ee_{a}": "m" for w in ("human", "robot") for a in "xyz"},
    **{f"{w}_ee_{a}_ndl": "1 (a fraction of the arm length)" for w in ("human", "robot")
       for a in "xyz"},
}
SUFFIX_UNITS = {"_ms_per_trial": "ms/trial", "_ms": "ms", "_s": "s", "_us": "us", "_m": "m"}
#: Decimal places of a float column in an export, by unit: the board measures to 1 us.
DECIMALS = {"ms": 3, "ms/trial": 3, "s": 6}
LEVELS = {
    "section": {"human": "the subject alone, wearing the linkage",
                "robot": "the subject teleoperating the robot"},
    "test": {"Seq": "sequential striking", "RxnS": "single-target reaction",
             "RxnM": "multi-target reaction"},
    "target": {"TL": "top left", "TM": "top middle", "TR": "top right",
               "BL": "bottom left", "BM": "bottom middle", "BR": "bottom right"},
    "source": {"button": "push button", "proximity": "infrared proximity switch"},
    "flag": {"anticipation": "a strike before the onset or within the anticipation window",
             "wrong_target": "a strike of a target other than the lit or next one",
             "miss": "no strike within the timeout",
             "stray": "a strike while the subject should have been returning home",
             "excluded": "a valid strike excluded afterwards by a recorded correction",
             "incomplete_trial": "a valid strike in a trial that did not end complete"},
    "window": {"first10": "the first ten usable trials", "second10": "the next ten",
               "last10": "the last ten (the stable window)"},
}
TYPES = {"str": "string", "int": "integer", "float": "float64", "value": "float64",
         "bool": "boolean"}


def unit(col: str) -> str | None:
    """A column's unit: ``UNITS``, else its name's suffix; None for a count, code or text."""
    if col in UNITS:
        return UNITS[col]
    return next((u for suffix, u in SUFFIX_UNITS.items() if col.endswith(suffix)), None)


def column_docs(name: str, float32: list[str] | tuple[str, ...] = (),
                levels: dict[str, dict[str, str]] | None = None) -> dict[str, dict]:
    """Every column's type, unit, meaning and levels, as an export's metadata gives them;
    ``levels`` adds or replaces some (the mapping's, which depend on the study)."""
    levels = {**LEVELS, **(levels or {})}
    out = {}
    for col, kind, text in COLUMNS[name]:
        doc = {"type": "float32" if col in float32 else TYPES[kind], "description": text}
        if unit(col) is not None:
            doc["unit"] = unit(col)
        if col in levels:
            doc["levels"] = levels[col]
        out[col] = doc
    return out


def rounded(df: pd.DataFrame, name: str) -> pd.DataFrame:
    """``df`` with each float64 column of a time unit rounded to the board's 1 us
    (``DECIMALS``: 892.899 ms, not 892.8990600000001); float32 sample values are left as
    logged. A new frame; ``df`` is not changed."""
    out = {}
    for col, *_ in COLUMNS[name]:
        places = DECIMALS.get(unit(col) or "")
        if places is not None and col in df and df[col].dtype == FLOAT64:
            out[col] = np.round(df[col].to_numpy(), places)
    return df.assign(**out) if out else df
