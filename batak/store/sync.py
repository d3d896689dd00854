"""Merging one study database into another: ``batak db push`` and ``batak db pull``.

Every row has a client-made UUID and rows are never updated, so a merge is a union by
id: a row missing from the target is inserted, a row already there must be equal in
every column, and a row with the same id but different content is a conflict (an
error naming the table and the id; nothing is overwritten). Pushing twice therefore
changes nothing, and the whole merge is one transaction on the target: a push that is
interrupted (an error, a killed process, a lost network) leaves the target as it was,
and repeating it is the same as pushing once.

``open_session`` is coordination state, not an observation: after the merge the target
has an open-session row exactly for the merged sessions that have no end, and rows of
sessions that have now ended are released (what ``end_session`` does on one rig).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import sqlalchemy as sa
from sqlalchemy import exc

from batak.errors import StoreError
from batak.store import db
from batak.store import schema as S
from batak.store.store import Store, open_store

#: What a rig needs before a session: the study definition, its blinding key (the
#: teleop loop needs the mappings), subjects and the allocation with its claims.
PULL_TABLES = ("study", "blinding_key", "blinding_seal", "subject", "allocation",
               "allocation_claim")
#: Everything else follows the rows it refers to (FK order); open_session is rebuilt and
#: a session lease belongs to the database its host writes to (never copied).
PUSH_TABLES = tuple(tb.name for tb in S.metadata.sorted_tables
                    if tb.name not in ("open_session", "session_lease"))

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class TableCount:
    table: str
    new: int
    present: int


@dataclass(frozen=True)
class SyncReport:
    """What a merge moved: per table, rows inserted and rows already present."""

    source: str
    target: str
    tables: tuple[TableCount, ...]
    opened: int = 0  # open-session rows added for merged sessions without an end
    released: int = 0  # open-session rows removed because their session has ended

    @property
    def new(self) -> int:
        return sum(c.new for c in self.tables)

    @property
    def present(self) -> int:
        return sum(c.present for c in self.tables)

    def lines(self) -> list[str]:
        width = max(len(c.table) for c in self.tables)
        out = [f"{c.table:<{width}}  {c.new:>7} new  {c.present:>7} already present"
               for c in self.tables if c.new or c.present]
        out.append(f"{'total':<{width}}  {self.new:>7} new  {self.present:>7} already present")
        if self.opened or self.released:
            out.append(f"open sessions: {self.opened} added, {self.released} released")
        return out


def push(source: str, target: str, *, chunk_rows: int = 500,
         progress: Progress | None = None) -> SyncReport:
    """Merge a rig's study database (``source``) into the central one (``target``).

    An empty target is migrated first; a target of another study is refused.
    """
    return _merge_urls(source, target, PUSH_TABLES, chunk_rows, progress, sessions=True)


def pull(source: str, target: str, *, chunk_rows: int = 500,
         progress: Progress | None = None) -> SyncReport:
    """Copy the study definition, blinding key, subjects and allocation to a rig."""
    return _merge_urls(source, target, PULL_TABLES, chunk_rows, progress, sessions=False)


def _merge_urls(source: str, target: str, tables: Sequence[str], chunk_rows: int,
                progress: Progress | None, sessions: bool) -> SyncReport:
    with open_store(source) as src, open_store(target, create=True) as dst:
        if src.url == dst.url:
            raise StoreError(f"source and target are the same database ({src.where})")
        return merge(src, dst, tables, chunk_rows=chunk_rows, progress=progress,
                     sessions=sessions)


def merge(src: Store, dst: Store, tables: Iterable[str], *, chunk_rows: int = 500,
          progress: Progress | None = None, sessions: bool = True) -> SyncReport:
    """Union ``tables`` of ``src`` into ``dst`` by row id, in one target transaction."""
    chosen = [S.metadata.tables[name] for name in tables]
    counts: list[TableCount] = []
    opened = released = 0
    with db.converted("read the source database", src.where), src.engine.connect() as sconn, \
            dst._write(f"merge {src.where} into the database") as tconn:
        sconn.begin()  # one snapshot of the source for the whole merge
        _same_study(sconn, tconn, src.where, dst.where)
        for table in chosen:
            new = present = 0
            rows = sconn.execution_options(stream_results=True).execute(
                sa.select(table).order_by(table.c.id))
            for chunk in rows.partitions(chunk_rows):
                fresh, seen = _compare(tconn, table, chunk)
                _insert(tconn, table, fresh)
                new, present = new + len(fresh), present + seen
                if progress is not None:
                    progress(table.name, new, present)
            counts.append(TableCount(table.name, new, present))
        if sessions:
            opened, released = _open_sessions(sconn, tconn)
    return SyncReport(src.where, dst.where, tuple(counts), opened, released)


def _same_study(sconn: sa.Connection, tconn: sa.Connection, src: str, dst: str) -> None:
    mine = sconn.execute(sa.select(S.study.c.id, S.study.c.name)).first()
    theirs = tconn.execute(sa.select(S.study.c.id, S.study.c.name)).first()
    if mine is not None and theirs is not None and mine.id != theirs.id:
        raise StoreError(f"{src} holds study {mine.name!r} ({mine.id}) but {dst} holds "
                         f"study {theirs.name!r} ({theirs.id}): not the same study")


def _compare(tconn: sa.Connection, table: sa.Table,
             chunk: Sequence[sa.Row]) -> tuple[list[dict], int]:
    """Rows of ``chunk`` missing from the target; a conflict if one differs."""
    ids = [row.id for row in chunk]
    there = {row.id: row for row in tconn.execute(sa.select(table).where(table.c.id.in_(ids)))}
    fresh: list[dict] = []
    for row in chunk:
        theirs = there.get(row.id)
        if theirs is None:
            fresh.append(dict(row._mapping))
            continue
        differ = [c.name for c in table.columns
                  if not _equal(row._mapping[c.name], theirs._mapping[c.name])]
        if differ:
            raise StoreError(f"conflict in table {table.name}: row {row.id} differs from the "
                             f"target's row with the same id ({', '.join(differ)}); "
                             "nothing was merged")
    return fresh, len(chunk) - len(fresh)


def _equal(a: object, b: object) -> bool:
    if isinstance(a, memoryview):
        a = a.tobytes()
    if isinstance(b, memoryview):
        b = b.tobytes()
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _insert(tconn: sa.Connection, table: sa.Table, rows: list[dict]) -> None:
    """Insert rows; a unique-key clash (same key, other id) names the row that caused it."""
    if not rows:
        return
    try:
        with tconn.begin_nested():
            tconn.execute(table.insert(), rows)
        return
    except exc.IntegrityError:
        pass
    for row in rows:  # find the culprit, one savepoint a row
        try:
            with tconn.begin_nested():
                tconn.execute(table.insert(), [row])
        except exc.IntegrityError as err:
            raise StoreError(f"conflict in table {table.name}: row {row['id']} clashes with "
                             f"another row of the target ({db.driver_message(err)}); "
                             "nothing was merged") from err


def _open_sessions(sconn: sa.Connection, tconn: sa.Connection) -> tuple[int, int]:
    """Open-session rows on the target: one per session without an end, no others."""
    os_, end = S.open_session, S.session_end
    ended = sa.select(end.c.session_id)
    released = tconn.execute(os_.delete().where(os_.c.session_id.in_(ended))).rowcount or 0
    have = set(tconn.execute(sa.select(os_.c.session_id)).scalars())
    ended_ids = set(tconn.execute(ended).scalars())
    opened = 0
    for row in sconn.execute(sa.select(os_).order_by(os_.c.id)):
        if row.session_id in have or row.session_id in ended_ids:
            continue
        try:
            with tconn.begin_nested():
                tconn.execute(os_.insert().values(**row._mapping))
        except exc.IntegrityError as err:
            raise StoreError(f"conflict in table open_session: session {row.session_id} is "
                             "open here while the target already has an open session of the "
                             "same subject and section; nothing was merged") from err
        opened += 1
    return opened, released
