"""The study database: SQLAlchemy 2.0 Core, SQLite by default or PostgreSQL, Alembic migrations.

Modules: ``db`` (engine, pragmas, error conversion), ``schema`` (tables and the rules
they follow), ``migrate`` + ``migrations/`` (schema versions), ``store`` (opening, and
the Store: ``transactions`` under the records of ``study_records``, ``session_records``
and ``trial_records`` and the DataFrame reads of ``table_reads``), ``queries`` (joined
reads), ``records`` (returned records), ``samples`` and ``sample_writer`` (trajectory
blocks; their row is ``batak.samplerow``), ``bench`` (``batak bench store``), ``seal``
(the blinding key's digest), ``sync`` (``batak db push|pull``), ``check``
(``batak db check``). Multi-rig studies on PostgreSQL: MULTIRIG.md.
"""

from batak.store.records import (
    AllocationSlot,
    PartProgress,
    SealedMapping,
    SessionInfo,
    SessionProgress,
    StudyInfo,
    SubjectInfo,
    TestProgress,
    Unblinding,
)
from batak.store.sample_writer import SampleWriter, WriterReport
from batak.store.samples import SAMPLE_COLUMNS, sample_dtype
from batak.store.store import Store, downgrade, open_store, sha256_text, upgrade

__all__ = [
    "SAMPLE_COLUMNS", "AllocationSlot", "PartProgress", "SampleWriter", "SealedMapping",
    "SessionInfo", "SessionProgress", "Store", "StudyInfo", "SubjectInfo", "TestProgress",
    "Unblinding", "WriterReport", "downgrade", "open_store", "sample_dtype", "sha256_text",
    "upgrade",
]
