"""Faults: ``kill -9`` at seeded random points of collect, abstract and learn; a full disk;
PostgreSQL going away in the middle of a collect. Afterwards the store is consistent,
nothing committed is lost, and the command can be rerun."""

from __future__ import annotations

import json
import random
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.hardening.consistency import check_consistent
from tests.hardening.helpers import Project, assert_clean_proc, make_project, roll_popen, roll_proc

RNG_SEED = 20261213
#: Experiences per run of the toy tour (n=3): six navigate tasks, and the robot-path trace
#: that `roll collect` records by default.
PER_RUN = 7


def _collect_args(p: Project, store: str, runs: int, seed: int = 0) -> list[str]:
    return ["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--runs", str(runs),
            "--seed", str(seed), "--store", store, "--json"]


def _kill_at(args: list[str], delay: float, cwd: Path) -> int:
    """Start ``roll ARGS``, SIGKILL it after ``delay`` seconds; return its exit status."""
    proc = roll_popen(args, cwd=cwd)
    try:
        proc.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    return proc.returncode


def _stats(store: str) -> dict[str, object]:
    res = roll_proc(["store", "stats", "--store", store, "--json"], timeout=60)
    assert_clean_proc(res)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def _kill_collect(p: Project, store: str, delays: list[float]) -> None:
    res = roll_proc(_collect_args(p, store, 3), cwd=p.root)
    assert res.returncode == 0, res.stderr
    before = check_consistent(store, per_run=PER_RUN)
    for i, delay in enumerate(delays):
        status = _kill_at(_collect_args(p, store, 400, seed=100 * (i + 1)), delay, p.root)
        after = check_consistent(store, per_run=PER_RUN)
        assert after.complete_runs >= before.complete_runs, "a committed run was lost"
        assert after.incomplete_runs <= before.incomplete_runs + 1
        assert status == -signal.SIGKILL or status == 0
        stats = _stats(store)
        assert stats["runs"] == after.complete_runs + after.incomplete_runs
        before = after
    res = roll_proc(_collect_args(p, store, 2, seed=7), cwd=p.root)
    assert res.returncode == 0, res.stderr
    final = check_consistent(store, per_run=PER_RUN)
    assert final.complete_runs == before.complete_runs + 2


@pytest.mark.timeout(240)
def test_kill_collect_sqlite(tmp_path: Path) -> None:
    rng = random.Random(RNG_SEED)
    p = make_project(tmp_path)
    _kill_collect(p, str(p.db), [rng.uniform(1.2, 3.5) for _ in range(2)])


@pytest.mark.timeout(240)
def test_kill_collect_postgres(tmp_path: Path, pg_url: str) -> None:
    rng = random.Random(RNG_SEED + 1)
    p = make_project(tmp_path)
    _kill_collect(p, pg_url, [rng.uniform(1.5, 4.0) for _ in range(2)])


@pytest.fixture(scope="module")
def big_store(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Project, Path]]:
    """A SQLite store with 150 toy runs (900 navigation experiences)."""
    root = tmp_path_factory.mktemp("big")
    p = make_project(root)
    res = roll_proc(_collect_args(p, str(p.db), 150), cwd=root)
    assert res.returncode == 0, res.stderr
    yield p, p.db


@pytest.mark.timeout(240)
@pytest.mark.parametrize("command", ["abstract", "learn"])
def test_kill_abstract_and_learn(command: str, big_store: tuple[Project, Path], tmp_path: Path) -> None:
    p0, template = big_store
    rng = random.Random(f"{RNG_SEED}-{command}")
    p = make_project(tmp_path)
    shutil.copy(template, p.db)
    spec = p.abstraction if command == "abstract" else p.learning
    args = [command, "--spec", str(spec), "--store", str(p.db), "--json"]
    start = check_consistent(str(p.db), per_run=PER_RUN)
    for _ in range(3):
        _kill_at(args, rng.uniform(0.6, 3.0), p.root)
        state = check_consistent(str(p.db), per_run=PER_RUN)
        assert state.complete_runs == start.complete_runs and state.experiences == start.experiences
        _stats(str(p.db))
    res = roll_proc(args, cwd=p.root)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    final = check_consistent(str(p.db), per_run=PER_RUN)
    # every succeeded navigation exactly once, however often the abstraction was cut off
    navigations = start.experiences - start.complete_runs  # each run also holds its robot-path trace
    assert navigations == 900
    assert final.abstract_rows == navigations
    if command == "abstract":
        assert out["total_rows"] == navigations
    else:
        assert out["training_rows"] == navigations
        # every stored model is whole: its blob loads with the trusted loader
        from sklearn.tree import DecisionTreeRegressor

        from roll_cli.learning import load_model
        from roll_cli.store import open_store

        with open_store(str(p.db)) as store:
            models = store.models("nav_time")
            assert [m.version for m in models] == list(range(len(models), 0, -1))
            for m in models:
                load_model(m.blob, DecisionTreeRegressor)


# --------------------------------------------------------------------------- disk full


@pytest.fixture
def small_fs(tmp_path: Path) -> Iterator[Path]:
    """A 2 MB tmpfs (needs root and mount permission; skipped otherwise)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True,
                         text=True, check=False)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({res.stderr.strip()}); "
                    "see test_sqlite_full_through_max_page_count")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _fill_until_full(p: Project, store: str) -> tuple[subprocess.CompletedProcess[str], int]:
    """Collect until the store cannot grow; returns the failing process and complete runs before."""
    res = roll_proc(_collect_args(p, store, 3), cwd=p.root)
    assert res.returncode == 0, res.stderr
    for i in range(40):
        before = check_consistent(store, per_run=PER_RUN).complete_runs
        res = roll_proc(_collect_args(p, store, 60, seed=1000 * (i + 1)), cwd=p.root, timeout=120)
        if res.returncode != 0:
            return res, before
    raise AssertionError("the store never filled up")


def _big_spec(p: Project) -> None:
    """Record a 100 Hz interval on each navigation so the store fills quickly."""
    p.spec.write_text(p.spec.read_text() + "    interval: {rate: 100, data: {v: fluent('robot-velocity'), "
                      "r: pose(fluent('robot'))}}\n")


@pytest.mark.timeout(240)
def test_disk_full(small_fs: Path, tmp_path: Path) -> None:
    p = make_project(tmp_path)
    _big_spec(p)
    store = str(small_fs / "roll.db")
    res, before = _fill_until_full(p, store)
    print(f"\n[fault] disk full: {res.stderr.strip()}")
    assert_clean_proc(res)
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith("error:") and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "full" in res.stderr.lower() or "space" in res.stderr.lower(), res.stderr
    after = check_consistent(store, per_run=PER_RUN)
    assert after.complete_runs >= before
    _stats(store)


@pytest.mark.timeout(240)
def test_sqlite_full_through_max_page_count(tmp_path: Path) -> None:
    """SQLite's own size limit (SQLITE_FULL) through the store: a clear error, exit 2,
    earlier runs intact. The limit is set on the connection the store uses via the
    ``sqlite:///`` URL's ``max_page_count`` pragma applied by a small wrapper script."""
    p = make_project(tmp_path)
    _big_spec(p)
    store = str(p.db)
    res = roll_proc(_collect_args(p, store, 3), cwd=p.root)
    assert res.returncode == 0, res.stderr
    before = check_consistent(store, per_run=PER_RUN).complete_runs
    script = tmp_path / "limited.py"
    script.write_text(
        "import sys\n"
        "import sqlalchemy as sa\n"
        "from sqlalchemy import event\n"
        "@event.listens_for(sa.engine.Engine, 'connect')\n"
        "def _limit(dbapi_conn, _rec):\n"
        "    if type(dbapi_conn).__module__.startswith('sqlite3'):\n"
        "        n = dbapi_conn.execute('PRAGMA page_count').fetchone()[0]\n"
        "        dbapi_conn.execute(f'PRAGMA max_page_count = {n + 20}')\n"
        "from roll_cli.cli.app import main\n"
        "sys.argv[0] = 'roll'\n"
        "main()\n")
    import sys

    res = subprocess.run([sys.executable, str(script), *_collect_args(p, store, 200, seed=500)], cwd=p.root,
                         capture_output=True, text=True, timeout=180, check=False)
    print(f"\n[fault] max_page_count: {res.stderr.strip()}")
    assert_clean_proc(res)
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    assert res.stderr.startswith("error:") and "full" in res.stderr.lower(), res.stderr
    after = check_consistent(store, per_run=PER_RUN)
    assert after.complete_runs >= before
    _stats(store)
    res = roll_proc(_collect_args(p, store, 1, seed=9), cwd=p.root)
    assert res.returncode == 0, res.stderr


# --------------------------------------------------------------------------- PostgreSQL goes away


class CuttableProxy:
    """A TCP proxy on 127.0.0.1 to the PostgreSQL server; :meth:`cut` closes every
    connection and stops listening (bounded: every thread is a daemon with timeouts)."""

    def __init__(self, target: tuple[str, int] = ("127.0.0.1", 5432)) -> None:
        self.target = target
        self.server = socket.create_server(("127.0.0.1", 0))
        self.server.settimeout(0.2)
        self.port = self.server.getsockname()[1]
        self.socks: list[socket.socket] = []
        self.lock = threading.Lock()
        self.open = True
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()

    def _accept(self) -> None:
        while self.open:
            try:
                client, _ = self.server.accept()
            except (TimeoutError, OSError):
                continue
            upstream = socket.create_connection(self.target, timeout=5)
            with self.lock:
                self.socks += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    def _pipe(self, src: socket.socket, dst: socket.socket) -> None:
        try:
            while True:
                data = src.recv(65536)
                if not data:
                    break
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

    def cut(self) -> None:
        self.open = False
        self.server.close()
        with self.lock:
            for s in self.socks:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                    s.close()
                except OSError:
                    pass


@pytest.mark.timeout(240)
def test_postgres_goes_away_mid_collect(tmp_path: Path, pg_url: str) -> None:
    p = make_project(tmp_path)
    res = roll_proc(_collect_args(p, pg_url, 2), cwd=p.root)
    assert res.returncode == 0, res.stderr
    before = check_consistent(pg_url, per_run=PER_RUN)
    proxy = CuttableProxy()
    via_proxy = pg_url.replace("127.0.0.1:5432", f"127.0.0.1:{proxy.port}")
    proc = roll_popen(_collect_args(p, via_proxy, 400, seed=50), cwd=p.root)
    # cut once at least one run went through the proxy and committed (polling, not a fixed
    # sleep, so a slow machine does not make the test flaky)
    deadline = time.monotonic() + 120
    while check_consistent(pg_url, per_run=PER_RUN).complete_runs <= before.complete_runs:
        assert proc.poll() is None, "collect ended before the cut"
        assert time.monotonic() < deadline, "no run committed through the proxy within 120 s"
        time.sleep(0.2)
    assert proc.poll() is None, "collect ended before the cut"
    proxy.cut()
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("collect hung after PostgreSQL went away")
    print(f"\n[fault] PostgreSQL cut: {err.strip()[-600:]}")
    assert "Traceback" not in err, err[-3000:]
    assert proc.returncode == 2, (proc.returncode, err[-2000:])
    assert err.startswith("error:") and len(err.strip().splitlines()) == 1, err
    after = check_consistent(pg_url, per_run=PER_RUN)
    print(f"[fault] PostgreSQL cut: complete runs {before.complete_runs} -> {after.complete_runs}, "
          f"incomplete {after.incomplete_runs}")
    assert after.complete_runs > before.complete_runs  # runs before the cut were committed
    assert after.incomplete_runs <= before.incomplete_runs + 1  # the cut one, rolled back
