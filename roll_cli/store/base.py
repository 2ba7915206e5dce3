"""The plumbing every part of :class:`~roll_cli.store.repository.ExperienceStore` shares:
the engine, the dialect, read and write transactions and their error messages, and the
joins the queries are made of (each written once here)."""

from __future__ import annotations

import socket
import sqlite3
import sys
from collections.abc import Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from datetime import UTC, datetime

import sqlalchemy as sa

from roll_cli.core.errors import StoreError
from roll_cli.store import migrate
from roll_cli.store.dialect import ModelProbe, StoreDialect, dialect_for
from roll_cli.store.engine import WRITE_OPTION, Target, is_lock_error, locked_message
from roll_cli.store.schema import data_values, experiences, specs

#: Ids per ``IN (...)`` list (well under SQLite's and PostgreSQL's parameter limits).
CHUNK = 500

#: Experiences with their spec (for its content hash): the join every experience read uses.
EXP_WITH_SPEC = experiences.join(specs, experiences.c.spec_id == specs.c.id)
#: Data values with their activation (for its automaton, spec and run).
DATA_WITH_EXP = data_values.join(experiences, data_values.c.experience_id == experiences.c.id)


def now() -> datetime:
    """The current wall time, UTC."""
    return datetime.now(UTC)


def chunks(ids: Sequence[int], n: int = CHUNK) -> Iterator[Sequence[int]]:
    """``ids`` in slices of ``n`` (for ``IN`` lists)."""
    for i in range(0, len(ids), n):
        yield ids[i:i + n]


def first_line(exc: BaseException) -> str:
    """The first line of a driver error, with a hint for a damaged SQLite file."""
    orig = getattr(exc, "orig", None) or exc
    text = str(orig).strip()
    line = text.splitlines()[0] if text else type(exc).__name__
    if isinstance(orig, sqlite3.DatabaseError) and ("disk image is malformed" in line or "not a database" in line):
        line += " (the SQLite file is damaged; `roll store stats` runs an integrity check)"
    return line


def driver_errors() -> tuple[type[BaseException], ...]:
    """The errors a store operation turns into :class:`StoreError`: SQLAlchemy's wrapped
    driver errors, and the drivers' own, raised where we use a driver cursor directly
    (``flatten``'s ``fetchall``, PostgreSQL's ``COPY``). psycopg is only named once it is
    imported (it is when a PostgreSQL store is open)."""
    errors: tuple[type[BaseException], ...] = (sa.exc.DBAPIError, sqlite3.Error)
    psycopg = sys.modules.get("psycopg")
    if psycopg is not None:
        errors += (psycopg.Error,)
    return errors


class StoreBase:
    """The engine, the dialect and the transactions (see ``ExperienceStore``)."""

    def __init__(self, engine: sa.Engine, target: Target, opened_at: str | None = None, *,
                 readonly: bool = False, lock_timeout: float | None = None) -> None:
        self.engine = engine
        self._target = target
        self._host = socket.gethostname()
        self._dialect: StoreDialect = dialect_for(engine.dialect.name)
        #: The schema revision the store had when it was opened (``None``: it was new).
        self.opened_at_revision = opened_at
        #: Opened for reading only (no write transaction is possible; see :func:`open_store`).
        self.readonly = readonly
        self._lock_timeout = lock_timeout
        #: The connection for the questions before each learned-function call (opened at
        #: the first, :meth:`ModelPart.change_token`); ``False``: an in-memory store.
        self._probe: ModelProbe | None | bool = None
        #: Write transactions this object committed (the change token of an in-memory store).
        self._own_writes = 0

    @property
    def url(self) -> str:
        """Where the store is (no password)."""
        return self._target.shown

    @property
    def backend(self) -> str:
        """``sqlite`` or ``postgresql``."""
        return self._target.backend

    def close(self) -> None:
        """Close all pooled connections (and the change-signal connection)."""
        probe, self._probe = self._probe, None
        if isinstance(probe, ModelProbe):
            probe.close()
        self.engine.dispose()

    def __repr__(self) -> str:
        return f"ExperienceStore({self.url!r})"

    def _fail(self, exc: BaseException) -> StoreError:
        """The one-line :class:`StoreError` for a driver error."""
        if is_lock_error(exc):
            return StoreError(f"store {self.url}: {locked_message(self._lock_timeout)}")
        return StoreError(f"store {self.url}: {first_line(exc)}")

    @contextmanager
    def _write(self, *, raise_integrity: bool = False) -> Iterator[sa.Connection]:
        """One write transaction (SQLite: ``BEGIN IMMEDIATE``).

        Args:
            raise_integrity: Let ``IntegrityError`` through (for callers that retry).
        """
        if self.readonly:
            raise StoreError(f"store {self.url} was opened for reading only; nothing was written")
        try:
            with self.engine.connect() as conn:
                conn.execution_options(**{WRITE_OPTION: True})
                with conn.begin():
                    yield conn
            self._own_writes += 1
        except sa.exc.IntegrityError as exc:
            if raise_integrity:
                raise
            raise StoreError(f"store {self.url}: the write breaks a constraint ({first_line(exc)}); "
                             "nothing was written") from None
        except driver_errors() as exc:
            raise self._fail(exc) from None

    @contextmanager
    def _read(self) -> Iterator[sa.Connection]:
        """One read transaction (a consistent snapshot).

        Raises:
            StoreError: Any database error of the reads inside it (e.g. "database disk
                image is malformed" from a damaged SQLite page), naming the store.
        """
        try:
            with self.engine.connect() as conn, conn.begin():
                yield conn
        except driver_errors() as exc:
            raise self._fail(exc) from None

    def reading(self) -> AbstractContextManager[sa.Connection]:
        """The public name of :meth:`_read`: one read transaction, for read-only views
        of the store that select in bulk on their own (``roll_cli.report``), with the
        store's error messages. Nothing may be written through it."""
        return self._read()

    def revision(self) -> str:
        """The schema's migration revision."""
        with self._read() as conn:
            rev = migrate.current_revision(conn)
        if rev is None:
            raise StoreError(f"store {self.url} has no schema version")
        return rev
