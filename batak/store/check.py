"""``batak db check``: is this a healthy batak study database?

Checks, each problem one line: the schema version; integrity (SQLite's
``integrity_check``, a read of every table on PostgreSQL); number columns holding only
numbers (SQLite keeps whatever it is given); orphan rows (every foreign
key resolves, even where the database did not enforce it); open-session rows agree
with the sessions that have no end; the allocation (codes in the blinding key, each
order a permutation of them, first-order balanced blocks, no slot or subject claimed
twice); the blinding key present and matching the seal written with it.

The database is opened without the open-time schema gate, so an old or damaged one can
still be diagnosed.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from itertools import pairwise

import sqlalchemy as sa

from batak.errors import StoreError
from batak.store import db, migrate
from batak.store import schema as S
from batak.store.seal import key_digest


@dataclass
class CheckResult:
    where: str
    facts: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def check_database(url_or_path: str | os.PathLike[str] | None = None) -> CheckResult:
    url = db.resolve_url(url_or_path)
    where = db.describe(url)
    path = db.sqlite_file(url)
    if path is not None and not path.is_file():
        raise StoreError(f"database file not found: {where}")
    result = CheckResult(where)
    engine = db.make_engine(url)
    try:
        with db.converted("check the database", where), engine.connect() as conn:
            if _schema(conn, result):
                _integrity(conn, result)
                _types(conn, result)
                _orphans(conn, result)
                _open_sessions(conn, result)
                _allocation(conn, result)
                _blinding(conn, result)
    finally:
        engine.dispose()
    return result


def _schema(conn: sa.Connection, result: CheckResult) -> bool:
    """Record the schema version; False if the rest cannot be checked."""
    try:
        current = migrate.revision_of(conn, result.where)
    except StoreError as err:
        result.problems.append(str(err))
        return False
    head = migrate.head_revision()
    result.facts.append(f"schema: {current or 'none'} (this batak: {head})")
    if current is None:
        result.problems.append(f"schema: {result.where} is empty, not a batak database yet")
        return False
    if not migrate.is_known(current):
        result.problems.append(f"schema: {current} is newer than this batak ({head})")
        return False
    if current != head:
        result.problems.append(f"schema: {current} is older than {head}; run `batak db upgrade`")
        return False
    missing = sorted(set(S.metadata.tables) - set(sa.inspect(conn).get_table_names()))
    for name in missing:
        result.problems.append(f"schema: table {name} is missing")
    return not missing


def _integrity(conn: sa.Connection, result: CheckResult) -> None:
    if conn.dialect.name == "sqlite":
        lines = conn.exec_driver_sql("PRAGMA integrity_check").scalars().all()
        result.facts.append(f"integrity_check: {'; '.join(lines)[:200]}")
        result.problems.extend(f"integrity: {line}" for line in lines if line != "ok")
        return
    version = conn.execute(sa.text("SHOW server_version")).scalar()
    rows = 0
    for table in S.metadata.sorted_tables:  # every table and its pages can be read
        rows += conn.execute(sa.select(sa.func.count()).select_from(table)).scalar()
    result.facts.append(f"integrity: {conn.dialect.name} {version}, "
                        f"{len(S.metadata.tables)} tables readable, {rows} rows")


def _types(conn: sa.Connection, result: CheckResult) -> None:
    """SQLite keeps any value in any column: a number column holding text (a hand edit,
    another tool) would stop every read of it. PostgreSQL enforces the types itself."""
    if conn.dialect.name != "sqlite":
        return
    for table in S.metadata.sorted_tables:
        for column in table.columns:
            if isinstance(column.type, sa.Integer):
                allowed = ("integer", "null")
            elif isinstance(column.type, sa.Float):
                allowed = ("integer", "real", "null")
            else:
                continue
            bad = sa.func.typeof(column).not_in(allowed)
            n = conn.execute(sa.select(sa.func.count()).select_from(table).where(bad)).scalar()
            if n:
                first = conn.execute(sa.select(column).where(bad).limit(1)).scalar()
                result.problems.append(f"types: {n} {table.name}.{column.name} value(s) are not "
                                       f"numbers (first: {first!r})")


def _orphans(conn: sa.Connection, result: CheckResult) -> None:
    checked = 0
    for table in S.metadata.sorted_tables:
        for fk in table.foreign_keys:
            child, parent = fk.parent, fk.column
            orphan = (sa.select(table.c.id).where(
                child.is_not(None),
                ~sa.exists().where(parent == child)).order_by(table.c.id))
            ids = conn.execute(orphan.limit(1)).scalars().all()
            checked += 1
            if ids:
                n = conn.execute(sa.select(sa.func.count()).select_from(orphan.subquery())).scalar()
                result.problems.append(
                    f"orphans: {n} {table.name} row(s) whose {child.name} has no "
                    f"{parent.table.name}.{parent.name} (first: {ids[0]})")
    result.facts.append(f"foreign keys checked: {checked}")


def _open_sessions(conn: sa.Connection, result: CheckResult) -> None:
    s, end, os_ = S.session, S.session_end, S.open_session
    unended = ~sa.exists().where(end.c.session_id == s.c.id)
    lost = conn.execute(sa.select(s.c.id).where(
        unended, ~sa.exists().where(os_.c.session_id == s.c.id))).scalars().all()
    for sid in lost:
        result.problems.append(f"sessions: session {sid} has no end and no open-session row")
    stale = conn.execute(sa.select(os_.c.session_id).where(
        sa.exists().where(end.c.session_id == os_.c.session_id))).scalars().all()
    for sid in stale:
        result.problems.append(f"sessions: session {sid} has ended but still holds its "
                               "open-session row")


def _allocation(conn: sa.Connection, result: CheckResult) -> None:
    a, claim = S.allocation, S.allocation_claim
    codes = set(conn.execute(sa.select(S.blinding_key.c.code)).scalars())
    orders = [tuple(o.split(",")) for o in conn.execute(
        sa.select(a.c.mapping_order).order_by(a.c.slot)).scalars()]
    claims = conn.execute(sa.select(sa.func.count()).select_from(claim)).scalar()
    result.facts.append(f"allocation: {len(orders)} slots, {claims} claimed")
    if not orders:
        return
    slots = conn.execute(sa.select(a.c.slot).order_by(a.c.slot)).scalars().all()
    if slots != list(range(1, len(slots) + 1)):
        result.problems.append("allocation: slots are not numbered 1..n without gaps")
    well_formed = True
    for slot, order in zip(slots, orders, strict=True):
        unknown = sorted(set(order) - codes)
        if unknown:
            result.problems.append(f"allocation: slot {slot} uses codes not in the blinding "
                                   f"key: {', '.join(unknown)}")
            well_formed = False
        elif sorted(order) != sorted(codes):
            result.problems.append(f"allocation: slot {slot} order {','.join(order)} is not "
                                   "a permutation of the study's codes")
            well_formed = False
    if well_formed:
        _balance(orders, len(codes), result)
    for column in (claim.c.allocation_id, claim.c.subject_id):
        twice = conn.execute(sa.select(column).group_by(column)
                             .having(sa.func.count() > 1)).scalars().all()
        what = "slot" if column.name == "allocation_id" else "subject"
        for value in twice:
            result.problems.append(f"allocation: {what} {value} is claimed more than once")


def _balance(orders: list[tuple[str, ...]], k: int, result: CheckResult) -> None:
    """Williams balance: each full block of rows (k rows, 2k when k is odd) puts every
    code in every position equally often and every ordered pair adjacent equally
    often; a partial last block repeats no order."""
    size = k if k % 2 == 0 else 2 * k
    for start in range(0, len(orders), size):
        block = orders[start:start + size]
        first, last = start + 1, start + len(block)
        if len(block) < size:
            if len(set(block)) != len(block):
                result.problems.append(f"allocation: slots {first}-{last} (a partial block) "
                                       "repeat an order")
            continue
        positions = Counter((i, c) for order in block for i, c in enumerate(order))
        pairs = Counter(p for order in block for p in pairwise(order))
        if len(set(positions.values())) > 1 or len(positions) != k * k:
            result.problems.append(f"allocation: slots {first}-{last} are not balanced "
                                   "(codes do not take every position equally often)")
        elif k > 1 and (len(set(pairs.values())) > 1 or len(pairs) != k * (k - 1)):
            result.problems.append(f"allocation: slots {first}-{last} are not balanced "
                                   "(ordered pairs do not follow each other equally often)")


def _blinding(conn: sa.Connection, result: CheckResult) -> None:
    key, seal = S.blinding_key, S.blinding_seal
    rows = conn.execute(sa.select(key.c.id, key.c.code, key.c.mapping, key.c.created_at)).all()
    sealed = conn.execute(sa.select(seal.c.sha256)).scalars().all()
    study = conn.execute(sa.select(sa.func.count()).select_from(S.study)).scalar()
    result.facts.append(f"blinding key: {len(rows)} codes, {'sealed' if sealed else 'no seal'}")
    if not rows:
        if study or sealed:
            result.problems.append("blinding key: missing (the study has no code -> mapping key)")
        return
    if not sealed:
        result.problems.append("blinding key: no seal recorded, so it cannot be shown untouched")
    elif key_digest(tuple(r) for r in rows) != sealed[0]:
        result.problems.append("blinding key: altered since it was written (its rows no "
                               "longer match the seal)")
