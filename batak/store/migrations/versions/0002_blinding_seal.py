"""Blinding seal: a digest of the blinding key, written with it and checked by `batak db check`.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-20 10:00:00.000000

A database that already has a key is sealed as its key stands at this upgrade. The
digest is computed here with its own copy of the algorithm (batak.store.seal), so the
migration stays as it was written even if that module changes.
"""

import hashlib
from datetime import UTC, datetime
from uuid import uuid4

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    seal = op.create_table(
        "blinding_seal",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.String(length=40), nullable=False),
        sa.Column("singleton", sa.Integer(), server_default="1", nullable=False),
        sa.CheckConstraint("singleton = 1", name=op.f("ck_blinding_seal_one_seal")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_blinding_seal")),
        sa.UniqueConstraint("singleton", name=op.f("uq_blinding_seal_singleton")),
    )
    rows = op.get_bind().execute(sa.text(
        "SELECT id, code, mapping, created_at FROM blinding_key")).all()
    if rows:
        lines = sorted("\x1f".join(tuple(r)) for r in rows)
        digest = hashlib.sha256("\x1e".join(lines).encode("utf-8")).hexdigest()
        op.bulk_insert(seal, [{"id": str(uuid4()), "sha256": digest, "singleton": 1,
                               "created_at": datetime.now(UTC).isoformat(
                                   timespec="microseconds")}])


def downgrade() -> None:
    op.drop_table("blinding_seal")
