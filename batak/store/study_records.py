"""Study-wide records: the study, the blinding key and its unblindings, subjects, allocation.

The key is written once with its seal (``seal.key_digest``) and read back only through
``reveal_mapping_key`` after a recorded unblinding, or code by code for the teleop loop
(``sealed_mapping``); allocation slots are claimed by inserts that race safely.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import sqlalchemy as sa
from sqlalchemy import exc

import batak
from batak.errors import BlindingError, StoreError
from batak.store import db, queries
from batak.store import schema as S
from batak.store.records import AllocationSlot, SealedMapping, StudyInfo, SubjectInfo, Unblinding
from batak.store.seal import key_digest
from batak.store.transactions import Transactions, is_unique, subject_id_of


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


SUBJECT_CODE = re.compile(r"[A-Za-z0-9._-]{1,32}")  # pseudonymous: no names, no spaces


class StudyRecords(Transactions):
    """The Store's study, blinding, subject and allocation records."""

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
                    subject_id = subject_id_of(conn, subject_code)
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
                lost_race = isinstance(cause, exc.IntegrityError) and is_unique(cause)
                if not (lost_race or db.sqlstate(cause) in db.PG_RETRYABLE):
                    raise
        raise StoreError(f"could not claim an allocation for {subject_code}: too much contention")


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



def _slot(row: sa.Row) -> AllocationSlot:
    return AllocationSlot(row.slot, tuple(row.mapping_order.split(",")), int(row.seed),
                          row.subject_code, row.claimed_at)
