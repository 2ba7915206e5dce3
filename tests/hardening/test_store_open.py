"""Opening a store (issue 12, items 7, 8, 9 and 14a).

- Nothing is written before a store is accepted: every refusal (a foreign SQLite file, a
  store at an unknown newer or an older revision, a corrupt file, junk, an empty file, a
  locked store) leaves the directory byte for byte as it was, with no side file
  (``-wal``, ``-shm``, ``-journal``), for every command that opens a store.
- A locked store is called locked, never corrupt, and the wait is ``--lock-timeout`` /
  ``ROLL_LOCK_TIMEOUT``.
- Read commands work on read-only media and leave nothing behind there or on a writable
  disk; write commands and the creation of a new store on read-only media fail with one
  line that names the user's path (never an internal temporary file).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.hardening.helpers import Project, assert_user_error, counts, invoke, make_project

#: A lock timeout short enough for the tests, long enough to be measured.
WAIT = "0.3"


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(autouse=True)
def _no_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROLL_STORE", raising=False)
    monkeypatch.delenv("ROLL_LOCK_TIMEOUT", raising=False)


@pytest.fixture(scope="module")
def seeded(tmp_path_factory: pytest.TempPathFactory) -> Project:
    """A project with a WAL store of two collected runs (no side files left)."""
    p = make_project(tmp_path_factory.mktemp("store_open"))
    out = invoke(["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--runs", "2",
                  "--store", str(p.db), "--json"])
    assert out.exit_code == 0, out.output
    assert sorted(x.name for x in p.root.iterdir() if x.name.startswith(p.db.name)) == [p.db.name]
    assert _journal_mode(p.db) == "wal"
    return p


def _journal_mode(db: Path) -> str:
    """The journal mode in a file's header, read without opening it with SQLite."""
    header = db.read_bytes()[:20]
    return "wal" if header[18] == 2 and header[19] == 2 else "rollback"


def snapshot(d: Path) -> dict[str, str]:
    """Every file in ``d`` with the md5 of its content."""
    return {f.name: hashlib.md5(f.read_bytes()).hexdigest() for f in sorted(d.iterdir()) if f.is_file()}  # noqa: S324


def _copy_wal(src: Path, dst: Path) -> Path:
    shutil.copyfile(src, dst)
    return dst


def _copy_rollback(src: Path, dst: Path) -> Path:
    """A rollback-journal backup (``VACUUM INTO`` writes journal_mode=delete)."""
    with sqlite3.connect(f"file:{src}?mode=ro", uri=True) as c:
        c.execute("VACUUM INTO ?", (str(dst),))
    assert _journal_mode(dst) == "rollback"
    return dst


def _set_revision(db: Path, rev: str) -> Path:
    c = sqlite3.connect(db)
    try:
        c.execute("UPDATE alembic_version SET version_num = ?", (rev,))
        c.commit()
    finally:
        c.close()
    return db


def _store_at(db: Path, rev: str) -> Path:
    """A store at an older schema revision, made by the migrations (WAL mode)."""
    from roll_cli.store import migrate
    from roll_cli.store.engine import make_engine, parse_target

    eng = make_engine(parse_target(str(db)))
    try:
        migrate.upgrade(eng, rev)
    finally:
        eng.dispose()
    return db


def _foreign(db: Path, *, alembic: bool = False) -> Path:
    c = sqlite3.connect(db)
    try:
        c.execute("CREATE TABLE customers (id INTEGER PRIMARY KEY, name TEXT)")
        c.execute("INSERT INTO customers (name) VALUES ('ada')")
        if alembic:
            c.execute("CREATE TABLE alembic_version (version_num TEXT)")
            c.execute("INSERT INTO alembic_version VALUES ('abc123')")
        c.commit()
    finally:
        c.close()
    return db


def _corrupt(src: Path, dst: Path) -> Path:
    """A copy whose first page (the schema) is garbage after the 100-byte header."""
    data = bytearray(src.read_bytes())
    data[100:4096] = b"\xa5" * (4096 - 100)
    dst.write_bytes(bytes(data))
    return dst


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _empty_sqlite(db: Path) -> Path:
    c = sqlite3.connect(db)
    try:
        c.execute("PRAGMA user_version = 7")  # a one-page database without tables
    finally:
        c.close()
    return db


#: Refusal cases: name -> (builder(seeded store, directory) -> store file, whether a
#: creating command may legitimately initialize it, whether `store upgrade` accepts it).
CASES: dict[str, tuple[Callable[[Path, Path], Path], bool, bool]] = {
    "foreign-sqlite": (lambda s, d: _foreign(d / "x.db"), False, False),
    "foreign-alembic": (lambda s, d: _foreign(d / "x.db", alembic=True), False, False),
    "newer-rollback": (lambda s, d: _set_revision(_copy_rollback(s, d / "x.db"), "ffff0000"), False, False),
    "newer-wal": (lambda s, d: _set_revision(_copy_wal(s, d / "x.db"), "ffff0000"), False, False),
    "older-rollback": (lambda s, d: _copy_rollback(_store_at(d / "old.db", "0001"), d / "x.db"), False, True),
    "older-wal": (lambda s, d: _store_at(d / "x.db", "0001"), False, True),
    "corrupt": (lambda s, d: _corrupt(s, d / "x.db"), False, False),
    "junk": (lambda s, d: _write(d / "x.db", b"not a database\n" * 200), False, False),
    "empty-sqlite": (lambda s, d: _empty_sqlite(d / "x.db"), True, True),
    "zero-bytes": (lambda s, d: _write(d / "x.db", b""), True, True),
}


def _read_cmds() -> list[list[str]]:
    return [["store", "runs"], ["store", "show", "1"], ["store", "show", "exp:1"],
            ["store", "export", "-a", "navigation"], ["store", "stats"]]


def _write_cmds(p: Project) -> list[list[str]]:
    return [["store", "init"], ["store", "upgrade"], ["store", "prune", "--keep-last", "1"],
            ["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy"],
            ["run", str(p.plan), "--world", "toy"]]


# ----------------------------------------------------------------- item 8: refusals write nothing


@pytest.mark.parametrize("case", list(CASES))
def test_refused_store_is_left_byte_for_byte(seeded: Project, tmp_path: Path, case: str) -> None:
    """Every command refuses the store with one line and exit 2, and afterwards every file
    in the directory is as it was (md5) and no side file appeared."""
    build, creatable, upgradable = CASES[case]
    db = build(seeded.db, tmp_path)
    for suffix in ("", "-wal", "-shm"):  # the source of the older-rollback copy
        Path(f"{tmp_path / 'old.db'}{suffix}").unlink(missing_ok=True)
    before = snapshot(tmp_path)
    creating = (["store", "init"], ["store", "upgrade"], ["collect"], ["run"])
    cmds = _read_cmds()
    for cmd in _write_cmds(seeded):
        if creatable and any(cmd[:len(c)] == c for c in creating):
            continue  # an empty file holds no data: a creating command initializes it
        if upgradable and cmd[:2] == ["store", "upgrade"]:
            continue  # an older store is what upgrade is for
        cmds.append(cmd)
    for cmd in cmds:
        out = invoke([*cmd, "--store", str(db)])
        msg = assert_user_error(out, db)
        assert snapshot(tmp_path) == before, (case, cmd, msg)
        if case != "corrupt":
            assert "corrupt" not in msg, (case, cmd, msg)
    assert snapshot(tmp_path) == before


def test_rollback_backup_at_head_is_read_without_switching_its_journal(seeded: Project, tmp_path: Path) -> None:
    """An accepted rollback-journal backup stays one under read commands (its header is not
    switched to WAL, its md5 is unchanged); a write command then puts it in WAL mode."""
    db = _copy_rollback(seeded.db, tmp_path / "backup.db")
    before = snapshot(tmp_path)
    for cmd in _read_cmds():
        out = invoke([*cmd, "--store", str(db)])
        assert out.exit_code == 0, (cmd, out.output)
        assert snapshot(tmp_path) == before, cmd
    assert _journal_mode(db) == "rollback"
    out = invoke(["store", "prune", "--keep-last", "100", "--store", str(db)])
    assert out.exit_code == 0, out.output
    assert _journal_mode(db) == "wal"


def test_read_commands_leave_no_side_files_on_a_writable_disk(seeded: Project, tmp_path: Path) -> None:
    db = _copy_wal(seeded.db, tmp_path / "s.db")
    before = snapshot(tmp_path)
    for cmd in [*_read_cmds(), ["agenda", "--min-count", "1"], ["model", "--automaton", "navigation"]]:
        out = invoke([*cmd, "--store", str(db)])
        assert out.exit_code == 0, (cmd, out.output)
        assert snapshot(tmp_path) == before, cmd


# ------------------------------------------------------------------- item 7: locked is not corrupt


_HOLDER = """
import sqlite3, sys
c = sqlite3.connect(sys.argv[1], isolation_level=None)
if sys.argv[2] == "exclusive-mode":
    c.execute("PRAGMA locking_mode = EXCLUSIVE")
c.execute("BEGIN IMMEDIATE" if sys.argv[2] == "immediate" else "BEGIN EXCLUSIVE")
c.execute("SELECT count(*) FROM runs").fetchall()
print("locked", flush=True)
sys.stdin.read()  # hold the lock until the test closes our stdin
"""


class _Holder:
    """Another process holding a lock on a SQLite file until :meth:`release`."""

    def __init__(self, db: Path, how: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(db), how], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        assert self.proc.stdout.readline().strip() == "locked"

    def release(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            self.proc.wait(timeout=10)


@pytest.fixture
def holder() -> Iterator[Callable[[Path, str], _Holder]]:
    made: list[_Holder] = []

    def start(db: Path, how: str) -> _Holder:
        h = _Holder(db, how)
        made.append(h)
        return h

    yield start
    for h in made:
        if h.proc.poll() is None:
            h.proc.kill()
            h.proc.wait()


@pytest.mark.parametrize("how", ["rollback", "exclusive-mode"])
def test_locked_store_is_called_locked(seeded: Project, tmp_path: Path, how: str,
                                       holder: Callable[[Path, str], _Holder]) -> None:
    """While another process holds an exclusive lock (a rollback-journal file in ``BEGIN
    EXCLUSIVE``, or a WAL file in exclusive locking mode, which readers cannot share),
    every command says the store is locked, after --lock-timeout, and changes nothing."""
    if how == "rollback":
        db = _copy_rollback(seeded.db, tmp_path / "s.db")
        holder(db, "exclusive")
    else:
        db = _copy_wal(seeded.db, tmp_path / "s.db")
        holder(db, "exclusive-mode")
    before = snapshot(tmp_path)
    for cmd in [*_read_cmds(), *_write_cmds(seeded)]:
        t0 = time.monotonic()
        out = invoke([*cmd, "--store", str(db), "--lock-timeout", WAIT])
        took = time.monotonic() - t0
        msg = assert_user_error(out, db)
        assert "locked by another process" in msg and "corrupt" not in msg, (cmd, msg)
        assert f"{float(WAIT):g} s" in msg, msg
        assert took < 5, (cmd, took)
        assert snapshot(tmp_path) == before, cmd


def test_lock_timeout_from_the_environment(seeded: Project, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                           holder: Callable[[Path, str], _Holder]) -> None:
    db = _copy_rollback(seeded.db, tmp_path / "s.db")
    holder(db, "exclusive")
    monkeypatch.setenv("ROLL_LOCK_TIMEOUT", "0.2")
    t0 = time.monotonic()
    msg = assert_user_error(invoke(["store", "runs", "--store", str(db)]), db)
    assert "locked by another process" in msg and "0.2 s" in msg, msg
    assert time.monotonic() - t0 < 5


def test_lock_timeout_is_waited_for(seeded: Project, tmp_path: Path,
                                    holder: Callable[[Path, str], _Holder]) -> None:
    """A lock released within the timeout is waited for: the command then succeeds."""
    import threading

    db = _copy_rollback(seeded.db, tmp_path / "s.db")
    h = holder(db, "exclusive")
    timer = threading.Timer(1.0, h.release)
    timer.start()
    try:
        out = invoke(["store", "runs", "--store", str(db), "--lock-timeout", "20", "--json"])
    finally:
        timer.join()
    assert out.exit_code == 0, out.output
    assert len(json.loads(out.output)) == 2


def test_writer_gives_up_after_the_lock_timeout(seeded: Project, tmp_path: Path,
                                                holder: Callable[[Path, str], _Holder]) -> None:
    """Another writer holds the WAL store's write lock: readers go on reading, a collect
    gives up after --lock-timeout saying so, and nothing is written."""
    db = _copy_wal(seeded.db, tmp_path / "s.db")
    h = holder(db, "immediate")
    rows = counts(db)
    out = invoke(["store", "runs", "--store", str(db), "--lock-timeout", WAIT, "--json"])
    assert out.exit_code == 0, out.output
    t0 = time.monotonic()
    msg = assert_user_error(invoke(["collect", "--spec", str(seeded.spec), "--plan", str(seeded.plan), "--world",
                                    "toy", "--store", str(db), "--lock-timeout", WAIT]), db)
    assert "locked by another process" in msg and "corrupt" not in msg, msg
    assert time.monotonic() - t0 < 10
    h.release()
    assert counts(db) == rows


@pytest.mark.parametrize("bad", [["--lock-timeout=-1"], ["--lock-timeout", "nan"], ["--lock-timeout", "inf"]])
def test_bad_lock_timeout_is_one_line(seeded: Project, bad: list[str]) -> None:
    assert_user_error(invoke(["store", "runs", "--store", str(seeded.db), *bad]))


def test_bad_lock_timeout_env_is_one_line(seeded: Project, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROLL_LOCK_TIMEOUT", "soon")
    msg = assert_user_error(invoke(["store", "runs", "--store", str(seeded.db)]))
    assert "ROLL_LOCK_TIMEOUT" in msg


# ------------------------------------------------------------------- item 9: read-only media


@pytest.fixture
def media(tmp_path: Path) -> Iterator[Path]:
    """A small tmpfs, to be made read-only by :func:`_mount_ro` once the stores are on it.
    Read-only media are emulated by a mount because the tests run as root, whom
    permission bits do not stop (skipped where mounting is not permitted)."""
    mnt = tmp_path / "media"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(mnt)], capture_output=True,
                         text=True, check=False)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({res.stderr.strip()})")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _mount_ro(mnt: Path) -> None:
    subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True, capture_output=True)


def _wal_with_side_files(src: Path, dst: Path) -> Path:
    """A copy of a store taken while a writer had it open: the last commit (run 1's seed
    set to 99) is only in the ``-wal``, next to a ``-shm``."""
    work = dst.parent.parent / "work.db"
    shutil.copyfile(src, work)
    c = sqlite3.connect(work, isolation_level=None)
    try:
        c.execute("PRAGMA wal_autocheckpoint = 0")
        c.execute("UPDATE runs SET seed = 99 WHERE id = 1")
        for suffix in ("", "-wal", "-shm"):
            shutil.copyfile(f"{work}{suffix}", f"{dst}{suffix}")
    finally:
        c.close()
    assert Path(f"{dst}-wal").stat().st_size > 0
    return dst


def test_read_commands_work_on_read_only_media(seeded: Project, tmp_path: Path, media: Path) -> None:
    """A WAL store, a rollback-journal backup and a copy of a live store (with its -wal and
    -shm) on read-only media: every read command works and nothing appears there."""
    mnt = media
    stores = [_copy_wal(seeded.db, mnt / "wal.db"), _copy_rollback(seeded.db, mnt / "backup.db"),
              _wal_with_side_files(seeded.db, mnt / "live.db")]
    _mount_ro(mnt)
    before = snapshot(mnt)
    for db in stores:
        for cmd in [*_read_cmds(), ["agenda", "--min-count", "1"], ["model", "--automaton", "navigation"]]:
            out = invoke([*cmd, "--store", str(db)])
            assert out.exit_code == 0, (db.name, cmd, out.output)
            assert snapshot(mnt) == before, (db.name, cmd)
        out = invoke(["store", "export", "-a", "navigation", "--store", str(db), "--out",
                      str(tmp_path / f"{db.stem}.csv")])
        assert out.exit_code == 0, out.output
        assert len((tmp_path / f"{db.stem}.csv").read_text().splitlines()) == 13  # header + 12 activations
        shown = json.loads(invoke(["store", "show", "1", "--store", str(db), "--json"]).output)
        assert shown["run"]["seed"] == (99 if db.name == "live.db" else 0)  # the -wal's commit is read
    assert snapshot(mnt) == before


def test_writes_on_read_only_media_fail_clearly(seeded: Project, media: Path) -> None:
    """Write commands on a store on read-only media: one line saying so, nothing written."""
    mnt = media
    db = _copy_wal(seeded.db, mnt / "s.db")
    _mount_ro(mnt)
    before = snapshot(mnt)
    for cmd in _write_cmds(seeded):
        msg = assert_user_error(invoke([*cmd, "--store", str(db)]), db)
        assert "read-only" in msg and "corrupt" not in msg, (cmd, msg)
        assert snapshot(mnt) == before, cmd


def test_new_store_on_read_only_media_names_the_users_path(seeded: Project, media: Path) -> None:
    """Creating a new store on read-only media: one line naming the user's path (not the
    temporary ``.NAME.PID.creating`` file), nothing written."""
    mnt = media
    _mount_ro(mnt)
    before = snapshot(mnt)
    new = mnt / "new.db"
    for cmd in (["store", "init"], ["collect", "--spec", str(seeded.spec), "--plan", str(seeded.plan),
                                    "--world", "toy"]):
        msg = assert_user_error(invoke([*cmd, "--store", str(new)]), new)
        assert ".creating" not in msg and "not writable" in msg, msg
        assert snapshot(mnt) == before, cmd
