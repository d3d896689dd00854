"""The study database schema, in SQLAlchemy Core.

Design rules (they hold for every table):

* Every row has a client-generated UUID text primary key ``id``, so rig databases can
  later be merged into a central one idempotently (issue 7): a row keeps its identity
  wherever it is copied.
* Observations are written once and never updated in place. Ends of trials and
  sessions, corrections and exclusions are rows of their own (``trial_end``,
  ``session_end``, ``correction``); a unique key on the parent id makes "ended twice"
  impossible.
* Board times are 64-bit integer microseconds, already unwrapped by the host
  (``*_board_us``); host times are ISO 8601 UTC strings (``*_at``).
* Only portable types: String, Text, Integer, BigInteger, Float, Boolean, LargeBinary.

Two rows are coordination state rather than observations:

* ``allocation_claim``: the allocation list is written once; a subject takes a slot
  by *inserting* a claim, and unique keys on both ``allocation_id`` and
  ``subject_id`` make a double hand-out impossible on any backend.
* ``open_session``: one row per (subject, section) while a session runs, inserted in
  the transaction that starts the session and deleted in the one that writes its
  ``session_end``. Its unique key is what stops the same subject and section from
  running twice at once, on two rigs or after a crash (a crashed session keeps its
  row until it is resumed or ended). It can always be rebuilt from sessions without an
  end, so a merge never needs to copy it.

* ``session_lease``: one row per subject while a host runs one of its sessions
  (``batak.store.lease``): which host and process holds it, since when, and until when
  it holds unless renewed, in the database server's clock (so hosts whose clocks differ
  agree on when it expires). A live host renews it; a second host is refused until it
  expires. Like ``open_session`` it is never merged.

Resuming after a crash continues the *same* session (same parts, tests and trial
numbering); ``session_resume`` rows, numbered per session, record each takeover and
stop two processes from resuming one session at once.
"""

from __future__ import annotations

import sqlalchemy as sa

NAMING = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

metadata = sa.MetaData(naming_convention=NAMING)

SECTIONS = ("human", "robot")
SESSION_STATUSES = ("complete", "aborted", "crashed")
TEST_NAMES = ("Seq", "RxnS", "RxnM")
HIT_SOURCES = ("button", "proximity")
CORRECTION_KINDS = ("exclude", "reinstate", "flag")


def _id() -> sa.Column:
    return sa.Column("id", sa.String(36), primary_key=True)


def _ref(table: str, nullable: bool = False) -> sa.Column:
    return sa.Column(f"{table}_id", sa.String(36), sa.ForeignKey(f"{table}.id"),
                     nullable=nullable)


def _at(name: str = "at", nullable: bool = False) -> sa.Column:
    return sa.Column(name, sa.String(40), nullable=nullable)


def _in(column: str, values: tuple[str, ...], name: str) -> sa.CheckConstraint:
    listed = ", ".join(f"'{v}'" for v in values)
    return sa.CheckConstraint(f"{column} IN ({listed})", name=name)


study = sa.Table(
    "study", metadata, _id(),
    sa.Column("name", sa.String(200), nullable=False),
    sa.Column("protocol_text", sa.Text, nullable=False),
    sa.Column("protocol_sha256", sa.String(64), nullable=False),
    sa.Column("software_version", sa.String(64), nullable=False),
    sa.Column("seed", sa.Text, nullable=False),  # decimal text: seeds may exceed 64 bits
    _at("created_at"),
    # One study per database: the constant column is unique.
    sa.Column("singleton", sa.Integer, nullable=False, server_default="1"),
    sa.UniqueConstraint("singleton"),
    sa.CheckConstraint("singleton = 1", name="one_study"),
)

blinding_key = sa.Table(
    "blinding_key", metadata, _id(),
    sa.Column("code", sa.String(16), nullable=False, unique=True),
    sa.Column("mapping", sa.String(64), nullable=False),
    _at("created_at"),
)

blinding_seal = sa.Table(
    # A digest of the blinding key's rows (batak.store.seal), written in the key's own
    # transaction; `batak db check` recomputes it to show the key is untouched.
    "blinding_seal", metadata, _id(),
    sa.Column("sha256", sa.String(64), nullable=False),
    _at("created_at"),
    sa.Column("singleton", sa.Integer, nullable=False, server_default="1"),
    sa.UniqueConstraint("singleton"),
    sa.CheckConstraint("singleton = 1", name="one_seal"),
)

unblinding = sa.Table(
    "unblinding", metadata, _id(),
    sa.Column("who", sa.String(200), nullable=False),
    _at(),
    sa.Column("reason", sa.Text, nullable=False),
    sa.Column("scope", sa.String(200), nullable=False),
)

subject = sa.Table(
    "subject", metadata, _id(),
    sa.Column("code", sa.String(32), nullable=False, unique=True),
    sa.Column("l1_m", sa.Float, nullable=False),
    sa.Column("upper_arm_m", sa.Float, nullable=False),
    sa.Column("forearm_m", sa.Float, nullable=False),
    sa.Column("source_sha256", sa.String(64), nullable=True),
    _at("created_at"),
    sa.CheckConstraint("l1_m > 0 AND upper_arm_m > 0 AND forearm_m > 0",
                       name="positive_lengths"),
)

allocation = sa.Table(
    "allocation", metadata, _id(),
    sa.Column("slot", sa.Integer, nullable=False, unique=True),
    sa.Column("mapping_order", sa.String(200), nullable=False),  # codes, e.g. "A,B"
    sa.Column("seed", sa.Text, nullable=False),
    _at("created_at"),
    sa.CheckConstraint("slot >= 1", name="slot_from_1"),
)

allocation_claim = sa.Table(
    "allocation_claim", metadata, _id(),
    sa.Column("allocation_id", sa.String(36), sa.ForeignKey("allocation.id"),
              nullable=False, unique=True),
    sa.Column("subject_id", sa.String(36), sa.ForeignKey("subject.id"),
              nullable=False, unique=True),
    _at("claimed_at"),
)

session = sa.Table(
    "session", metadata, _id(), _ref("subject"),
    sa.Column("section", sa.String(8), nullable=False),
    sa.Column("operator", sa.String(200), nullable=False),
    _at("started_at"),
    sa.Column("rig_config", sa.Text, nullable=False),
    sa.Column("firmware_version", sa.String(64), nullable=True),
    sa.Column("board_id", sa.String(64), nullable=True),
    sa.Column("boot_count", sa.Integer, nullable=True),
    sa.Column("software_version", sa.String(64), nullable=False),
    sa.Column("protocol_sha256", sa.String(64), nullable=False),
    _in("section", SECTIONS, "section"),
)

open_session = sa.Table(
    "open_session", metadata, _id(), _ref("subject"),
    sa.Column("section", sa.String(8), nullable=False),
    sa.Column("session_id", sa.String(36), sa.ForeignKey("session.id"),
              nullable=False, unique=True),
    sa.UniqueConstraint("subject_id", "section"),
)

session_lease = sa.Table(
    # Seconds are the database server's clock (epoch seconds), not a host's.
    "session_lease", metadata, _id(), _ref("subject"),
    sa.Column("section", sa.String(8), nullable=False),
    sa.Column("token", sa.String(36), nullable=False),
    sa.Column("host", sa.String(255), nullable=False),
    sa.Column("pid", sa.Integer, nullable=False),
    sa.Column("machine", sa.String(255), nullable=False),
    sa.Column("since_s", sa.Float, nullable=False),
    sa.Column("renewed_s", sa.Float, nullable=False),
    sa.Column("expires_s", sa.Float, nullable=False),
    sa.UniqueConstraint("subject_id"),
    _in("section", SECTIONS, "section"),
)

session_end = sa.Table(
    "session_end", metadata, _id(),
    sa.Column("session_id", sa.String(36), sa.ForeignKey("session.id"),
              nullable=False, unique=True),
    sa.Column("status", sa.String(16), nullable=False),
    _at("ended_at"),
    sa.Column("note", sa.Text, nullable=True),
    _in("status", SESSION_STATUSES, "status"),
)

session_resume = sa.Table(
    # A resume after a crash: numbered from 1 per session. A resumer claims the number
    # after the last one it saw, so two processes resuming the same session at once
    # cannot both win (the unique key refuses the second).
    "session_resume", metadata, _id(), _ref("session"),
    sa.Column("number", sa.Integer, nullable=False),
    _at(),
    sa.Column("operator", sa.String(200), nullable=False),
    sa.Column("firmware_version", sa.String(64), nullable=True),
    sa.Column("board_id", sa.String(64), nullable=True),
    sa.Column("boot_count", sa.Integer, nullable=True),
    sa.UniqueConstraint("session_id", "number"),
    sa.CheckConstraint("number >= 1", name="number_from_1"),
)

clock_sync = sa.Table(
    "clock_sync", metadata, _id(), _ref("session"), _at(),
    sa.Column("offset_us", sa.Float, nullable=False),
    sa.Column("drift_ppm", sa.Float, nullable=False),
    sa.Column("residual_us", sa.Float, nullable=False),
    sa.Column("rtt_us", sa.Float, nullable=False),
    sa.Index(None, "session_id"),
)

calibration = sa.Table(
    "calibration", metadata, _id(), _ref("session"), _at(),
    sa.Column("target", sa.String(8), nullable=False),
    sa.Column("x_m", sa.Float, nullable=False),
    sa.Column("y_m", sa.Float, nullable=False),
    sa.Column("z_m", sa.Float, nullable=False),
    sa.Column("proximity_mm", sa.Float, nullable=False),
    sa.Index(None, "session_id"),
)

instruction = sa.Table(
    "instruction", metadata, _id(), _ref("session"),
    _at("given_at"),
    sa.Column("key", sa.String(64), nullable=False),
    sa.Column("text", sa.Text, nullable=False),
    sa.Index(None, "session_id"),
)

part = sa.Table(
    "part", metadata, _id(), _ref("session"),
    sa.Column("index", sa.Integer, nullable=False),
    sa.Column("mapping_code", sa.String(16), sa.ForeignKey("blinding_key.code"),
              nullable=True),  # NULL in the human section
    _at("started_at"),
    sa.UniqueConstraint("session_id", "index"),
    sa.CheckConstraint('"index" >= 1', name="index_from_1"),
)

test = sa.Table(
    "test", metadata, _id(), _ref("part"),
    sa.Column("name", sa.String(8), nullable=False),
    sa.Column("index", sa.Integer, nullable=False),
    _at("started_at"),
    sa.UniqueConstraint("part_id", "index"),
    sa.UniqueConstraint("part_id", "name"),
    _in("name", TEST_NAMES, "name"),
)

trial = sa.Table(
    "trial", metadata, _id(), _ref("test"),
    sa.Column("number", sa.Integer, nullable=False),
    _at("started_at"),
    sa.Column("start_board_us", sa.BigInteger, nullable=True),
    sa.UniqueConstraint("test_id", "number"),
    sa.CheckConstraint("number >= 1", name="number_from_1"),
)

trial_end = sa.Table(
    "trial_end", metadata, _id(),
    sa.Column("trial_id", sa.String(36), sa.ForeignKey("trial.id"),
              nullable=False, unique=True),
    sa.Column("complete", sa.Boolean, nullable=False),
    sa.Column("reason", sa.Text, nullable=True),
    _at("ended_at"),
    sa.Column("end_board_us", sa.BigInteger, nullable=True),
)

stimulus = sa.Table(
    "stimulus", metadata, _id(), _ref("trial"),
    sa.Column("index", sa.Integer, nullable=False),
    sa.Column("target", sa.String(8), nullable=False),
    sa.Column("planned_delay_us", sa.BigInteger, nullable=True),  # none in Seq
    sa.Column("onset_board_us", sa.BigInteger, nullable=True),  # none if never lit
    _at(),
    sa.UniqueConstraint("trial_id", "index"),
)

hit = sa.Table(
    "hit", metadata, _id(), _ref("trial"), _ref("stimulus", nullable=True),
    sa.Column("index", sa.Integer, nullable=False),
    sa.Column("target", sa.String(8), nullable=False),
    sa.Column("source", sa.String(16), nullable=True),
    sa.Column("board_us", sa.BigInteger, nullable=True),
    sa.Column("rt_us", sa.BigInteger, nullable=True),
    sa.Column("flag", sa.String(32), nullable=True),
    _at(),
    sa.UniqueConstraint("trial_id", "index"),
    # Only a miss (no strike within the timeout) may lack a source and a board time.
    sa.CheckConstraint(
        "(source IN ('button', 'proximity') AND board_us IS NOT NULL)"
        " OR (flag = 'miss' AND source IS NULL)",
        name="struck_or_missed"),
)

correction = sa.Table(
    "correction", metadata, _id(),
    _ref("hit", nullable=True), _ref("trial", nullable=True),
    sa.Column("kind", sa.String(16), nullable=False),
    sa.Column("value", sa.Text, nullable=True),
    sa.Column("reason", sa.Text, nullable=False),
    sa.Column("who", sa.String(200), nullable=False),
    _at(),
    sa.CheckConstraint("(hit_id IS NULL) <> (trial_id IS NULL)", name="one_target"),
    _in("kind", CORRECTION_KINDS, "kind"),
)

event = sa.Table(
    "event", metadata, _id(), _ref("session"), _ref("part", nullable=True),
    sa.Column("kind", sa.String(32), nullable=False),
    _at(),
    sa.Column("board_us", sa.BigInteger, nullable=True),
    sa.Column("detail", sa.Text, nullable=True),  # JSON text
    sa.Index(None, "session_id", "at"),
)

answer = sa.Table(
    "answer", metadata, _id(), _ref("session"),
    sa.Column("question_key", sa.String(64), nullable=False),
    sa.Column("answer", sa.Text, nullable=False),
    _at(),
    sa.UniqueConstraint("session_id", "question_key"),
)

sample_block = sa.Table(
    "sample_block", metadata, _id(), _ref("session"), _ref("part", nullable=True),
    sa.Column("seq", sa.Integer, nullable=False),  # write order within the session
    sa.Column("t0_s", sa.Float, nullable=False),
    sa.Column("t1_s", sa.Float, nullable=False),
    sa.Column("n", sa.Integer, nullable=False),
    sa.Column("layout", sa.String(16), nullable=False),
    sa.Column("codec", sa.String(8), nullable=False),
    sa.Column("data", sa.LargeBinary, nullable=False),
    _at("written_at"),
    sa.UniqueConstraint("session_id", "seq"),
    sa.Index(None, "session_id", "t0_s"),
    sa.CheckConstraint("n >= 1", name="not_empty"),
)
