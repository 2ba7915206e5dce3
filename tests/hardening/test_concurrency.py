"""Four ``roll collect`` processes against one store at once: every experience exactly
once, ids unique, every run complete (SQLite file and PostgreSQL)."""

from __future__ import annotations

import sqlite3
import subprocess
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa

from tests.hardening.consistency import check_consistent, sa_url
from tests.hardening.helpers import assert_clean_proc, make_project, roll_popen

#: Per run: six navigations and the robot-path trace (`roll collect` traces by default).
WORKERS, RUNS, PER_RUN = 4, 8, 7


def _four_collects(tmp_path: Path, store: str) -> None:
    p = make_project(tmp_path)
    procs = [roll_popen(["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--runs",
                         str(RUNS), "--seed", str(1000 * w), "--store", store, "--json"], cwd=p.root)
             for w in range(WORKERS)]
    for proc in procs:
        try:
            out, err = proc.communicate(timeout=180)
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            pytest.fail("a concurrent collect hung")
        assert_clean_proc(subprocess.CompletedProcess(proc.args, proc.returncode, out, err))
        assert proc.returncode == 0, err
    state = check_consistent(store, per_run=PER_RUN)
    assert state.complete_runs == WORKERS * RUNS and state.incomplete_runs == 0
    assert state.experiences == WORKERS * RUNS * PER_RUN
    eng = sa.create_engine(sa_url(store))
    try:
        with eng.connect() as c:
            ids = [r[0] for r in c.execute(sa.text("select id from experiences"))]
            assert len(ids) == len(set(ids)) == WORKERS * RUNS * PER_RUN
            seeds = sorted(r[0] for r in c.execute(sa.text("select seed from runs")))
            assert seeds == sorted(1000 * w + i for w in range(WORKERS) for i in range(RUNS))
            # each (run, task) recorded once: no experience written twice
            dup = c.execute(sa.text("select run_id, task_id, count(*) from experiences group by run_id, task_id "
                                    "having count(*) > 1")).all()
            assert not dup
            (n_specs,) = c.execute(sa.text("select count(*) from specs")).one()
            assert n_specs == 2  # the spec and the built-in robot-path trace, each registered once however many raced
    finally:
        eng.dispose()


@pytest.mark.timeout(240)
def test_four_collects_sqlite(tmp_path: Path) -> None:
    _four_collects(tmp_path, str(tmp_path / "shared.db"))


@pytest.mark.timeout(240)
def test_four_collects_postgres(tmp_path: Path, pg_url: str) -> None:
    _four_collects(tmp_path, pg_url)


def _open_at(url: str, start: float) -> str:
    """Worker: open (and create) the store at wall-clock ``start``; the error text, or ""."""
    import time

    from roll_cli.core.errors import RollError
    from roll_cli.store import open_store

    time.sleep(max(0.0, start - time.time()))
    try:
        open_store(url, create=True).close()
    except RollError as exc:
        return str(exc)
    return ""


@pytest.mark.timeout(240)
def test_first_opens_race_postgres(pg_available: bool) -> None:
    """Six processes open one new PostgreSQL schema at staggered instants, 30 times.

    Before the fix one opener in about 30 such trials read the catalog while another
    process committed the new schema between its two reads, and refused the store as
    "not a roll store" (seen in CI as a failed four-collector test). This test detects
    that race with high probability; it cannot prove its absence.
    """
    import multiprocessing as mp
    import random
    import time
    import uuid

    from tests.conftest import PG_BASE

    rng = random.Random(7)
    trials = 30
    eng = sa.create_engine(PG_BASE)
    errors: list[str] = []
    try:
        with mp.get_context("spawn").Pool(6) as pool:
            pool.map(abs, range(6))  # workers up before the first trial
            for _ in range(trials):
                schema = f"roll_race_{uuid.uuid4().hex[:12]}"
                with eng.begin() as c:
                    c.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
                url = f"{PG_BASE}?options=-csearch_path%3D{schema}"
                try:
                    t0 = time.time() + 0.3
                    errors += [e for e in pool.starmap(_open_at, [(url, t0 + rng.random() * 0.3)
                                                                 for _ in range(6)]) if e]
                finally:
                    with eng.begin() as c:
                        c.execute(sa.text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
    finally:
        eng.dispose()
    assert errors == []


def _second_writer(db: str, created: Any, opened: Any, failed: Any) -> None:
    """Open the store another process just created, wait until that one has failed,
    then write (as a second collector would)."""
    from roll_cli.stages.session import open_for_writing

    created.wait(30)
    with open_for_writing(db) as s:
        opened.set()
        failed.wait(30)
        s.register_spec("experience", "x", "h" * 64, "text")


@pytest.mark.timeout(120)
def test_a_failed_creator_never_deletes_a_store_another_process_has_open(tmp_path: Path) -> None:
    """Found by review: the creator of a new store failed (bad input) while a second
    process had the new file open; deleting it let the second process commit into an
    unlinked file, lost without an error. The file is now kept while anyone has it open,
    and still removed when nobody does."""
    import multiprocessing as mp

    from roll_cli.core.errors import SpecError
    from roll_cli.stages.session import open_for_writing

    db = str(tmp_path / "new.db")
    ctx = mp.get_context("spawn")
    created, opened, failed = ctx.Event(), ctx.Event(), ctx.Event()
    other = ctx.Process(target=_second_writer, args=(db, created, opened, failed))
    other.start()
    try:
        with pytest.raises(SpecError), open_for_writing(db):
            created.set()
            assert opened.wait(60)
            raise SpecError("bad spec")
    finally:
        failed.set()
        other.join(60)
    assert other.exitcode == 0
    with sqlite3.connect(db) as c:
        assert c.execute("select name from specs").fetchall() == [("x",)]
    # alone, a failed creator still leaves nothing behind
    lonely = tmp_path / "lonely.db"
    with pytest.raises(SpecError), open_for_writing(str(lonely)):
        raise SpecError("bad spec")
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("lonely")) == []
