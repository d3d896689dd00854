"""The Store: every write and read of the study database goes through it.

Each write method is one short transaction that has committed when the method returns
(``add_hit`` included: the engine commits a hit before arming the next stimulus).
SQLAlchemy and driver errors become ``StoreError`` here, with one-line messages.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from typing import Any

import numpy as np
import pandas as pd
import sqlalchemy as sa
from sqlalchemy import exc
from sqlalchemy.engine import URL

import batak
from batak.errors import BlindingError, StoreError
from batak.store import db, migrate, queries
from batak.store import schema as S
from batak.store.records import (
    AllocationSlot,
    SealedMapping,
    SessionInfo,
    SessionProgress,
    StudyInfo,
    SubjectInfo,
    Unblinding,
)
from batak.store.samples import DEFAULT_LAYOUT, as_matrix, encode_block, split_rows
from batak.store.seal import key_digest
from batak.store.writelock import WriteLock


def open_store(url_or_path: str | None = None, create: bool = False, *,
               durable: bool = True) -> Store:
    """Open the study database; with ``create=True`` a new or empty one is migrated to head.

    ``None`` means ``$BATAK_DB`` or ``data/study.sqlite``; a plain path means SQLite;
    any SQLAlchemy URL is accepted. ``durable=False``: simulations only (see
    ``db.make_engine``).
    """
    url = db.resolve_url(url_or_path)
    where = db.describe(url)
    path = db.sqlite_file(url)
    if path is not None:
        if path.is_dir():
            raise StoreError(f"not a batak database: {where} is a directory")
        if not path.exists():
            if not create:
                raise StoreError(f"database file not found: {where} (create it first)")
            path.parent.mkdir(parents=True, exist_ok=True)
    engine = db.make_engine(url, durable=durable)
    try:
        with db.converted("open the database", where):
            migrate.check_schema(engine, where, create)
    except BaseException:
        engine.dispose()
        raise
    return Store(engine, url)


def upgrade(url_or_path: str | None = None, revision: str = "head") -> str:
    """Migrate an existing batak database forward; returns the revision it is at."""
    return migrate.migrate_url(db.resolve_url(url_or_path), revision, migrate.upgrade_to)


def downgrade(url_or_path: str | None, revision: str) -> str:
    """Migrate back to ``revision`` ("base" drops everything); for rollbacks and tests."""
    return migrate.migrate_url(db.resolve_url(url_or_path), revision, migrate.downgrade_to)


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


SUBJECT_CODE = re.compile(r"[A-Za-z0-9._-]{1,32}")  # pseudonymous: no names, no spaces


class Store:
    """The study database (see the module doc and ``schema.py`` for the rules)."""

    def __init__(self, engine: sa.Engine, url: URL) -> None:
        self._engine = engine
        self._writer = db.writer(engine)
        self.url = url
        self.where = db.describe(url)
        path = db.sqlite_file(url)
        self._lock = (WriteLock(path, db.BUSY_TIMEOUT_MS / 1000) if path is not None
                      else nullcontext())
        self._pid = os.getpid()  # the process the engine's pool belongs to

    # -- lifecycle --------------------------------------------------------------------

    @property
    def engine(self) -> sa.Engine:
        self._own_pool()
        return self._engine

    def close(self) -> None:
        if self._pid == os.getpid():
            self._engine.dispose()
        if isinstance(self._lock, WriteLock):
            self._lock.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def schema_revision(self) -> str | None:
        with self._read("read the schema version") as conn:
            return migrate.current_revision(conn)

    def integrity_check(self) -> str:
        """SQLite's ``PRAGMA integrity_check`` ('ok' when healthy); elsewhere 'ok' once a
        sanity query answers (``batak db check`` goes further)."""
        if self.url.get_backend_name() != "sqlite":
            with self._read("check integrity") as conn:
                conn.execute(sa.select(sa.func.count()).select_from(S.study)).scalar()
            return "ok"
        with self._read("check integrity") as conn:
            rows = conn.exec_driver_sql("PRAGMA integrity_check").scalars().all()
        return "\n".join(rows)

    def _own_pool(self) -> None:
        """In a forked child, a pool of its own before the first use: never a connection
        of the parent's (SQLAlchemy's recipe for os.fork, ``dispose(close=False)``)."""
        if self._pid != os.getpid():
            self._engine.dispose(close=False)
            self._pid = os.getpid()

    @contextmanager
    def _write(self, action: str) -> Iterator[sa.Connection]:
        self._own_pool()
        with db.converted(action, self.where), self._lock, self._writer.begin() as conn:
            yield conn

    @contextmanager
    def _read(self, action: str) -> Iterator[sa.Connection]:
        self._own_pool()
        with db.converted(action, self.where), self._engine.connect() as conn:
            yield conn

    def _insert(self, table: sa.Table, action: str, duplicate: str | None = None,
                **values: Any) -> str:
        """Insert one row in its own transaction; ``duplicate`` names a unique-key clash."""
        unknown = set(values) - set(table.c.keys())
        if unknown:  # parameters name no column: SQLAlchemy would drop them silently
            raise StoreError(f"{table.name} has no column {', '.join(sorted(unknown))}")
        row_id = db.new_id()
        try:
            with self._write(action) as conn:
                conn.execute(table.insert(), {"id": row_id, **values})
        except StoreError as err:
            cause = err.__cause__
            if duplicate and isinstance(cause, exc.IntegrityError) \
                    and _is_unique(cause):
                raise StoreError(duplicate) from cause
            raise
        return row_id

    # -- study, blinding, subjects, allocation ------------------------------------------------

    def create_study(self, name: str, protocol_text: str, seed: int,
                     software_version: str | None = None) -> str:
        """Record the study once: the protocol file's content and hash, version and seed."""
        return self._insert(
            S.study, "record the study", "the study is already recorded in this database",
            **_study_values(name, protocol_text, seed, software_version, db.utc_now()))

    def study(self) -> StudyInfo | None:
        with self._read("read the study") as conn:
            row = conn.execute(sa.select(S.study)).mappings().first()
        if row is None:
            return None
        return StudyInfo(row["id"], row["name"], row["protocol_text"], row["protocol_sha256"],
                         row["software_version"], int(row["seed"]), row["created_at"])

    def create_blinding_key(self, key: Mapping[str, str]) -> None:
        """Write the code -> mapping key once (study-wide codes such as "A", "B")."""
        with self._write("write the blinding key") as conn:
            _write_key(conn, key, db.utc_now())

    def create_study_with_key(self, name: str, protocol_text: str, seed: int,
                              key: Mapping[str, str], orders: Sequence[Sequence[str]],
                              software_version: str | None = None) -> None:
        """Study, blinding key and allocation in one transaction: a study is never half
        made, whatever fails or kills the process in between."""
        if not orders:
            raise StoreError("an allocation needs at least one slot")
        now = db.utc_now()
        with self._write("record the study") as conn:
            if conn.execute(sa.select(sa.func.count()).select_from(S.study)).scalar():
                raise StoreError("the study is already recorded in this database")
            conn.execute(S.study.insert().values(
                id=db.new_id(), **_study_values(name, protocol_text, seed, software_version, now)))
            _write_key(conn, key, now)
            _write_orders(conn, orders, seed, set(key), now)

    def mapping_codes(self) -> tuple[str, ...]:
        """The study's mapping codes (never their mappings)."""
        with self._read("read the mapping codes") as conn:
            return tuple(conn.execute(
                sa.select(S.blinding_key.c.code).order_by(S.blinding_key.c.code)).scalars())

    def record_unblinding(self, who: str, reason: str, scope: str = "study") -> str:
        """Log an unblinding: who, when (now, UTC), why and what it covers."""
        if not who.strip() or not reason.strip():
            raise BlindingError("an unblinding needs who and a reason")
        self.check_seal()
        return self._insert(S.unblinding, "record the unblinding", who=who, reason=reason,
                            scope=scope, at=db.utc_now())

    def check_seal(self) -> None:
        """StoreError unless the blinding key is there and matches its seal: an altered
        key must not be revealed, nor its unblinding recorded, as if it were the study's."""
        with self._read("check the blinding key's seal") as conn:
            rows = conn.execute(sa.select(S.blinding_key.c.id, S.blinding_key.c.code,
                                          S.blinding_key.c.mapping,
                                          S.blinding_key.c.created_at)).all()
            sealed = conn.execute(sa.select(S.blinding_seal.c.sha256)).scalars().all()
        if not rows:
            raise StoreError(f"{self.where} has no blinding key (see 'batak db check')")
        if not sealed:
            raise StoreError(f"the blinding key in {self.where} has no seal, so it cannot be "
                             "shown untouched (see 'batak db check')")
        if key_digest(tuple(r) for r in rows) != sealed[0]:
            raise StoreError(f"the blinding key in {self.where} was altered since it was "
                             "written (it no longer matches its seal; see 'batak db check')")

    def unblindings(self) -> list[Unblinding]:
        with self._read("read the unblindings") as conn:
            rows = conn.execute(sa.select(S.unblinding).order_by(S.unblinding.c.at)).all()
        return [Unblinding(r.id, r.who, r.at, r.reason, r.scope) for r in rows]

    def reveal_mapping_key(self) -> dict[str, str]:
        """The code -> mapping key; BlindingError unless an unblinding has been recorded."""
        with self._read("read the blinding key") as conn:
            if not conn.execute(sa.select(sa.func.count()).select_from(S.unblinding)).scalar():
                raise BlindingError("the study is blinded: record an unblinding "
                                    "(who, reason) before revealing the mapping key")
            rows = conn.execute(sa.select(S.blinding_key.c.code, S.blinding_key.c.mapping)
                                .order_by(S.blinding_key.c.code)).all()
        return {code: mapping for code, mapping in rows}

    def sealed_mapping(self, code: str) -> SealedMapping:
        """The mapping behind ``code`` for the teleop loop only, sealed against display."""
        with self._read("read the blinding key") as conn:
            name = conn.execute(sa.select(S.blinding_key.c.mapping)
                                .where(S.blinding_key.c.code == code)).scalar()
        if name is None:
            raise StoreError(f"no mapping code {code!r} in the blinding key")
        return SealedMapping(code, name)

    def add_subject(self, code: str, l1_m: float, upper_arm_m: float, forearm_m: float,
                    source_sha256: str | None = None) -> str:
        """A subject, checked first: the code becomes file names and BIDS labels, and the
        lengths divide every trajectory (the schema's CHECK would only say 'failed')."""
        if not SUBJECT_CODE.fullmatch(code or ""):
            raise StoreError(f"subject code {code!r} must be 1-32 letters, digits, '.', '-' "
                             "or '_'")
        for name, v in (("l1", l1_m), ("upper arm", upper_arm_m), ("forearm", forearm_m)):
            if not (math.isfinite(v) and v > 0):
                raise StoreError(f"subject {code}: {name} length is {v} m; it must be above 0")
        return self._insert(S.subject, f"add subject {code}",
                            f"subject {code} already exists", code=code, l1_m=float(l1_m),
                            upper_arm_m=float(upper_arm_m), forearm_m=float(forearm_m),
                            source_sha256=source_sha256, created_at=db.utc_now())

    def subjects(self) -> list[SubjectInfo]:
        with self._read("read the subjects") as conn:
            rows = conn.execute(sa.select(S.subject).order_by(S.subject.c.code)).all()
        return [SubjectInfo(r.id, r.code, r.l1_m, r.upper_arm_m, r.forearm_m,
                            r.source_sha256, r.created_at) for r in rows]

    def write_allocation(self, orders: Sequence[Sequence[str]], seed: int) -> None:
        """Write the allocation list once: slot i (from 1) gets ``orders[i-1]`` of codes."""
        if not orders:
            raise StoreError("an allocation needs at least one slot")
        try:
            with self._write("write the allocation") as conn:
                known = set(conn.execute(sa.select(S.blinding_key.c.code)).scalars())
                if not known:
                    raise StoreError("write the blinding key before the allocation")
                _write_orders(conn, orders, seed, known, db.utc_now())
        except StoreError as err:
            if isinstance(err.__cause__, exc.IntegrityError):
                raise StoreError("allocation already exists; it is written once") from err
            raise

    def allocation(self) -> list[AllocationSlot]:
        with self._read("read the allocation") as conn:
            rows = conn.execute(queries.allocation_select()).all()
        return [_slot(r) for r in rows]

    def claim_allocation(self, subject_code: str) -> AllocationSlot:
        """Give the lowest free slot to a subject, atomically; a subject keeps its slot.

        Claims are inserted rows with unique keys on slot and subject, so two rigs racing
        for a slot cannot both win: the loser's insert fails and it retries the next one.
        """
        for _attempt in range(1000):
            try:
                with self._write(f"claim an allocation for {subject_code}") as conn:
                    subject_id = _subject_id(conn, subject_code)
                    held = conn.execute(queries.allocation_select()
                                        .where(S.subject.c.id == subject_id)).first()
                    if held is not None:
                        return _slot(held)
                    free = conn.execute(
                        sa.select(S.allocation.c.id)
                        .where(~sa.exists().where(
                            S.allocation_claim.c.allocation_id == S.allocation.c.id))
                        .order_by(S.allocation.c.slot).limit(1)).scalar()
                    if free is None:
                        total = conn.execute(
                            sa.select(sa.func.count()).select_from(S.allocation)).scalar()
                        raise StoreError(f"allocation exhausted: all {total} slots are claimed"
                                         if total else "no allocation written yet")
                    conn.execute(S.allocation_claim.insert().values(
                        id=db.new_id(), allocation_id=free, subject_id=subject_id,
                        claimed_at=db.utc_now()))
                    claimed = conn.execute(queries.allocation_select()
                                           .where(S.allocation.c.id == free)).one()
                    return _slot(claimed)
            except StoreError as err:
                cause = err.__cause__
                lost_race = isinstance(cause, exc.IntegrityError) and _is_unique(cause)
                if not (lost_race or db.sqlstate(cause) in db.PG_RETRYABLE):
                    raise
        raise StoreError(f"could not claim an allocation for {subject_code}: too much contention")

    # -- sessions -----------------------------------------------------------------------

    def start_session(self, subject_code: str, section: str, operator: str, rig_config: str,
                      firmware_version: str | None = None, board_id: str | None = None,
                      boot_count: int | None = None) -> str:
        """Start a session; refused while the subject has an open session of that section."""
        _check_in(section, S.SECTIONS, "section")
        session_id = db.new_id()
        try:
            with self._write(f"start a {section} session for {subject_code}") as conn:
                subject_id = _subject_id(conn, subject_code)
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
        _check_in(status, S.SESSION_STATUSES, "session status")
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
            if isinstance(cause, exc.IntegrityError) and _is_unique(cause):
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
            if isinstance(cause, exc.IntegrityError) and _is_unique(cause):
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

    # -- parts, tests, trials, stimuli, hits ---------------------------------------------

    def add_part(self, session_id: str, index: int, mapping_code: str | None = None) -> str:
        """A part of a session: a mapping code in the robot section, None in the human one."""
        section = self.session(session_id).section
        if (section == "human") != (mapping_code is None):
            raise StoreError(f"a {section} part takes "
                             f"{'no mapping code' if section == 'human' else 'a mapping code'}")
        return self._insert(S.part, f"add part {index}",
                            f"part {index} already exists in session {session_id}",
                            session_id=session_id, index=int(index), mapping_code=mapping_code,
                            started_at=db.utc_now())

    def add_test(self, part_id: str, name: str, index: int) -> str:
        _check_in(name, S.TEST_NAMES, "test name")
        return self._insert(S.test, f"add test {name}",
                            f"test {name} (or index {index}) already exists in this part",
                            part_id=part_id, name=name, index=int(index),
                            started_at=db.utc_now())

    def next_trial_number(self, test_id: str) -> int:
        with self._read("read the trial numbers") as conn:
            top = conn.execute(sa.select(sa.func.max(S.trial.c.number))
                               .where(S.trial.c.test_id == test_id)).scalar()
        return (top or 0) + 1

    def start_trial(self, test_id: str, number: int, start_board_us: int | None = None) -> str:
        return self._insert(S.trial, f"start trial {number}",
                            f"trial {number} already exists in this test", test_id=test_id,
                            number=int(number), started_at=db.utc_now(),
                            start_board_us=_int_or_none(start_board_us))

    def end_trial(self, trial_id: str, complete: bool, reason: str | None = None,
                  end_board_us: int | None = None) -> str:
        """The trial's end row, written once (complete, or incomplete with a reason)."""
        return self._insert(S.trial_end, "end the trial", f"trial {trial_id} has already ended",
                            trial_id=trial_id, complete=bool(complete), reason=reason,
                            ended_at=db.utc_now(), end_board_us=_int_or_none(end_board_us))

    def add_stimulus(self, trial_id: str, index: int, target: str,
                     planned_delay_us: int | None = None,
                     onset_board_us: int | None = None) -> str:
        return self._insert(S.stimulus, f"add stimulus {index}",
                            f"stimulus {index} already exists in this trial", trial_id=trial_id,
                            index=int(index), target=target,
                            planned_delay_us=_int_or_none(planned_delay_us),
                            onset_board_us=_int_or_none(onset_board_us), at=db.utc_now())

    def add_hit(self, trial_id: str, index: int, target: str, source: str | None,
                board_us: int | None, rt_us: int | None = None, flag: str | None = None,
                stimulus_id: str | None = None) -> str:
        """Record a hit; it is committed (and on SQLite synced) when this returns.

        A miss is a row with ``flag='miss'`` and no source (``board_us`` may then be None).
        """
        if source is not None:
            _check_in(source, S.HIT_SOURCES, "hit source")
        elif flag != "miss":
            raise StoreError("a hit needs a source ('button' or 'proximity') unless it is a miss")
        return self._insert(S.hit, f"add hit {index}",
                            f"hit {index} already exists in this trial", trial_id=trial_id,
                            stimulus_id=stimulus_id, index=int(index), target=target,
                            source=source, board_us=_int_or_none(board_us),
                            rt_us=_int_or_none(rt_us), flag=flag, at=db.utc_now())

    def add_correction(self, kind: str, reason: str, who: str, *, hit_id: str | None = None,
                       trial_id: str | None = None, value: str | None = None) -> str:
        """Exclude, reinstate or re-flag a hit or a trial, as a new row (never an update)."""
        _check_in(kind, S.CORRECTION_KINDS, "correction kind")
        if (hit_id is None) == (trial_id is None):
            raise StoreError("a correction names exactly one of hit_id and trial_id")
        if not reason.strip() or not who.strip():
            raise StoreError("a correction needs who and a reason")
        return self._insert(S.correction, f"record the {kind}", hit_id=hit_id,
                            trial_id=trial_id, kind=kind, value=value, reason=reason, who=who,
                            at=db.utc_now())

    # -- events, answers, samples ----------------------------------------------------------

    def add_event(self, session_id: str, kind: str, detail: Mapping[str, Any] | None = None,
                  board_us: int | None = None, part_id: str | None = None) -> str:
        """An event (mapping_switch, estop, safety, board_fault, note, pause, resume, ...)."""
        text = None if detail is None else json.dumps(detail, sort_keys=True, default=str)
        return self._insert(S.event, f"record a {kind} event", session_id=session_id,
                            part_id=part_id, kind=kind, at=db.utc_now(),
                            board_us=_int_or_none(board_us), detail=text)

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
                    and _is_unique(cause):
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

    # -- bulk reads for exports -----------------------------------------------------------

    def read_samples(self, session_id: str, part_id: str | None = None,
                     t_from: float | None = None, t_to: float | None = None) -> pd.DataFrame:
        """Samples of a session (optionally one part, a time window), in time order."""
        with self._read("read samples") as conn:
            return queries.read_samples(conn, session_id, part_id, t_from, t_to)

    def trials(self, **filters: str) -> pd.DataFrame:
        """Trials joined with test, part, session and subject; ``filters``: subject,
        section, session_id."""
        with self._read("read trials") as conn:
            return queries.trials_frame(conn, **filters)

    def stimuli(self, **filters: str) -> pd.DataFrame:
        with self._read("read stimuli") as conn:
            return queries.stimuli_frame(conn, **filters)

    def hits(self, **filters: str) -> pd.DataFrame:
        """Hits with their context and corrections applied (``excluded``, ``flag``);
        ``flag_recorded`` keeps the flag as written."""
        with self._read("read hits") as conn:
            return queries.hits_frame(conn, **filters)

    def events(self, session_id: str | None = None) -> pd.DataFrame:
        with self._read("read events") as conn:
            return queries.events_frame(conn, session_id)

    def corrections(self) -> pd.DataFrame:
        with self._read("read corrections") as conn:
            return queries.frame(conn, sa.select(S.correction).order_by(S.correction.c.at))

    def table(self, name: str) -> pd.DataFrame:
        """Any table except the blinding key, as a DataFrame (for checks and exports)."""
        if name == S.blinding_key.name:
            raise BlindingError("the blinding key is read only through reveal_mapping_key()")
        if name not in S.metadata.tables:
            raise StoreError(f"no table {name!r}; known: {', '.join(sorted(S.metadata.tables))}")
        with self._read(f"read table {name}") as conn:
            return queries.frame(conn, sa.select(S.metadata.tables[name]))


def _is_unique(err: exc.IntegrityError) -> bool:
    message = db.driver_message(err).lower()
    return "unique" in message or "duplicate key" in message


def _study_values(name: str, protocol_text: str, seed: int, software_version: str | None,
                  now: str) -> dict[str, Any]:
    """The study row: the protocol file's content and hash, the version and the seed."""
    return {"name": name, "protocol_text": protocol_text,
            "protocol_sha256": sha256_text(protocol_text),
            "software_version": software_version or batak.__version__, "seed": str(int(seed)),
            "created_at": now}


def _write_key(conn: sa.Connection, key: Mapping[str, str], now: str) -> None:
    """The key's rows and their seal, on ``conn`` (refused if a key exists)."""
    if not key:
        raise StoreError("a blinding key needs at least one code")
    if len(set(key.values())) != len(key):
        raise StoreError("a blinding key must give each code a different mapping")
    for code in key:
        if not code or len(code) > 16 or not code.isalnum():
            raise StoreError(f"mapping code {code!r} must be 1-16 letters or digits")
    if conn.execute(sa.select(sa.func.count()).select_from(S.blinding_key)).scalar():
        raise StoreError("blinding key already exists; it is written once")
    rows = [{"id": db.new_id(), "code": code, "mapping": name, "created_at": now}
            for code, name in key.items()]
    conn.execute(S.blinding_key.insert(), rows)
    conn.execute(S.blinding_seal.insert().values(
        id=db.new_id(), created_at=now, sha256=key_digest(
            (r["id"], r["code"], r["mapping"], r["created_at"]) for r in rows)))


def _write_orders(conn: sa.Connection, orders: Sequence[Sequence[str]], seed: int,
                  known: set[str], now: str) -> None:
    """The allocation rows, on ``conn`` (refused if an allocation exists)."""
    for order in orders:
        unknown = [c for c in order if c not in known]
        if unknown or not order:
            raise StoreError(f"allocation order {list(order)} uses codes outside the "
                             f"blinding key ({', '.join(sorted(known))})")
    count = conn.execute(sa.select(sa.func.count()).select_from(S.allocation)).scalar()
    if count:
        raise StoreError(f"allocation already exists ({count} slots); "
                         "it is written once and never edited")
    conn.execute(S.allocation.insert(), [
        {"id": db.new_id(), "slot": i, "mapping_order": ",".join(order),
         "seed": str(int(seed)), "created_at": now}
        for i, order in enumerate(orders, start=1)])


def _check_in(value: str, allowed: tuple[str, ...], what: str) -> None:
    if value not in allowed:
        raise StoreError(f"{what} {value!r} is not one of {', '.join(allowed)}")


def _int_or_none(value: int | None) -> int | None:
    return None if value is None else int(value)


def _subject_id(conn: sa.Connection, code: str) -> str:
    subject_id = conn.execute(sa.select(S.subject.c.id).where(S.subject.c.code == code)).scalar()
    if subject_id is None:
        raise StoreError(f"no subject {code!r} in this database")
    return subject_id


def _slot(row: sa.Row) -> AllocationSlot:
    return AllocationSlot(row.slot, tuple(row.mapping_order.split(",")), int(row.seed),
                          row.subject_code, row.claimed_at)
