"""The model registry's pins, and the models each run used.

``model_pins``: one row per learning problem whose pin was ever set: ``name`` (primary
key), ``version`` (the pinned version; ``NULL`` once unpinned), ``pinned_at`` (when the
pin last changed) and ``change`` (a number that grows with every pin and unpin, across
all rows: the warm learned-function call's change token includes its maximum, so that
a pin or an unpin is seen at the next call). Unpinning keeps the row with ``version``
``NULL`` so that ``max(change)`` never goes back to a value a learned function has seen.

``runs.models``: the learned models a run's plans called (JSON: function, model,
version, how it was chosen -- pinned, newest or explicit -- and the number of calls);
``NULL`` for runs that called none and for every run stored before.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-23
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Create ``model_pins`` and add the nullable ``runs.models``."""
    op.create_table(
        "model_pins",
        sa.Column("name", sa.String, primary_key=True),
        sa.Column("version", sa.Integer, nullable=True),
        sa.Column("pinned_at", sa.DateTime, nullable=False),
        sa.Column("change", sa.BigInteger, nullable=False),
        sa.UniqueConstraint("change", name="uq_model_pins_change"),
    )
    # plain ADD COLUMN: a batch (table copy) on SQLite would drop runs and so cascade to
    # their task trees
    op.add_column("runs", sa.Column("models", sa.Text, nullable=True))


def downgrade() -> None:
    """Drop them."""
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("models")
    op.drop_table("model_pins")
