"""The store's tables (SQLAlchemy Core), as at the head migration.

A small, generic schema: no table per automaton or action, and values carry their kind
explicitly (:func:`roll_cli.core.values.encode_value`). The migrations in
``migrations/versions`` create exactly this; ``tests/store/test_migrations.py`` checks
that they agree.
"""

from __future__ import annotations

import sqlalchemy as sa

from roll_cli.store.types import Id, JSONText, UTCDateTime

metadata = sa.MetaData()

campaigns = sa.Table(  # 0007: a collect of --runs N with its parameters
    "campaigns",
    metadata,
    sa.Column("id", Id, primary_key=True),
    sa.Column("seed", sa.BigInteger, nullable=False),
    sa.Column("runs", sa.BigInteger, nullable=False),
    sa.Column("parameters", JSONText, nullable=False),  # plan, plan_file, specs, world, args
    sa.Column("created_at", UTCDateTime, nullable=False),
    sqlite_autoincrement=True,
)

runs = sa.Table(
    "runs",
    metadata,
    sa.Column("id", Id, primary_key=True),
    sa.Column("plan", sa.String, nullable=False),
    sa.Column("plan_file", sa.String),
    sa.Column("world", sa.String, nullable=False),
    sa.Column("seed", sa.BigInteger, nullable=False),
    sa.Column("args", JSONText),
    sa.Column("roll_version", sa.String, nullable=False),
    sa.Column("wall_start", UTCDateTime, nullable=False),
    sa.Column("wall_end", UTCDateTime),
    sa.Column("sim_time", sa.Float),
    sa.Column("ticks", sa.BigInteger),
    sa.Column("status", sa.String(16), nullable=False),
    sa.Column("failure_class", sa.String),
    sa.Column("failure_message", sa.Text),
    sa.Column("result", JSONText),
    sa.Column("listener_errors", JSONText),
    sa.Column("host", sa.String),  # 0002
    sa.Column("command", sa.String(32)),  # 0004: run, collect, evaluate, experiment
    sa.Column("tasks_dropped", UTCDateTime),  # 0005: when prune --drop-task-trees removed its tasks
    sa.Column("tick", sa.Float),  # 0006: the world's seconds per control tick
    sa.Column("sample_rates", JSONText),  # 0006: effective interval Hz by SPEC/AUTOMATON
    sa.Column("campaign_id", Id),  # 0007: campaigns.id (no FK: SQLite adds it only by a table copy)
    sa.Column("campaign_index", sa.BigInteger),  # 0007: run i of the campaign (seed = campaign seed + i)
    sa.Column("models", JSONText),  # 0008: the learned models its plans called (version, how chosen, calls)
    sa.Index("uq_runs_campaign_index", "campaign_id", "campaign_index", unique=True),  # exactly once
    sqlite_autoincrement=True,
)

tasks = sa.Table(
    "tasks",
    metadata,
    sa.Column("run_id", Id, sa.ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True),
    sa.Column("task_id", sa.BigInteger, primary_key=True, autoincrement=False),
    sa.Column("parent_id", sa.BigInteger),
    sa.Column("path", sa.Text, nullable=False),
    sa.Column("kind", sa.String(32), nullable=False),
    sa.Column("name", sa.String, nullable=False),
    sa.Column("label", sa.String),
    sa.Column("args", JSONText),
    sa.Column("status", sa.String(16), nullable=False),
    sa.Column("failure_class", sa.String),
    sa.Column("failure_message", sa.Text),
    sa.Column("t_begin", sa.Float, nullable=False),
    sa.Column("t_end", sa.Float),
    sa.Column("result", JSONText),
    sa.Column("locals", JSONText),  # a plan call's local variables at its end (revision 0003)
)

specs = sa.Table(
    "specs",
    metadata,
    sa.Column("id", Id, primary_key=True),
    sa.Column("kind", sa.String(32), nullable=False),
    sa.Column("name", sa.String, nullable=False),
    sa.Column("content_hash", sa.String(128), nullable=False),
    sa.Column("text", sa.Text, nullable=False),
    sa.Column("created_at", UTCDateTime, nullable=False),
    sa.UniqueConstraint("kind", "name", "content_hash", name="uq_specs_kind_name_hash"),
    sa.Index("ix_specs_hash", "content_hash"),
    sqlite_autoincrement=True,
)

experiences = sa.Table(
    "experiences",
    metadata,
    sa.Column("id", Id, primary_key=True),
    sa.Column("run_id", Id, sa.ForeignKey("runs.id", ondelete="CASCADE"), nullable=False),
    sa.Column("spec_id", Id, sa.ForeignKey("specs.id"), nullable=False),
    sa.Column("automaton", sa.String, nullable=False),
    sa.Column("parent_id", Id, sa.ForeignKey("experiences.id", ondelete="CASCADE")),
    sa.Column("occurrence", sa.Integer, nullable=False),
    sa.Column("task_id", sa.BigInteger),
    sa.Column("t_begin", sa.Float, nullable=False),
    sa.Column("t_end", sa.Float),
    sa.Column("duration", sa.Float),  # 0002, backfilled
    sa.Column("outcome", sa.String(16), nullable=False),
    sa.Column("failure_class", sa.String),
    sa.Column("collected_at", UTCDateTime, nullable=False),
    sa.Index("ix_experiences_automaton_spec", "automaton", "spec_id", "id"),
    sa.Index("ix_experiences_parent", "parent_id"),
    sa.Index("ix_experiences_run", "run_id"),
    sa.Index("ix_experiences_collected", "collected_at"),  # 0002
    sqlite_autoincrement=True,
)

data_values = sa.Table(
    "data_values",
    metadata,
    sa.Column("id", Id, primary_key=True),
    sa.Column("experience_id", Id, sa.ForeignKey("experiences.id", ondelete="CASCADE"), nullable=False),
    sa.Column("name", sa.String, nullable=False),
    sa.Column("event", sa.String(16), nullable=False),
    sa.Column("seq", sa.Integer, nullable=False),
    sa.Column("t", sa.Float, nullable=False),
    sa.Column("kind", sa.String(8), nullable=False),
    sa.Column("num", sa.Float),
    sa.Column("text", sa.Text),
    sa.Index("ix_data_values_experience", "experience_id"),
)

abstract_rows = sa.Table(
    "abstract_rows",
    metadata,
    sa.Column("id", Id, primary_key=True),
    sa.Column("abstraction", sa.String, nullable=False),
    sa.Column("content_hash", sa.String(128), nullable=False),
    sa.Column("source_id", sa.BigInteger, nullable=False),
    sa.Column("seq", sa.Integer, nullable=False),
    sa.Column("features", JSONText, nullable=False),
    sa.Column("collected_at", UTCDateTime, nullable=False),
    sa.UniqueConstraint("abstraction", "content_hash", "source_id", "seq", name="uq_abstract_rows_source"),
)

abstract_state = sa.Table(
    "abstract_state",
    metadata,
    sa.Column("abstraction", sa.String, primary_key=True),
    sa.Column("content_hash", sa.String(128), primary_key=True),
    sa.Column("watermark", sa.BigInteger, nullable=False),
)

models = sa.Table(
    "models",
    metadata,
    sa.Column("id", Id, primary_key=True),
    sa.Column("name", sa.String, nullable=False),
    sa.Column("version", sa.Integer, nullable=False),
    sa.Column("spec_hash", sa.String(128), nullable=False),
    sa.Column("code_hash", sa.String(128)),  # 0005: meta["code_hash"], backfilled
    sa.Column("metrics", JSONText),
    sa.Column("trained_on", JSONText),
    sa.Column("meta", JSONText),
    sa.Column("created_at", UTCDateTime, nullable=False),
    # last (0005): on SQLite the columns after a large blob are read through its overflow pages
    sa.Column("blob", sa.LargeBinary, nullable=False),
    sa.UniqueConstraint("name", "version", name="uq_models_name_version"),
    sa.Index("ix_models_name_code_version", "name", "code_hash", "version"),  # 0005
    sqlite_autoincrement=True,
)

model_pins = sa.Table(  # 0008: the registry's pins (roll models pin / unpin)
    "model_pins",
    metadata,
    sa.Column("name", sa.String, primary_key=True),
    sa.Column("version", sa.Integer),  # NULL: unpinned (the row stays, so max(change) never goes back)
    sa.Column("pinned_at", UTCDateTime, nullable=False),  # when the pin last changed
    sa.Column("change", sa.BigInteger, nullable=False),  # grows with every pin and unpin (the change token's)
    sa.UniqueConstraint("change", name="uq_model_pins_change"),  # orders concurrent pins (max + 1, retried)
)

evaluations = sa.Table(
    "evaluations",
    metadata,
    sa.Column("id", Id, primary_key=True),
    sa.Column("name", sa.String, nullable=False),
    sa.Column("run_id", Id, sa.ForeignKey("runs.id", ondelete="SET NULL")),
    sa.Column("rows", JSONText, nullable=False),
    sa.Column("created_at", UTCDateTime, nullable=False),
    sa.Column("meta", JSONText),  # what was scored: model versions, baselines, plan, seeds (0003)
    sqlite_autoincrement=True,
)

#: The tables whose presence marks a database as a roll store.
MARKER_TABLES = frozenset({"runs", "experiences", "data_values", "alembic_version"})
