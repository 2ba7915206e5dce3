"""Opening a store: inspect before anything is written, create a new SQLite file
atomically, then check, create or upgrade the schema (see :func:`open_store`)."""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import sqlalchemy as sa

from roll_cli.core.errors import StoreError
from roll_cli.store import migrate
from roll_cli.store.base import driver_errors, first_line
from roll_cli.store.dialect import dialect_for
from roll_cli.store.engine import (
    FileState,
    Target,
    check_sqlite_integrity,
    inspect_sqlite_file,
    inspect_sqlite_store,
    is_lock_error,
    lock_timeout_s,
    locked_message,
    make_engine,
    parse_target,
    writable_here,
)
from roll_cli.store.repository import ExperienceStore
from roll_cli.store.schema import MARKER_TABLES


def open_store(url_or_path: str, *, create: bool = True, upgrade: bool = False,
               verify: bool = False, readonly: bool = False, lock_timeout: float | None = None) -> ExperienceStore:
    """Open (and with ``create``, initialize) an experience store.

    Nothing is written to a store before it is accepted: a SQLite file is first inspected
    strictly read-only (:func:`roll_cli.store.engine.inspect_sqlite_store`: header,
    tables, schema revision), and a foreign, damaged, locked or other-revision store is
    refused from there, left byte for byte as it was and without side files. Only then is
    an engine made.

    A *read* open (``readonly``: the commands that only look, ``roll store runs``,
    ``show``, ``export``, ``stats``, ``roll model``, ``agenda``, ``world show``) never
    writes: no journal-mode switch, ``query_only``, and on read-only media or in a
    read-only directory a ``mode=ro``/``immutable=1`` connection, so it works there and
    leaves no side file. A *write* open (the default) puts an accepted SQLite store in WAL
    mode, which a rollback-journal copy (``VACUUM INTO``) is then switched to.

    Args:
        url_or_path: A SQLite file path (parent directories are created) or a SQLAlchemy
            URL (``sqlite:///file.db``, ``postgresql+psycopg://user@host/db``).
        create: Give an empty or missing store the schema (all migrations).
        upgrade: Upgrade an older store's schema to this code's; without it an older
            store is refused (``roll store upgrade`` upgrades it).
        verify: Before anything else, check a SQLite file's integrity with ``PRAGMA
            quick_check`` (read-only; it reads the whole file, so only the ``roll store``
            administration commands ask for it). No effect on PostgreSQL.
        readonly: Open for reading only (implies neither ``create`` nor ``upgrade``).
        lock_timeout: Seconds to wait for another process's lock on a SQLite store
            (default 30); when it runs out the open or transaction fails with "locked by
            another process".

    Raises:
        StoreError: Missing (without ``create``), corrupt, foreign, unreachable, locked,
            older (without ``upgrade``) or newer than this code; damaged (with ``verify``);
            not writable (a write open on read-only media).
    """
    timeout = lock_timeout_s(lock_timeout)
    if readonly:
        create = upgrade = False
    target = parse_target(url_or_path)
    if target.path is None:
        return _open(target, create=create, upgrade=upgrade, readonly=readonly, lock_timeout=timeout)
    found = inspect_sqlite_store(target.path, lock_timeout=timeout)
    if found.state is FileState.OURS:
        assert found.revision is not None
        migrate.check_revision(found.revision, target.shown, upgrade=upgrade)
        if verify:
            check_sqlite_integrity(target.path, lock_timeout=timeout)
        if not readonly and not writable_here(target.path):
            raise StoreError("the store cannot be written here (the file or its directory is read-only); "
                             "commands that only read it (`roll store runs/show/export/stats`) work",
                             file=str(target.path))
        return _open(target, create=create, upgrade=upgrade, readonly=readonly, lock_timeout=timeout)
    if not create:
        what = "no store here" if found.state is FileState.MISSING else "an empty file, not an initialized store"
        raise StoreError(f"{what} (`roll store init` creates one)", file=str(target.path))
    created = False
    with _creation_lock(target.path):
        # again, under the lock: another process may have made it meanwhile
        if inspect_sqlite_file(target.path, lock_timeout=timeout) is not FileState.OURS:
            _create_atomically(target, lock_timeout=timeout)
            created = True
    store = _open(target, create=create, upgrade=upgrade, lock_timeout=timeout)
    if created:
        store.opened_at_revision = None  # it was new
    return store


def _create_atomically(target: Target, *, lock_timeout: float | None = None) -> None:
    """Initialize a new SQLite store under a temporary name in the same directory (schema,
    WAL mode), then move it into place: no process ever opens a half-made store file.
    Messages name the user's path, never the temporary one.

    It also keeps a POSIX rule from biting: closing *any* descriptor of a file drops all
    of the process's record locks on it, SQLite's included. The former creation lock
    (``flock`` on a descriptor of the store file, closed after the store was opened) did
    that, and a concurrent writer then lost its runs (found by the four-collector
    hardening test, about one run in six under load). Now no descriptor of the store
    file is opened or closed beside SQLite's own.
    """
    path = target.path
    assert path is not None
    tmp = path.with_name(f".{path.name}.{os.getpid()}.creating")
    for suffix in ("", "-wal", "-shm", "-journal"):
        Path(f"{tmp}{suffix}").unlink(missing_ok=True)
    try:
        _open(Target(target.url.set(database=str(tmp)), tmp, shown_as=path), create=True, upgrade=False,
              lock_timeout=lock_timeout).close()
        con = sqlite3.connect(tmp)
        try:  # fold the WAL into the file before it moves
            con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        finally:
            con.close()  # closed before the move: no descriptor of the file outlives this
        os.replace(tmp, path)  # atomic; only an empty file (or none) is replaced, under the lock
    except (OSError, sqlite3.Error) as exc:
        raise StoreError(f"cannot create the store: {getattr(exc, 'strerror', None) or exc}",
                         file=str(path)) from None
    finally:
        for suffix in ("", "-wal", "-shm", "-journal"):
            Path(f"{tmp}{suffix}").unlink(missing_ok=True)


@contextmanager
def _creation_lock(path: Path) -> Iterator[None]:
    """Serialize processes that create the same new SQLite store at once: an exclusive
    ``flock`` on the store's directory (the store file itself does not exist yet)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fh = os.open(path.parent, os.O_RDONLY)
    except OSError as exc:
        raise StoreError(f"cannot create the store: {exc.strerror or exc}", file=str(path)) from None
    try:
        if not writable_here(path):
            raise StoreError(f"cannot create the store: its directory {path.parent} is not writable "
                             "(read-only media or permissions)", file=str(path))
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            yield
            return
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
    finally:
        os.close(fh)


def _open(target: Target, *, create: bool, upgrade: bool, readonly: bool = False,
          lock_timeout: float | None = None) -> ExperienceStore:
    engine = make_engine(target, readonly=readonly, lock_timeout=lock_timeout)
    try:
        before = _prepare(engine, target, create=create, upgrade=upgrade, lock_timeout=lock_timeout)
    except BaseException:
        engine.dispose()
        raise
    return ExperienceStore(engine, target, before, readonly=readonly, lock_timeout=lock_timeout)


def _inspect(engine: sa.Engine, *, locked: bool = False) -> tuple[str | None, set[str]]:
    """The store's revision and table names.

    Two catalog reads: a concurrent creation can commit between them. With ``locked``
    (PostgreSQL), they run behind the migration lock, where no creation is in flight.
    """
    with engine.connect() as conn:
        if locked:
            with conn.begin():
                migrate.lock_for_migration(conn)
                names = set(migrate.table_names(conn))
                rev = migrate.current_revision(conn)
        else:
            names = set(migrate.table_names(conn))
            rev = migrate.current_revision(conn)
    return rev, names


def _prepare(engine: sa.Engine, target: Target, *, create: bool, upgrade: bool,
             lock_timeout: float | None = None) -> str | None:
    """Check (and create or upgrade) the schema; returns the revision found."""
    try:
        rev, names = _inspect(engine)
        if dialect_for(engine.dialect.name).recheck_catalog and (
                (rev is None and names) or (rev is not None and not MARKER_TABLES <= names)):
            # Another process may have committed a new schema between the two catalog
            # reads (found by the four-collector test, about one open in 30 under a
            # concurrent creation); look again behind the migration lock, which a creator
            # holds until it commits, so the two reads agree.
            rev, names = _inspect(engine, locked=True)
        if rev is None:
            if names:
                shown = ", ".join(sorted(names)[:6]) + (", ..." if len(names) > 6 else "")
                raise StoreError(f"store {target.shown}: not a roll store, the database holds other tables "
                                 f"({shown}); refusing to touch it")
            if not create:
                raise StoreError(f"store {target.shown} is not initialized (`roll store init` creates it)")
            migrate.upgrade(engine)
            return None
        if not MARKER_TABLES <= names:
            raise StoreError(f"store {target.shown}: not a roll store (an Alembic database of another application)")
        if migrate.check_revision(rev, target.shown, upgrade=upgrade):
            migrate.upgrade(engine)
        return rev
    except driver_errors() as exc:
        if is_lock_error(exc):
            raise StoreError(f"cannot open store {target.shown}: {locked_message(lock_timeout)}") from None
        raise StoreError(f"cannot open store {target.shown}: {first_line(exc)}") from None
