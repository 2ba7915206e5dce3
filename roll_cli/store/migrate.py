"""Schema versions: Alembic migrations shipped in ``roll_cli/store/migrations``.

Migrations run inside one locked write transaction (SQLite ``BEGIN IMMEDIATE``;
PostgreSQL ``pg_advisory_xact_lock``), so two processes opening a new store at once
never both create it.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

import sqlalchemy as sa

from roll_cli.core.errors import StoreError
from roll_cli.store.dialect import dialect_for
from roll_cli.store.engine import WRITE_OPTION

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"


def _config() -> Any:
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    return cfg


@cache
def _script() -> Any:
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(_config())


def head_revision() -> str:
    """The newest revision this code knows."""
    head = _script().get_current_head()
    assert head is not None
    return str(head)


def known_revisions() -> list[str]:
    """All revisions this code knows, oldest first."""
    return [str(r.revision) for r in reversed(list(_script().walk_revisions()))]


def current_revision(conn: sa.Connection) -> str | None:
    """The revision a database is at, ``None`` when it has no version table."""
    if not sa.inspect(conn).has_table("alembic_version"):
        return None
    rows = conn.exec_driver_sql("SELECT version_num FROM alembic_version").all()
    if len(rows) != 1:
        raise StoreError(f"the store's alembic_version table holds {len(rows)} rows; expected one")
    return str(rows[0][0])


def table_names(conn: sa.Connection) -> list[str]:
    """The tables in the connection's database (its current schema on PostgreSQL)."""
    return list(sa.inspect(conn).get_table_names())


def is_known(revision: str) -> bool:
    """Whether this code knows ``revision``."""
    return revision in known_revisions()


def check_revision(rev: str, shown: str, *, upgrade: bool) -> bool:
    """Accept or refuse a store at schema revision ``rev`` (``shown`` names it).

    Returns:
        Whether the store needs migrations (an older store, with ``upgrade``).

    Raises:
        StoreError: ``rev`` is unknown to this code (newer), or older without ``upgrade``.
    """
    head = head_revision()
    if rev == head:
        return False
    if not is_known(rev):
        raise StoreError(f"store {shown} is at schema revision {rev}, newer than this roll "
                         f"(which knows up to {head}); upgrade roll")
    if not upgrade:
        raise StoreError(f"store {shown} is at schema revision {rev}, this roll needs {head}: "
                         f"run `roll store upgrade --store {shown}`")
    return True


def lock_for_migration(conn: sa.Connection) -> None:
    """Serialize schema changes between processes (the caller holds a write transaction;
    :meth:`~roll_cli.store.dialect.StoreDialect.lock_for_migration`)."""
    dialect_for(conn.dialect.name).lock_for_migration(conn)


def upgrade(engine: sa.Engine, target: str = "head") -> tuple[str | None, str]:
    """Apply migrations up to ``target`` in one locked transaction.

    Returns:
        The revision before and after.
    """
    from alembic import command

    with engine.connect() as conn:
        conn.execution_options(**{WRITE_OPTION: True})
        with conn.begin():
            lock_for_migration(conn)
            before = current_revision(conn)
            if before is not None and not is_known(before):
                raise StoreError(f"the store is at schema revision {before}, newer than this roll "
                                 f"(knows up to {head_revision()}); upgrade roll")
            cfg = _config()
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, target)
            after = current_revision(conn)
    assert after is not None
    return before, after
