"""The initial schema: runs, tasks, specs, experiences, data values, abstract rows, models,
evaluations.

Revision ID: 0001
Revises:
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

# Frozen copies of the column types as of this revision (never import the live schema).
Id = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
Ts = sa.DateTime(timezone=False)


def upgrade() -> None:
    """Create the tables."""
    op.create_table(
        "runs",
        sa.Column("id", Id, primary_key=True),
        sa.Column("plan", sa.String, nullable=False),
        sa.Column("plan_file", sa.String),
        sa.Column("world", sa.String, nullable=False),
        sa.Column("seed", sa.BigInteger, nullable=False),
        sa.Column("args", sa.Text),
        sa.Column("roll_version", sa.String, nullable=False),
        sa.Column("wall_start", Ts, nullable=False),
        sa.Column("wall_end", Ts),
        sa.Column("sim_time", sa.Float),
        sa.Column("ticks", sa.BigInteger),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("failure_class", sa.String),
        sa.Column("failure_message", sa.Text),
        sa.Column("result", sa.Text),
        sa.Column("listener_errors", sa.Text),
        sqlite_autoincrement=True,
    )
    op.create_table(
        "tasks",
        sa.Column("run_id", Id, sa.ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("task_id", sa.BigInteger, primary_key=True, autoincrement=False),
        sa.Column("parent_id", sa.BigInteger),
        sa.Column("path", sa.Text, nullable=False),
        sa.Column("kind", sa.String(32), nullable=False),
        sa.Column("name", sa.String, nullable=False),
        sa.Column("label", sa.String),
        sa.Column("args", sa.Text),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("failure_class", sa.String),
        sa.Column("failure_message", sa.Text),
        sa.Column("t_begin", sa.Float, nullable=False),
        sa.Column("t_end", sa.Float),
        sa.Column("result", sa.Text),
    )
    op.create_table(
        "specs",
        sa.Column("id", Id, primary_key=True),
        sa.Column("kind", sa.String(32), nullable=False),
        sa.Column("name", sa.String, nullable=False),
        sa.Column("content_hash", sa.String(128), nullable=False),
        sa.Column("text", sa.Text, nullable=False),
        sa.Column("created_at", Ts, nullable=False),
        sa.UniqueConstraint("kind", "name", "content_hash", name="uq_specs_kind_name_hash"),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_specs_hash", "specs", ["content_hash"])
    op.create_table(
        "experiences",
        sa.Column("id", Id, primary_key=True),
        sa.Column("run_id", Id, sa.ForeignKey("runs.id", ondelete="CASCADE"), nullable=False),
        sa.Column("spec_id", Id, sa.ForeignKey("specs.id"), nullable=False),
        sa.Column("automaton", sa.String, nullable=False),
        sa.Column("parent_id", Id, sa.ForeignKey("experiences.id", ondelete="CASCADE")),
        sa.Column("occurrence", sa.Integer, nullable=False),
        sa.Column("task_id", sa.BigInteger),
        sa.Column("t_begin", sa.Float, nullable=False),
        sa.Column("t_end", sa.Float),
        sa.Column("outcome", sa.String(16), nullable=False),
        sa.Column("failure_class", sa.String),
        sa.Column("collected_at", Ts, nullable=False),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_experiences_automaton_spec", "experiences", ["automaton", "spec_id", "id"])
    op.create_index("ix_experiences_parent", "experiences", ["parent_id"])
    op.create_index("ix_experiences_run", "experiences", ["run_id"])
    op.create_table(
        "data_values",
        sa.Column("id", Id, primary_key=True),
        sa.Column("experience_id", Id, sa.ForeignKey("experiences.id", ondelete="CASCADE"), nullable=False),
        sa.Column("name", sa.String, nullable=False),
        sa.Column("event", sa.String(16), nullable=False),
        sa.Column("seq", sa.Integer, nullable=False),
        sa.Column("t", sa.Float, nullable=False),
        sa.Column("kind", sa.String(8), nullable=False),
        sa.Column("num", sa.Float),
        sa.Column("text", sa.Text),
    )
    op.create_index("ix_data_values_experience", "data_values", ["experience_id"])
    op.create_table(
        "abstract_rows",
        sa.Column("id", Id, primary_key=True),
        sa.Column("abstraction", sa.String, nullable=False),
        sa.Column("content_hash", sa.String(128), nullable=False),
        sa.Column("source_id", sa.BigInteger, nullable=False),
        sa.Column("seq", sa.Integer, nullable=False),
        sa.Column("features", sa.Text, nullable=False),
        sa.Column("collected_at", Ts, nullable=False),
        sa.UniqueConstraint("abstraction", "content_hash", "source_id", "seq", name="uq_abstract_rows_source"),
    )
    op.create_table(
        "abstract_state",
        sa.Column("abstraction", sa.String, primary_key=True),
        sa.Column("content_hash", sa.String(128), primary_key=True),
        sa.Column("watermark", sa.BigInteger, nullable=False),
    )
    op.create_table(
        "models",
        sa.Column("id", Id, primary_key=True),
        sa.Column("name", sa.String, nullable=False),
        sa.Column("version", sa.Integer, nullable=False),
        sa.Column("spec_hash", sa.String(128), nullable=False),
        sa.Column("blob", sa.LargeBinary, nullable=False),
        sa.Column("metrics", sa.Text),
        sa.Column("trained_on", sa.Text),
        sa.Column("meta", sa.Text),
        sa.Column("created_at", Ts, nullable=False),
        sa.UniqueConstraint("name", "version", name="uq_models_name_version"),
        sqlite_autoincrement=True,
    )
    op.create_table(
        "evaluations",
        sa.Column("id", Id, primary_key=True),
        sa.Column("name", sa.String, nullable=False),
        sa.Column("run_id", Id, sa.ForeignKey("runs.id", ondelete="SET NULL")),
        sa.Column("rows", sa.Text, nullable=False),
        sa.Column("created_at", Ts, nullable=False),
        sqlite_autoincrement=True,
    )


def downgrade() -> None:
    """Drop everything."""
    for name in ("evaluations", "models", "abstract_state", "abstract_rows", "data_values", "experiences",
                 "specs", "tasks", "runs"):
        op.drop_table(name)
