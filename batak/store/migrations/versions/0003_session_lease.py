"""Session lease: one host at a time per subject (a live host renews it; it expires).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-17 18:30:00.000000

Coordination state, not an observation (see schema.py): an upgraded database starts
with no lease, as if no host were running a session.
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "session_lease",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("subject_id", sa.String(length=36), nullable=False),
        sa.Column("section", sa.String(length=8), nullable=False),
        sa.Column("token", sa.String(length=36), nullable=False),
        sa.Column("host", sa.String(length=255), nullable=False),
        sa.Column("pid", sa.Integer(), nullable=False),
        sa.Column("machine", sa.String(length=255), nullable=False),
        sa.Column("since_s", sa.Float(), nullable=False),
        sa.Column("renewed_s", sa.Float(), nullable=False),
        sa.Column("expires_s", sa.Float(), nullable=False),
        sa.CheckConstraint("section IN ('human', 'robot')",
                           name=op.f("ck_session_lease_section")),
        sa.ForeignKeyConstraint(["subject_id"], ["subject.id"],
                                name=op.f("fk_session_lease_subject_id_subject")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_session_lease")),
        sa.UniqueConstraint("subject_id", name=op.f("uq_session_lease_subject_id")),
    )


def downgrade() -> None:
    op.drop_table("session_lease")
