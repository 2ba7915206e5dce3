"""Keep each plan call's local variables with its task, and what an evaluation scored
(the model versions, the baselines, the plan and seeds).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Add the two JSON text columns (NULL for rows written before)."""
    with op.batch_alter_table("tasks") as batch:
        batch.add_column(sa.Column("locals", sa.Text))
    with op.batch_alter_table("evaluations") as batch:
        batch.add_column(sa.Column("meta", sa.Text))


def downgrade() -> None:
    """Drop them again."""
    with op.batch_alter_table("evaluations") as batch:
        batch.drop_column("meta")
    with op.batch_alter_table("tasks") as batch:
        batch.drop_column("locals")
