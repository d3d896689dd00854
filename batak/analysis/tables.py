"""The tidy tables of issue 6, as pure functions of a ``StudyData`` (and of each other).

hits -> trials -> stable / adaptation; samples from the logged trajectories. "Usable" trials
(complete, not excluded, with at least one valid time) are the ones stable means, windows and
learning curves use, ranked in the order they were run within their testing combination.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from batak.analysis.learning import detect_adaptation, fit_learning_curve
from batak.analysis.load import HUMAN_MAPPING, StudyData
from batak.analysis.schema import conform

COMBO_KEYS = ["subject", "section", "mapping", "test"]
TRIAL_KEYS = ["subject", "section", "part", "test"]
WINDOWS = ("first10", "second10", "last10")


def _trial_numbers(trials: pd.DataFrame) -> pd.Series:
    """Trial number from 1 within subject, section, part and test, in the order run."""
    order = trials.sort_values(["session_started", "part_index", "test_index", "trial_number"])
    ranks = order.groupby(["subject", "section", "part_index", "test"]).cumcount() + 1
    return ranks.reindex(trials.index)


def _trial_context(data: StudyData) -> pd.DataFrame:
    """One row per trial: context columns, the renumbered trial and the mapping label."""
    tr = data.trials.copy()
    started = data.sessions.set_index("session_id")["started_at"]
    tr["session_started"] = tr["session_id"].map(started).fillna("")
    tr["trial"] = _trial_numbers(tr) if len(tr) else pd.Series(dtype="Int64")
    tr["part"] = tr["part_index"]
    tr["mapping"] = [
        data.label(s, c) for s, c in zip(tr["section"], tr["mapping_code"], strict=True)
    ]
    tr["complete"] = tr["complete"].astype(object).where(tr["complete"].notna(), False)
    tr["complete"] = tr["complete"].astype(bool)
    return tr


def hits_table(data: StudyData) -> pd.DataFrame:
    """One row per recorded hit (misses included), in the order they happened."""
    tr = _trial_context(data).set_index("trial_id")
    h = data.hits.copy()
    for col in ("trial", "part", "mapping", "complete"):
        h[col] = h["trial_id"].map(tr[col])
    stim = data.stimuli.set_index("stimulus_id") if len(data.stimuli) else None
    if stim is not None and len(h):
        h["delay_ms"] = h["stimulus_id"].map(stim["planned_delay_us"]).astype("Float64") / 1000
        h["onset_board_us"] = h["stimulus_id"].map(stim["onset_board_us"])
    else:
        h["delay_ms"] = np.nan
        h["onset_board_us"] = pd.NA
    h["hit"] = h["hit_index"] + 1
    h["rt_ms"] = h["rt_us"].astype("Float64") / 1000
    h["valid"] = h["flag"].isna() & ~h["excluded"]
    flag = h["flag"].astype(object)
    flag = flag.where(flag.notna(), np.where(h["excluded"], "excluded", None))
    flag = flag.where(flag.notna(), np.where(~h["complete"].astype(bool), "incomplete_trial", None))
    h["flag"] = flag
    h["trial_complete"] = h["complete"]
    return conform(h, "hits")


def trials_table(data: StudyData, hits: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per trial: count, mean and SD of its valid times and of its flagged hits."""
    tr = _trial_context(data)
    h = data.hits
    timed = h[h["flag"].isna() & ~h["excluded"] & h["rt_us"].notna()]
    rt = timed["rt_us"].astype(float) / 1000
    agg = rt.groupby(timed["trial_id"]).agg(["count", "mean", "std"])
    counts = h.groupby(["trial_id", "flag"]).size().unstack(fill_value=0) if len(h) else None
    tr["n_times"] = tr["trial_id"].map(agg["count"]).fillna(0).astype(int)
    tr["mean_ms"] = tr["trial_id"].map(agg["mean"])
    tr["sd_ms"] = tr["trial_id"].map(agg["std"])
    for col, flag in (
        ("n_anticipations", "anticipation"),
        ("n_errors", "wrong_target"),
        ("n_misses", "miss"),
        ("n_stray", "stray"),
    ):
        has = counts is not None and flag in counts
        tr[col] = tr["trial_id"].map(counts[flag]).fillna(0).astype(int) if has else 0
    return conform(tr, "trials")


def usable_trials(trials: pd.DataFrame) -> pd.DataFrame:
    """Complete, not excluded trials with a mean, ranked (``rank`` from 1) per combination."""
    ok = trials[
        trials["complete"].fillna(False).astype(bool)
        & ~trials["excluded"].fillna(False).astype(bool)
        & trials["mean_ms"].notna()
    ]
    ok = ok.sort_values([*COMBO_KEYS, "part", "trial"]).copy()
    ok["rank"] = ok.groupby(COMBO_KEYS).cumcount() + 1
    return ok


def _summary(g: pd.DataFrame) -> dict:
    return {
        "n_trials": len(g),
        "mean": g["mean_ms"].mean(),
        "sd_of_means": g["mean_ms"].std(ddof=1) if len(g) > 1 else math.nan,
        "mean_sd": g["sd_ms"].mean(),
        "first_trial": int(g["trial"].iloc[0]),
        "last_trial": int(g["trial"].iloc[-1]),
    }


def stable_table(trials: pd.DataFrame, n_last: int = 10) -> pd.DataFrame:
    """Stable means: the last ``n_last`` usable trials of each testing combination."""
    rows = []
    for key, g in usable_trials(trials).groupby(COMBO_KEYS, sort=True):
        s = _summary(g.tail(n_last))
        rows.append(
            dict(
                zip(COMBO_KEYS, key, strict=True),
                n_trials=s["n_trials"],
                stable_mean_ms=s["mean"],
                stable_sd_ms=s["sd_of_means"],
                mean_trial_sd_ms=s["mean_sd"],
                first_trial=s["first_trial"],
                last_trial=s["last_trial"],
            )
        )
    return conform(_frame(rows), "stable")


def _frame(rows: list[dict]) -> pd.DataFrame:
    return pd.DataFrame(rows) if rows else pd.DataFrame(columns=COMBO_KEYS)


def windows(g: pd.DataFrame, size: int = 10) -> dict[str, pd.DataFrame]:
    """first10 / second10 / last10 of a combination's usable trials (empty ones left out)."""
    out = {"first10": g.iloc[:size], "second10": g.iloc[size : 2 * size], "last10": g.tail(size)}
    return {name: w for name, w in out.items() if len(w)}


def adaptation_table(trials: pd.DataFrame) -> pd.DataFrame:
    """Window means and SDs, plus the combination's learning curve and adaptation verdict."""
    rows = []
    for key, g in usable_trials(trials).groupby(COMBO_KEYS, sort=True):
        fit = fit_learning_curve(g["rank"], g["mean_ms"])
        ad = detect_adaptation(g["mean_ms"], g["sd_ms"])
        common = dict(
            zip(COMBO_KEYS, key, strict=True),
            curve_model=fit.model,
            curve_asymptote_ms=fit.asymptote_ms,
            curve_amplitude_ms=fit.amplitude_ms,
            curve_rate=fit.rate,
            curve_trials_to_half=fit.trials_to_half,
            curve_rmse_ms=fit.rmse_ms,
            mean_slope_ms=ad.mean_slope_ms,
            sd_slope_ms=ad.sd_slope_ms,
            last10_cv=ad.last10_cv,
            last10_drift=ad.last10_drift,
            adapted=ad.adapted,
        )
        for name, w in windows(g).items():
            s = _summary(w)
            rows.append(
                dict(
                    common,
                    window=name,
                    mean_ms=s["mean"],
                    sd_ms=s["mean_sd"],
                    n_trials=s["n_trials"],
                    first_trial=s["first_trial"],
                    last_trial=s["last_trial"],
                    sd_of_means_ms=s["sd_of_means"],
                )
            )
    return conform(_frame(rows), "adaptation")


# -- samples ------------------------------------------------------------------------------


def trial_windows(data: StudyData) -> pd.DataFrame:
    """Per trial: session, start and end in host seconds (for assigning samples to trials).

    Board times come from the trial's own rows (start/end, stimulus onsets, hits). They are
    put on the host axis with the session's latest clock sync, read as
    board_us = offset_us + (1 + drift_ppm 1e-6) 1e6 host_s; a session without a sync is
    taken to share the host's time base (board_us = 1e6 host_s).
    """
    tr = _trial_context(data)
    times = pd.concat(
        [
            data.hits[["trial_id", "board_us"]].rename(columns={"board_us": "b"}),
            data.stimuli[["trial_id", "onset_board_us"]].rename(columns={"onset_board_us": "b"}),
        ]
    ).dropna()
    times["b"] = times["b"].astype(float)
    lo = times.groupby("trial_id")["b"].min()
    hi = times.groupby("trial_id")["b"].max()
    start = tr["start_board_us"].astype("Float64").fillna(tr["trial_id"].map(lo))
    end = tr["end_board_us"].astype("Float64").fillna(tr["trial_id"].map(hi))
    out = tr[["session_id", "trial_id", "part_id", *TRIAL_KEYS, "mapping", "trial"]].copy()
    out["start_s"] = to_host_s(out["session_id"], start, data.clock_sync)
    out["end_s"] = to_host_s(out["session_id"], end, data.clock_sync)
    return out.dropna(subset=["start_s", "end_s"]).reset_index(drop=True)


def to_host_s(session_ids: pd.Series, board_us: pd.Series, clock_sync: pd.DataFrame) -> pd.Series:
    """Board microseconds -> host seconds with each session's latest sync (see trial_windows)."""
    sync = _latest_sync(clock_sync)
    offset = session_ids.map(sync["offset_us"]).astype(float).fillna(0.0)
    drift = session_ids.map(sync["drift_ppm"]).astype(float).fillna(0.0)
    board = pd.to_numeric(pd.Series(board_us, index=session_ids.index), errors="coerce")
    return (board.astype(float) - offset) / (1e6 * (1 + drift * 1e-6))


def _latest_sync(sync: pd.DataFrame) -> pd.DataFrame:
    if sync is None or not len(sync):
        return pd.DataFrame(columns=["offset_us", "drift_ppm"])
    return sync.sort_values("at").groupby("session_id")[["offset_us", "drift_ppm"]].last()


def samples_table(
    samples: pd.DataFrame,
    data: StudyData,
    robot_length_m: float,
    windows_: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Samples with context, the trial they fall in, and nondimensional end-effector columns."""
    s = samples.copy()
    sessions = data.sessions.set_index("session_id")
    s["subject"] = _map_few(s["session_id"], sessions["subject"])
    s["section"] = _map_few(s["session_id"], sessions["section"])
    parts = data.trials.drop_duplicates("part_id").set_index("part_id")
    s["part"] = _map_few(s["part_id"], parts["part_index"]) if len(parts) else pd.NA
    codes = (
        _map_few(s["part_id"], parts["mapping_code"])
        if len(parts)
        else pd.Series([None] * len(s), dtype=object)
    )
    s["mapping"] = _labels(data, s["section"], codes)
    s = _assign_trials(s, trial_windows(data) if windows_ is None else windows_)
    arm = s["subject"].map(data.subjects.set_index("subject")["arm_length_m"]).astype(float)
    for a in "xyz":
        s[f"human_ee_{a}_ndl"] = s[f"human_ee_{a}"] / arm
        s[f"robot_ee_{a}_ndl"] = s[f"robot_ee_{a}"] / robot_length_m
    return conform(s, "samples")


def _map_few(keys: pd.Series, mapping: pd.Series) -> pd.Series:
    """``keys.map(mapping)`` for many rows with few distinct keys: map the distinct ones."""
    idx, uniq = pd.factorize(keys, use_na_sentinel=True)
    mapped = pd.Series(uniq, dtype=object).map(mapping)
    out = mapped.take(np.where(idx < 0, 0, idx)) if len(mapped) else keys.map(mapping)
    out = out.set_axis(keys.index)
    if (idx < 0).any():
        out[idx < 0] = keys.map(mapping)[idx < 0]
    return out


def _labels(data: StudyData, section: pd.Series, codes: pd.Series) -> pd.Series:
    """``data.label`` for many rows at once: one call per distinct code."""
    codes = pd.Series(np.asarray(codes, dtype=object), index=section.index)
    present = codes.notna()
    uniq = pd.unique(codes[present])
    lookup = {c: data.label("robot", c) for c in uniq}
    out = codes.map(lookup).astype(object)
    human = (section.astype(object) == "human").to_numpy(dtype=bool)
    out[human | ~present.to_numpy()] = HUMAN_MAPPING
    return out


def _assign_trials(s: pd.DataFrame, win: pd.DataFrame) -> pd.DataFrame:
    """The trial (and its test) whose [start_s, end_s] holds each sample, else empty."""
    s = s.reset_index(drop=True)
    s["test"], s["trial"] = None, pd.NA
    if not len(s) or not len(win):
        return s
    w = win.sort_values("start_s")[["session_id", "start_s", "end_s", "test", "trial"]]
    w = w.reset_index(drop=True)
    sess = s["session_id"].astype(object).to_numpy()
    wsess = w["session_id"].astype(object).to_numpy()
    t = s["t_s"].to_numpy(dtype=float)
    hit = np.full(len(s), -1, dtype=np.int64)
    for sid in pd.unique(wsess):
        rows = np.flatnonzero(sess == sid)
        if not len(rows):
            continue
        cand = np.flatnonzero(wsess == sid)  # in start_s order, as merge_asof takes them
        starts = w["start_s"].to_numpy(dtype=float)[cand]
        ends = w["end_s"].to_numpy(dtype=float)[cand]
        k = np.searchsorted(starts, t[rows], side="right") - 1
        ok = k >= 0
        ok[ok] = t[rows][ok] <= ends[k[ok]]
        hit[rows[ok]] = cand[k[ok]]
    inside = hit >= 0
    test = np.full(len(s), None, dtype=object)
    test[inside] = w["test"].astype(object).to_numpy()[hit[inside]]
    trial = np.full(len(s), np.nan)
    trial[inside] = pd.to_numeric(w["trial"], errors="coerce").to_numpy(dtype=float)[hit[inside]]
    s["test"] = pd.Series(test, index=s.index, dtype=object)
    s["trial"] = trial
    return s
