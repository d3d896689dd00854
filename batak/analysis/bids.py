"""A BIDS behavioural export that the official validator accepts (bids-validator-deno).

Layout::

    dataset_description.json  README  participants.tsv/json  task-<test>_events.json
    sub-<id>/sub-<id>_sessions.tsv
    sub-<id>/ses-<section>/beh/sub-<id>_ses-<section>_task-<test>[_run-<n>]_events.tsv

Conventions (also written into README):
- One row per stimulus record: the moment a target became due. ``onset`` (s) is that
  moment in every test: the light's onset in RxnS/RxnM; in Seq, the subject's previous
  valid strike of the trial (which makes the next target due); the trial's first Seq strike
  has no due time and is its own onset. ``response_time`` is the strike minus the onset,
  so onset + response_time is always the strike; n/a for a miss. ``duration`` is 0 (a
  row marks a moment; how long a light stayed on is its response_time).
- ``trial_type`` is the condition: ``human`` in the human section, the mapping in the
  robot section (its blinded code until an unblinding, then its name; ``mapping_code``
  keeps the code). ``outcome`` is what the record was (valid, anticipation, ...).
- A run is one part of a session: the robot section's two mappings are run-1 and run-2
  (in the order run); a section with one part has no run entity. Onsets are seconds from
  the run's first board event, on the board's clock.
- One sidecar per test at the top (``task-<test>_events.json``), inherited by every
  events file of that test.
The tree is built in a temporary directory and swapped into place, never half-written.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from urllib.parse import quote

import numpy as np
import pandas as pd

import batak
from batak.analysis.files import atomic_folder
from batak.analysis.load import StudyData
from batak.analysis.tables import hits_table
from batak.errors import ExportError

BIDS_VERSION = "1.9.0"
NA = "n/a"
HUMAN_CONDITION = "human"
OUTCOMES = {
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
TASKS = {
    "Seq": ("sequential striking",
            "Strike TL, TM, TR, then BR, BM, BL as fast as possible; the time between two "
            "adjacent strikes is recorded.",
            "Hit the targets in order as fast as you can. Punch with the fist; keep your "
            "torso and wrist still."),
    "RxnS": ("single-target reaction",
             "TM lights 0.5-1 s after the previous strike; the time from light-up to strike "
             "is recorded; the subject returns to the start position between strikes.",
             "When the middle top target lights, hit it as fast as you can; do not predict "
             "it. Return to the start position after each hit."),
    "RxnM": ("multi-target reaction",
             "A random one of six targets lights 0.5-1 s after the previous strike; the time "
             "from light-up to strike is recorded.",
             "When a target lights, hit it as fast as you can; do not predict it. Return to "
             "the start position after each hit."),
}
ROBOT_NOTE = " In the robot section: safety first, then accuracy, then speed."
FIXED6 = ("onset", "duration", "response_time", "delay")  # seconds, to the microsecond
LENGTH_DECIMALS = 4  # arm lengths in m, to 0.1 mm (as measured, without float noise)


def label(text: str) -> str:
    """A BIDS label: letters and digits only."""
    return re.sub(r"[^A-Za-z0-9]", "", str(text)) or "x"


def session_events(hits: pd.DataFrame) -> pd.DataFrame:
    """The events of every run in ``hits`` (see the module doc), with ``session_id`` and
    ``test`` columns, sorted by session, part, test, onset."""
    sessions = hits["session_id"]
    board = hits["board_us"].astype("Float64")
    onset_b = hits["onset_board_us"].astype("Float64")
    first = np.fmin(board.astype(float).to_numpy(), onset_b.astype(float).to_numpy())
    t0 = pd.Series(first, index=hits.index).groupby([sessions, hits["part"]]).transform("min")
    valid_b = board.where(hits["valid"].fillna(False).astype(bool))
    keys = [sessions, hits["part"], hits["test"], hits["trial"]]
    prev = valid_b.groupby(keys).shift(1).groupby(keys).ffill()
    due = onset_b.fillna(prev.where(hits["test"] == "Seq"))
    rt = (board - due).astype(float) / 1e6  # n/a for a miss and for a strike never due
    due = due.fillna(board)
    out = pd.DataFrame({
        "onset": (due.astype(float) - t0) / 1e6,
        "duration": 0.0,
        "trial_type": np.where(hits["section"] == "human", HUMAN_CONDITION,
                               hits["mapping"].astype(object)),
        "response_time": rt,
        "outcome": hits["flag"].fillna("valid").astype(str),
        "part": hits["part"], "trial": hits["trial"], "hit": hits["hit"],
        "target": hits["target"], "source": hits["source"], "delay": hits["delay_ms"] / 1000,
        "session_id": sessions, "test": hits["test"],
    })
    out = out[out["onset"].notna()]
    return out.sort_values(["session_id", "part", "test", "onset", "trial", "hit"],
                           kind="stable").reset_index(drop=True)


_NEEDS_QUOTES = re.compile('[\t"\n\r]')


def write_tsv(df: pd.DataFrame, path: Path) -> None:
    """A BIDS TSV: n/a for a missing value, seconds with six decimals (pandas' writer)."""
    text = df.astype(object).where(df.notna(), NA)
    for col in FIXED6:
        if col in text:
            text[col] = [v if v == NA else f"{float(v):.6f}" for v in text[col]]
    text.to_csv(path, sep="\t", index=False, lineterminator="\n")


def mapping_levels(data: StudyData, human: str = HUMAN_CONDITION,
                   human_text: str = "human section: the subject alone, wearing the linkage",
                   ) -> dict[str, str]:
    """The condition's levels: ``human``, then each mapping by its code while blinded, by
    its name with its code after an unblinding (both are kept)."""
    levels = {human: human_text}
    for code in data.codes:
        name = data.label("robot", code)
        levels[name] = ("robot section, blinded mapping code" if data.blinded
                        else f"robot section, mapping {name}, blinded code {code}")
    return levels


def events_sidecar(data: StudyData, test: str) -> dict:
    """The top-level sidecar of one test's events files (inherited by all of them)."""
    name, description, instructions = TASKS.get(test, (test, test, ""))
    return {
        "TaskName": test,
        "TaskDescription": f"{name}: {description}",
        "Instructions": instructions + ROBOT_NOTE,
        "StimulusPresentation": {"SoftwareName": "batak", "SoftwareVersion": batak.__version__},
        "onset": {"Description": "when the target became due: the light's onset (RxnS, RxnM) "
                                 "or the previous valid strike of the trial (Seq; its first "
                                 "strike is its own onset); from the run's first board "
                                 "event", "Units": "s"},
        "duration": {"Description": "0: a row marks a moment", "Units": "s"},
        "trial_type": {"Description": "condition: human section, or the teleoperation "
                                      "mapping", "Levels": mapping_levels(data)},
        "response_time": {"Description": "the strike minus the onset (n/a for a miss)",
                          "Units": "s"},
        "outcome": {"Description": "what the record was", "Levels": OUTCOMES},
        "part": {"Description": "part of the section, from 1 (one mapping per robot part)"},
        "trial": {"Description": "trial within subject, section, part and test, from 1"},
        "hit": {"Description": "record within the trial, from 1"},
        "target": {"Description": "target struck (or lit, for a miss)", "Levels": TARGETS},
        "source": {"Description": "switch that fired",
                   "Levels": {"button": "push button", "proximity": "infrared proximity"}},
        "delay": {"Description": "planned delay before the onset (RxnS, RxnM)", "Units": "s"},
    }


def _sequences(data: StudyData) -> pd.Series:
    """Each subject's robot mappings in the order run ("A-B"; names after unblinding)."""
    tr = data.trials
    robot = tr[tr["section"] == "robot"].drop_duplicates(["subject", "part_index"])
    robot = robot.sort_values(["subject", "part_index"])
    return robot.groupby("subject")["mapping_code"].agg(
        lambda codes: "-".join(data.label("robot", c) for c in codes))


def _participants(data: StudyData) -> pd.DataFrame:
    s = data.subjects
    seq = _sequences(data) if len(data.trials) else pd.Series(dtype=object)
    return pd.DataFrame({"participant_id": ["sub-" + label(c) for c in s["subject"]],
                         "upper_arm_m": s["upper_arm_m"].round(LENGTH_DECIMALS),
                         "forearm_m": s["forearm_m"].round(LENGTH_DECIMALS),
                         "arm_length_m": s["arm_length_m"].round(LENGTH_DECIMALS),
                         "sequence": s["subject"].map(seq)})


def source_uri(source: str) -> str:
    """The study database as a URI: a SQLite file as file:, a server URL as it is."""
    if "://" in source:
        return source
    path = Path(source.removeprefix("sqlite:").strip())
    if path.is_absolute():
        return path.as_uri()
    return "file:" + quote(str(path))


def _readme(data: StudyData) -> str:
    doc = __doc__.split("Conventions (also written into README):", 1)[1]
    doc = doc.split("The tree is built", 1)[0]
    return (f"# {data.study_name or 'batak study'}\n\nBehavioural data of a reaction-test "
            f"study of robot teleoperation, exported by batak {batak.__version__} from "
            f"{source_uri(data.source)}.\n\n## Conventions\n{doc}\n"
            "The License in dataset_description.json is a default (CC0-1.0): replace it "
            "with the study's own before sharing.\n")


def _write_tree(data: StudyData, root: Path, hits: pd.DataFrame | None = None) -> None:
    operators = sorted({o for o in data.sessions.get("operator", pd.Series(dtype=object))
                        if isinstance(o, str) and o})
    meta = {"Name": f"batak study {data.study_name or ''}".strip(), "BIDSVersion": BIDS_VERSION,
            "DatasetType": "raw", "License": "CC0-1.0",
            "Authors": operators or ["batak"],
            "GeneratedBy": [{"Name": "batak", "Version": batak.__version__}],
            "SourceDatasets": [{"URL": source_uri(data.source)}]}
    (root / "dataset_description.json").write_text(json.dumps(meta, indent=2) + "\n")
    (root / "README").write_text(_readme(data))
    participants = _participants(data)
    write_tsv(participants, root / "participants.tsv")
    (root / "participants.json").write_text(json.dumps({
        **{c: {"Description": d, "Units": "m"} for c, d in
           (("upper_arm_m", "upper-arm length"), ("forearm_m", "forearm length to the fist"),
            ("arm_length_m", "arm length L = upper arm + forearm"))},
        "sequence": {"Description": "sequence group: the robot mappings in the order run",
                     "Levels": {v: "mappings in this order" for v in
                                sorted(set(participants["sequence"].dropna()))}},
    }, indent=2) + "\n")
    (root / "sessions.json").write_text(json.dumps({
        "acq_time": {"Description": "when the section's first session started (UTC)"},
        "batak_sessions": {"Description": "the section's session ids in the study database "
                                          "(more than one where a session was resumed)"},
    }, indent=2) + "\n")
    hits = hits_table(data) if hits is None else hits
    for test in sorted(set(hits["test"].dropna())):
        (root / f"task-{label(test)}_events.json").write_text(
            json.dumps(events_sidecar(data, test), indent=2) + "\n")
    _write_events(data, root, hits)


def _write_events(data: StudyData, root: Path, hits: pd.DataFrame) -> None:
    """Every run's events files, and each subject's sessions.tsv."""
    events = session_events(hits)
    groups = events.groupby(["session_id", "part", "test"], sort=False).indices
    started = data.sessions.set_index("session_id")["started_at"]
    for subject, mine in data.sessions.groupby("subject", sort=True):
        sub = f"sub-{label(subject)}"
        rows = []
        for section, ses in mine.groupby("section", sort=True):
            runs = sorted({(started[sid], sid, part) for (sid, part, _) in groups
                           if sid in set(ses["session_id"])})
            if not runs:
                continue
            beh = root / sub / f"ses-{label(section)}" / "beh"
            beh.mkdir(parents=True, exist_ok=True)
            for run, (_, sid, part) in enumerate(runs, start=1):
                run_part = f"_run-{run}" if len(runs) > 1 else ""
                for (gsid, gpart, test), at in groups.items():
                    if (gsid, gpart) != (sid, part):
                        continue
                    stem = f"{sub}_ses-{label(section)}_task-{label(test)}{run_part}"
                    write_tsv(events.iloc[at].drop(columns=["session_id", "test"]),
                              beh / f"{stem}_events.tsv")
            first = min(started[sid] for _, sid, _ in runs)
            rows.append({"session_id": f"ses-{label(section)}",
                         "acq_time": str(first)[:19],
                         "batak_sessions": " ".join(sorted({sid for _, sid, _ in runs}))})
        if rows:
            write_tsv(pd.DataFrame(rows), root / sub / f"{sub}_sessions.tsv")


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
