"""The tidy tables of issue 6, as pure functions of a ``StudyData`` (and of each other).

hits -> trials -> stable / adaptation (the samples table is ``samples_table``'s; the trial
windows and host times here place samples and hits in time). "Usable" trials
(complete, not excluded, with at least one valid time) are the ones stable means, windows and
learning curves use, ranked in the order they were run within their testing combination.
"""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pandas as pd

from batak.analysis.adaptation import detect_adaptation
from batak.analysis.learning import fit_learning_curve
from batak.analysis.load import StudyData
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


def _map_columns(keys: pd.Series, table: pd.DataFrame, columns) -> dict[str, pd.Series]:
    """``keys.map(table[c])`` for each of ``columns``, the index looked up once when every key
    is in it (then a map is a take), else by ``Series.map`` itself."""
    at = table.index.get_indexer(keys)
    if (at < 0).any():
        return {c: keys.map(table[c]) for c in columns}
    return {c: pd.Series(table[c].array.take(at), index=keys.index) for c in columns}


def hits_table(data: StudyData) -> pd.DataFrame:
    """One row per recorded hit (misses included), in the order they happened."""
    tr = _trial_context(data).set_index("trial_id")
    h = data.hits.copy(deep=False)  # a column set on h is h's own: data.hits keeps its
    for col, values in _map_columns(h["trial_id"], tr, ("trial", "part", "mapping",
                                                        "complete")).items():
        h[col] = values
    stim = data.stimuli.set_index("stimulus_id") if len(data.stimuli) else None
    if stim is not None and len(h):
        onset = _map_columns(h["stimulus_id"], stim, ("planned_delay_us", "onset_board_us"))
        h["delay_ms"] = onset["planned_delay_us"].astype("Float64") / 1000
        h["onset_board_us"] = onset["onset_board_us"]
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
    tr["console_trial"] = tr["trial_number"]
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


def _combinations(trials: pd.DataFrame) -> list[tuple[dict, dict[str, np.ndarray]]]:
    """Per testing combination, in key order: its key and its usable trials' trial numbers,
    means and SDs as arrays, what ``usable_trials(...).groupby(COMBO_KEYS)`` gives without a
    frame per group. Its rows are contiguous (usable_trials sorts by the keys first); rows
    with a missing key are left out, as groupby leaves them out."""
    ok = usable_trials(trials)
    ok = ok[ok[COMBO_KEYS].notna().all(axis=1).to_numpy()]
    keys = [ok[c].to_numpy(dtype=object) for c in COMBO_KEYS]
    cols = {c: ok[c].to_numpy(dtype=float, na_value=np.nan) for c in ("trial", "mean_ms",
                                                                      "sd_ms")}
    n = len(ok)
    head = np.zeros(n, dtype=bool)
    head[:1] = True
    for k in keys:
        head[1:] |= k[1:] != k[:-1]
    bounds = [*np.flatnonzero(head).tolist(), n]
    out = []
    for lo, hi in pairwise(bounds):
        key = dict(zip(COMBO_KEYS, (k[lo] for k in keys), strict=True))
        out.append((key, {c: v[lo:hi] for c, v in cols.items()}))
    return out


def _nanmean(x: np.ndarray) -> float:
    """``Series.mean()`` bit for bit: NaN left out by summing the zero-filled values over the
    full length and dividing by the count, as pandas does."""
    missing = np.isnan(x)
    count = np.float64(len(x) - np.count_nonzero(missing))
    if not count:
        return math.nan
    return float(np.add.reduce(np.where(missing, 0.0, x)) / count)


def _nanstd(x: np.ndarray) -> float:
    """``Series.std(ddof=1)`` bit for bit: pandas' two-pass variance over the zero-filled
    values, NaN when fewer than two are present."""
    missing = np.isnan(x)
    count = np.float64(len(x) - np.count_nonzero(missing))
    if count <= 1:
        return math.nan
    values = np.where(missing, 0.0, x)
    sqr = (np.add.reduce(values) / count - values) ** 2
    return float(np.sqrt(np.add.reduce(np.where(missing, 0.0, sqr)) / (count - 1)))


def _summary(c: dict[str, np.ndarray]) -> dict:
    """Trial count, mean of the means, SD of the means, mean of the SDs, first and last trial
    of some consecutive usable trials of one combination."""
    means = c["mean_ms"]
    return {
        "n_trials": len(means),
        "mean": _nanmean(means),
        "sd_of_means": _nanstd(means) if len(means) > 1 else math.nan,
        "mean_sd": _nanmean(c["sd_ms"]),
        "first_trial": int(c["trial"][0]),
        "last_trial": int(c["trial"][-1]),
    }


def stable_table(trials: pd.DataFrame, n_last: int = 10) -> pd.DataFrame:
    """Stable means: the last ``n_last`` usable trials of each testing combination."""
    rows = []
    for key, c in _combinations(trials):
        s = _summary({name: v[-n_last:] for name, v in c.items()})
        rows.append(
            dict(
                key,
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
    """first10 / second10 / last10 of a combination's usable trials (see ``_window_slices``)."""
    return {name: g.iloc[w] for name, w in _window_slices(len(g), size).items()}


def _window_slices(n: int, size: int = 10) -> dict[str, slice]:
    """The windows of a combination's ``n`` usable trials, each whole and none overlapping:
    last10 (the stable window) from ``size`` trials on, first10 from ``2 size`` (before that
    it would share trials with last10), second10 from ``3 size``."""
    out = {}
    if n >= 2 * size:
        out["first10"] = slice(0, size)
    if n >= 3 * size:
        out["second10"] = slice(size, 2 * size)
    if n >= size:
        out["last10"] = slice(n - size, n)
    return out


def adaptation_columns(means: np.ndarray, sds: np.ndarray) -> dict:
    """A combination's learning curve and adaptation verdict, as adaptation-table columns.

    An undetermined fit keeps its model and error but not its numbers (``curve_status`` says
    why), so no one quotes an asymptote of 0 ms or 1.8e5 trials to half.
    """
    fit = fit_learning_curve(np.arange(1.0, len(means) + 1), means)  # k: the rank
    ad = detect_adaptation(means, sds)
    shown = fit.determined
    return dict(
        curve_model=fit.model,
        curve_status=fit.status,
        curve_asymptote_ms=fit.asymptote_ms if shown else math.nan,
        curve_asymptote_low_ms=fit.asymptote_low_ms,
        curve_asymptote_high_ms=fit.asymptote_high_ms,
        curve_amplitude_ms=fit.amplitude_ms if shown else math.nan,
        curve_rate_per_trial=fit.rate if shown and fit.model == "exp" else math.nan,
        curve_exponent=fit.rate if shown and fit.model == "power" else math.nan,
        curve_trials_to_half=fit.trials_to_half if shown else math.nan,
        curve_trials_to_half_low=fit.trials_to_half_low,
        curve_trials_to_half_high=fit.trials_to_half_high,
        curve_rmse_ms=fit.rmse_ms,
        mean_slope_ms_per_trial=ad.means.value,
        mean_slope_low_ms_per_trial=ad.means.low,
        mean_slope_high_ms_per_trial=ad.means.high,
        sd_slope_ms_per_trial=ad.sds.value,
        sd_slope_low_ms_per_trial=ad.sds.low,
        sd_slope_high_ms_per_trial=ad.sds.high,
        last10_slope_ms_per_trial=ad.last10.value,
        last10_cv=ad.last10_cv,
        last10_drift=ad.last10_drift,
        verdict=ad.verdict,
        adapted=ad.adapted,
        n_combination_trials=len(means),
    )


def adaptation_table(trials: pd.DataFrame) -> pd.DataFrame:
    """Window means and SDs, plus the combination's learning curve and adaptation verdict.

    One row per window; a combination with no whole window (under ten usable trials) still
    has one row, its window empty, so its verdict is not lost.
    """
    rows = []
    for key, c in _combinations(trials):
        common = dict(key, **adaptation_columns(c["mean_ms"], c["sd_ms"]))
        slices = _window_slices(len(c["mean_ms"]))
        if not slices:
            rows.append(dict(common, window=None, n_trials=0))
        for name, w in slices.items():
            s = _summary({col: v[w] for col, v in c.items()})
            rows.append(
                dict(
                    common,
                    window=name,
                    mean_ms=s["mean"],
                    mean_trial_sd_ms=s["mean_sd"],
                    n_trials=s["n_trials"],
                    first_trial=s["first_trial"],
                    last_trial=s["last_trial"],
                    sd_of_means_ms=s["sd_of_means"],
                )
            )
    return conform(_frame(rows), "adaptation")


def adaptation_summary(adaptation: pd.DataFrame) -> pd.DataFrame:
    """One row per combination of the adaptation table (its per-combination columns)."""
    if not len(adaptation):
        return adaptation
    per = [c for c in adaptation.columns if c not in WINDOW_COLUMNS]
    return adaptation.drop_duplicates(COMBO_KEYS)[per].reset_index(drop=True)


WINDOW_COLUMNS = ("window", "mean_ms", "mean_trial_sd_ms", "n_trials", "first_trial", "last_trial",
                  "sd_of_means_ms")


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
