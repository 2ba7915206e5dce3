"""Record the rates a run was sampled at: the world's tick and each automaton's
effective interval rate.

``runs.tick``: the world's seconds per control tick. ``runs.sample_rates``: the interval
rate, in Hz, each automaton with interval data was sampled at in the run, by
``SPEC/AUTOMATON`` -- the rate its spec asks for, at most one sample per tick (a spec
asking 20 Hz in a world that ticks every 0.1 s was sampled at 10 Hz). Both ``NULL`` for
runs stored before (not recorded; not backfilled, since the tick of an old run is not
known exactly).

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-18
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Add the two nullable columns to ``runs``."""
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("tick", sa.Float))
        batch.add_column(sa.Column("sample_rates", sa.Text))


def downgrade() -> None:
    """Drop them."""
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("sample_rates")
        batch.drop_column("tick")
