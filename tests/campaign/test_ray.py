"""Campaigns on a real local Ray cluster (started by the test, its folders in a temp dir
of its own) into a real PostgreSQL store: the stored experiences equal the in-process
ones value for value, and a Ray worker killed in the middle of a run leaves exactly N
runs, none twice, none lost.

Skipped without Ray unless ``ROLL_REQUIRE_RAY=1`` (CI sets it: then they fail)."""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from roll_cli.stages.campaign import wait_until
from tests.campaign.common import BASE, kill_session, local_ray, roll_json, run_rows, stored_values
from tests.campaign.common import import_ray as _ray

pytestmark = pytest.mark.timeout(400)




@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Any]:
    """A 2-CPU local Ray cluster for this module; shut down and its folder removed after."""
    with local_ray(2, "rr") as ray:
        yield ray


def test_ray_campaign_equals_the_in_process_one(ray_cluster: Any, pg_url: str, tmp_path: Path) -> None:
    out = roll_json(*BASE, "--runs", "6", "--seed", "5", "--executor", "ray", "--jobs", "2", "--store", pg_url)
    assert out["campaign"]["done"] == 6 and len(out["runs"]) == 6
    assert run_rows(pg_url) == [(1, i, 5 + i, "succeeded") for i in range(6)]
    one = str(tmp_path / "one.db")
    roll_json(*BASE, "--runs", "6", "--seed", "5", "--store", one)
    values = stored_values(pg_url)
    assert values and values == stored_values(one)


def _chunk_workers() -> list[int]:
    """Pids of Ray workers executing a chunk (Ray titles them ``ray::run_chunk``)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                cmd = Path(f"/proc/{d}/cmdline").read_bytes()
            except OSError:
                continue
            if cmd.startswith(b"ray::run_chunk"):
                out.append(int(d))
    return out


def test_a_killed_ray_worker_leaves_exactly_n_runs(ray_cluster: Any, pg_url: str) -> None:
    from roll_cli.store import open_store

    box: dict[str, Any] = {}

    def drive() -> None:
        try:
            box["out"] = roll_json(*BASE[:-3], "--args", "{n: 4}", "--no-trace", "--runs", "6",
                                   "--executor", "ray", "--jobs", "2", "--store", pg_url)
        except BaseException as exc:  # reported by the assertion below
            box["error"] = exc

    t = threading.Thread(target=drive, daemon=True)
    t.start()
    with open_store(pg_url, readonly=True) if wait_until(lambda: _has_store(pg_url), 120) else _nothing() as s:
        def running_in_a_worker() -> bool:
            cs = s.campaigns()
            return bool(cs) and cs[0].running >= 1 and bool(_chunk_workers())

        assert wait_until(running_in_a_worker, 200), box
        victim = _chunk_workers()[0]
        os.kill(victim, signal.SIGKILL)  # in the middle of a run: its RUNNING row stays
    t.join(300)
    assert not t.is_alive() and "error" not in box, box
    assert box["out"]["campaign"]["done"] == 6 and box["out"]["campaign"]["running"] == 0
    assert run_rows(pg_url) == [(1, i, i, "succeeded") for i in range(6)]  # none twice, none lost
    with open_store(pg_url, readonly=True) as s:
        assert s.campaign(1).missing == 0


def _has_store(url: str) -> bool:
    from roll_cli.store import open_store

    try:
        with open_store(url, readonly=True) as s:
            return bool(s.campaigns())
    except Exception:
        return False


def _nothing() -> Any:
    pytest.fail("the campaign never started")


def test_a_killed_ray_driver_is_resumed_with_exact_counts(pg_url: str) -> None:
    """The driver (and the local cluster it started) killed mid-campaign: --resume runs
    the rest, and every index is stored exactly once."""
    _ray()
    from tests.campaign.common import roll_process

    tmp = tempfile.mkdtemp(prefix="rk", dir="/tmp")
    env = {**os.environ, "ROLL_RAY_TMPDIR": tmp}
    env.pop("RAY_ADDRESS", None)
    p = roll_process(*BASE, "--runs", "8", "--executor", "ray", "--jobs", "2", "--store", pg_url, env=env)
    try:
        from roll_cli.store import open_store

        def some_done() -> bool:
            try:
                with open_store(pg_url, readonly=True) as s:
                    cs = s.campaigns()
                    return bool(cs) and cs[0].done >= 1
            except Exception:
                return False

        assert wait_until(some_done, 250), "no run done"
    finally:
        kill_session(p)  # the driver, its cluster and its workers
        shutil.rmtree(tmp, ignore_errors=True)
    before = roll_json("store", "campaigns", "--store", pg_url)[0]
    if before["done"] == 8:
        pytest.skip("the campaign finished before the kill")
    out = roll_json("collect", "--resume", "1", "--store", pg_url)
    assert len(out["runs"]) == 8 - before["done"]
    assert out["campaign"]["done"] == 8 and out["campaign"]["missing"] == 0
    assert run_rows(pg_url) == [(1, i, i, "succeeded") for i in range(8)]
