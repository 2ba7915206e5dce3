"""Engines for SQLite and PostgreSQL, and the inspection of a SQLite file before any write.

SQLite connections get WAL mode, a 30 s busy timeout and foreign keys on, set by an event
listener on every connection. Write transactions start with ``BEGIN IMMEDIATE`` (they take
the write lock at once, so two writers never dead-lock upgrading a read lock); read
transactions start with a plain ``BEGIN``.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any
from urllib.parse import quote

import sqlalchemy as sa
from sqlalchemy.engine import URL, make_url

from roll_cli.core.errors import StoreError
from roll_cli.store.schema import MARKER_TABLES

SQLITE_BUSY_TIMEOUT_S = 30.0
PG_CONNECT_TIMEOUT_S = 5
SQLITE_MAGIC = b"SQLite format 3\x00"
#: ``PRAGMA quick_check`` stops at this many complaints. One: it is the one shown, and
#: going on over a damaged b-tree can make SQLite give up with a bare "database disk
#: image is malformed" instead of naming the page.
QUICK_CHECK_ERRORS = 1
#: Execution option that makes a SQLite transaction ``BEGIN IMMEDIATE``.
WRITE_OPTION = "roll_write"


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

    @property
    def backend(self) -> str:
        """``sqlite`` or ``postgresql``."""
        return self.url.get_backend_name()

    @property
    def shown(self) -> str:
        """The location as shown in messages (no password)."""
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
        if url.drivername != "postgresql+psycopg":
            url = url.set(drivername="postgresql+psycopg")
        return Target(url, None)
    raise StoreError(f"unsupported store backend {backend!r} in {url.render_as_string(hide_password=True)}; "
                     "use a SQLite path or postgresql+psycopg://...")


def inspect_sqlite_file(path: Path) -> FileState:
    """Find out, strictly read-only, whether ``path`` is missing, empty or a roll store.

    The file is never modified and no journal, WAL or shared-memory file is created for
    it: the header is checked first, then the schema is read over a ``mode=ro`` (or, for
    a WAL file nobody has open, ``immutable=1``) connection.

    Raises:
        StoreError: The path is a directory, not a SQLite file, corrupt, or a SQLite
            database of another application.
    """
    if not path.exists():
        return FileState.MISSING
    if path.is_dir():
        raise StoreError("is a directory, not a store file", file=str(path))
    try:
        with path.open("rb") as fh:
            header = fh.read(100)
    except OSError as exc:
        raise StoreError(f"cannot read the store file: {exc.strerror or exc}", file=str(path)) from None
    if len(header) == 0:
        return FileState.EMPTY
    if len(header) < 100 or not header.startswith(SQLITE_MAGIC):
        raise StoreError("not a roll store: the file is not a SQLite database (refusing to touch it)",
                         file=str(path))
    try:
        con = _connect_read_only(path, header)
        try:
            names = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        finally:
            con.close()
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"not a readable roll store: the SQLite file is corrupt ({exc})", file=str(path)) from None
    if not names:
        return FileState.EMPTY
    if MARKER_TABLES <= names:
        return FileState.OURS
    shown = ", ".join(sorted(names)[:6]) + (", ..." if len(names) > 6 else "")
    raise StoreError(f"not a roll store: a SQLite database of another application (tables: {shown}); "
                     "refusing to touch it", file=str(path))


def _connect_read_only(path: Path, header: bytes) -> sqlite3.Connection:
    """A connection that cannot modify ``path`` or create side files for it: ``mode=ro``,
    or ``immutable=1`` for a WAL-mode file without ``-wal``/``-shm`` (nobody has it open)."""
    wal_mode = header[18] == 2 and header[19] == 2
    shm = path.with_name(path.name + "-shm")
    wal = path.with_name(path.name + "-wal")
    params = "mode=ro"
    if wal_mode and not shm.exists() and not wal.exists():
        params = "immutable=1"  # nobody has it open; read it without creating -shm/-wal
    uri = f"file:{quote(str(path))}?{params}"
    return sqlite3.connect(uri, uri=True, timeout=SQLITE_BUSY_TIMEOUT_S)


def check_sqlite_integrity(path: Path) -> None:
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
        con = _connect_read_only(path, header)
        try:
            rows = con.execute(f"PRAGMA quick_check({int(QUICK_CHECK_ERRORS)})").fetchall()
        finally:
            con.close()
    except sqlite3.DatabaseError as exc:  # too damaged to even walk: "database disk image is malformed"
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


def _sqlite_on_connect(dbapi_conn: Any, _record: Any) -> None:
    dbapi_conn.isolation_level = None  # we emit BEGIN ourselves (see _sqlite_on_begin)
    cur = dbapi_conn.cursor()
    cur.execute(f"PRAGMA busy_timeout = {int(SQLITE_BUSY_TIMEOUT_S * 1000)}")
    cur.execute("PRAGMA journal_mode = WAL")
    cur.execute("PRAGMA synchronous = NORMAL")
    cur.execute("PRAGMA foreign_keys = ON")
    cur.close()


def _sqlite_on_begin(conn: sa.Connection) -> None:
    if conn.get_execution_options().get(WRITE_OPTION):
        conn.exec_driver_sql("BEGIN IMMEDIATE")
    else:
        conn.exec_driver_sql("BEGIN")


def make_engine(target: Target) -> sa.Engine:
    """Create the engine for a parsed target (no connection is made yet)."""
    if target.backend == "sqlite":
        kwargs: dict[str, Any] = {"connect_args": {"timeout": SQLITE_BUSY_TIMEOUT_S}}
        if target.path is None:
            kwargs["poolclass"] = sa.StaticPool
            kwargs["connect_args"]["check_same_thread"] = False
        engine = sa.create_engine(target.url, **kwargs)
        sa.event.listen(engine, "connect", _sqlite_on_connect)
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
