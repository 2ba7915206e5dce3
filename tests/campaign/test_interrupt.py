"""A campaign on the local executor that stops early really stops: Ctrl-C (SIGINT to
the driver) or a dead worker process terminates the running workers and starts no
pending chunk, so nothing commits after the driver's "interrupted" line, and it exits at
once; under ``--json`` the campaign id, its counts and the resume command are printed on
stdout as the error object of every command.

"Nothing commits after the line", precisely: let ``N0`` be the campaign's done count
read just before the SIGINT, ``N1`` the count once the driver has exited (it prints the
line after its workers are terminated and waited for, then exits), and ``N2`` the count
3 s later. Then ``N2 == N1`` (no worker outlived the driver), and ``N1 - N0`` is at most
two runs per worker (runs that were finishing when the signal came, while the driver
noticed it: it polls every 0.25 s); no process of the campaign is left."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from roll_cli.stages.campaign import wait_until
from tests.campaign.common import BASE, _session, kill_session, roll_json, roll_process, run_rows

pytestmark = pytest.mark.timeout(400)

RUNS = 80
JOBS = 2


def _done(db: str) -> int:
    from roll_cli.store import open_store

    try:
        with open_store(db, readonly=True) as s:
            cs = s.campaigns()
            return cs[0].done if cs else 0
    except Exception:
        return 0


def _counts(db: str) -> tuple[int, int]:
    from roll_cli.store import open_store

    try:
        with open_store(db, readonly=True) as s:
            cs = s.campaigns()
            return (cs[0].done, cs[0].running) if cs else (0, 0)
    except Exception:
        return (0, 0)


def _pool_workers(driver: int) -> list[int]:
    """The pool's worker processes: children of the forkserver (itself a child of the driver)."""
    out = []
    for pid in _session(driver):
        try:
            ppid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[1])
        except (OSError, ValueError):
            continue
        if pid != driver and ppid != driver:
            out.append(pid)
    return out


def test_ctrl_c_stops_running_workers_and_nothing_commits_after_interrupted(tmp_path: Path) -> None:
    db = str(tmp_path / "i.db")
    p = roll_process(*BASE, "--runs", str(RUNS), "--jobs", str(JOBS), "--store", db, "--json")
    try:
        assert wait_until(lambda: Path(db).exists() and _done(db) >= 2, 250), "no run done"
        n0 = _done(db)
        t0 = time.monotonic()
        os.kill(p.pid, signal.SIGINT)  # the driver only: it stops its workers itself
        out, err = p.communicate(timeout=120)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            kill_session(p)
    n1 = _done(db)
    if p.returncode == 0:
        pytest.skip("the campaign finished before the interrupt")
    assert p.returncode == 130, err
    assert took < 10, f"the driver took {took:.1f} s to exit after SIGINT"
    assert wait_until(lambda: not _session(p.pid), 5), f"processes outlived the driver: {_session(p.pid)}"
    time.sleep(3)
    n2 = _done(db)
    assert n2 == n1, f"{n2 - n1} run(s) committed after the driver exited"
    assert n1 - n0 <= 2 * JOBS, f"{n1 - n0} runs committed after the SIGINT (at {n0} done)"
    assert n1 < RUNS
    assert "interrupted: pending runs cancelled" in err and f"roll collect --resume 1 --store {db}" in err
    error = json.loads(out)["error"]
    assert error["reason"] == "interrupted" and error["campaign_id"] == 1
    assert error["resume"] == f"roll collect --resume 1 --store {db}"
    assert error["campaign"]["done"] == n1 and error["campaign"]["runs"] == RUNS
    assert error["message"] == "campaign 1 interrupted: pending runs cancelled"
    # the terminated runs left RUNNING rows at most; --resume makes every index exactly once
    res = roll_json("collect", "--resume", "1", "--jobs", str(JOBS), "--store", db)
    assert res["campaign"]["done"] == RUNS and len(res["runs"]) == RUNS - n1
    assert run_rows(db) == [(1, i, i, "succeeded") for i in range(RUNS)]


def test_a_dead_worker_stops_the_others_and_json_names_the_resume(tmp_path: Path) -> None:
    db = str(tmp_path / "w.db")
    p = roll_process(*BASE, "--runs", str(RUNS), "--jobs", str(JOBS), "--store", db, "--json")
    try:
        def ready() -> bool:
            done, running = _counts(db)
            return done >= 1 and running >= 1 and len(_pool_workers(p.pid)) == JOBS

        assert wait_until(ready, 250), "no run done"
        victim = _pool_workers(p.pid)[0]
        os.kill(victim, signal.SIGKILL)
        t0 = time.monotonic()
        out, err = p.communicate(timeout=120)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            kill_session(p)
    n1 = _done(db)
    if p.returncode == 0:
        pytest.skip("the campaign finished before the kill")
    assert p.returncode == 1, err
    assert took < 10, f"the driver took {took:.1f} s to exit after its worker died"
    assert wait_until(lambda: not _session(p.pid), 5), f"processes outlived the driver: {_session(p.pid)}"
    time.sleep(3)
    assert _done(db) == n1
    assert "a worker process died: pending runs cancelled" in err
    error = json.loads(out)["error"]
    assert error["reason"] == "worker_died" and error["campaign_id"] == 1
    assert error["resume"] == f"roll collect --resume 1 --store {db}" and error["campaign"]["done"] == n1


def test_fanouts_pool_stops_its_running_tasks_on_ctrl_c() -> None:
    """The pool of ``roll evaluate --jobs`` and campaigns (:class:`Fanout`): a Ctrl-C
    while tasks run terminates their processes at once; none is left running."""
    from roll_cli.stages.campaign import Fanout

    pids: list[int] = []

    def poll() -> None:
        procs = fan._pool._processes  # noqa: SLF001 (the test looks at the workers it must see stopped)
        if len(procs) == JOBS:
            pids.extend(procs)
            raise KeyboardInterrupt

    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt), Fanout("local", JOBS) as fan:
        fan.run(time.sleep, [(60,)] * 5, on_result=lambda _k, _r: None, on_poll=poll)
    assert time.monotonic() - t0 < 30
    assert len(pids) == JOBS

    def gone(pid: int) -> bool:
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0] in ("Z", "X")
        except OSError:
            return True

    assert wait_until(lambda: all(gone(p) for p in pids), 5), [p for p in pids if not gone(p)]
