"""`roll collect --runs N` keeps O(1) run results in memory (issue 18).

The collect stage summarizes each run as it ends (counts per automaton, each distinct
automaton error once, one small line per run for the output) and drops the run's
experiences and task tree: they are in the store. A caller that needs them gets each
whole run through ``on_run``.
"""

from __future__ import annotations

import gc
import sqlite3
import sys
from pathlib import Path

import pytest

from roll_cli.core.records import Datum, Experience, RunSummary, TaskRecord
from roll_cli.stages.run import collect
from tests.hardening.helpers import Project, make_project

pytestmark = pytest.mark.timeout(300)

#: Per-run state that must never pile up in the collector.
HEAVY = (Experience, Datum, TaskRecord, RunSummary)
#: What the result may keep per run: its line of ``--json`` output (about 1.5 KiB as
#: Python objects here; a run's experiences and task tree are far more).
PER_RUN_BYTES = 4096


@pytest.fixture
def project(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Project:
    monkeypatch.chdir(tmp_path)
    return make_project(tmp_path)


def _reachable(root: object) -> list[object]:
    """Every object reachable from ``root`` (modules and classes excluded)."""
    seen: dict[int, object] = {}
    todo = [root]
    while todo:
        o = todo.pop()
        if id(o) in seen or isinstance(o, type) or type(o).__name__ == "module":
            continue
        seen[id(o)] = o
        todo.extend(gc.get_referents(o))
    return list(seen.values())


def _live(cls: type) -> int:
    return sum(1 for o in gc.get_objects() if type(o) is cls)


def _collect(p: Project, runs: int, **kw: object) -> object:
    return collect([p.spec], p.plan, str(p.db), runs=runs, world_file="toy", **kw)  # type: ignore[arg-type]


def test_the_result_holds_no_run_experiences_or_task_trees(project: Project) -> None:
    res = _collect(project, 3)
    held = [o for o in _reachable(res) if isinstance(o, HEAVY)]
    assert held == []
    assert res.counts()["navigation"]["activations"] == 3 * 6  # type: ignore[attr-defined]


def test_memory_held_while_collecting_does_not_grow_with_runs(project: Project) -> None:
    """Live experiences at the end of run 3 and of run 30 are those of about one run:
    the stage keeps no finished run (the old stage kept every run until the end)."""
    live: list[int] = []

    def measure(_result: object) -> None:
        if len(live) in (2, 29):  # the ends of runs 3 and 30
            gc.collect()
            live.append(_live(Experience))
        else:
            live.append(-1)

    _collect(project, 30, on_run=measure)
    at3, at30 = live[2], live[29]
    assert 0 < at3 and at30 <= at3 + 2, (at3, at30)


def _deep_size(root: object) -> int:
    return sum(sys.getsizeof(o) for o in _reachable(root))


def test_what_the_result_keeps_per_run_is_about_its_output_line(project: Project) -> None:
    sizes = {n: _deep_size(_collect(project, n)) for n in (3, 30)}
    per_run = (sizes[30] - sizes[3]) / 27
    assert per_run < PER_RUN_BYTES, sizes


def test_on_run_gets_each_whole_run_and_the_summary_matches_the_store(project: Project) -> None:
    whole: list[object] = []
    res = _collect(project, 4, on_run=whole.append)
    assert [r.run_id for r in whole] == [r.run_id for r in res.runs]  # type: ignore[attr-defined]
    assert all(len(r.experiences) == 6 for r in whole)  # type: ignore[attr-defined]
    js = res.to_json()  # type: ignore[attr-defined]
    assert [r["experiences"] for r in js["runs"]] == [6, 6, 6, 6]
    assert js["experiences"] == {"navigation": 24}
    assert res.succeeded == 4  # type: ignore[attr-defined]
    with sqlite3.connect(project.db) as c:
        stored = dict(c.execute("select automaton, count(*) from experiences group by automaton").fetchall())
    assert stored == {"navigation": 24, "robot-path": 4}
    assert res.counts() == {"navigation": {"activations": 24, "data": sum(  # type: ignore[attr-defined]
        len(e.data) for r in whole for e in r.experiences), "failures": 0}}  # type: ignore[attr-defined]
