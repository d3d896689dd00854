"""What ``batak sim fit`` reads from a study: one read, then plain frames for the estimators.

Per subject: the human section's reaction strokes cut from the motion-capture samples at
movement onset (the reaction time proper, the stroke's duration and distance), the trials
in the order they ran (for the practice and fatigue each trial carried), the error counts per
presentation, and the robot section's per-trial means per mapping. Mapping names are needed
(the population is per mapping), so a blinded study is refused here, before anything is read
that could show them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from batak.analysis import tables as T
from batak.analysis.load import StudyData, load_samples, load_study
from batak.analysis.step_responses import AFTER_HIT_S, movement_span
from batak.engine.protocol import Protocol
from batak.engine.study import study_protocol
from batak.errors import BlindingError, FitError
from batak.sim.reaching import min_jerk_shape
from batak.store import open_store

MIN_SUBJECTS = 4
"""Subjects with both sections and both mappings the fit needs: a between-subject spread and a
bootstrap over subjects from fewer is noise, and transfer needs subjects of both orders."""
FIST = ["human_ee_x", "human_ee_y", "human_ee_z"]
CUT = (0.1, 0.9)
"""A stroke is timed where the fist has covered 10 % and 90 % of its distance; the minimum-jerk
shape (``reaching.min_jerk_shape``, the subject model's and DOMAIN.md's) maps those two times
to the stroke's onset and duration. Thresholds on the fist's path, not its speed: a 5 % speed
threshold fires 6 % of the stroke late (15-20 ms on a human stroke)."""
_S = np.linspace(0.0, 1.0, 4001)
_CUT_S = np.interp(CUT, min_jerk_shape(_S), _S)


@dataclass(frozen=True)
class FitInput:
    """The frames the estimators take (see the module doc); ``protocol`` as the study recorded."""

    source: str
    study_name: str | None
    protocol: Protocol
    subjects: pd.DataFrame  # subject, l1_m, upper_arm_m, forearm_m, first (mapping run first)
    trials: pd.DataFrame  # trials_table rows with time_on_task_s, in the order run
    strokes: pd.DataFrame  # subject, test, trial (human), onset_s, duration_s, distance_m, width_m
    errors: pd.DataFrame  # subject, presentations, anticipations, choices, wrong_targets


def read_study(db: str) -> FitInput:
    """Open ``db`` and read what the fit needs; every fault is one line (StoreError,
    FitError, BlindingError), raised before any output exists."""
    store = open_store(db)
    try:
        return read_store(store)
    finally:
        store.close()


def read_store(store, data: StudyData | None = None) -> FitInput:
    """``read_study`` of an open store (``data``: its StudyData when the caller has it)."""
    if store.study() is None:
        raise FitError(f"{store.where} holds no study: nothing to fit")
    data = data if data is not None else load_study(store)
    if data.blinded:
        raise BlindingError(
            f"{store.where} is still blinded: the fit is per mapping, so it needs the "
            "mapping key; record an unblinding first (batak unblind --reason ...)")
    protocol, _ = study_protocol(store)
    trials = _trials(data)
    subjects = _complete_subjects(data, trials)
    trials = trials[trials["subject"].isin(subjects["subject"])]
    hits = T.hits_table(data)
    hits = hits[hits["subject"].isin(subjects["subject"])]
    strokes = _strokes(store, data, hits, protocol)
    errors = _errors(data, hits, subjects)
    return FitInput(data.source, data.study_name, protocol, subjects, trials, strokes, errors)


def _trials(data: StudyData) -> pd.DataFrame:
    """Every trial with its mean, in the order run, and its time on task in its section (the
    trial's start less the section's first trial's, board times on the host axis as
    ``tables.trial_windows`` puts them)."""
    tr = T.trials_table(data)
    start = T.trial_windows(data).set_index("trial_id")["start_s"]
    tr["start_s"] = tr["trial_id"].map(start).astype(float)
    first = tr.groupby("session_id")["start_s"].transform("min")
    tr["time_on_task_s"] = (tr["start_s"] - first).fillna(0.0)
    return tr.sort_values(["subject", "section", "start_s"], kind="stable").reset_index(drop=True)


def _complete_subjects(data: StudyData, trials: pd.DataFrame) -> pd.DataFrame:
    """Subjects with usable trials in the human section and under every mapping, with the
    mapping they ran first; fewer than ``MIN_SUBJECTS`` is a FitError."""
    ok = T.usable_trials(trials)
    mappings = sorted(set(data.labels()))
    rows = []
    for subject, g in ok.groupby("subject"):
        robot = g[g["section"] == "robot"]
        if (g["section"] == "human").any() and set(robot["mapping"]) >= set(mappings):
            first = robot.sort_values("part")["mapping"].iloc[0]
            rows.append((subject, first))
    out = pd.DataFrame(rows, columns=["subject", "first"])
    if len(out) < MIN_SUBJECTS:
        raise FitError(f"{data.source}: {len(out)} subject(s) completed both sections with "
                       f"every mapping; the fit needs at least {MIN_SUBJECTS}")
    return out.merge(data.subjects, on="subject")


def _errors(data: StudyData, hits: pd.DataFrame, subjects: pd.DataFrame) -> pd.DataFrame:
    """Per subject: presentations of RxnS and RxnM (stimuli, both sections) and anticipations
    among them; presentations with a choice (RxnM) and wrong targets among them."""
    st = data.stimuli[data.stimuli["subject"].isin(subjects["subject"])]
    out = pd.DataFrame({"subject": subjects["subject"]}).set_index("subject")
    rxn = st[st["test"].isin(["RxnS", "RxnM"])]
    out["presentations"] = rxn.groupby("subject").size()
    out["choices"] = rxn[rxn["test"] == "RxnM"].groupby("subject").size()
    flagged = hits[hits["test"].isin(["RxnS", "RxnM"])]
    out["anticipations"] = flagged[flagged["flag"] == "anticipation"].groupby("subject").size()
    wrong = flagged[(flagged["flag"] == "wrong_target") & (flagged["test"] == "RxnM")]
    out["wrong_targets"] = wrong.groupby("subject").size()
    return out.fillna(0).astype(int).reset_index()


def _strokes(store, data: StudyData, hits: pd.DataFrame, protocol: Protocol) -> pd.DataFrame:
    """The human section's valid RxnS/RxnM hits, each cut from the samples at the stroke that
    made it (``stroke``); hits whose stroke cannot be cut (no samples, no rest) are left out."""
    h = hits[(hits["section"] == "human") & hits["test"].isin(["RxnS", "RxnM"])
             & hits["valid"].astype(bool) & hits["onset_board_us"].notna()
             & hits["board_us"].notna()].copy()
    columns = ["subject", "test", "trial", "onset_s", "duration_s", "distance_m", "width_m"]
    if not len(h):
        return pd.DataFrame(columns=columns)
    h["light_s"] = T.to_host_s(h["session_id"], h["onset_board_us"], data.clock_sync)
    h["hit_s"] = T.to_host_s(h["session_id"], h["board_us"], data.clock_sync)
    windows = pd.DataFrame({"session_id": h["session_id"], "t_from": h["light_s"],
                            "t_to": h["hit_s"] + AFTER_HIT_S})
    sc = load_samples(store, data, windows)  # the blocks the windows overlap, decoded
    xyz_all = np.column_stack([sc.column(c) for c in FIST]).astype(float)
    by_session = {}
    for i, sid in enumerate(sc.session_ids):
        mine = np.flatnonzero(sc.session == i)
        mine = mine[np.argsort(sc.t_s[mine], kind="stable")]
        by_session[sid] = (sc.t_s[mine], xyz_all[mine])
    width = 2.0 * protocol.timing.proximity_mm / 1000.0  # the human section's sphere: the fist's
    rows = []
    for sid, subject, test, trial, light, hit in zip(
            h["session_id"], h["subject"], h["test"], h["trial"], h["light_s"], h["hit_s"],
            strict=True):
        if sid not in by_session:
            continue
        t, xyz = by_session[sid]
        lo, hi = np.searchsorted(t, [light, hit + AFTER_HIT_S])
        cut = stroke(t[lo:hi], xyz[lo:hi], hit)
        if cut is not None:
            onset, duration, distance = cut
            rows.append((subject, test, int(trial), onset - light, duration, distance, width))
    return pd.DataFrame(rows, columns=columns)


def stroke(t: np.ndarray, xyz: np.ndarray, hit_s: float) -> tuple[float, float, float] | None:
    """(onset, duration, distance) of the stroke that made the hit at ``hit_s``, from fist
    samples (n, 3) at times t from the light on; None if it cannot be cut. The stroke is the
    movement ``step_responses.movement_span`` finds (onset to rest after the hit); onset and
    duration come from the 10 % and 90 % crossings of its path (``CUT``)."""
    span = movement_span(t, xyz, hit_s)
    if span is None:
        return None
    on, end = span
    start, stop = xyz[:on + 1].mean(axis=0), xyz[end]  # at rest before the onset: its mean
    d = stop - start
    distance = float(np.linalg.norm(d))
    if not distance > 0:
        return None
    u = (xyz[on:end + 1] - start) @ d / distance**2
    tt = t[on:end + 1]
    times = []
    for level in CUT:
        i = int(np.argmax(u >= level))
        if u[i] < level or i == 0:
            return None
        times.append(tt[i - 1] + (level - u[i - 1]) / (u[i] - u[i - 1]) * (tt[i] - tt[i - 1]))
    duration = (times[1] - times[0]) / float(_CUT_S[1] - _CUT_S[0])
    return times[0] - float(_CUT_S[0]) * duration, duration, distance
