"""Helpers for the sync tests: a rig study on virtual time, and a row-for-row dump."""

from __future__ import annotations

import sqlalchemy as sa

from batak.store import schema as S
from batak.store.db import make_engine, resolve_url
from tests.engine.rig import make_rig, run_section


def rig_study(db: str, subjects=("S01", "S02"), seed: int = 5) -> None:
    """A rig's study: the short protocol, both sections for each subject, and samples."""
    store, clock, board, client, subject = make_rig(db, "short", seed=seed)
    try:
        for code in subjects:
            for section in ("human", "robot"):
                _, status = run_section(store, client, code, section)
                assert status == "complete"
    finally:
        client.close() if hasattr(client, "close") else None
        store.close()


def dump(url: str) -> dict[str, list[tuple]]:
    """Every table's rows, sorted by id, bytes normalised: equal dumps = equal databases."""
    engine = make_engine(resolve_url(url))
    try:
        with engine.connect() as conn:
            return {table.name: sorted(
                tuple(bytes(v) if isinstance(v, memoryview) else v for v in row)
                for row in conn.execute(sa.select(table)))
                for table in S.metadata.sorted_tables}
    finally:
        engine.dispose()
