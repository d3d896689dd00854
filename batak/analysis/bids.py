"""A BIDS-style behavioural export: one events.tsv per subject, session (section) and test.

Layout: ``sub-<id>/ses-<section>/beh/sub-<id>_ses-<section>_task-<test>[_run-<n>]_events.tsv``
with a JSON sidecar per file (columns with Levels and Units), plus ``dataset_description.json``
and ``participants.tsv/json`` at the top. One row per recorded hit (misses included). Onsets are
seconds from the session's first board event (board clock, so onsets and response times share
one time base); a run entity is added only when a subject has several sessions of a section.
The tree is built in a temporary directory and swapped into place, never half-written.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd

import batak
from batak.analysis.files import ExportError, atomic_folder
from batak.analysis.load import HUMAN_MAPPING, StudyData
from batak.analysis.tables import hits_table

BIDS_VERSION = "1.9.0"
NA = "n/a"
TRIAL_TYPES = {
    "valid": "a valid strike of the lit (RxnS, RxnM) or next (Seq) target",
    "anticipation": "a strike before the onset or within the anticipation window",
    "wrong_target": "a strike of a target other than the lit or next one",
    "miss": "no strike within the timeout",
    "stray": "a strike while the subject should have been returning home",
    "excluded": "a valid strike excluded afterwards by a recorded correction",
    "incomplete_trial": "a valid strike in a trial that did not end complete",
}
TARGETS = {"TL": "top left", "TM": "top middle", "TR": "top right",
           "BL": "bottom left", "BM": "bottom middle", "BR": "bottom right"}


def label(text: str) -> str:
    """A BIDS label: letters and digits only."""
    return re.sub(r"[^A-Za-z0-9]", "", str(text)) or "x"


def events_frame(hits: pd.DataFrame) -> pd.DataFrame:
    """BIDS events for the hits of one session (all tests), onsets from its first board event."""
    return session_events(hits).drop(columns="session_id")


def session_events(hits: pd.DataFrame) -> pd.DataFrame:
    """``events_frame`` of every session in ``hits`` at once, with a ``session_id`` column:
    sorted by session, then as ``events_frame`` sorts (one pass instead of one per session,
    the same values: per-session onsets and per-trial carries are keyed by the session)."""
    sessions = hits["session_id"]
    board = hits["board_us"].astype("Float64")
    onset_b = hits["onset_board_us"].astype("Float64")
    first = np.fmin(board.astype(float).to_numpy(), onset_b.astype(float).to_numpy())
    t0 = pd.Series(first, index=hits.index).groupby(sessions).transform("min")
    # When the target became due in Seq: the previous valid strike of the same trial.
    valid_b = board.where(hits["valid"].fillna(False).astype(bool))
    # (per trial: the last valid strike before each row = shift by one, then carry forward)
    keys = [sessions, hits["part"], hits["test"], hits["trial"]]
    prev = valid_b.groupby(keys).shift(1).groupby(keys).ffill()
    due = onset_b.fillna(prev.where(hits["test"] == "Seq")).fillna(board)
    rt = hits["rt_ms"].astype(float) / 1000
    miss = (hits["flag"] == "miss").fillna(False).to_numpy(bool)
    out = pd.DataFrame({
        "onset": (due.astype(float) - t0) / 1e6,
        "duration": rt.where(rt.notna(), np.where(miss, np.nan, 0.0)),
        "trial_type": hits["flag"].fillna("valid").astype(str),
        "response_time": rt,
        "test": hits["test"], "mapping": hits["mapping"], "part": hits["part"],
        "trial": hits["trial"], "hit": hits["hit"], "target": hits["target"],
        "source": hits["source"], "delay": hits["delay_ms"] / 1000,
        "session_id": sessions,
    })
    return out[out["onset"].notna()].sort_values(["session_id", "onset", "part", "trial", "hit"],
                                                 kind="stable").reset_index(drop=True)


FIXED6 = ("onset", "duration", "response_time", "delay")  # seconds, to the microsecond
_NEEDS_QUOTES = re.compile('[\t"\n\r]')


def write_tsv(df: pd.DataFrame, path: Path) -> None:
    """A BIDS TSV: n/a for a missing value, seconds with six decimals; lines joined here, by
    pandas when a cell needs quoting."""
    lines = tsv_lines(df)
    if lines is None:
        _write_tsv_pandas(df, path)
    else:
        _write_lines(tsv_header(df), lines, path)


def tsv_header(df: pd.DataFrame) -> str:
    return "\t".join(str(c) for c in df.columns)


def tsv_lines(df: pd.DataFrame) -> list[str] | None:
    """Each row as the line pandas' ``to_csv`` writes for it (cells as ``write_tsv`` turns
    them into text), joined here, or None when a cell or name would need quotes (then only
    pandas' writer gives the same text)."""
    if len(df.columns) < 2 or any(_NEEDS_QUOTES.search(str(c)) for c in df.columns):
        return None
    cells = [_cells(df[c], c in FIXED6) for c in df.columns]
    if any(_NEEDS_QUOTES.search("".join(col)) for col in cells):
        return None
    return ["\t".join(row) for row in zip(*cells, strict=True)]


def _cells(col: pd.Series, fixed6: bool) -> list[str]:
    """One column's cell text: n/a for a missing value, seconds with six decimals, else
    ``str`` of the value (what the csv module writes of an object cell)."""
    if fixed6:
        text = list(map("{:.6f}".format, col.to_numpy(dtype=float, na_value=np.nan).tolist()))
    else:
        text = list(map(str, col.to_numpy(dtype=object, na_value=None).tolist()))
    for i in np.flatnonzero(col.isna().to_numpy(dtype=bool)).tolist():
        text[i] = NA
    return text


def _write_lines(header: str, lines: list[str], path: Path) -> None:
    path.write_bytes(("\n".join([header, *lines]) + "\n").encode("utf-8"))


def _write_tsv_pandas(df: pd.DataFrame, path: Path) -> None:
    text = df.astype(object).where(df.notna(), NA)
    for col in FIXED6:
        if col in text:
            text[col] = [v if v == NA else f"{float(v):.6f}" for v in text[col]]
    text.to_csv(path, sep="\t", index=False, lineterminator="\n")


def events_sidecar(data: StudyData, test: str) -> dict:
    """Column descriptions with Levels and Units; mapping levels are codes until unblinded."""
    mappings = {HUMAN_MAPPING: "human section: no teleoperation"}
    for code in data.codes:
        name = data.label("robot", code)
        mappings[name] = ("blinded mapping code" if data.blinded
                          else f"mapping {name} (code {code})")
    return {
        "onset": {"Description": "when the target became due: stimulus onset (RxnS, RxnM) or "
                                 "the previous valid strike (Seq), else the strike itself; "
                                 "from the session's first board event", "Units": "s"},
        "duration": {"Description": "response time when known, 0 for untimed strikes",
                     "Units": "s"},
        "trial_type": {"Description": "outcome of the hit record", "Levels": TRIAL_TYPES},
        "response_time": {"Description": "RxnS/RxnM: onset to strike; Seq: time since the "
                                         "previous strike", "Units": "s"},
        "test": {"Description": "reaction test", "Levels": {test: test}},
        "mapping": {"Description": "teleoperation mapping", "Levels": mappings},
        "part": {"Description": "part of the section, from 1"},
        "trial": {"Description": "trial within subject, section, part and test, from 1"},
        "hit": {"Description": "hit record within the trial, from 1"},
        "target": {"Description": "target struck (or lit, for a miss)", "Levels": TARGETS},
        "source": {"Description": "switch that fired",
                   "Levels": {"button": "push button", "proximity": "infrared proximity"}},
        "delay": {"Description": "planned delay before the onset", "Units": "s"},
        "GeneratedBy": {"Name": "batak", "Version": batak.__version__},
    }


def _participants(data: StudyData) -> pd.DataFrame:
    s = data.subjects
    return pd.DataFrame({"participant_id": ["sub-" + label(c) for c in s["subject"]],
                         "upper_arm_m": s["upper_arm_m"], "forearm_m": s["forearm_m"],
                         "arm_length_m": s["arm_length_m"]})


def _write_tree(data: StudyData, root: Path, hits: pd.DataFrame | None = None) -> None:
    meta = {"Name": f"batak study {data.study_name or ''}".strip(), "BIDSVersion": BIDS_VERSION,
            "DatasetType": "raw",
            "GeneratedBy": [{"Name": "batak", "Version": batak.__version__}],
            "SourceDatasets": [{"URL": data.source}]}
    (root / "dataset_description.json").write_text(json.dumps(meta, indent=2) + "\n")
    write_tsv(_participants(data), root / "participants.tsv")
    (root / "participants.json").write_text(json.dumps({
        c: {"Description": d, "Units": "m"} for c, d in
        (("upper_arm_m", "upper-arm length"), ("forearm_m", "forearm length to the fist"),
         ("arm_length_m", "arm length L = upper arm + forearm"))}, indent=2) + "\n")
    _write_events(data, root, hits_table(data) if hits is None else hits)


def _write_events(data: StudyData, root: Path, hits: pd.DataFrame) -> None:
    """Every session's events files and sidecars: the events of all sessions built and
    turned into lines at once, each file then its rows' lines."""
    events = session_events(hits)
    files = events.drop(columns=["test", "session_id"])
    lines, header = tsv_lines(files), tsv_header(files)
    rows = events.groupby(["session_id", "test"], sort=True).indices
    tests_of: dict[str, list[str]] = {}
    for sid, test in rows:  # sorted by session, then test
        tests_of.setdefault(sid, []).append(test)
    sidecars: dict[str, str] = {}
    with_hits = set(hits["session_id"].dropna())
    sessions = data.sessions.sort_values("started_at")
    for (subject, section), ses in sessions.groupby(["subject", "section"], sort=True):
        for run, sid in enumerate(ses["session_id"], start=1):
            if sid not in with_hits:
                continue
            beh = root / f"sub-{label(subject)}" / f"ses-{label(section)}" / "beh"
            beh.mkdir(parents=True, exist_ok=True)
            run_part = f"_run-{run}" if len(ses) > 1 else ""
            for test in tests_of.get(sid, ()):
                stem = f"sub-{label(subject)}_ses-{label(section)}_task-{label(test)}{run_part}"
                at = rows[(sid, test)]
                if lines is None:
                    _write_tsv_pandas(files.iloc[at], beh / f"{stem}_events.tsv")
                else:
                    _write_lines(header, [lines[i] for i in at], beh / f"{stem}_events.tsv")
                if test not in sidecars:
                    sidecars[test] = json.dumps(_events_sidecar_of(data, test), indent=2) + "\n"
                (beh / f"{stem}_events.json").write_text(sidecars[test])


def _events_sidecar_of(data: StudyData, test: str) -> dict:
    """The sidecar of one test's events file (the file has no test column)."""
    side = events_sidecar(data, test)
    side.pop("test")
    return side


def is_bids_export(folder: Path) -> bool:
    """Whether ``folder`` is an earlier BIDS export of batak (its dataset_description.json
    names batak as the generator): only such a folder may be replaced."""
    try:
        meta = json.loads((Path(folder) / "dataset_description.json").read_text())
        return any(g.get("Name") == "batak" for g in meta.get("GeneratedBy", ()))
    except (OSError, ValueError, AttributeError, TypeError):
        return False


def check_labels(data: StudyData) -> None:
    """Refuse subjects whose BIDS labels coincide (``S01`` and ``S-01`` are both
    ``sub-S01``): one's files would overwrite the other's."""
    seen: dict[str, str] = {}
    for subject in data.subjects["subject"]:
        other = seen.setdefault(label(subject), subject)
        if other != subject:
            raise ExportError(f"subjects {other!r} and {subject!r} would both be "
                              f"sub-{label(subject)} in BIDS; rename one of them")


def write_bids(data: StudyData, out_dir: Path, hits: pd.DataFrame | None = None,
               store=None) -> Path:
    """Build the tree in a temporary sibling directory, then swap it onto ``out_dir``.

    ``hits``: the hits table of ``data`` when the caller has built it already. An existing
    ``out_dir`` is replaced only if it is an earlier batak BIDS export; ``store``: the
    database, never to be written over."""
    out_dir = Path(out_dir)
    check_labels(data)
    with atomic_folder(out_dir, store, ours=is_bids_export, what="BIDS export") as tmp:
        _write_tree(data, tmp, hits)
    return out_dir
