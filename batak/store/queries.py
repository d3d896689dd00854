"""Read queries: the joins behind the Store's read API and the export frames.

Every frame carries its context (subject code, section, session, part index, mapping
code, test) so exports need no further joins. Mapping codes only: the blinding key is
never joined here.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pandas as pd
import sqlalchemy as sa

from batak.errors import StoreError
from batak.store import schema as t
from batak.store.records import PartProgress, SessionInfo, SessionProgress, TestProgress
from batak.store.samples import SAMPLE_COLUMNS, decode_block, frame_from_matrix

BOARD_US_COLUMNS = ("start_board_us", "end_board_us", "planned_delay_us", "onset_board_us",
                    "board_us", "rt_us")


def frame(conn: sa.Connection, query: sa.Select) -> pd.DataFrame:
    """Rows as a DataFrame; microsecond columns stay exact integers (pandas Int64, NULL as
    <NA>) instead of floats, which would round 64-bit board times."""
    result = conn.execute(query)
    keys = list(result.keys())
    rows = result.all()
    columns = {}
    for i, key in enumerate(keys):
        values = [row[i] for row in rows]
        if key in BOARD_US_COLUMNS:
            try:
                columns[key] = pd.array(values, dtype="Int64")
            except (TypeError, ValueError) as exc:  # SQLite stores whatever it was given
                bad = next((v for v in values if v is not None and not _is_int(v)), values)
                raise StoreError(f"column {key} holds {bad!r}, not a whole number of "
                                 "microseconds: the database was altered (see "
                                 "'batak db check')") from exc
        else:
            column = pd.Series(values, dtype=object if not values else None)
            if pd.api.types.is_string_dtype(column.dtype):
                column = pd.Series(values, dtype=object)  # keep None as None
            columns[key] = column
    return pd.DataFrame(columns, columns=keys)


def _is_int(v) -> bool:
    """Whether v is a whole number that fits a signed 64-bit integer."""
    try:
        return int(v) == v and -2 ** 63 <= int(v) < 2 ** 63
    except (TypeError, ValueError, OverflowError):
        return False


def allocation_select() -> sa.Select:
    return (sa.select(t.allocation.c.id, t.allocation.c.slot, t.allocation.c.mapping_order,
                      t.allocation.c.seed, t.subject.c.code.label("subject_code"),
                      t.allocation_claim.c.claimed_at)
            .select_from(t.allocation)
            .outerjoin(t.allocation_claim,
                       t.allocation_claim.c.allocation_id == t.allocation.c.id)
            .outerjoin(t.subject, t.subject.c.id == t.allocation_claim.c.subject_id)
            .order_by(t.allocation.c.slot))


def session_select() -> sa.Select:
    return (sa.select(t.session, t.subject.c.code.label("subject_code"),
                      t.session_end.c.status, t.session_end.c.ended_at)
            .join(t.subject, t.subject.c.id == t.session.c.subject_id)
            .outerjoin(t.session_end, t.session_end.c.session_id == t.session.c.id)
            .order_by(t.session.c.started_at, t.session.c.id))


def session_info(row: sa.Row) -> SessionInfo:
    return SessionInfo(row.id, row.subject_code, row.section, row.operator, row.started_at,
                       row.rig_config, row.firmware_version, row.board_id, row.boot_count,
                       row.software_version, row.protocol_sha256, row.status, row.ended_at)


def session_progress(conn: sa.Connection, info: SessionInfo) -> SessionProgress:
    query = (sa.select(t.part.c.id.label("part_id"), t.part.c.index.label("part_index"),
                       t.part.c.mapping_code, t.test.c.id.label("test_id"),
                       t.test.c.name, t.test.c.index.label("test_index"),
                       t.trial.c.id.label("trial_id"), t.trial.c.number,
                       t.trial_end.c.id.label("end_id"), t.trial_end.c.complete)
             .select_from(t.part)
             .outerjoin(t.test, t.test.c.part_id == t.part.c.id)
             .outerjoin(t.trial, t.trial.c.test_id == t.test.c.id)
             .outerjoin(t.trial_end, t.trial_end.c.trial_id == t.trial.c.id)
             .where(t.part.c.session_id == info.id)
             .order_by(t.part.c.index, t.test.c.index, t.trial.c.number))
    parts: dict[str, tuple] = {}
    tests: dict[str, dict] = defaultdict(dict)
    for r in conn.execute(query):
        parts.setdefault(r.part_id, (r.part_index, r.mapping_code))
        if r.test_id is None:
            continue
        entry = tests[r.part_id].setdefault(
            r.test_id, {"name": r.name, "index": r.test_index, "ended": [], "complete": [],
                        "interrupted": [], "ids": [], "top": 0})
        if r.trial_id is None:
            continue
        entry["top"] = max(entry["top"], r.number)
        if r.end_id is None:
            entry["interrupted"].append(r.number)
            entry["ids"].append(r.trial_id)
        else:
            entry["ended"].append(r.number)
            if r.complete:
                entry["complete"].append(r.number)
    resumes = conn.execute(sa.select(sa.func.count()).select_from(t.session_resume)
                           .where(t.session_resume.c.session_id == info.id)).scalar()
    return SessionProgress(info, tuple(
        PartProgress(part_id, index, code, tuple(
            TestProgress(test_id, e["name"], e["index"], tuple(e["ended"]),
                         tuple(e["complete"]), tuple(e["interrupted"]), tuple(e["ids"]),
                         e["top"] + 1)
            for test_id, e in tests[part_id].items()))
        for part_id, (index, code) in parts.items()), resumes)


def _context(query: sa.Select, **filters: str | None) -> sa.Select:
    """Join a query that already reaches ``trial`` up to subject, and apply filters."""
    query = (query.join(t.test, t.test.c.id == t.trial.c.test_id)
             .join(t.part, t.part.c.id == t.test.c.part_id)
             .join(t.session, t.session.c.id == t.part.c.session_id)
             .join(t.subject, t.subject.c.id == t.session.c.subject_id))
    allowed = {"subject": t.subject.c.code, "section": t.session.c.section,
               "session_id": t.session.c.id}
    for key, value in filters.items():
        if key not in allowed:
            raise TypeError(f"unknown filter {key!r}; use {', '.join(allowed)}")
        if value is not None:
            query = query.where(allowed[key] == value)
    return query


CONTEXT_COLUMNS = (
    t.subject.c.code.label("subject"), t.session.c.section,
    t.session.c.id.label("session_id"), t.part.c.id.label("part_id"),
    t.part.c.index.label("part_index"), t.part.c.mapping_code,
    t.test.c.id.label("test_id"), t.test.c.name.label("test"),
    t.test.c.index.label("test_index"),
)


def trials_frame(conn: sa.Connection, **filters: str | None) -> pd.DataFrame:
    query = _context(
        sa.select(*CONTEXT_COLUMNS, t.trial.c.id.label("trial_id"),
                  t.trial.c.number.label("trial_number"), t.trial.c.started_at,
                  t.trial.c.start_board_us, t.trial_end.c.complete, t.trial_end.c.reason,
                  t.trial_end.c.ended_at, t.trial_end.c.end_board_us)
        .select_from(t.trial)
        .outerjoin(t.trial_end, t.trial_end.c.trial_id == t.trial.c.id), **filters)
    df = frame(conn, query.order_by(t.session.c.started_at, t.part.c.index, t.test.c.index,
                                    t.trial.c.number))
    excluded = _latest_exclusion(conn, t.correction.c.trial_id)
    df["excluded"] = [excluded.get(ref, False) for ref in df["trial_id"]]
    df["excluded"] = df["excluded"].astype(bool)
    return df


def stimuli_frame(conn: sa.Connection, **filters: str | None) -> pd.DataFrame:
    query = _context(
        sa.select(*CONTEXT_COLUMNS, t.trial.c.id.label("trial_id"),
                  t.trial.c.number.label("trial_number"),
                  t.stimulus.c.id.label("stimulus_id"),
                  t.stimulus.c.index.label("stimulus_index"), t.stimulus.c.target,
                  t.stimulus.c.planned_delay_us, t.stimulus.c.onset_board_us)
        .select_from(t.stimulus).join(t.trial, t.trial.c.id == t.stimulus.c.trial_id),
        **filters)
    return frame(conn, query.order_by(t.session.c.started_at, t.part.c.index, t.test.c.index,
                                      t.trial.c.number, t.stimulus.c.index))


def hits_frame(conn: sa.Connection, **filters: str | None) -> pd.DataFrame:
    query = _context(
        sa.select(*CONTEXT_COLUMNS, t.trial.c.id.label("trial_id"),
                  t.trial.c.number.label("trial_number"), t.hit.c.id.label("hit_id"),
                  t.hit.c.index.label("hit_index"), t.hit.c.stimulus_id,
                  t.hit.c.target, t.hit.c.source, t.hit.c.board_us, t.hit.c.rt_us,
                  t.hit.c.flag.label("flag_recorded"), t.hit.c.at)
        .select_from(t.hit).join(t.trial, t.trial.c.id == t.hit.c.trial_id), **filters)
    df = frame(conn, query.order_by(t.session.c.started_at, t.part.c.index, t.test.c.index,
                                    t.trial.c.number, t.hit.c.index))
    by_hit = _latest_exclusion(conn, t.correction.c.hit_id)
    by_trial = _latest_exclusion(conn, t.correction.c.trial_id)
    df["excluded"] = [by_hit.get(h, False) or by_trial.get(r, False)
                      for h, r in zip(df["hit_id"], df["trial_id"], strict=True)]
    df["excluded"] = df["excluded"].astype(bool)
    reflagged = _latest_flags(conn)
    flags = [reflagged.get(h, f) for h, f in zip(df["hit_id"], df["flag_recorded"], strict=True)]
    df["flag"] = pd.Series(flags, dtype=object, index=df.index)
    return df


def _latest_exclusion(conn: sa.Connection, key: sa.Column) -> dict[str, bool]:
    """Per hit or trial: True if its latest exclude/reinstate row is an exclude."""
    rows = conn.execute(sa.select(key, t.correction.c.kind)
                        .where(key.is_not(None),
                               t.correction.c.kind.in_(("exclude", "reinstate")))
                        .order_by(t.correction.c.at, t.correction.c.id)).all()
    return {ref: kind == "exclude" for ref, kind in rows}


def _latest_flags(conn: sa.Connection) -> dict[str, str | None]:
    rows = conn.execute(sa.select(t.correction.c.hit_id, t.correction.c.value)
                        .where(t.correction.c.hit_id.is_not(None),
                               t.correction.c.kind == "flag")
                        .order_by(t.correction.c.at, t.correction.c.id)).all()
    return {ref: value for ref, value in rows}


def events_frame(conn: sa.Connection, session_id: str | None) -> pd.DataFrame:
    query = (sa.select(t.event.c.id, t.subject.c.code.label("subject"), t.session.c.section,
                       t.event.c.session_id, t.event.c.part_id, t.event.c.kind, t.event.c.at,
                       t.event.c.board_us, t.event.c.detail)
             .join(t.session, t.session.c.id == t.event.c.session_id)
             .join(t.subject, t.subject.c.id == t.session.c.subject_id)
             .order_by(t.event.c.at, t.event.c.id))
    if session_id is not None:
        query = query.where(t.event.c.session_id == session_id)
    return frame(conn, query)


def read_samples(conn: sa.Connection, session_id: str, part_id: str | None,
                 t_from: float | None, t_to: float | None) -> pd.DataFrame:
    block = t.sample_block.c
    query = (sa.select(block.part_id, block.n, block.layout, block.codec, block.data)
             .where(block.session_id == session_id).order_by(block.seq))
    if part_id is not None:
        query = query.where(block.part_id == part_id)
    if t_from is not None:
        query = query.where(block.t1_s >= t_from)
    if t_to is not None:
        query = query.where(block.t0_s <= t_to)
    matrices, parts = [], []
    for r in conn.execute(query):
        matrices.append(decode_block(r.data, r.n, r.layout, r.codec))
        parts.extend([r.part_id] * r.n)
    if not matrices:
        df = frame_from_matrix(np.empty((0, len(SAMPLE_COLUMNS))))
        df["part_id"] = pd.Series(dtype=object)
        return df
    df = frame_from_matrix(np.concatenate(matrices))
    df["part_id"] = parts
    if t_from is not None or t_to is not None:
        lo = -np.inf if t_from is None else t_from
        hi = np.inf if t_to is None else t_to
        df = df[(df["t_s"] >= lo) & (df["t_s"] <= hi)].reset_index(drop=True)
    return df
