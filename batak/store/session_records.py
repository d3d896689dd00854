"""Session records: start, end and resume, and what a session logs besides its trials.

A (subject, section) has at most one open session (the ``open_session`` row's unique key);
a resume is numbered so that two processes cannot both take over a crashed session.
Clock syncs, calibrations, instructions, events, answers and sample blocks belong to a
session.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy import exc

import batak
from batak.errors import StoreError
from batak.store import db, queries
from batak.store import schema as S
from batak.store.records import SessionInfo, SessionProgress
from batak.store.samples import DEFAULT_LAYOUT, as_matrix, encode_block, split_rows
from batak.store.transactions import Transactions, check_in, int_or_none, is_unique, subject_id_of


class SessionRecords(Transactions):
    """The Store's session records."""

    def start_session(self, subject_code: str, section: str, operator: str, rig_config: str,
                      firmware_version: str | None = None, board_id: str | None = None,
                      boot_count: int | None = None) -> str:
        """Start a session; refused while the subject has an open session of that section."""
        check_in(section, S.SECTIONS, "section")
        session_id = db.new_id()
        try:
            with self._write(f"start a {section} session for {subject_code}") as conn:
                subject_id = subject_id_of(conn, subject_code)
                study = conn.execute(sa.select(S.study.c.protocol_sha256)).scalar()
                if study is None:
                    raise StoreError("no study recorded in this database yet")
                conn.execute(S.session.insert().values(
                    id=session_id, subject_id=subject_id, section=section, operator=operator,
                    started_at=db.utc_now(), rig_config=rig_config,
                    firmware_version=firmware_version, board_id=board_id,
                    boot_count=boot_count, software_version=batak.__version__,
                    protocol_sha256=study))
                conn.execute(S.open_session.insert().values(
                    id=db.new_id(), subject_id=subject_id, section=section,
                    session_id=session_id))
        except StoreError as err:
            if isinstance(err.__cause__, exc.IntegrityError):
                open_id = self._open_session_id(subject_code, section)
                raise StoreError(f"subject {subject_code} already has an open {section} "
                                 f"session {open_id}: resume it or end it") from err
            raise
        return session_id

    def _open_session_id(self, subject_code: str, section: str) -> str | None:
        with self._read("find the open session") as conn:
            return conn.execute(
                sa.select(S.open_session.c.session_id)
                .join(S.subject, S.subject.c.id == S.open_session.c.subject_id)
                .where(S.subject.c.code == subject_code, S.open_session.c.section == section)
            ).scalar()

    def end_session(self, session_id: str, status: str, note: str | None = None) -> str:
        """Write the session's end row (once) and release its (subject, section) lock."""
        check_in(status, S.SESSION_STATUSES, "session status")
        end_id = db.new_id()
        try:
            with self._write("end the session") as conn:
                conn.execute(S.session_end.insert().values(
                    id=end_id, session_id=session_id, status=status,
                    ended_at=db.utc_now(), note=note))
                conn.execute(S.open_session.delete()
                             .where(S.open_session.c.session_id == session_id))
        except StoreError as err:
            cause = err.__cause__
            if isinstance(cause, exc.IntegrityError) and is_unique(cause):
                raise StoreError(f"session {session_id} has already ended") from cause
            if isinstance(cause, exc.IntegrityError):
                raise StoreError(f"no session {session_id}") from cause
            raise
        return end_id

    def resume_session(self, session_id: str, seen_resumes: int, operator: str,
                       firmware_version: str | None = None, board_id: str | None = None,
                       boot_count: int | None = None) -> int:
        """Take over an open session after a crash; returns this resume's number.

        ``seen_resumes`` is ``session_progress(...).resumes`` as the caller read it: if
        another process resumed in between, the unique key refuses this one.
        """
        number = int(seen_resumes) + 1
        try:
            with self._write("resume the session") as conn:
                ended = conn.execute(sa.select(S.session_end.c.status)
                                     .where(S.session_end.c.session_id == session_id)).scalar()
                if ended is not None:
                    raise StoreError(f"session {session_id} has ended ({ended}); "
                                     "it cannot be resumed")
                conn.execute(S.session_resume.insert().values(
                    id=db.new_id(), session_id=session_id, number=number, at=db.utc_now(),
                    operator=operator, firmware_version=firmware_version, board_id=board_id,
                    boot_count=boot_count))
        except StoreError as err:
            cause = err.__cause__
            if isinstance(cause, exc.IntegrityError) and is_unique(cause):
                raise StoreError(f"session {session_id} was resumed by another process "
                                 f"(resume {number} exists); re-read its progress") from cause
            if isinstance(cause, exc.IntegrityError):
                raise StoreError(f"no session {session_id}") from cause
            raise
        return number

    def find_open_session(self, subject_code: str, section: str) -> SessionInfo | None:
        """The session of this subject and section that has no end yet (crashed or running)."""
        open_id = self._open_session_id(subject_code, section)
        return None if open_id is None else self.session(open_id)

    def sessions(self, subject: str | None = None) -> list[SessionInfo]:
        query = queries.session_select()
        if subject is not None:
            query = query.where(S.subject.c.code == subject)
        with self._read("read the sessions") as conn:
            return [queries.session_info(r) for r in conn.execute(query).all()]

    def session(self, session_id: str) -> SessionInfo:
        with self._read("read the session") as conn:
            row = conn.execute(queries.session_select()
                               .where(S.session.c.id == session_id)).first()
        if row is None:
            raise StoreError(f"no session {session_id}")
        return queries.session_info(row)

    def session_progress(self, session_id: str) -> SessionProgress:
        """Per part and test: trial numbers ended, complete and interrupted (see TestProgress)."""
        info = self.session(session_id)
        with self._read("read the session progress") as conn:
            return queries.session_progress(conn, info)

    def add_clock_sync(self, session_id: str, offset_us: float, drift_ppm: float,
                       residual_us: float, rtt_us: float) -> str:
        return self._insert(S.clock_sync, "record the clock sync", session_id=session_id,
                            at=db.utc_now(), offset_us=float(offset_us),
                            drift_ppm=float(drift_ppm), residual_us=float(residual_us),
                            rtt_us=float(rtt_us))

    def add_calibration(self, session_id: str, target: str, x_m: float, y_m: float,
                        z_m: float, proximity_mm: float) -> str:
        return self._insert(S.calibration, f"record the calibration of {target}",
                            session_id=session_id, at=db.utc_now(), target=target,
                            x_m=float(x_m), y_m=float(y_m), z_m=float(z_m),
                            proximity_mm=float(proximity_mm))

    def add_instruction(self, session_id: str, key: str, text: str) -> str:
        """Record that instruction ``key`` (with the exact text read) was given."""
        return self._insert(S.instruction, "record the instruction", session_id=session_id,
                            given_at=db.utc_now(), key=key, text=text)

    def add_event(self, session_id: str, kind: str, detail: Mapping[str, Any] | None = None,
                  board_us: int | None = None, part_id: str | None = None) -> str:
        """An event (mapping_switch, estop, safety, board_fault, note, pause, resume, ...)."""
        text = None if detail is None else json.dumps(detail, sort_keys=True, default=str)
        return self._insert(S.event, f"record a {kind} event", session_id=session_id,
                            part_id=part_id, kind=kind, at=db.utc_now(),
                            board_us=int_or_none(board_us), detail=text)

    def add_answers(self, session_id: str, answers: Mapping[str, str]) -> None:
        """All of a questionnaire's answers in one transaction: all saved, or none."""
        now = db.utc_now()
        try:
            with self._write("record the answers") as conn:
                for key, text in answers.items():
                    conn.execute(S.answer.insert().values(
                        id=db.new_id(), session_id=session_id, question_key=key,
                        answer=text, at=now))
        except StoreError as err:
            cause = err.__cause__
            if isinstance(cause, exc.IntegrityError) \
                    and is_unique(cause):
                raise StoreError("this session's questions are already answered") from cause
            raise

    def add_samples(self, session_id: str, part_id: str | None, samples: np.ndarray, *,
                    layout: str = DEFAULT_LAYOUT, compress: bool = True,
                    block_rows: int = 1000) -> list[str]:
        """Write samples as blocks of at most ``block_rows`` rows, in one transaction."""
        matrix = as_matrix(samples)
        if matrix.shape[0] == 0:
            return []
        blocks = [encode_block(m, layout, compress) for m in split_rows(matrix, block_rows)]
        now = db.utc_now()
        rows = [{"id": db.new_id(), "session_id": session_id, "part_id": part_id,
                 "t0_s": b.t0_s, "t1_s": b.t1_s, "n": b.n, "layout": b.layout,
                 "codec": b.codec, "data": b.data, "written_at": now} for b in blocks]
        with self._write("write samples") as conn:
            top = conn.execute(sa.select(sa.func.max(S.sample_block.c.seq))
                               .where(S.sample_block.c.session_id == session_id)).scalar()
            for seq, row in enumerate(rows, start=(top or 0) + 1):
                row["seq"] = seq
            conn.execute(S.sample_block.insert(), rows)
        return [r["id"] for r in rows]
