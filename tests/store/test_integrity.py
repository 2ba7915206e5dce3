"""Damaged SQLite stores: the admin commands run ``PRAGMA quick_check`` and refuse them,
untouched; every database error of a read is a ``StoreError`` naming the store."""

from __future__ import annotations

import hashlib
import os
import random
import sqlite3
from datetime import UTC, datetime
from pathlib import Path

import pytest

from roll_cli.core.errors import StoreError
from roll_cli.store import open_store
from tests.store import factory
from tests.store.cli import roll_store as _roll

H = "e" * 64
PAGE = 4096


def _filled_store(path: Path, runs: int = 20) -> None:
    """A store of ``runs`` runs with 60 activations each, checkpointed into one file."""
    with open_store(str(path)) as s:
        sid = s.register_spec("experience", "kitchen", H, factory.SPEC_TEXT)
        for i in range(runs):
            rid = s.begin_run(factory.info(seed=i), datetime.now(UTC))
            s.finish_run(rid, factory.summary(), factory.tree(H, n_places=10, grips_per_place=5), {H: sid})
    con = sqlite3.connect(path)
    try:
        con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    finally:
        con.close()
    assert not path.with_name(path.name + "-wal").exists() or path.with_name(path.name + "-wal").stat().st_size == 0


def _leaf_pages(path: Path, table: str) -> list[int]:
    """1-based page numbers of a table's leaf pages (SQLite's dbstat)."""
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return [int(p) for (p,) in con.execute(
            "SELECT pageno FROM dbstat WHERE name = ? AND pagetype = 'leaf' ORDER BY pageno", (table,))]
    finally:
        con.close()


def _overwrite(path: Path, pages: list[int], seed: int = 3) -> None:
    """Overwrite whole 4 KiB pages (never page 1, the header and schema) with random bytes."""
    rnd = random.Random(seed)
    data = bytearray(path.read_bytes())
    for pg in pages:
        assert pg > 1
        data[(pg - 1) * PAGE:pg * PAGE] = rnd.randbytes(PAGE)
    path.write_bytes(bytes(data))


def _quick_check(path: Path) -> str:
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        row = str(con.execute("PRAGMA quick_check(1)").fetchone()[0])
        return next((ln for ln in row.splitlines() if not ln.startswith("***")), row)
    except sqlite3.DatabaseError as exc:
        return str(exc)
    finally:
        con.close()


def _md5(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def _side_files(path: Path) -> list[str]:
    return sorted(p.name for p in path.parent.iterdir())


@pytest.fixture
def damaged(tmp_path: Path) -> Path:
    """A store with two pages of ``data_values`` overwritten, beyond the header."""
    p = tmp_path / "roll.db"
    _filled_store(p)
    leaves = _leaf_pages(p, "data_values")
    assert len(leaves) > 10
    _overwrite(p, [leaves[len(leaves) // 3], leaves[2 * len(leaves) // 3]])
    assert _quick_check(p) != "ok"  # the file really is damaged
    return p


@pytest.mark.parametrize("cmd", [["init"], ["upgrade"], ["stats"], ["init", "--json"], ["upgrade", "--json"]])
def test_admin_commands_refuse_a_damaged_store_untouched(damaged: Path, cmd: list[str]) -> None:
    before, files = _md5(damaged), _side_files(damaged)
    mtime = damaged.stat().st_mtime_ns
    code, out, err = _roll(*cmd, "--store", str(damaged))
    assert code == 2, out
    assert "damaged" in err and str(damaged) in err and "Traceback" not in err
    assert "quick_check" not in out and "already initialized" not in out and "up to date" not in out
    assert _md5(damaged) == before and damaged.stat().st_mtime_ns == mtime
    assert _side_files(damaged) == files  # no -wal/-shm/-journal appeared


def test_verify_names_sqlites_first_complaint(damaged: Path) -> None:
    first = _quick_check(damaged)
    with pytest.raises(StoreError) as err:
        open_store(str(damaged), create=True, upgrade=True, verify=True)
    assert err.value.file == str(damaged) and first in str(err.value) and "***" not in str(err.value)


def test_sound_store_passes_the_check(tmp_path: Path) -> None:
    p = tmp_path / "ok.db"
    _filled_store(p, runs=2)
    for cmd in (["init"], ["upgrade"], ["stats", "--json"]):
        code, _, err = _roll(*cmd, "--store", str(p))
        assert code == 0, err


def test_reads_of_damaged_pages_are_store_errors(tmp_path: Path) -> None:
    """Reads that hit a damaged page (also through the driver cursors ``flatten`` uses
    directly) exit 2 with a message naming the store, never a traceback."""
    p = tmp_path / "roll.db"
    _filled_store(p)
    # The newest experience rows: `flatten` streams them by id through a driver cursor
    # (its first rows come through SQLAlchemy, the damaged ones from the raw fetchall).
    leaves = _leaf_pages(p, "experiences")
    _overwrite(p, leaves[-2:], seed=5)
    before = _md5(p)
    for cmd in (["export", "-a", "place/grip"], ["export", "-a", "place", "-f", "jsonl"]):
        code, _, err = _roll(*cmd, "--store", str(p))
        assert code == 2 and str(p) in err and "malformed" in err and "Traceback" not in err, err
    with open_store(str(p), create=False) as s, pytest.raises(StoreError, match="malformed") as exc:
        s.flatten("place/grip")
    assert str(p) in str(exc.value)
    assert _md5(p) == before


def test_postgres_store_is_not_affected_by_verify(pg_url: str) -> None:
    with open_store(pg_url, verify=True) as s:
        assert s.revision()
    code, _, err = _roll("stats", "--store", pg_url)
    assert code == 0, err


def test_missing_and_empty_files_pass_the_check(tmp_path: Path) -> None:
    from roll_cli.store.engine import check_sqlite_integrity

    check_sqlite_integrity(tmp_path / "none.db")
    (tmp_path / "empty.db").write_bytes(b"")
    check_sqlite_integrity(tmp_path / "empty.db")
    assert not (tmp_path / "none.db").exists() and os.path.getsize(tmp_path / "empty.db") == 0
