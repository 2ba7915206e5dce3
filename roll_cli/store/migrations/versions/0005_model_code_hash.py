"""Make the newest model version of a code hash one index lookup, keep each model's
metadata apart from its blob, and record when a run's task tree was dropped.

``models.code_hash`` (backfilled from ``meta["code_hash"]``) with the index
``ix_models_name_code_version``: a learned function asks for ``max(version)`` of its
model and code hash without reading a row. On SQLite the table is rebuilt with ``blob``
as its last column: SQLite stores a row's columns in order and a large blob spills to
overflow pages, so every column after it (``metrics``, ``trained_on``, ``meta``,
``created_at``) was reached only by walking the blob's overflow chain -- listing the
versions of a model read every stored model. PostgreSQL keeps large values out of line
(TOAST) already; there only the column and index are added.

``runs.tasks_dropped``: when ``roll store prune --drop-task-trees`` removed the run's task
rows (its experiences stay); ``NULL`` for every run that still has its tree.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-18
"""

from __future__ import annotations

import json

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

_ORDER = ("id", "name", "version", "spec_hash", "code_hash", "metrics", "trained_on", "meta", "created_at", "blob")


def upgrade() -> None:
    """Add and backfill ``code_hash``, index it, and (SQLite) move ``blob`` last."""
    sqlite = op.get_bind().dialect.name == "sqlite"
    with op.batch_alter_table("models", recreate="always" if sqlite else "auto",
                              partial_reordering=[_ORDER] if sqlite else (),
                              table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.add_column(sa.Column("code_hash", sa.String(128)))
    conn = op.get_bind()
    models = sa.table("models", sa.column("id", sa.Integer), sa.column("meta", sa.Text),
                      sa.column("code_hash", sa.String))
    params = []
    for mid, meta in conn.execute(sa.select(models.c.id, models.c.meta)):
        try:
            code = json.loads(meta).get("code_hash") if meta else None
        except (ValueError, AttributeError):
            code = None
        if isinstance(code, str):
            params.append({"mid": int(mid), "code": code})
    if params:
        conn.execute(models.update().where(models.c.id == sa.bindparam("mid"))
                     .values(code_hash=sa.bindparam("code")), params)
    op.create_index("ix_models_name_code_version", "models", ["name", "code_hash", "version"])
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("tasks_dropped", sa.DateTime(timezone=False)))


def downgrade() -> None:
    """Drop the columns and the index (the blob stays last on SQLite: order is not schema)."""
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("tasks_dropped")
    op.drop_index("ix_models_name_code_version", table_name="models")
    with op.batch_alter_table("models", table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.drop_column("code_hash")
