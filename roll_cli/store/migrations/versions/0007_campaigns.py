"""Collection campaigns: a ``roll collect --runs N`` is a campaign with an id and its
parameters, and each of its runs knows its campaign and its index in it.

``campaigns``: one row per campaign (``seed``, ``runs``, ``parameters`` as JSON: plan,
plan file, specs, world, args; ``created_at``). ``runs.campaign_id`` and
``runs.campaign_index``: ``NULL`` for runs outside a campaign (and for every run stored
before). A unique index on ``(campaign_id, campaign_index)``: one row per index, so a retried
task's second attempt can never store a run twice (NULLs are distinct on SQLite and
PostgreSQL alike, so runs outside campaigns are not constrained).

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-18
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

_ID = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def upgrade() -> None:
    """Create ``campaigns`` and add the two nullable columns and the key to ``runs``."""
    op.create_table(
        "campaigns",
        sa.Column("id", _ID, primary_key=True),
        sa.Column("seed", sa.BigInteger, nullable=False),
        sa.Column("runs", sa.BigInteger, nullable=False),
        sa.Column("parameters", sa.Text, nullable=False),
        sa.Column("created_at", sa.DateTime, nullable=False),
        sqlite_autoincrement=True,
    )
    # plain ADD COLUMN and CREATE INDEX: a batch (table copy) on SQLite would drop runs
    # and so cascade to their task trees
    op.add_column("runs", sa.Column("campaign_id", _ID, nullable=True))
    op.add_column("runs", sa.Column("campaign_index", sa.BigInteger, nullable=True))
    op.create_index("uq_runs_campaign_index", "runs", ["campaign_id", "campaign_index"], unique=True)


def downgrade() -> None:
    """Drop them."""
    op.drop_index("uq_runs_campaign_index", table_name="runs")
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("campaign_index")
        batch.drop_column("campaign_id")
    op.drop_table("campaigns")
