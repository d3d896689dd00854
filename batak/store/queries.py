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
from batak.store import schema as S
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
    return (sa.select(S.allocation.c.id, S.allocation.c.slot, S.allocation.c.mapping_order,
                      S.allocation.c.seed, S.subject.c.code.label("subject_code"),
                      S.allocation_claim.c.claimed_at)
            .select_from(S.allocation)
            .outerjoin(S.allocation_claim,
                       S.allocation_claim.c.allocation_id == S.allocation.c.id)
            .outerjoin(S.subject, S.subject.c.id == S.allocation_claim.c.subject_id)
            .order_by(S.allocation.c.slot))


def session_select() -> sa.Select:
    return (sa.select(S.session, S.subject.c.code.label("subject_code"),
                      S.session_end.c.status, S.session_end.c.ended_at)
            .join(S.subject, S.subject.c.id == S.session.c.subject_id)
            .outerjoin(S.session_end, S.session_end.c.session_id == S.session.c.id)
            .order_by(S.session.c.started_at, S.session.c.id))


def session_info(row: sa.Row) -> SessionInfo:
    return SessionInfo(row.id, row.subject_code, row.section, row.operator, row.started_at,
                       row.rig_config, row.firmware_version, row.board_id, row.boot_count,
                       row.software_version, row.protocol_sha256, row.status, row.ended_at)


def session_progress(conn: sa.Connection, info: SessionInfo) -> SessionProgress:
    query = (sa.select(S.part.c.id.label("part_id"), S.part.c.index.label("part_index"),
                       S.part.c.mapping_code, S.test.c.id.label("test_id"),
                       S.test.c.name, S.test.c.index.label("test_index"),
                       S.trial.c.id.label("trial_id"), S.trial.c.number,
                       S.trial_end.c.id.label("end_id"), S.trial_end.c.complete)
             .select_from(S.part)
             .outerjoin(S.test, S.test.c.part_id == S.part.c.id)
             .outerjoin(S.trial, S.trial.c.test_id == S.test.c.id)
             .outerjoin(S.trial_end, S.trial_end.c.trial_id == S.trial.c.id)
             .where(S.part.c.session_id == info.id)
             .order_by(S.part.c.index, S.test.c.index, S.trial.c.number))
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
    resumes = conn.execute(sa.select(sa.func.count()).select_from(S.session_resume)
                           .where(S.session_resume.c.session_id == info.id)).scalar()
    return SessionProgress(info, tuple(
        PartProgress(part_id, index, code, tuple(
            TestProgress(test_id, e["name"], e["index"], tuple(e["ended"]),
                         tuple(e["complete"]), tuple(e["interrupted"]), tuple(e["ids"]),
                         e["top"] + 1)
            for test_id, e in tests[part_id].items()))
        for part_id, (index, code) in parts.items()), resumes)


def _context(query: sa.Select, **filters: str | None) -> sa.Select:
    """Join a query that already reaches ``trial`` up to subject, and apply filters."""
    query = (query.join(S.test, S.test.c.id == S.trial.c.test_id)
             .join(S.part, S.part.c.id == S.test.c.part_id)
             .join(S.session, S.session.c.id == S.part.c.session_id)
             .join(S.subject, S.subject.c.id == S.session.c.subject_id))
    allowed = {"subject": S.subject.c.code, "section": S.session.c.section,
               "session_id": S.session.c.id}
    for key, value in filters.items():
        if key not in allowed:
            raise TypeError(f"unknown filter {key!r}; use {', '.join(allowed)}")
        if value is not None:
            query = query.where(allowed[key] == value)
    return query


CONTEXT_COLUMNS = (
    S.subject.c.code.label("subject"), S.session.c.section,
    S.session.c.id.label("session_id"), S.part.c.id.label("part_id"),
    S.part.c.index.label("part_index"), S.part.c.mapping_code,
    S.test.c.id.label("test_id"), S.test.c.name.label("test"),
    S.test.c.index.label("test_index"),
)


def trials_frame(conn: sa.Connection, **filters: str | None) -> pd.DataFrame:
    query = _context(
        sa.select(*CONTEXT_COLUMNS, S.trial.c.id.label("trial_id"),
                  S.trial.c.number.label("trial_number"), S.trial.c.started_at,
                  S.trial.c.start_board_us, S.trial_end.c.complete, S.trial_end.c.reason,
                  S.trial_end.c.ended_at, S.trial_end.c.end_board_us)
        .select_from(S.trial)
        .outerjoin(S.trial_end, S.trial_end.c.trial_id == S.trial.c.id), **filters)
    df = frame(conn, query.order_by(S.session.c.started_at, S.part.c.index, S.test.c.index,
                                    S.trial.c.number))
    excluded = _latest_exclusion(conn, S.correction.c.trial_id)
    df["excluded"] = [excluded.get(ref, False) for ref in df["trial_id"]]
    df["excluded"] = df["excluded"].astype(bool)
    return df


def stimuli_frame(conn: sa.Connection, **filters: str | None) -> pd.DataFrame:
    query = _context(
        sa.select(*CONTEXT_COLUMNS, S.trial.c.id.label("trial_id"),
                  S.trial.c.number.label("trial_number"),
                  S.stimulus.c.id.label("stimulus_id"),
                  S.stimulus.c.index.label("stimulus_index"), S.stimulus.c.target,
                  S.stimulus.c.planned_delay_us, S.stimulus.c.onset_board_us)
        .select_from(S.stimulus).join(S.trial, S.trial.c.id == S.stimulus.c.trial_id),
        **filters)
    return frame(conn, query.order_by(S.session.c.started_at, S.part.c.index, S.test.c.index,
                                      S.trial.c.number, S.stimulus.c.index))


def hits_frame(conn: sa.Connection, **filters: str | None) -> pd.DataFrame:
    query = _context(
        sa.select(*CONTEXT_COLUMNS, S.trial.c.id.label("trial_id"),
                  S.trial.c.number.label("trial_number"), S.hit.c.id.label("hit_id"),
                  S.hit.c.index.label("hit_index"), S.hit.c.stimulus_id,
                  S.hit.c.target, S.hit.c.source, S.hit.c.board_us, S.hit.c.rt_us,
                  S.hit.c.flag.label("flag_recorded"), S.hit.c.at)
        .select_from(S.hit).join(S.trial, S.trial.c.id == S.hit.c.trial_id), **filters)
    df = frame(conn, query.order_by(S.session.c.started_at, S.part.c.index, S.test.c.index,
                                    S.trial.c.number, S.hit.c.index))
    by_hit = _latest_exclusion(conn, S.correction.c.hit_id)
    by_trial = _latest_exclusion(conn, S.correction.c.trial_id)
    df["excluded"] = [by_hit.get(h, False) or by_trial.get(r, False)
                      for h, r in zip(df["hit_id"], df["trial_id"], strict=True)]
    df["excluded"] = df["excluded"].astype(bool)
    reflagged = _latest_flags(conn)
    flags = [reflagged.get(h, f) for h, f in zip(df["hit_id"], df["flag_recorded"], strict=True)]
    df["flag"] = pd.Series(flags, dtype=object, index=df.index)
    return df


def _latest_exclusion(conn: sa.Connection, key: sa.Column) -> dict[str, bool]:
    """Per hit or trial: True if its latest exclude/reinstate row is an exclude."""
    rows = conn.execute(sa.select(key, S.correction.c.kind)
                        .where(key.is_not(None),
                               S.correction.c.kind.in_(("exclude", "reinstate")))
                        .order_by(S.correction.c.at, S.correction.c.id)).all()
    return {ref: kind == "exclude" for ref, kind in rows}


def _latest_flags(conn: sa.Connection) -> dict[str, str | None]:
    rows = conn.execute(sa.select(S.correction.c.hit_id, S.correction.c.value)
                        .where(S.correction.c.hit_id.is_not(None),
                               S.correction.c.kind == "flag")
                        .order_by(S.correction.c.at, S.correction.c.id)).all()
    return {ref: value for ref, value in rows}


def events_frame(conn: sa.Connection, session_id: str | None) -> pd.DataFrame:
    query = (sa.select(S.event.c.id, S.subject.c.code.label("subject"), S.session.c.section,
                       S.event.c.session_id, S.event.c.part_id, S.event.c.kind, S.event.c.at,
                       S.event.c.board_us, S.event.c.detail)
             .join(S.session, S.session.c.id == S.event.c.session_id)
             .join(S.subject, S.subject.c.id == S.session.c.subject_id)
             .order_by(S.event.c.at, S.event.c.id))
    if session_id is not None:
        query = query.where(S.event.c.session_id == session_id)
    return frame(conn, query)


def read_samples(conn: sa.Connection, session_id: str, part_id: str | None,
                 t_from: float | None, t_to: float | None) -> pd.DataFrame:
    block = S.sample_block.c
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
