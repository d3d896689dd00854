"""The tidy tables of issue 6, as pure functions of a ``StudyData`` (and of each other).

hits -> trials -> stable / adaptation; samples from the logged trajectories. "Usable" trials
(complete, not excluded, with at least one valid time) are the ones stable means, windows and
learning curves use, ranked in the order they were run within their testing combination.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pyarrow as pa

from batak.analysis.learning import detect_adaptation, fit_learning_curve
from batak.analysis.load import HUMAN_MAPPING, StudyData
from batak.analysis.memory import small_pages
from batak.analysis.schema import DTYPES, conform
from batak.store.bulk import SampleColumns
from batak.store.samples import VALUE_COLUMNS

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


@small_pages()
def samples_table(
    samples: SampleColumns | pd.DataFrame,
    data: StudyData,
    robot_length_m: float,
    windows_: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Samples with context, the trial they fall in, and nondimensional end-effector columns.

    ``samples``: as ``load.load_samples`` returns them (or a frame with ``session_id``,
    ``part_id`` and the sample columns). Built column by column from the decoded arrays:
    context comes per session or part and is spread over their samples; value columns keep
    the width the store holds them in (float32 for layout v1-f4), the nondimensional ones
    too (computed in float64, then rounded to it).
    """
    sc = samples if isinstance(samples, SampleColumns) else columns_from_frame(samples)
    n = len(sc)
    sessions = data.sessions.set_index("session_id")
    subjects = sessions["subject"].reindex(list(sc.session_ids))
    sections = sessions["section"].reindex(list(sc.session_ids))
    parts = data.trials.drop_duplicates("part_id").set_index("part_id")
    part_ids = list(sc.part_ids)
    part_index = parts["part_index"].reindex(part_ids) if len(parts) else \
        pd.Series([pd.NA] * len(part_ids), dtype=object)
    codes = parts["mapping_code"].reindex(part_ids) if len(parts) else \
        pd.Series([None] * len(part_ids), dtype=object)
    # the mapping label per (session, part) pair that occurs (pairs come in runs: blocks)
    pair = sc.session.astype(np.int64) * (len(part_ids) + 1) + (sc.part + 1)
    starts, run_pair = _runs(pair)
    pairs, run_code = np.unique(run_pair, return_inverse=True)
    pair_code = np.repeat(run_code.reshape(-1), np.diff(np.append(starts, n)))
    labels = []
    for p in pairs.tolist():
        sess, part = divmod(p, len(part_ids) + 1)
        code = codes.iloc[part - 1] if part > 0 else None
        section = sections.iloc[sess]
        known = code is not None and not (isinstance(code, float) and math.isnan(code))
        labels.append(data.label(section, code) if known and section != "human"
                      else HUMAN_MAPPING)
    out: dict[str, object] = {
        "session_id": _text(list(sc.session_ids), sc.session),
        "subject": _text(_nullable(subjects), sc.session),
        "section": _text(_nullable(sections), sc.session),
        "part": _ints(part_index, sc.part),
        "mapping": _text(labels, pair_code),
    }
    win = trial_windows(data) if windows_ is None else windows_
    test_code, test_labels, trial = _assign_trials(sc, win)
    out["test"] = _text(test_labels, test_code)
    out["trial"] = trial
    out["t_s"] = sc.t_s
    for c in VALUE_COLUMNS:
        out[c] = sc.column(c)
    out["flags"] = pd.arrays.IntegerArray(sc.flags.astype(np.int64), np.zeros(n, dtype=bool))
    arm = data.subjects.set_index("subject")["arm_length_m"]
    arm_by_session = pd.to_numeric(subjects.map(arm), errors="coerce").to_numpy(dtype=float)
    width = sc.values.dtype
    starts, run_session = _runs(sc.session)
    ends = np.append(starts[1:], n)[:len(starts)]
    bounds = list(zip(starts.tolist(), ends.tolist(), run_session.tolist(), strict=True))
    for a in "xyz":
        out[f"human_ee_{a}_ndl"] = human = np.empty(n, dtype=width)
        col = sc.column(f"human_ee_{a}")
        for lo, hi, code in bounds:  # one arm length per session run
            _ratio(col[lo:hi], arm_by_session[code], human[lo:hi])
        out[f"robot_ee_{a}_ndl"] = _ratio(sc.column(f"robot_ee_{a}"), robot_length_m,
                                          np.empty(n, dtype=width))
    return conform(pd.DataFrame(out, copy=False), "samples")


def _ratio(x: np.ndarray, divisor: float, out: np.ndarray) -> np.ndarray:
    """``x / divisor`` computed in float64 and rounded once to ``out``'s width, in numpy's
    buffered chunks (no full-length float64 temporary)."""
    return np.divide(x, np.float64(divisor), out=out, dtype=np.float64, casting="same_kind")


def columns_from_frame(df: pd.DataFrame) -> SampleColumns:
    """A samples frame (session_id, part_id, the sample columns) as ``SampleColumns``."""
    sess, session_ids = pd.factorize(df["session_id"], use_na_sentinel=True)
    part, part_ids = pd.factorize(df["part_id"], use_na_sentinel=True) if "part_id" in df \
        else (np.full(len(df), -1), [])
    values = np.vstack([df[c].to_numpy(dtype=np.float64) for c in VALUE_COLUMNS]) if len(df) \
        else np.empty((len(VALUE_COLUMNS), 0))
    return SampleColumns(tuple(session_ids), tuple(part_ids), sess.astype(np.int32),
                         np.asarray(part, dtype=np.int32), df["t_s"].to_numpy(dtype=np.float64),
                         values, df["flags"].to_numpy(dtype=np.uint32))


def _nullable(values: pd.Series) -> list:
    return [None if v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v))
            else str(v) for v in values]


def _runs(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start index and value of each run of equal consecutive codes."""
    codes = np.asarray(codes)
    if not len(codes):
        return np.zeros(0, dtype=np.int64), codes[:0]
    starts = np.flatnonzero(np.concatenate([[True], codes[1:] != codes[:-1]]))
    return starts, codes[starts]


def _text(labels: list, codes: np.ndarray) -> pd.api.extensions.ExtensionArray:
    """``labels[codes]`` as a string array (code -1, or a label None, is missing).

    Built from the runs of equal codes (samples come in blocks of one session, part or
    trial): each run's text is its label's bytes tiled, straight into the Arrow buffers,
    so the cost is a copy of the text, not a lookup per row.
    """
    codes = np.asarray(codes)
    if codes.dtype.kind not in "iu":
        codes = codes.astype(np.int64)
    n = len(codes)
    encoded = [np.frombuffer(str(v).encode("utf-8"), dtype=np.uint8) if v is not None
               else None for v in labels]
    sizes = np.array([0 if e is None else len(e) for e in encoded] + [0], dtype=np.int64)
    valid = np.array([e is not None for e in encoded] + [False])
    starts, run_codes = _runs(codes)
    run_codes = np.where(run_codes < 0, len(encoded), run_codes)  # -1: the missing slot
    counts = np.diff(np.append(starts, n)).astype(np.int64)
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.repeat(sizes[run_codes], counts), out=offsets[1:])
    data = np.empty(int(offsets[-1]), dtype=np.uint8)
    for at, code, count in zip(offsets[starts].tolist(), run_codes.tolist(), counts.tolist(),
                               strict=True):
        size = int(sizes[code])
        if size:
            data[at:at + size * count] = np.tile(encoded[code], count)
    run_valid = valid[run_codes]
    bitmap, nulls = None, 0
    if not run_valid.all():
        mask = np.repeat(run_valid, counts)
        nulls = int(n - mask.sum())
        bitmap = pa.py_buffer(np.packbits(mask, bitorder="little"))
    text = pa.LargeStringArray.from_buffers(n, pa.py_buffer(offsets), pa.py_buffer(data),
                                            bitmap, nulls)
    out = pd.arrays.ArrowStringArray(text)
    return out if out.dtype == DTYPES["str"] else out.astype(DTYPES["str"])


def _ints(per_code: pd.Series, codes: np.ndarray) -> pd.api.extensions.ExtensionArray:
    """``per_code[codes]`` as nullable integers (code -1, or a missing value, is missing)."""
    vals = pd.array(pd.to_numeric(pd.Series(list(per_code), dtype=object), errors="coerce"),
                    dtype="Int64")
    values = np.append(vals.to_numpy(dtype=np.int64, na_value=0), 0)
    missing = np.append(vals.isna(), True)
    codes = np.where(np.asarray(codes) < 0, len(vals), codes)
    return pd.arrays.IntegerArray(values[codes], missing[codes])


def _assign_trials(sc: SampleColumns, win: pd.DataFrame) -> tuple[np.ndarray, list, object]:
    """The trial (and its test) whose [start_s, end_s] holds each sample, else missing.

    Returns per-sample codes into a list of test names, and the trial numbers (Int64).
    Windows are taken in start order within each session, the latest start at or before
    a sample's time wins if the sample is not past its end.
    """
    n = len(sc)
    hit = np.full(n, -1, dtype=np.int64)
    if not n or not len(win):
        return hit, [], pd.arrays.IntegerArray(np.zeros(n, dtype=np.int64),
                                               np.ones(n, dtype=bool))
    w = win.sort_values("start_s", kind="stable")[["session_id", "start_s", "end_s", "test",
                                                    "trial"]].reset_index(drop=True)
    wsess = w["session_id"].astype(object).to_numpy()
    starts_all = w["start_s"].to_numpy(dtype=float)
    ends_all = w["end_s"].to_numpy(dtype=float)
    rank = {sid: i for i, sid in enumerate(sc.session_ids)}
    by_code: dict[int, np.ndarray] = {}  # session code -> its windows, in start_s order
    for sid in pd.unique(wsess):
        code = rank.get(sid)
        if code is not None:
            by_code[code] = np.flatnonzero(wsess == sid)  # as merge_asof takes them
    # the rows of each session: runs of one session code (reads come in session order)
    starts, run_session = _runs(sc.session)
    ends = np.append(starts[1:], n)
    for lo, hi, code in zip(starts.tolist(), ends.tolist(), run_session.tolist(), strict=True):
        cand = by_code.get(code)
        if cand is None:
            continue
        t = sc.t_s[lo:hi]
        k = np.searchsorted(starts_all[cand], t, side="right") - 1
        ok = k >= 0
        ok[ok] = t[ok] <= ends_all[cand][k[ok]]
        hit[lo:hi][ok] = cand[k[ok]]
    test_of_window, tests = pd.factorize(w["test"].astype(object), use_na_sentinel=True)
    outside = hit < 0
    pick = np.maximum(hit, 0)
    test_code = np.where(outside, -1, test_of_window[pick])  # a window without a test: -1
    trial_num = pd.array(pd.to_numeric(w["trial"], errors="coerce"), dtype="Int64")
    trial = pd.arrays.IntegerArray(trial_num.to_numpy(dtype=np.int64, na_value=0)[pick],
                                   outside | trial_num.isna()[pick])
    return test_code, list(tests), trial
