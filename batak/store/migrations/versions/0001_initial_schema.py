"""Initial schema: study, blinding, allocation, sessions, trials, hits, samples.

Revision ID: 0001
Revises: (none)
Create Date: 2026-12-12 05:35:23.349006
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "allocation",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("slot", sa.Integer(), nullable=False),
        sa.Column("mapping_order", sa.String(length=200), nullable=False),
        sa.Column("seed", sa.Text(), nullable=False),
        sa.Column("created_at", sa.String(length=40), nullable=False),
        sa.CheckConstraint("slot >= 1", name=op.f("ck_allocation_slot_from_1")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_allocation")),
        sa.UniqueConstraint("slot", name=op.f("uq_allocation_slot")),
    )
    op.create_table(
        "blinding_key",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("code", sa.String(length=16), nullable=False),
        sa.Column("mapping", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.String(length=40), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_blinding_key")),
        sa.UniqueConstraint("code", name=op.f("uq_blinding_key_code")),
    )
    op.create_table(
        "study",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("protocol_text", sa.Text(), nullable=False),
        sa.Column("protocol_sha256", sa.String(length=64), nullable=False),
        sa.Column("software_version", sa.String(length=64), nullable=False),
        sa.Column("seed", sa.Text(), nullable=False),
        sa.Column("created_at", sa.String(length=40), nullable=False),
        sa.Column("singleton", sa.Integer(), server_default="1", nullable=False),
        sa.CheckConstraint("singleton = 1", name=op.f("ck_study_one_study")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_study")),
        sa.UniqueConstraint("singleton", name=op.f("uq_study_singleton")),
    )
    op.create_table(
        "subject",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("code", sa.String(length=32), nullable=False),
        sa.Column("l1_m", sa.Float(), nullable=False),
        sa.Column("upper_arm_m", sa.Float(), nullable=False),
        sa.Column("forearm_m", sa.Float(), nullable=False),
        sa.Column("source_sha256", sa.String(length=64), nullable=True),
        sa.Column("created_at", sa.String(length=40), nullable=False),
        sa.CheckConstraint(
            "l1_m > 0 AND upper_arm_m > 0 AND forearm_m > 0",
            name=op.f("ck_subject_positive_lengths"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_subject")),
        sa.UniqueConstraint("code", name=op.f("uq_subject_code")),
    )
    op.create_table(
        "unblinding",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("who", sa.String(length=200), nullable=False),
        sa.Column("at", sa.String(length=40), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("scope", sa.String(length=200), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_unblinding")),
    )
    op.create_table(
        "allocation_claim",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("allocation_id", sa.String(length=36), nullable=False),
        sa.Column("subject_id", sa.String(length=36), nullable=False),
        sa.Column("claimed_at", sa.String(length=40), nullable=False),
        sa.ForeignKeyConstraint(
            ["allocation_id"],
            ["allocation.id"],
            name=op.f("fk_allocation_claim_allocation_id_allocation"),
        ),
        sa.ForeignKeyConstraint(
            ["subject_id"], ["subject.id"], name=op.f("fk_allocation_claim_subject_id_subject")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_allocation_claim")),
        sa.UniqueConstraint("allocation_id", name=op.f("uq_allocation_claim_allocation_id")),
        sa.UniqueConstraint("subject_id", name=op.f("uq_allocation_claim_subject_id")),
    )
    op.create_table(
        "session",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("subject_id", sa.String(length=36), nullable=False),
        sa.Column("section", sa.String(length=8), nullable=False),
        sa.Column("operator", sa.String(length=200), nullable=False),
        sa.Column("started_at", sa.String(length=40), nullable=False),
        sa.Column("rig_config", sa.Text(), nullable=False),
        sa.Column("firmware_version", sa.String(length=64), nullable=True),
        sa.Column("board_id", sa.String(length=64), nullable=True),
        sa.Column("boot_count", sa.Integer(), nullable=True),
        sa.Column("software_version", sa.String(length=64), nullable=False),
        sa.Column("protocol_sha256", sa.String(length=64), nullable=False),
        sa.CheckConstraint("section IN ('human', 'robot')", name=op.f("ck_session_section")),
        sa.ForeignKeyConstraint(
            ["subject_id"], ["subject.id"], name=op.f("fk_session_subject_id_subject")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_session")),
    )
    op.create_table(
        "answer",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("session_id", sa.String(length=36), nullable=False),
        sa.Column("question_key", sa.String(length=64), nullable=False),
        sa.Column("answer", sa.Text(), nullable=False),
        sa.Column("at", sa.String(length=40), nullable=False),
        sa.ForeignKeyConstraint(
            ["session_id"], ["session.id"], name=op.f("fk_answer_session_id_session")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_answer")),
        sa.UniqueConstraint(
            "session_id", "question_key", name=op.f("uq_answer_session_id_question_key")
        ),
    )
    op.create_table(
        "calibration",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("session_id", sa.String(length=36), nullable=False),
        sa.Column("at", sa.String(length=40), nullable=False),
        sa.Column("target", sa.String(length=8), nullable=False),
        sa.Column("x_m", sa.Float(), nullable=False),
        sa.Column("y_m", sa.Float(), nullable=False),
        sa.Column("z_m", sa.Float(), nullable=False),
        sa.Column("proximity_mm", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(
            ["session_id"], ["session.id"], name=op.f("fk_calibration_session_id_session")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_calibration")),
    )
    with op.batch_alter_table("calibration", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_calibration_session_id"), ["session_id"], unique=False)

    op.create_table(
        "clock_sync",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("session_id", sa.String(length=36), nullable=False),
        sa.Column("at", sa.String(length=40), nullable=False),
        sa.Column("offset_us", sa.Float(), nullable=False),
        sa.Column("drift_ppm", sa.Float(), nullable=False),
        sa.Column("residual_us", sa.Float(), nullable=False),
        sa.Column("rtt_us", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(
            ["session_id"], ["session.id"], name=op.f("fk_clock_sync_session_id_session")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_clock_sync")),
    )
    with op.batch_alter_table("clock_sync", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_clock_sync_session_id"), ["session_id"], unique=False)

    op.create_table(
        "instruction",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("session_id", sa.String(length=36), nullable=False),
        sa.Column("given_at", sa.String(length=40), nullable=False),
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("text", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(
            ["session_id"], ["session.id"], name=op.f("fk_instruction_session_id_session")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_instruction")),
    )
    with op.batch_alter_table("instruction", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_instruction_session_id"), ["session_id"], unique=False)

    op.create_table(
        "open_session",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("subject_id", sa.String(length=36), nullable=False),
        sa.Column("section", sa.String(length=8), nullable=False),
        sa.Column("session_id", sa.String(length=36), nullable=False),
        sa.ForeignKeyConstraint(
            ["session_id"], ["session.id"], name=op.f("fk_open_session_session_id_session")
        ),
        sa.ForeignKeyConstraint(
            ["subject_id"], ["subject.id"], name=op.f("fk_open_session_subject_id_subject")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_open_session")),
        sa.UniqueConstraint("session_id", name=op.f("uq_open_session_session_id")),
        sa.UniqueConstraint(
            "subject_id", "section", name=op.f("uq_open_session_subject_id_section")
        ),
    )
    op.create_table(
        "part",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("session_id", sa.String(length=36), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("mapping_code", sa.String(length=16), nullable=True),
        sa.Column("started_at", sa.String(length=40), nullable=False),
        sa.CheckConstraint('"index" >= 1', name=op.f("ck_part_index_from_1")),
        sa.ForeignKeyConstraint(
            ["mapping_code"], ["blinding_key.code"], name=op.f("fk_part_mapping_code_blinding_key")
        ),
        sa.ForeignKeyConstraint(
            ["session_id"], ["session.id"], name=op.f("fk_part_session_id_session")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_part")),
        sa.UniqueConstraint("session_id", "index", name=op.f("uq_part_session_id_index")),
    )
    op.create_table(
        "session_end",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("session_id", sa.String(length=36), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("ended_at", sa.String(length=40), nullable=False),
        sa.Column("note", sa.Text(), nullable=True),
        sa.CheckConstraint(
            "status IN ('complete', 'aborted', 'crashed')", name=op.f("ck_session_end_status")
        ),
        sa.ForeignKeyConstraint(
            ["session_id"], ["session.id"], name=op.f("fk_session_end_session_id_session")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_session_end")),
        sa.UniqueConstraint("session_id", name=op.f("uq_session_end_session_id")),
    )
    op.create_table(
        "session_resume",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("session_id", sa.String(length=36), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("at", sa.String(length=40), nullable=False),
        sa.Column("operator", sa.String(length=200), nullable=False),
        sa.Column("firmware_version", sa.String(length=64), nullable=True),
        sa.Column("board_id", sa.String(length=64), nullable=True),
        sa.Column("boot_count", sa.Integer(), nullable=True),
        sa.CheckConstraint("number >= 1", name=op.f("ck_session_resume_number_from_1")),
        sa.ForeignKeyConstraint(
            ["session_id"], ["session.id"], name=op.f("fk_session_resume_session_id_session")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_session_resume")),
        sa.UniqueConstraint(
            "session_id", "number", name=op.f("uq_session_resume_session_id_number")
        ),
    )
    op.create_table(
        "event",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("session_id", sa.String(length=36), nullable=False),
        sa.Column("part_id", sa.String(length=36), nullable=True),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("at", sa.String(length=40), nullable=False),
        sa.Column("board_us", sa.BigInteger(), nullable=True),
        sa.Column("detail", sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(["part_id"], ["part.id"], name=op.f("fk_event_part_id_part")),
        sa.ForeignKeyConstraint(
            ["session_id"], ["session.id"], name=op.f("fk_event_session_id_session")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_event")),
    )
    with op.batch_alter_table("event", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_event_session_id_at"), ["session_id", "at"], unique=False
        )

    op.create_table(
        "sample_block",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("session_id", sa.String(length=36), nullable=False),
        sa.Column("part_id", sa.String(length=36), nullable=True),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("t0_s", sa.Float(), nullable=False),
        sa.Column("t1_s", sa.Float(), nullable=False),
        sa.Column("n", sa.Integer(), nullable=False),
        sa.Column("layout", sa.String(length=16), nullable=False),
        sa.Column("codec", sa.String(length=8), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("written_at", sa.String(length=40), nullable=False),
        sa.CheckConstraint("n >= 1", name=op.f("ck_sample_block_not_empty")),
        sa.ForeignKeyConstraint(
            ["part_id"], ["part.id"], name=op.f("fk_sample_block_part_id_part")
        ),
        sa.ForeignKeyConstraint(
            ["session_id"], ["session.id"], name=op.f("fk_sample_block_session_id_session")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_sample_block")),
        sa.UniqueConstraint("session_id", "seq", name=op.f("uq_sample_block_session_id_seq")),
    )
    with op.batch_alter_table("sample_block", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_sample_block_session_id_t0_s"), ["session_id", "t0_s"], unique=False
        )

    op.create_table(
        "test",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("part_id", sa.String(length=36), nullable=False),
        sa.Column("name", sa.String(length=8), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("started_at", sa.String(length=40), nullable=False),
        sa.CheckConstraint("name IN ('Seq', 'RxnS', 'RxnM')", name=op.f("ck_test_name")),
        sa.ForeignKeyConstraint(["part_id"], ["part.id"], name=op.f("fk_test_part_id_part")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_test")),
        sa.UniqueConstraint("part_id", "index", name=op.f("uq_test_part_id_index")),
        sa.UniqueConstraint("part_id", "name", name=op.f("uq_test_part_id_name")),
    )
    op.create_table(
        "trial",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("test_id", sa.String(length=36), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("started_at", sa.String(length=40), nullable=False),
        sa.Column("start_board_us", sa.BigInteger(), nullable=True),
        sa.CheckConstraint("number >= 1", name=op.f("ck_trial_number_from_1")),
        sa.ForeignKeyConstraint(["test_id"], ["test.id"], name=op.f("fk_trial_test_id_test")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_trial")),
        sa.UniqueConstraint("test_id", "number", name=op.f("uq_trial_test_id_number")),
    )
    op.create_table(
        "stimulus",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("trial_id", sa.String(length=36), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("target", sa.String(length=8), nullable=False),
        sa.Column("planned_delay_us", sa.BigInteger(), nullable=True),
        sa.Column("onset_board_us", sa.BigInteger(), nullable=True),
        sa.Column("at", sa.String(length=40), nullable=False),
        sa.ForeignKeyConstraint(
            ["trial_id"], ["trial.id"], name=op.f("fk_stimulus_trial_id_trial")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_stimulus")),
        sa.UniqueConstraint("trial_id", "index", name=op.f("uq_stimulus_trial_id_index")),
    )
    op.create_table(
        "trial_end",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("trial_id", sa.String(length=36), nullable=False),
        sa.Column("complete", sa.Boolean(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("ended_at", sa.String(length=40), nullable=False),
        sa.Column("end_board_us", sa.BigInteger(), nullable=True),
        sa.ForeignKeyConstraint(
            ["trial_id"], ["trial.id"], name=op.f("fk_trial_end_trial_id_trial")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_trial_end")),
        sa.UniqueConstraint("trial_id", name=op.f("uq_trial_end_trial_id")),
    )
    op.create_table(
        "hit",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("trial_id", sa.String(length=36), nullable=False),
        sa.Column("stimulus_id", sa.String(length=36), nullable=True),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("target", sa.String(length=8), nullable=False),
        sa.Column("source", sa.String(length=16), nullable=True),
        sa.Column("board_us", sa.BigInteger(), nullable=True),
        sa.Column("rt_us", sa.BigInteger(), nullable=True),
        sa.Column("flag", sa.String(length=32), nullable=True),
        sa.Column("at", sa.String(length=40), nullable=False),
        sa.CheckConstraint(
            "(source IN ('button', 'proximity') AND board_us IS NOT NULL)"
            " OR (flag = 'miss' AND source IS NULL)",
            name=op.f("ck_hit_struck_or_missed"),
        ),
        sa.ForeignKeyConstraint(
            ["stimulus_id"], ["stimulus.id"], name=op.f("fk_hit_stimulus_id_stimulus")
        ),
        sa.ForeignKeyConstraint(["trial_id"], ["trial.id"], name=op.f("fk_hit_trial_id_trial")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_hit")),
        sa.UniqueConstraint("trial_id", "index", name=op.f("uq_hit_trial_id_index")),
    )
    op.create_table(
        "correction",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("hit_id", sa.String(length=36), nullable=True),
        sa.Column("trial_id", sa.String(length=36), nullable=True),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("value", sa.Text(), nullable=True),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("who", sa.String(length=200), nullable=False),
        sa.Column("at", sa.String(length=40), nullable=False),
        sa.CheckConstraint(
            "kind IN ('exclude', 'reinstate', 'flag')", name=op.f("ck_correction_kind")
        ),
        sa.CheckConstraint(
            "(hit_id IS NULL) <> (trial_id IS NULL)", name=op.f("ck_correction_one_target")
        ),
        sa.ForeignKeyConstraint(["hit_id"], ["hit.id"], name=op.f("fk_correction_hit_id_hit")),
        sa.ForeignKeyConstraint(
            ["trial_id"], ["trial.id"], name=op.f("fk_correction_trial_id_trial")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_correction")),
    )


def downgrade() -> None:
    op.drop_table("correction")
    op.drop_table("hit")
    op.drop_table("trial_end")
    op.drop_table("stimulus")
    op.drop_table("trial")
    op.drop_table("test")
    with op.batch_alter_table("sample_block", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_sample_block_session_id_t0_s"))

    op.drop_table("sample_block")
    with op.batch_alter_table("event", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_event_session_id_at"))

    op.drop_table("event")
    op.drop_table("session_resume")
    op.drop_table("session_end")
    op.drop_table("part")
    op.drop_table("open_session")
    with op.batch_alter_table("instruction", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_instruction_session_id"))

    op.drop_table("instruction")
    with op.batch_alter_table("clock_sync", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_clock_sync_session_id"))

    op.drop_table("clock_sync")
    with op.batch_alter_table("calibration", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_calibration_session_id"))

    op.drop_table("calibration")
    op.drop_table("answer")
    op.drop_table("session")
    op.drop_table("allocation_claim")
    op.drop_table("unblinding")
    op.drop_table("subject")
    op.drop_table("study")
    op.drop_table("blinding_key")
    op.drop_table("allocation")
