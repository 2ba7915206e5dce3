"""Real processes: concurrent writers into one store, and a kill -9 in the middle of a write."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path

import sqlalchemy as sa

from roll_cli.core.enums import RunStatus
from roll_cli.store import open_store
from tests.store import factory
from tests.store.worker import SPEC_HASH

ROOT = Path(__file__).resolve().parents[2]


def _spawn(url: str, name: str, runs: int, places: int, grips: int, go: Path | None = None) -> subprocess.Popen[str]:
    args = [sys.executable, "-m", "tests.store.worker", url, name, str(runs), str(places), str(grips)]
    if go is not None:
        args.append(str(go))
    return subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ))


def test_concurrent_writers(store_url: str, tmp_path: Path) -> None:
    """Four processes create the store and write into it at once: every experience arrives
    exactly once, ids never collide, parent links stay within their tree."""
    go = tmp_path / "go"
    n_proc, runs, places, grips = 4, 4, 5, 2
    procs = [_spawn(store_url, f"w{k}", runs, places, grips, go) for k in range(n_proc)]
    time.sleep(0.3)
    go.touch()
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    with open_store(store_url, create=False) as s:
        rows = s.runs()
        assert len(rows) == n_proc * runs and all(r.complete for r in rows)
        places_ = s.experiences("place", SPEC_HASH)
        every = [e for p in places_ for e in p.walk()]
        per_run = places * (1 + grips)
        assert len(every) == n_proc * runs * per_run == s.stats().experiences
        ids = [e.id for e in every]
        assert len(set(ids)) == len(ids)
        tags = Counter(e.value("tag", "begin") for e in every)
        want = {f"w{k}r{i}p{p}" + (f"g{g}" if g is not None else "")
                for k in range(n_proc) for i in range(runs) for p in range(places) for g in [None, *range(grips)]}
        assert set(tags) == want and set(tags.values()) == {1}
        for p in places_:
            for c in p.children:
                assert c.run_id == p.run_id and c.value("tag", "begin").startswith(p.value("tag", "begin") + "g")
        # each run's experiences are one contiguous batch of its own
        by_run = Counter(e.run_id for e in every)
        assert set(by_run.values()) == {per_run}


def test_kill_9_mid_write(store_url: str) -> None:
    """kill -9 while finish_run writes a big batch: what was committed stays, the cut run is
    incomplete (RUNNING, no end, nothing of it written), and the store works afterwards."""
    open_store(store_url).close()
    places, grips = 2000, 2
    proc = _spawn(store_url, "victim", 100, places, grips)
    committed: dict[int, int] = {}
    took: list[float] = []
    cut: int | None = None
    assert proc.stdout is not None
    for line in proc.stdout:
        word, *rest = line.split()
        if word == "committed":
            committed[int(rest[0])] = int(rest[1])
            took.append(float(rest[2]))
        elif word == "finishing" and len(committed) >= 2:
            cut = int(rest[0])
            # land inside the write: between 30 % and 80 % of the time a finish_run takes
            time.sleep(random.uniform(0.3, 0.8) * min(took))
            os.kill(proc.pid, signal.SIGKILL)
            break
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read() if proc.stderr else ""
    assert cut is not None and len(committed) >= 2
    with open_store(store_url, create=False) as s:
        for run_id, n in committed.items():
            r = s.run(run_id)
            assert r.complete and r.n_experiences == n
            assert len(s.tasks(run_id)) == len(factory.task_tree())
        r = s.run(cut)
        per_run = next(iter(committed.values()))  # every run of the victim writes the same tree
        if r.status is RunStatus.RUNNING:  # the kill landed inside the transaction (the usual case)
            assert r.wall_end is None and r.incomplete
            assert r.n_experiences == 0 and s.tasks(cut) == []
            assert {x.id for x in s.runs() if x.incomplete} == {cut}
        else:  # the write had already committed when the signal arrived: complete, never half
            assert r.complete and r.n_experiences == per_run
            committed[cut] = per_run
        assert s.stats().experiences == sum(committed.values())
        with s.engine.connect() as c:
            if c.dialect.name == "sqlite":
                assert c.exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"
            n_data = c.execute(sa.text("SELECT count(*) FROM data_values")).scalar_one()
        assert n_data == len(committed) * (places * 8 + places * grips * 5)
        # writable afterwards
        sid = s.register_spec("experience", "kitchen", SPEC_HASH, factory.SPEC_TEXT)
        run_id = s.begin_run(factory.info(), datetime.now(UTC))
        s.finish_run(run_id, factory.summary(), factory.tree(SPEC_HASH), {SPEC_HASH: sid})
        assert s.run(run_id).complete
