"""What differs between SQLite and PostgreSQL, behind one object per backend.

Everything else in the store is one code path: the schema, the queries (SQLAlchemy
Core) and the transactions. A :class:`StoreDialect` holds the rest:

- how experience ids are reserved so that they become visible in increasing order
  (:meth:`StoreDialect.allocate_ids`),
- how bulk rows are written (PostgreSQL: ``COPY``; SQLite: ``executemany``),
- the ``INSERT ... ON CONFLICT`` construct, the lock that serializes migrations,
- whether opening must look at the catalog twice (PostgreSQL's concurrent creation),
- the cheap "may anything have changed?" signal (:meth:`StoreDialect.change_probe`).

:func:`dialect_for` picks it by the SQLAlchemy dialect name.
"""

from __future__ import annotations

import threading
from typing import Any

import sqlalchemy as sa

#: Advisory lock key (PostgreSQL) that orders experience writers: id order = commit order.
PG_WRITE_LOCK = 0x726F6C6C  # "roll"
#: Advisory lock key (PostgreSQL) that serializes schema changes between processes.
PG_MIGRATION_LOCK = 0x524F4C4C  # "ROLL"
#: From this many rows on, PostgreSQL bulk inserts use COPY.
COPY_MIN_ROWS = 64


class StoreDialect:
    """The SQLite behaviour; :class:`PostgresDialect` overrides what differs."""

    name = "sqlite"
    #: Opening re-reads the catalog behind the migration lock when the two reads disagree.
    recheck_catalog = False

    def __init__(self) -> None:
        self._insert_sql: dict[tuple[str, tuple[str, ...]], str] = {}

    def allocate_ids(self, conn: sa.Connection, n: int) -> list[int]:
        """Reserve ``n`` experience ids no other writer can get (``n`` > 0).

        SQLite: the caller holds the write lock (``BEGIN IMMEDIATE``), so the next ids
        after the AUTOINCREMENT counter are ours.
        """
        top = conn.execute(sa.text(
            "SELECT max(coalesce((SELECT seq FROM sqlite_sequence WHERE name = 'experiences'), 0), "
            "coalesce((SELECT max(id) FROM experiences), 0))")).scalar_one()
        return list(range(int(top) + 1, int(top) + 1 + n))

    def compile_dialect(self, dialect: sa.Dialect) -> sa.Dialect:
        """The dialect positional INSERT statements are compiled for."""
        return dialect

    def insert_sql(self, dialect: sa.Dialect, table: sa.Table, cols: tuple[str, ...]) -> str:
        """The positional INSERT statement for ``cols`` of ``table``, compiled from Core
        once (then cached)."""
        key = (table.name, cols)
        sql = self._insert_sql.get(key)
        if sql is None:
            stmt = table.insert().values({c: sa.bindparam(c) for c in cols})
            compiled = stmt.compile(dialect=self.compile_dialect(dialect))
            if tuple(compiled.positiontup or ()) != cols:
                raise AssertionError(f"unexpected parameter order {compiled.positiontup} for {cols}")
            sql = self._insert_sql[key] = str(compiled)
        return sql

    def bulk_insert(self, conn: sa.Connection, table: sa.Table, cols: tuple[str, ...],
                    rows: list[tuple[Any, ...]]) -> None:
        """``executemany`` of positional rows (the hot path: no per-row parameter
        processing). The statement is compiled from the Core table, values are bound
        parameters."""
        conn.exec_driver_sql(self.insert_sql(conn.dialect, table, cols), rows)

    def insert(self) -> Any:
        """The dialect's ``insert`` construct (it has ``on_conflict_do_update``)."""
        from sqlalchemy.dialects.sqlite import insert

        return insert

    def lock_for_migration(self, conn: sa.Connection) -> None:
        """Serialize schema changes between processes (the caller holds a write
        transaction; on SQLite that is ``BEGIN IMMEDIATE``, which is the lock)."""

    def change_probe(self, engine: sa.Engine) -> ModelProbe | None:
        """The connection of the store's own that answers the questions asked before
        every learned-function call (:class:`ModelProbe`); ``None`` for an in-memory
        database, which no other connection can write (the store counts its own commits
        then, and asks through the pool).

        SQLite: its token is ``PRAGMA data_version``, which changes whenever *another*
        connection commits; this connection never writes, so to it every connection is
        another, this process's pooled ones included. No file is read (the WAL index is
        shared memory): a few microseconds.
        """
        if engine.url.database in (None, "", ":memory:"):
            return None
        raw = engine.raw_connection()
        driver = raw.driver_connection
        raw.detach()  # ours for good: never returned to the pool, never used for a write
        assert driver is not None
        return ModelProbe(driver, "PRAGMA data_version", (),
                          "SELECT max(version) FROM models WHERE name = ? AND code_hash = ?", prepare=False,
                          pinned_sql="SELECT version FROM model_pins WHERE name = ?")


class PostgresDialect(StoreDialect):
    """PostgreSQL: ids from the sequence under an advisory lock, ``COPY``, advisory
    migration lock, and a sequence read as the change signal."""

    name = "postgresql"
    recheck_catalog = True

    def allocate_ids(self, conn: sa.Connection, n: int) -> list[int]:
        """Reserve ``n`` ids from the table's sequence (one round trip, never rolled
        back, so ids are unique across concurrent transactions).

        Writers take ids in turn and hold the lock to their commit, so ids become
        visible in increasing order, as on SQLite: incremental readers (abstraction
        watermarks, ``after_id``) never skip an experience that commits late.
        """
        conn.execute(sa.text("SELECT pg_advisory_xact_lock(:k)"), {"k": PG_WRITE_LOCK})
        got = conn.execute(sa.text("SELECT nextval(pg_get_serial_sequence('experiences', 'id')) "
                                   "FROM generate_series(1, :n)"), {"n": n}).scalars().all()
        return sorted(int(i) for i in got)

    def compile_dialect(self, dialect: sa.Dialect) -> sa.Dialect:
        """psycopg's ``format`` paramstyle (positional ``%s``)."""
        from sqlalchemy.dialects.postgresql.psycopg import dialect as pg_dialect

        return pg_dialect(paramstyle="format")

    def bulk_insert(self, conn: sa.Connection, table: sa.Table, cols: tuple[str, ...],
                    rows: list[tuple[Any, ...]]) -> None:
        """From :data:`COPY_MIN_ROWS` rows on, ``COPY ... FROM STDIN`` (psycopg's row
        protocol: values never become SQL text), several times faster than
        ``executemany``."""
        if len(rows) < COPY_MIN_ROWS:
            super().bulk_insert(conn, table, cols, rows)
            return
        from psycopg import sql

        raw = conn.connection.driver_connection
        stmt = sql.SQL("COPY {} ({}) FROM STDIN").format(sql.Identifier(table.name),
                                                         sql.SQL(", ").join(map(sql.Identifier, cols)))
        with raw.cursor() as cur, cur.copy(stmt) as copy:  # type: ignore[union-attr]
            for r in rows:
                copy.write_row(r)

    def insert(self) -> Any:
        """PostgreSQL's ``insert`` construct."""
        from sqlalchemy.dialects.postgresql import insert

        return insert

    def lock_for_migration(self, conn: sa.Connection) -> None:
        """A transaction-scoped advisory lock, held to the commit."""
        conn.execute(sa.text("SELECT pg_advisory_xact_lock(:k)"), {"k": PG_MIGRATION_LOCK})

    def change_probe(self, engine: sa.Engine) -> ModelProbe | None:
        """A :class:`ModelProbe` on one autocommit connection of the store's own, whose
        token is the newest *committed* model row's id (``max(id)``, one probe of the
        primary key's index) times 2**32 plus the newest committed pin change number
        (``max(model_pins.change)``, one probe of its unique index, revision 0008): a save
        that commits always raises the first (prune never removes a model's newest
        version), a pin or an unpin the second (unpinning keeps its row, so it never goes
        back). Only model saves, pins and unpins change it. One round trip.

        Not the id sequence: a save takes its id at the INSERT, before it commits, so a
        token read in between would move while the version lookup still saw the old
        model, and after the commit the token would not move again (the new model missed
        until the next save)."""
        raw = engine.raw_connection()
        driver: Any = raw.driver_connection
        raw.detach()
        assert driver is not None
        driver.autocommit = True
        return ModelProbe(driver, "SELECT coalesce((SELECT max(id) FROM models), 0) * 4294967296 "
                                  "+ coalesce((SELECT max(change) FROM model_pins), 0)", (),
                          "SELECT max(version) FROM models WHERE name = %s AND code_hash = %s", prepare=True,
                          pinned_sql="SELECT version FROM model_pins WHERE name = %s")


class ModelProbe:
    """One driver connection of a store's own, outside the pool, that never writes: it
    answers :meth:`token` (has anything changed?), :meth:`latest_version` (the newest
    version of a model and code hash, one statement in autocommit, through the covering
    index) and :meth:`pinned_version` (the registry's pin, by primary key) without
    SQLAlchemy's per-transaction cost. Thread-safe (one lock)."""

    def __init__(self, driver: Any, token_sql: str, token_params: tuple[Any, ...], latest_sql: str, *,
                 prepare: bool, pinned_sql: str) -> None:
        self._driver = driver
        self._token_sql = token_sql
        self._token_params = token_params
        self._latest_sql = latest_sql
        self._pinned_sql = pinned_sql
        self._kw: dict[str, Any] = {"prepare": True} if prepare else {}
        self._lock = threading.Lock()

    def token(self) -> int:
        """The change signal's current value (0 before any model was saved, on PostgreSQL)."""
        with self._lock:
            value = self._driver.execute(self._token_sql, self._token_params, **self._kw).fetchone()[0]
        return 0 if value is None else int(value)

    def latest_version(self, name: str, code_hash: str) -> int | None:
        """``max(version)`` of model ``name`` with ``code_hash``, ``None`` if none."""
        with self._lock:
            value = self._driver.execute(self._latest_sql, (name, code_hash), **self._kw).fetchone()[0]
        return None if value is None else int(value)

    def pinned_version(self, name: str) -> int | None:
        """The pinned version of model ``name`` (``model_pins``), ``None`` if none."""
        with self._lock:
            row = self._driver.execute(self._pinned_sql, (name,), **self._kw).fetchone()
        return None if row is None or row[0] is None else int(row[0])

    def close(self) -> None:
        """Close the connection."""
        with self._lock:
            self._driver.close()


def dialect_for(name: str) -> StoreDialect:
    """A new store dialect for a SQLAlchemy dialect name (``sqlite`` or ``postgresql``);
    each store has its own (it caches compiled statements)."""
    return PostgresDialect() if name == "postgresql" else StoreDialect()
