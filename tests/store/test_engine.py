"""Opening stores: paths and URLs, foreign and corrupt files (never modified), servers."""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import pytest

from roll_cli.core.errors import StoreError
from roll_cli.store import open_store


def _snapshot(path: Path) -> tuple[bytes, int, list[str]]:
    return path.read_bytes(), path.stat().st_mtime_ns, sorted(p.name for p in path.parent.iterdir())


def _assert_refused_unchanged(path: Path, match: str) -> None:
    before = _snapshot(path)
    for create in (True, False):
        with pytest.raises(StoreError, match=match) as err:
            open_store(str(path), create=create)
        assert str(path) in str(err.value)
        with pytest.raises(StoreError, match=match):
            open_store(f"sqlite:///{path}", create=create)
    assert _snapshot(path) == before  # same bytes, same mtime, no -wal/-shm/-journal created


def test_text_file_is_refused_and_unchanged(tmp_path: Path) -> None:
    p = tmp_path / "notes.db"
    p.write_text("these are my notes, not a database\n" * 10)
    _assert_refused_unchanged(p, "not a SQLite database")


def test_random_binary_is_refused_and_unchanged(tmp_path: Path) -> None:
    p = tmp_path / "blob.db"
    p.write_bytes(os.urandom(8192))
    _assert_refused_unchanged(p, "not a SQLite database")


def test_corrupt_sqlite_is_refused_and_unchanged(tmp_path: Path) -> None:
    p = tmp_path / "broken.db"
    con = sqlite3.connect(p)
    con.execute("CREATE TABLE t (x)")
    con.executemany("INSERT INTO t VALUES (?)", [("x" * 500,)] * 50)
    con.commit()
    con.close()
    data = bytearray(p.read_bytes())
    data[100:4096] = os.urandom(4096 - 100)  # the schema page
    p.write_bytes(bytes(data))
    _assert_refused_unchanged(p, "corrupt|not a roll store")


@pytest.mark.parametrize("wal", [False, True])
def test_foreign_sqlite_is_refused_and_unchanged(tmp_path: Path, wal: bool) -> None:
    p = tmp_path / "other-app.sqlite"
    con = sqlite3.connect(p)
    if wal:
        con.execute("PRAGMA journal_mode=WAL")
    con.execute("CREATE TABLE customers (id INTEGER PRIMARY KEY, name TEXT)")
    con.execute("INSERT INTO customers (name) VALUES ('ada')")
    con.commit()
    con.close()
    _assert_refused_unchanged(p, "another application.*customers")


def test_directory_and_missing(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="directory"):
        open_store(str(tmp_path))
    missing = tmp_path / "deep" / "er" / "roll.db"
    with pytest.raises(StoreError, match="no store here"):
        open_store(str(missing), create=False)
    assert not missing.parent.exists()
    s = open_store(str(missing))  # creates parent dirs
    try:
        assert missing.exists() and s.revision()
        con = sqlite3.connect(missing)
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        con.close()
        with s.engine.connect() as c:
            assert c.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
            assert c.exec_driver_sql("PRAGMA busy_timeout").scalar() == 30000
    finally:
        s.close()
    open_store(str(missing), create=False).close()  # ours now: opens without create


def test_empty_file_is_initialized(tmp_path: Path) -> None:
    p = tmp_path / "empty.db"
    p.touch()
    with pytest.raises(StoreError, match="empty file"):
        open_store(str(p), create=False)
    open_store(str(p)).close()
    assert p.read_bytes().startswith(b"SQLite format 3\x00")


def test_bad_urls() -> None:
    with pytest.raises(StoreError, match="unsupported store backend"):
        open_store("mysql://u@h/db")
    with pytest.raises(StoreError, match="not a store URL"):
        open_store("::://")
    with pytest.raises(StoreError, match="empty"):
        open_store("  ")


def test_unreachable_postgres_is_a_clear_error() -> None:
    with pytest.raises(StoreError, match="cannot open store postgresql.*127.0.0.1:1"):
        open_store("postgresql+psycopg://nobody:secret@127.0.0.1:1/none")


def test_password_is_not_shown() -> None:
    with pytest.raises(StoreError) as err:
        open_store("postgresql+psycopg://nobody:hunter2@127.0.0.1:1/none")
    assert "hunter2" not in str(err.value)


def test_foreign_postgres_schema_is_refused(pg_url: str) -> None:
    import sqlalchemy as sa

    eng = sa.create_engine(pg_url)
    with eng.begin() as c:
        c.execute(sa.text("CREATE TABLE invoices (id int)"))
    with pytest.raises(StoreError, match="not a roll store.*invoices"):
        open_store(pg_url)
    with eng.connect() as c:
        assert sa.inspect(c).get_table_names() == ["invoices"]
    eng.dispose()


def test_uninitialized_postgres_without_create(pg_url: str) -> None:
    with pytest.raises(StoreError, match="not initialized"):
        open_store(pg_url, create=False)


def test_in_memory_sqlite() -> None:
    with open_store("sqlite://") as s:
        assert s.stats().runs == 0
