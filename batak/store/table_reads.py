"""Bulk reads for exports and checks: samples and the joined tables as DataFrames.

The blinding key is not among them: it is read only through ``reveal_mapping_key``.
"""

from __future__ import annotations

import pandas as pd
import sqlalchemy as sa

from batak.errors import BlindingError, StoreError
from batak.store import queries
from batak.store import schema as S
from batak.store.transactions import Transactions


class TableReads(Transactions):
    """The Store's reads as DataFrames."""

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
