"""Engines for SQLite and PostgreSQL, and the inspection of a SQLite file before any write.

A SQLite file is first inspected strictly read-only (:func:`inspect_sqlite_store`: its
header, tables and schema revision, over a ``mode=ro`` or ``immutable=1`` connection); only
a store that is accepted gets an engine. Engines come in two kinds (:func:`make_engine`):

- a *write* engine: every connection gets WAL mode, the lock timeout as busy timeout and
  foreign keys on. Write transactions start with ``BEGIN IMMEDIATE`` (they take the write
  lock at once, so two writers never dead-lock upgrading a read lock); read transactions
  with a plain ``BEGIN``.
- a *read* engine: no pragma that writes (the journal mode is left as it is) and
  ``query_only``. Where SQLite can create and remove its side files (the file and its
  directory are writable) it opens the file normally, and the last connection to close
  removes the ``-wal``/``-shm`` it made; elsewhere (read-only media or directory) it opens
  ``mode=ro``, or ``immutable=1`` for a WAL file without side files, which no writer can
  then exist for (a writer must create a ``-wal`` next to it).

The lock timeout (default :data:`SQLITE_BUSY_TIMEOUT_S`) is how long a SQLite connection
waits for another process's lock before the open or the transaction fails with
"locked by another process" (never "corrupt").
"""

from __future__ import annotations

import math
import os
import sqlite3
import stat
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any
from urllib.parse import quote

import sqlalchemy as sa
from sqlalchemy.engine import URL, make_url

from roll_cli.core.errors import StoreError
from roll_cli.store.schema import MARKER_TABLES

#: The default lock timeout: how long a SQLite connection waits for another process's lock.
SQLITE_BUSY_TIMEOUT_S = 30.0
PG_CONNECT_TIMEOUT_S = 5
SQLITE_MAGIC = b"SQLite format 3\x00"
#: ``PRAGMA quick_check`` stops at this many complaints. One: it is the one shown, and
#: going on over a damaged b-tree can make SQLite give up with a bare "database disk
#: image is malformed" instead of naming the page.
QUICK_CHECK_ERRORS = 1
#: Execution option that makes a SQLite transaction ``BEGIN IMMEDIATE``.
WRITE_OPTION = "roll_write"
#: SQLite's primary result codes (``sqlite_errorcode & 0xff``) that mean another
#: connection holds a lock (SQLITE_BUSY, SQLITE_LOCKED), and real damage (SQLITE_CORRUPT,
#: SQLITE_NOTADB).
_SQLITE_LOCK_CODES = frozenset({5, 6})
_SQLITE_DAMAGE_CODES = frozenset({11, 26})


def lock_timeout_s(value: float | None) -> float:
    """The lock timeout to use: ``value`` in seconds, or the default for ``None``.

    Raises:
        StoreError: ``value`` is negative or not a finite number.
    """
    if value is None:
        return SQLITE_BUSY_TIMEOUT_S
    try:
        t = float(value)
    except (TypeError, ValueError):
        raise StoreError(f"the lock timeout must be a number of seconds, not {value!r}") from None
    if not math.isfinite(t) or t < 0:
        raise StoreError(f"the lock timeout must be a finite number of seconds >= 0, not {value!r}")
    return t


def is_lock_error(exc: BaseException) -> bool:
    """Whether a (possibly SQLAlchemy-wrapped) driver error means that another process
    holds the SQLite store's lock and the lock timeout ran out."""
    orig = getattr(exc, "orig", None) or exc
    code = getattr(orig, "sqlite_errorcode", None)
    if isinstance(code, int):
        return (code & 0xFF) in _SQLITE_LOCK_CODES
    return isinstance(orig, sqlite3.OperationalError) and "database is locked" in str(orig)


def locked_message(lock_timeout: float | None) -> str:
    """What a user is told when a SQLite store stays locked by another process."""
    t = lock_timeout_s(lock_timeout)
    return (f"the store is locked by another process (gave up after waiting {t:g} s; wait longer with "
            "--lock-timeout SECONDS or ROLL_LOCK_TIMEOUT); nothing was changed")


def sqlite_problem(exc: sqlite3.Error, lock_timeout: float | None) -> str:
    """A SQLite error met while reading a store file, in words: locked, corrupt (real
    damage only) or unreadable."""
    if is_lock_error(exc):
        return locked_message(lock_timeout)
    code = getattr(exc, "sqlite_errorcode", None)
    if isinstance(code, int) and (code & 0xFF) in _SQLITE_DAMAGE_CODES:
        return f"not a readable roll store: the SQLite file is corrupt ({exc})"
    return f"cannot read the store file ({exc})"


class FileState(StrEnum):
    """What a SQLite path holds before we open it."""

    MISSING = "missing"
    EMPTY = "empty"  # a zero-byte file or a SQLite database without tables
    OURS = "ours"


@dataclass(frozen=True, slots=True)
class Target:
    """A parsed store location."""

    url: URL
    path: Path | None  # the SQLite file, None for PostgreSQL and in-memory SQLite
    #: The path messages name instead of ``path`` (a new store's temporary file is
    #: shown as the user's path).
    shown_as: Path | None = None

    @property
    def backend(self) -> str:
        """``sqlite`` or ``postgresql``."""
        return self.url.get_backend_name()

    @property
    def shown(self) -> str:
        """The location as shown in messages (no password)."""
        if self.shown_as is not None:
            return str(self.shown_as)
        if self.path is not None:
            return str(self.path)
        return self.url.render_as_string(hide_password=True)


def parse_target(url_or_path: str) -> Target:
    """Parse a bare path (a SQLite file) or a SQLAlchemy URL."""
    if not url_or_path or not url_or_path.strip():
        raise StoreError("no store given (an empty path or URL)")
    if "://" not in url_or_path:
        path = Path(url_or_path).expanduser().resolve()
        return Target(URL.create("sqlite", database=str(path)), path)
    try:
        url = make_url(url_or_path)
    except Exception as exc:  # sqlalchemy.exc.ArgumentError and friends
        raise StoreError(f"not a store URL: {url_or_path!r} ({exc})") from None
    backend = url.get_backend_name()
    if backend == "sqlite":
        if url.drivername not in ("sqlite", "sqlite+pysqlite"):
            raise StoreError(f"unsupported SQLite driver {url.drivername!r}; use sqlite:///path")
        db = url.database
        if not db or db == ":memory:":
            return Target(url, None)
        path = Path(db).expanduser().resolve()
        return Target(url.set(database=str(path)), path)
    if backend == "postgresql":
        import importlib.util

        if importlib.util.find_spec("psycopg") is None:  # an optional dependency (the postgres extra)
            raise StoreError("a PostgreSQL store needs psycopg, which is not installed: "
                             "pip install 'roll-cli[postgres]'")
        if url.drivername != "postgresql+psycopg":
            url = url.set(drivername="postgresql+psycopg")
        return Target(url, None)
    raise StoreError(f"unsupported store backend {backend!r} in {url.render_as_string(hide_password=True)}; "
                     "use a SQLite path or postgresql+psycopg://...")


@dataclass(frozen=True, slots=True)
class Inspection:
    """What :func:`inspect_sqlite_store` found."""

    state: FileState
    revision: str | None = None  # the schema revision of a roll store (``OURS``)


def inspect_sqlite_file(path: Path, *, lock_timeout: float | None = None) -> FileState:
    """:func:`inspect_sqlite_store`'s state of ``path``."""
    return inspect_sqlite_store(path, lock_timeout=lock_timeout).state


def inspect_sqlite_store(path: Path, *, lock_timeout: float | None = None) -> Inspection:
    """Find out, strictly read-only, whether ``path`` is missing, empty or a roll store,
    and a roll store's schema revision.

    The file is never modified and no journal, WAL or shared-memory file is created for
    it: the header is checked first, then the schema is read over a ``mode=ro`` (or, for
    a WAL file nobody has open, ``immutable=1``) connection. So a store that is then
    refused (foreign, damaged, at another revision) is left exactly as it was.

    Raises:
        StoreError: The path is a directory, not a SQLite file, corrupt, locked by
            another process for longer than ``lock_timeout``, unreadable, or a SQLite
            database of another application.
    """
    try:
        st = os.stat(path)  # follows symlinks; never opens (a FIFO would block)
    except FileNotFoundError:
        return Inspection(FileState.MISSING)
    except OSError as exc:
        raise StoreError(f"cannot read the store file: {exc.strerror or exc}", file=str(path)) from None
    if stat.S_ISDIR(st.st_mode):
        raise StoreError("is a directory, not a store file", file=str(path))
    if not stat.S_ISREG(st.st_mode):
        raise StoreError("is not a regular file (a FIFO, a device or a socket), not a store file", file=str(path))
    try:
        with path.open("rb") as fh:
            header = fh.read(100)
    except OSError as exc:
        raise StoreError(f"cannot read the store file: {exc.strerror or exc}", file=str(path)) from None
    if len(header) == 0:
        return Inspection(FileState.EMPTY)
    if len(header) < 100 or not header.startswith(SQLITE_MAGIC):
        raise StoreError("not a roll store: the file is not a SQLite database (refusing to touch it)",
                         file=str(path))
    versions: list[Any] = []
    try:
        con = _connect_read_only(path, header, lock_timeout)
        try:
            names = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if MARKER_TABLES <= names:
                versions = con.execute("SELECT version_num FROM alembic_version").fetchall()
        finally:
            con.close()
    except sqlite3.DatabaseError as exc:
        raise StoreError(sqlite_problem(exc, lock_timeout), file=str(path)) from None
    if not names:
        return Inspection(FileState.EMPTY)
    if MARKER_TABLES <= names:
        if len(versions) != 1:
            raise StoreError(f"the store's alembic_version table holds {len(versions)} rows; expected one "
                             "(refusing to touch it)", file=str(path))
        return Inspection(FileState.OURS, str(versions[0][0]))
    shown = ", ".join(sorted(names)[:6]) + (", ..." if len(names) > 6 else "")
    raise StoreError(f"not a roll store: a SQLite database of another application (tables: {shown}); "
                     "refusing to touch it", file=str(path))


def _wal_header(header: bytes) -> bool:
    """Whether a SQLite header says WAL mode (file format read and write versions 2)."""
    return len(header) >= 20 and header[18] == 2 and header[19] == 2


def _no_side_files(path: Path) -> bool:
    return not Path(f"{path}-wal").exists() and not Path(f"{path}-shm").exists()


def _connect_read_only(path: Path, header: bytes, lock_timeout: float | None = None) -> sqlite3.Connection:
    """A connection that cannot modify ``path`` or create side files for it: ``mode=ro``,
    or ``immutable=1`` for a WAL-mode file without ``-wal``/``-shm`` (nobody has it open)."""
    params = "mode=ro"
    if _wal_header(header) and _no_side_files(path):
        params = "immutable=1"  # nobody has it open; read it without creating -shm/-wal
    uri = f"file:{quote(str(path))}?{params}"
    return sqlite3.connect(uri, uri=True, timeout=lock_timeout_s(lock_timeout))


def writable_here(path: Path) -> bool:
    """Whether SQLite can write ``path`` and create its side files next to it: the
    directory (and the file, if it exists) are writable. False on read-only media even
    for root (``access`` answers ``EROFS``)."""
    if not os.access(path.parent, os.W_OK | os.X_OK):
        return False
    return not path.exists() or os.access(path, os.W_OK)


def read_only_uri(path: Path) -> str | None:
    """The URI of a read engine's connections to ``path``, or ``None`` to open it normally.

    ``None`` where SQLite can create and remove its own side files (:func:`writable_here`):
    a normal connection takes part in the locking of live writers, and the last one to
    close removes the ``-wal``/``-shm`` it created. Elsewhere no writer can exist (it would
    need to create a ``-wal`` or ``-journal`` next to the file), so ``immutable=1`` is safe
    for a WAL file without side files; with side files (copied along, or left by a
    crashed writer), ``mode=ro`` reads them.
    """
    if writable_here(path):
        return None
    try:
        with path.open("rb") as fh:
            header = fh.read(100)
    except OSError:
        header = b""
    params = "immutable=1" if _wal_header(header) and _no_side_files(path) else "mode=ro"
    return f"file:{quote(str(path))}?{params}"


def check_sqlite_integrity(path: Path, *, lock_timeout: float | None = None) -> None:
    """Run ``PRAGMA quick_check`` on a SQLite store file, strictly read-only.

    ``quick_check`` reads every page of the file (b-tree structure, record formats, free
    list), so its cost grows with the store; ``roll store init``, ``upgrade`` and ``stats``
    run it, ordinary opens (``roll run``, ``collect``, ...) do not (see ``docs/store.md``).
    A missing or zero-byte file passes (there is nothing to damage).

    Raises:
        StoreError: The file is damaged, naming it and SQLite's first complaint.
    """
    try:
        with path.open("rb") as fh:
            header = fh.read(100)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise StoreError(f"cannot read the store file: {exc.strerror or exc}", file=str(path)) from None
    if not header:
        return
    try:
        con = _connect_read_only(path, header, lock_timeout)
        try:
            rows = con.execute(f"PRAGMA quick_check({int(QUICK_CHECK_ERRORS)})").fetchall()
        finally:
            con.close()
    except sqlite3.DatabaseError as exc:  # too damaged to even walk: "database disk image is malformed"
        if is_lock_error(exc):
            raise StoreError(locked_message(lock_timeout), file=str(path)) from None
        complaint = str(exc) or type(exc).__name__
    else:
        complaints = [str(r[0]) for r in rows if r and r[0] != "ok"]
        if not complaints:
            return
        # e.g. "*** in database main ***\nPage 122: btreeInitPage() returns error code 11"
        lines = [ln.strip() for ln in complaints[0].splitlines() if ln.strip() and not ln.startswith("***")]
        complaint = "; ".join(lines) or complaints[0].strip()
    raise StoreError(f"the store file is damaged (SQLite integrity check: {complaint}); refusing to use it, "
                     "nothing was changed (restore a backup, or recover the rows with the sqlite3 shell's "
                     "`.recover`)", file=str(path))


def _sqlite_on_connect(lock_timeout: float, *, readonly: bool) -> Any:
    """The connect listener of a SQLite engine. A read engine's issues no pragma that
    writes (above all not ``journal_mode``, which rewrites the header of a rollback-journal
    file) and turns ``query_only`` on; a write engine's sets WAL mode (it only ever runs on
    a store that was accepted, or one being created)."""
    ms = int(lock_timeout * 1000)

    def on_connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # we emit BEGIN ourselves (see _sqlite_on_begin)
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA busy_timeout = {ms}")
        if readonly:
            cur.execute("PRAGMA query_only = ON")
        else:
            cur.execute("PRAGMA journal_mode = WAL")
            cur.execute("PRAGMA synchronous = NORMAL")
        cur.execute("PRAGMA foreign_keys = ON")
        cur.close()

    return on_connect


def _sqlite_on_begin(conn: sa.Connection) -> None:
    if conn.get_execution_options().get(WRITE_OPTION):
        conn.exec_driver_sql("BEGIN IMMEDIATE")
    else:
        conn.exec_driver_sql("BEGIN")


def make_engine(target: Target, *, readonly: bool = False, lock_timeout: float | None = None) -> sa.Engine:
    """Create the engine for a parsed target (no connection is made yet).

    Args:
        target: The store.
        readonly: A read engine (see the module's docstring): for SQLite, no pragma that
            writes, ``query_only``, and ``mode=ro``/``immutable=1`` where SQLite could not
            remove its side files again.
        lock_timeout: Seconds a SQLite connection waits for another process's lock
            (default :data:`SQLITE_BUSY_TIMEOUT_S`).
    """
    if target.backend == "sqlite":
        timeout = lock_timeout_s(lock_timeout)
        kwargs: dict[str, Any] = {"connect_args": {"timeout": timeout}}
        if target.path is None:
            kwargs["poolclass"] = sa.StaticPool
            kwargs["connect_args"]["check_same_thread"] = False
        elif readonly:
            uri = read_only_uri(target.path)
            if uri is not None:
                kwargs["creator"] = lambda: sqlite3.connect(uri, uri=True, timeout=timeout,
                                                            check_same_thread=False)
        engine = sa.create_engine(target.url, **kwargs)
        sa.event.listen(engine, "connect", _sqlite_on_connect(timeout, readonly=readonly))
        sa.event.listen(engine, "begin", _sqlite_on_begin)
        return engine
    try:
        return sa.create_engine(target.url, connect_args={"connect_timeout": PG_CONNECT_TIMEOUT_S},
                                pool_pre_ping=True)
    except Exception as exc:  # missing driver, bad URL arguments
        raise StoreError(f"cannot use store {target.shown}: {exc}") from None


#: Byte of a WAL-mode database's ``-shm`` file on which every open SQLite connection
#: holds a shared POSIX lock for as long as it is open (the unix VFS's "DMS" lock:
#: ``UNIX_SHM_BASE`` 120 + ``SQLITE_SHM_NLOCK`` 8).
_SHM_DMS_BYTE = 128


def remove_if_unused(path: Path) -> bool:
    """Delete a SQLite store file (with its side files) that no other process has open.

    The stages call it for a store their failed command created and never wrote to. A
    second process may have opened the new file meanwhile: deleting it then would let
    that process commit runs into an unlinked file, lost without an error. Every open
    connection of a WAL-mode database holds a shared lock on one byte of its ``-shm``
    file, so this takes an exclusive lock on that byte first: if it cannot, someone has
    the store open and it is kept. While the lock is held a newcomer cannot connect
    (it gets "database is locked", a clear error, not a silent loss).

    Returns:
        True if the files were removed.
    """
    import fcntl
    import os

    shm = Path(f"{path}-shm")
    fd = None
    try:
        if shm.exists():
            fd = os.open(shm, os.O_RDWR)
            try:
                fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB, 1, _SHM_DMS_BYTE)
            except OSError:
                return False  # another connection is open
        for suffix in ("", "-wal", "-journal", "-shm"):
            Path(f"{path}{suffix}").unlink(missing_ok=True)
        return True
    except OSError:
        return False
    finally:
        if fd is not None:
            os.close(fd)
