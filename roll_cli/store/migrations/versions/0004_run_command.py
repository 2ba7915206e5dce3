"""Record the roll command that made each run (run, collect, evaluate, experiment), so
that ``roll store runs`` can tell training runs from evaluation runs.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Add the column; runs stored before have no command (NULL, shown as "—")."""
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("command", sa.String(32)))


def downgrade() -> None:
    """Drop it again."""
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("command")
