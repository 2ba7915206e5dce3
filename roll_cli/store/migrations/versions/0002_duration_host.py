"""Store each activation's duration (backfilled), index experiences by collection time
(for pruning by age), and record the host that wrote a run.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Add the columns and the index; compute the duration of every stored activation."""
    with op.batch_alter_table("experiences") as batch:
        batch.add_column(sa.Column("duration", sa.Float))
    exp = sa.table("experiences", sa.column("t_begin", sa.Float), sa.column("t_end", sa.Float),
                   sa.column("duration", sa.Float))
    op.execute(exp.update().where(exp.c.t_end.is_not(None)).values(duration=exp.c.t_end - exp.c.t_begin))
    op.create_index("ix_experiences_collected", "experiences", ["collected_at"])
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("host", sa.String))


def downgrade() -> None:
    """Drop them again."""
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("host")
    op.drop_index("ix_experiences_collected", table_name="experiences")
    with op.batch_alter_table("experiences") as batch:
        batch.drop_column("duration")

