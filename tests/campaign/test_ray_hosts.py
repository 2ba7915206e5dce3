"""Ray campaigns, on a real local Ray cluster (started by the test, its folders in a
temp dir of its own): a SQLite store is written by Ray workers of this machine and
refused, before anything is written, when a node is on another host (one machine here:
that node list is faked on the real cluster, nothing else); the summary after a killed
Ray worker counts every run the store holds; roll's own cluster keeps its folders in a
private (0700) folder of this user's.

Skipped without Ray unless ``ROLL_REQUIRE_RAY=1`` (CI sets it: then they fail)."""

from __future__ import annotations

import os
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from roll_cli.stages.campaign import wait_until
from tests.campaign.common import BASE, kill_session, local_ray, roll, roll_json, roll_process, run_rows
from tests.campaign.test_ray import _chunk_workers, _has_store, _ray

pytestmark = pytest.mark.timeout(400)


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Any]:
    """A 2-CPU local Ray cluster for this module; shut down and its folder removed after."""
    with local_ray(2, "rh") as ray:
        yield ray


def _campaigns(db: Path) -> int:
    from roll_cli.store import open_store

    if not db.exists():
        return 0
    with open_store(str(db), readonly=True) as s:
        return len(s.campaigns())


def test_a_sqlite_store_takes_the_workers_of_this_machine(ray_cluster: Any, tmp_path: Path) -> None:
    db = str(tmp_path / "here.db")
    out = roll_json(*BASE, "--runs", "4", "--executor", "ray", "--jobs", "2", "--store", db)
    assert out["campaign"]["done"] == 4
    assert run_rows(db) == [(1, i, i, "succeeded") for i in range(4)]


@pytest.mark.parametrize("extra_node", [True, False], ids=["a-node-elsewhere", "the-one-node-elsewhere"])
def test_a_sqlite_store_refuses_a_node_on_another_host(ray_cluster: Any, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch, extra_node: bool) -> None:
    real = ray_cluster.nodes()
    assert real and all(n["Alive"] for n in real)
    other = {**real[0], "NodeManagerAddress": "203.0.113.5", "NodeID": "f" * 56}  # TEST-NET-3: never this host
    monkeypatch.setattr(ray_cluster, "nodes", lambda: [*real, other] if extra_node else [other])
    db = tmp_path / "s.db"
    assert roll("store", "init", "--store", str(db))[0] == 0
    code, out, err = roll(*BASE, "--runs", "2", "--executor", "ray", "--jobs", "2", "--store", str(db))
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("error: a SQLite store cannot be written by Ray workers on another host "
                               "(203.0.113.5;")
    assert _campaigns(db) == 0 and run_rows(str(db)) == []  # refused before the campaign was created


def test_the_summary_after_killed_ray_workers_counts_every_stored_run(ray_cluster: Any, pg_url: str) -> None:
    """Both chunks' workers killed once each stored a run: the retries skip those runs,
    and the summary reads them back from the store."""
    from roll_cli.store import open_store

    box: dict[str, Any] = {}
    runs = 6
    NAVS = 8  # noqa: N806 -- long runs (about 1 s each), so the kill lands while both chunks still run

    def drive() -> None:
        try:
            box["out"] = roll_json(*BASE[:-3], "--args", f"{{n: {NAVS}}}", "--no-trace", "--runs", str(runs),
                                   "--executor", "ray", "--jobs", "2", "--store", pg_url)
        except BaseException as exc:  # reported by the assertion below
            box["error"] = exc

    t = threading.Thread(target=drive, daemon=True)
    t.start()
    assert wait_until(lambda: _has_store(pg_url), 120), box
    with open_store(pg_url, readonly=True) as s:
        def both_stored_one() -> bool:
            indices = {r[1] for r in run_rows(pg_url) if r[3] == "succeeded"}
            return bool(indices & {0, 1, 2}) and bool(indices & {3, 4, 5}) and len(_chunk_workers()) == 2

        assert wait_until(lambda: both_stored_one() or "out" in box, 250), box
        if "out" in box:  # the campaign outran the observer (a slow poll on a loaded machine)
            pytest.skip("the campaign finished before both chunks were seen running")
        before = s.campaign(1).done
        for victim in _chunk_workers():
            os.kill(victim, signal.SIGKILL)
    t.join(300)
    assert not t.is_alive() and "error" not in box, box
    out = box["out"]
    if before == runs:
        pytest.skip("the campaign finished before the kill")
    assert out["campaign"]["done"] == runs
    assert sorted(r["run_id"] for r in out["runs"]) == sorted(_run_ids(pg_url))  # every stored run, once
    assert [r["status"] for r in out["runs"]] == ["succeeded"] * runs
    assert out["experiences"] == {"navigation": NAVS * runs}
    assert all(r["experiences"] == NAVS and r["task_count"] > 0 for r in out["runs"])


def _run_ids(url: str) -> list[int]:
    import sqlalchemy as sa

    from tests.campaign.common import engine

    eng = engine(url)
    try:
        with eng.connect() as c:
            return [int(i) for (i,) in c.execute(sa.text("SELECT id FROM runs"))]
    finally:
        eng.dispose()


def test_rolls_own_cluster_keeps_its_folder_private(tmp_path: Path) -> None:
    """roll starts the cluster (no RAY_ADDRESS): its folder under $TMPDIR is 0700 and
    Ray's own (world-writable) folder is inside it; a folder of someone else's is refused."""
    _ray()
    base = Path(tempfile.mkdtemp(prefix="rt", dir="/tmp"))  # short: Ray's socket paths
    try:
        env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "ROLL_RAY_TMPDIR")}
        env["TMPDIR"] = str(base)
        db = str(tmp_path / "own.db")
        p = roll_process(*BASE, "--runs", "2", "--executor", "ray", "--jobs", "2", "--store", db, "--json", env=env)
        try:
            _, err = p.communicate(timeout=300)
        finally:
            if p.poll() is None:
                kill_session(p)
        assert p.returncode == 0, err
        folder = base / f"roll-ray-{os.getuid()}"
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700
        assert (folder / "ray").is_dir()
        assert run_rows(db) == [(1, 0, 0, "succeeded"), (1, 1, 1, "succeeded")]
    finally:
        shutil.rmtree(base, ignore_errors=True)


def test_a_ray_folder_of_someone_else_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from roll_cli.core.errors import RollError
    from roll_cli.stages.campaign import ray_folder

    theirs = tmp_path / "theirs"
    theirs.mkdir()
    if os.getuid() != 0:
        pytest.skip("making a folder of another user's needs root")
    os.chown(theirs, 65534, 65534)
    monkeypatch.setenv("ROLL_RAY_TMPDIR", str(theirs))
    with pytest.raises(RollError, match="Ray's folder must be a folder of this user's"):
        ray_folder()
    link = tmp_path / "link"
    link.symlink_to(tmp_path)
    monkeypatch.setenv("ROLL_RAY_TMPDIR", str(link))
    with pytest.raises(RollError, match="not someone else's or a link"):
        ray_folder()
    monkeypatch.delenv("ROLL_RAY_TMPDIR")
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile as tf

    monkeypatch.setattr(tf, "tempdir", None)
    wide = tmp_path / f"roll-ray-{os.getuid()}"
    wide.mkdir(mode=0o777)
    wide.chmod(0o777)
    assert ray_folder() == wide / "ray" and stat.S_IMODE(wide.stat().st_mode) == 0o700
