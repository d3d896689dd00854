"""The samples tidy table: the logged trajectories with their context, the trial each
sample falls in, and the nondimensional end-effector columns.

Two and a half million rows for the demo study, so it is built column by column from the
decoded arrays, context spread over runs of samples rather than looked up per sample.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
import pyarrow as pa

from batak.analysis.load import HUMAN_MAPPING, StudyData
from batak.analysis.schema import DTYPES, conform
from batak.analysis.tables import trial_windows
from batak.store.bulk import SampleColumns
from batak.store.samples import VALUE_COLUMNS


def samples_table(
    samples: SampleColumns | pd.DataFrame,
    data: StudyData,
    robot_length_m: float,
    windows_: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Samples with context, the trial they fall in, and nondimensional end-effector columns.

    ``samples``: as ``load.load_samples`` returns them (or a frame with ``session_id``,
    ``part_id`` and the sample columns). Built column by column from the decoded arrays:
    context comes per run of samples of one session and part (or of one trial window) and
    is spread over the run, never looked up per sample; value columns keep the width the
    store holds them in (float32 for layout v1-f4), the nondimensional ones too (computed
    in float64, then rounded to it). The context text is written on a second thread
    meanwhile: it is mostly large copies, which numpy makes outside the GIL.
    """
    sc = samples if isinstance(samples, SampleColumns) else columns_from_frame(samples)
    with ThreadPoolExecutor(1) as pool:
        context = pool.submit(_context_columns, sc, data)
        out = _trial_columns(sc, trial_windows(data) if windows_ is None else windows_)
        out["t_s"] = sc.t_s
        for c in VALUE_COLUMNS:
            out[c] = sc.column(c)
        out["flags"] = pd.arrays.IntegerArray(sc.flags.astype(np.int64, copy=False),
                                              np.zeros(len(sc), dtype=bool))
        out.update(_ndl_columns(sc, data, robot_length_m))
        out.update(context.result())
    return conform(pd.DataFrame(out, copy=False), "samples")


def _context_columns(sc: SampleColumns, data: StudyData) -> dict[str, object]:
    """session_id, subject, section, part and mapping, each from the runs of samples."""
    counts = sc.counts
    sessions = data.sessions.set_index("session_id")
    subjects = sessions["subject"].reindex(list(sc.session_ids))
    sections = sessions["section"].reindex(list(sc.session_ids))
    parts = data.trials.drop_duplicates("part_id").set_index("part_id")
    part_ids = list(sc.part_ids)
    part_index = parts["part_index"].reindex(part_ids) if len(parts) else \
        pd.Series([pd.NA] * len(part_ids), dtype=object)
    codes = parts["mapping_code"].reindex(part_ids) if len(parts) else \
        pd.Series([None] * len(part_ids), dtype=object)
    labels, run_label = _mapping_labels(sc, data, sections, codes)
    return {
        "session_id": _text(list(sc.session_ids), sc.run_session, counts),
        "subject": _text(_nullable(subjects), sc.run_session, counts),
        "section": _text(_nullable(sections), sc.run_session, counts),
        "part": _ints(part_index, sc.run_part, counts),
        "mapping": _text(labels, run_label, counts),
    }


def _trial_columns(sc: SampleColumns, win: pd.DataFrame) -> dict[str, object]:
    """test and trial of the window each sample falls in (see ``_assign_trials``)."""
    counts, window, w = _assign_trials(sc, win)
    test_of_window, tests = pd.factorize(w["test"].astype(object), use_na_sentinel=True)
    test_code = np.where(window < 0, -1, test_of_window[np.maximum(window, 0)]) \
        if len(w) else window  # a window without a test: -1
    return {"test": _text(list(tests), test_code, counts),
            "trial": _ints(w["trial"], window, counts)}


def _ndl_columns(sc: SampleColumns, data: StudyData,
                 robot_length_m: float) -> dict[str, np.ndarray]:
    """End-effector columns over the subject's arm length (human) or the robot's."""
    n = len(sc)
    subjects = data.sessions.set_index("session_id")["subject"].reindex(list(sc.session_ids))
    arm = data.subjects.set_index("subject")["arm_length_m"]
    arm_by_session = pd.to_numeric(subjects.map(arm), errors="coerce").to_numpy(dtype=float)
    width = sc.values.dtype
    bounds = list(zip(sc.starts.tolist(), (sc.starts + sc.counts).tolist(),
                      sc.run_session.tolist(), strict=True))
    out = {}
    for a in "xyz":
        out[f"human_ee_{a}_ndl"] = human = np.empty(n, dtype=width)
        col = sc.column(f"human_ee_{a}")
        for lo, hi, code in bounds:  # one arm length per session run
            _ratio(col[lo:hi], arm_by_session[code], human[lo:hi])
        out[f"robot_ee_{a}_ndl"] = _ratio(sc.column(f"robot_ee_{a}"), robot_length_m,
                                          np.empty(n, dtype=width))
    return out


def _mapping_labels(sc: SampleColumns, data: StudyData, sections: pd.Series,
                    codes: pd.Series) -> tuple[list[str], np.ndarray]:
    """The mapping label of each (session, part) pair that occurs, and per run its index
    into them: none in the human section or outside a part, else ``data.label``."""
    labels: list[str] = []
    seen: dict[tuple[int, int], int] = {}
    run_label = np.empty(len(sc.starts), dtype=np.int64)
    for i, pair in enumerate(zip(sc.run_session.tolist(), sc.run_part.tolist(), strict=True)):
        if pair not in seen:
            sess, part = pair
            code = codes.iloc[part] if part >= 0 else None
            section = sections.iloc[sess]
            known = code is not None and not (isinstance(code, float) and math.isnan(code))
            seen[pair] = len(labels)
            labels.append(data.label(section, code) if known and section != "human"
                          else HUMAN_MAPPING)
        run_label[i] = seen[pair]
    return labels, run_label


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
    return SampleColumns.from_codes(session_ids, part_ids, sess, part,
                                    df["t_s"].to_numpy(dtype=np.float64), values,
                                    df["flags"].to_numpy(dtype=np.int64))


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


def _as_runs(codes: np.ndarray, counts: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(codes, counts) of runs: as given, or the runs of per-row ``codes``."""
    codes = np.asarray(codes)
    if codes.dtype.kind not in "iu":
        codes = codes.astype(np.int64)
    if counts is not None:
        return codes, np.asarray(counts, dtype=np.int64)
    starts, run_codes = _runs(codes)
    return run_codes, np.diff(np.append(starts, len(codes)))


def _text(labels: list, codes: np.ndarray,
          counts: np.ndarray | None = None) -> pd.api.extensions.ExtensionArray:
    """``labels[codes]`` as a string array (code -1, or a label None, is missing); with
    ``counts``, ``codes`` are per run: ``counts[i]`` rows of ``codes[i]``.

    Samples come in runs of one session, part or trial, so the Arrow buffers are written
    run by run: offsets as a ramp, text as the label's bytes tiled by doubling copies. The
    cost is writing the column once, not a lookup per row.
    """
    codes, counts = _as_runs(codes, counts)
    n = int(counts.sum())
    encoded = [None if v is None else str(v).encode("utf-8") for v in labels] + [None]
    codes = np.where(codes < 0, len(labels), codes)  # -1: the missing slot
    sizes = np.array([0 if e is None else len(e) for e in encoded], dtype=np.int64)[codes]
    offsets = _offsets(sizes, counts, n)
    text = np.empty(int(offsets[-1]), dtype=np.uint8)
    at = 0
    longest: dict[int, tuple[int, int]] = {}  # code -> where its longest text so far is
    for code, size, count in zip(codes.tolist(), sizes.tolist(), counts.tolist(), strict=True):
        if size and count:
            _tile(text, at, size * count, encoded[code], longest.get(code))
            if size * count > longest.get(code, (0, 0))[1]:
                longest[code] = (at, size * count)
        at += size * count
    valid = np.array([e is not None for e in encoded])[codes]
    bitmap, nulls = None, 0
    if not valid.all():
        mask = np.repeat(valid, counts)
        nulls = int(n - np.count_nonzero(mask))
        bitmap = pa.py_buffer(np.packbits(mask, bitorder="little"))
    arrow = pa.LargeStringArray.from_buffers(n, pa.py_buffer(offsets), pa.py_buffer(text),
                                             bitmap, nulls)
    out = pd.arrays.ArrowStringArray(arrow)
    return out if out.dtype == DTYPES["str"] else out.astype(DTYPES["str"])


def _offsets(sizes: np.ndarray, counts: np.ndarray, n: int) -> np.ndarray:
    """Arrow offsets of ``n`` rows whose byte lengths come in runs (``counts[i]`` rows of
    ``sizes[i]`` bytes): one ramp when all are alike, else filled run by run and summed in
    place (no row-length temporaries)."""
    if len(np.unique(sizes)) <= 1:
        size = int(sizes[0]) if len(sizes) else 0
        return np.arange(0, size * (n + 1), size, dtype=np.int64) if size \
            else np.zeros(n + 1, dtype=np.int64)
    offsets = np.empty(n + 1, dtype=np.int64)
    offsets[0] = 0
    at = 1
    for size, count in zip(sizes.tolist(), counts.tolist(), strict=True):
        offsets[at:at + count] = size
        at += count
    return np.cumsum(offsets, out=offsets)


def _tile(text: np.ndarray, at: int, length: int, label: bytes,
          earlier: tuple[int, int] | None) -> None:
    """Fill ``text[at:at + length]`` with copies of ``label``: from the label's longest
    earlier run (``earlier``: where, how long) or the label itself, then doubling what is
    written, so a run is a few large copies whatever its length."""
    out = text[at:at + length]
    if earlier is None:
        done = len(label)
        out[:done] = np.frombuffer(label, dtype=np.uint8)
    else:
        done = min(earlier[1], length)
        out[:done] = text[earlier[0]:earlier[0] + done]
    while done < length:
        step = min(done, length - done)
        out[done:done + step] = out[:step]
        done += step


def _ints(per_code: pd.Series, codes: np.ndarray,
          counts: np.ndarray | None = None) -> pd.api.extensions.ExtensionArray:
    """``per_code[codes]`` as nullable integers (code -1, or a missing value, is missing);
    with ``counts``, ``codes`` are per run as in ``_text``."""
    codes, counts = _as_runs(codes, counts)
    vals = pd.array(pd.to_numeric(pd.Series(list(per_code), dtype=object), errors="coerce"),
                    dtype="Int64")
    values = np.append(vals.to_numpy(dtype=np.int64, na_value=0), 0)
    missing = np.append(vals.isna(), True)
    codes = np.where(codes < 0, len(vals), codes)
    return pd.arrays.IntegerArray(np.repeat(values[codes], counts),
                                  np.repeat(missing[codes], counts))


def _assign_trials(sc: SampleColumns,
                   win: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """The trial window whose [start_s, end_s] holds each sample, as runs.

    Returns (counts, window, windows): ``counts[i]`` consecutive samples fall in
    ``windows`` row ``window[i]`` (-1: in none), ``windows`` being ``win``'s session_id,
    start_s, end_s, test and trial in start order. Within a session the latest start at or
    before a sample's time wins if the sample is not past its end.
    """
    if not len(sc) or not len(win):
        none = pd.Series([], dtype=object)
        return sc.counts, np.full(len(sc.starts), -1), pd.DataFrame({"test": none, "trial": none})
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
    counts, window = [], []
    for lo, count, code in zip(sc.starts.tolist(), sc.counts.tolist(), sc.run_session.tolist(),
                               strict=True):
        cand = by_code.get(code)
        if cand is None:
            counts.append(np.array([count]))
            window.append(np.array([-1]))
            continue
        c, k = _windows_of(sc.t_s[lo:lo + count], starts_all[cand], ends_all[cand])
        counts.append(c)
        window.append(np.where(k < 0, -1, cand[k]))
    if not counts:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), w
    return np.concatenate(counts).astype(np.int64), np.concatenate(window).astype(np.int64), w


def _windows_of(t: np.ndarray, starts: np.ndarray,
                ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Runs of samples at times ``t`` by the window each falls in: (counts, window index,
    -1 for none), windows by ``starts`` (sorted) and ``ends``.

    Times in order (as logged) are cut at the windows' bounds, found by binary search;
    otherwise (or with a missing bound) each sample is looked up.
    """
    if bool(np.all(t[1:] >= t[:-1])) and not (np.isnan(starts).any() or np.isnan(ends).any()):
        first = np.searchsorted(t, starts, side="left")  # where window j takes over
        stop = np.searchsorted(t, ends, side="right")  # past its end
        stop = np.maximum(first, np.minimum(stop, np.append(first[1:], len(t))))
        bounds = np.empty(2 * len(starts) + 2, dtype=np.int64)
        bounds[0], bounds[-1] = 0, len(t)
        bounds[1:-1:2], bounds[2:-1:2] = first, stop
        k = np.full(len(bounds) - 1, -1, dtype=np.int64)  # gaps: -1, windows: j
        k[1::2] = np.arange(len(starts))
        counts = np.diff(bounds)
        return counts[counts > 0], k[counts > 0]
    k = np.searchsorted(starts, t, side="right") - 1
    ok = k >= 0
    ok[ok] = t[ok] <= ends[k[ok]]
    k[~ok] = -1
    heads, run_k = _runs(k)
    return np.diff(np.append(heads, len(t))), run_k
