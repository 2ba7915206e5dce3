"""``roll collect --resume`` runs a campaign exactly as it was created: it refuses (one
line, exit 2, nothing run) when the plan or a spec file changed since, or when an option
that defines the campaign is given; a campaign stored before roll recorded its files'
hashes is resumed with a warning. ``--runs`` is bounded, and a campaign's missing
indices are ranges, its chunks made lazily and bounded: no per-run memory."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.campaign.common import PLAN, SPEC, roll, roll_json, run_rows

pytestmark = pytest.mark.timeout(300)


def _project(tmp_path: Path) -> tuple[Path, Path]:
    plan, spec = tmp_path / "plan.yaml", tmp_path / "spec.yaml"
    shutil.copy(PLAN, plan)
    shutil.copy(Path(PLAN).parent / "library.yaml", tmp_path / "library.yaml")  # the plan's import
    shutil.copy(SPEC, spec)
    return plan, spec


def _one_error_line(code: int, err: str) -> str:
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def _cut_off(db: str, keep: int) -> None:
    """Leave only the first ``keep`` runs of campaign 1 (as if its driver was killed)."""
    import sqlalchemy as sa

    from tests.campaign.common import engine

    eng = engine(db)
    try:
        with eng.begin() as c:
            ids = [r for (r,) in c.execute(sa.text("SELECT id FROM runs WHERE campaign_index >= :k"), {"k": keep})]
            for rid in ids:
                c.execute(sa.text("DELETE FROM data_values WHERE experience_id IN "
                                  "(SELECT id FROM experiences WHERE run_id = :r)"), {"r": rid})
                c.execute(sa.text("DELETE FROM experiences WHERE run_id = :r"), {"r": rid})
                c.execute(sa.text("DELETE FROM tasks WHERE run_id = :r"), {"r": rid})
                c.execute(sa.text("DELETE FROM runs WHERE id = :r"), {"r": rid})
    finally:
        eng.dispose()


@pytest.mark.parametrize("which", ["plan", "spec"])
def test_resume_refuses_a_changed_plan_or_spec(tmp_path: Path, which: str) -> None:
    plan, spec = _project(tmp_path)
    db = str(tmp_path / "c.db")
    roll_json("collect", "--spec", str(spec), "--plan", str(plan), "--args", "{n: 2}", "--no-trace", "--runs", "3",
              "--store", db)
    _cut_off(db, 1)
    before = run_rows(db)
    assert before == [(1, 0, 0, "succeeded")]
    edited = plan if which == "plan" else spec
    edited.write_text(edited.read_text() + "\n# edited after the campaign was created\n")
    code, _, err = roll("collect", "--resume", "1", "--store", db)
    line = _one_error_line(code, err)
    assert f"{edited.resolve()}: changed since campaign 1 was created" in line
    assert run_rows(db) == before  # nothing run
    edited.unlink()
    line = _one_error_line(*roll("collect", "--resume", "1", "--store", db)[::2])
    assert f"{edited.resolve()}: this file of campaign 1 is gone" in line
    assert run_rows(db) == before


def test_resume_with_the_same_files_runs_and_hashes_are_stored(tmp_path: Path) -> None:
    import hashlib

    plan, spec = _project(tmp_path)
    db = str(tmp_path / "c.db")
    out = roll_json("collect", "--spec", str(spec), "--plan", str(plan), "--args", "{n: 2}", "--no-trace",
                    "--runs", "2", "--store", db)
    files = out["campaign"]["parameters"]["files"]
    assert files == {str(p.resolve()): hashlib.sha256(p.read_bytes()).hexdigest() for p in (plan, spec)}
    _cut_off(db, 1)
    res = roll_json("collect", "--resume", "1", "--store", db)
    assert res["campaign"]["done"] == 2 and len(res["runs"]) == 1


def test_a_campaign_without_hashes_is_resumed_with_a_warning(tmp_path: Path) -> None:
    """A campaign created before roll recorded its files (no ``files`` parameter)."""
    from roll_cli.store import open_store

    db = str(tmp_path / "old.db")
    with open_store(db, create=True) as s:
        s.create_campaign(0, 2, {"specs": [SPEC], "plan_file": PLAN, "plan": None, "world": None,
                                 "args": {"n": 2}, "seed": 0, "runs": 2, "learned": [], "trace": False})
    code, out, err = roll("collect", "--resume", "1", "--store", db)
    assert code == 0, err
    assert "campaign 1 was created before roll recorded its files' content" in " ".join(err.split())
    assert run_rows(db) == [(1, 0, 0, "succeeded"), (1, 1, 1, "succeeded")]


@pytest.mark.parametrize(("extra", "named"), [
    (["--runs", "50"], "--runs"),
    (["--seed", "9"], "--seed"),
    (["--args", "{n: 7}"], "--args"),
    (["--world", "nowhere"], "--world"),
    (["--learned", "specs/x.yaml"], "--learned"),
    (["--no-trace"], "--no-trace"),
    (["--trace"], "--trace"),
    (["--plan-name", "other"], "--plan-name"),
    (["--seed", "0"], "--seed"),  # given, even with the default value
])
def test_resume_refuses_options_that_define_a_campaign(tmp_path: Path, extra: list[str], named: str) -> None:
    db = str(tmp_path / "o.db")
    roll_json("collect", "--spec", SPEC, "--plan", PLAN, "--args", "{n: 2}", "--no-trace", "--runs", "2",
              "--store", db)
    _cut_off(db, 1)
    before = run_rows(db)
    line = _one_error_line(*roll("collect", "--resume", "1", *extra, "--store", db)[::2])
    assert f"--resume runs campaign 1 as it was created: give no {named} " in line
    assert run_rows(db) == before


def test_resume_takes_the_options_that_do_not_change_the_campaign(tmp_path: Path) -> None:
    db = str(tmp_path / "k.db")
    roll_json("collect", "--spec", SPEC, "--plan", PLAN, "--args", "{n: 2}", "--no-trace", "--runs", "2",
              "--store", db)
    _cut_off(db, 1)
    out = roll_json("collect", "--resume", "1", "--jobs", "1", "--executor", "local", "--lock-timeout", "5",
                    "--store", db)
    assert out["campaign"]["done"] == 2


def test_a_huge_runs_is_one_line_exit_2_nothing_written(tmp_path: Path) -> None:
    from roll_cli.stages.campaign import MAX_RUNS

    db = tmp_path / "h.db"
    for n in (MAX_RUNS + 1, 1_000_000_000):
        line = _one_error_line(*roll("collect", "--spec", SPEC, "--plan", PLAN, "--runs", str(n),
                                     "--store", str(db))[::2])
        assert f"--runs must be between 1 and {MAX_RUNS:,}" in line
    assert not db.exists()


def test_missing_indices_are_ranges_and_chunks_are_lazy_and_bounded(tmp_path: Path) -> None:
    """A campaign of 2,000,000 runs: its missing indices and its first chunks take a few
    kilobytes (a list of them would take tens of megabytes)."""
    import tracemalloc
    from datetime import UTC, datetime
    from itertools import chain, islice

    from roll_cli.core.enums import RunStatus
    from roll_cli.core.records import RunInfo, RunSummary
    from roll_cli.stages.campaign import MAX_CHUNK, chunks_of, span_count
    from roll_cli.store import open_store

    n = 2_000_000
    with open_store(str(tmp_path / "m.db"), create=True) as s:
        cid = s.create_campaign(0, n, {})
        for i in (0, 5, 6, n - 1):
            rid = s.begin_campaign_run(cid, i, RunInfo(plan="p", plan_file=None, world="w", seed=i),
                                       datetime.now(UTC))
            assert rid is not None
            s.finish_run(rid, RunSummary(info=RunInfo(plan="p", plan_file=None, world="w", seed=i),
                                         status=RunStatus.SUCCEEDED, sim_time=1.0, ticks=1, tasks=()), (), {})
        s.campaign_missing(cid)  # warm up (statement caches)
        tracemalloc.start()
        try:
            spans = s.campaign_missing(cid)
            chunks = chunks_of(chain.from_iterable(spans), 2, span_count(spans))
            first = list(islice(chunks, 3))
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    assert spans == [range(1, 5), range(7, n - 1)]
    assert [len(c) for c in first] == [MAX_CHUNK] * 3 and first[0][:5] == [1, 2, 3, 4, 7]
    assert peak < 512 * 1024, f"{peak / 1e6:.1f} MB for the missing indices of {n:,} runs"
    assert len(next(chunks_of(range(10_000), 2))) == MAX_CHUNK  # not 2,500 runs a chunk
