"""On a real store (SQLite file and PostgreSQL): a warm learned-function call asks the
store nothing about models while nothing changed; a model another connection stores mid-
run is used by the same run's next call; incremental abstraction reads and decodes only
new rows, and ``roll learn`` reads its training rows once."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa

from roll_cli.core.geometry import Pose
from roll_cli.learning import LearnedFunction
from roll_cli.learning.functions import learned_calls
from roll_cli.stages.abstract import compile_on_store, update
from roll_cli.stages.learn import learn, learned_functions_on_store
from roll_cli.store import open_store
from roll_cli.store.repository import ExperienceStore
from tests.abstraction.factories import NAV_ABSTRACTION, NAV_LEARNING, random_navs, write_run, write_yaml
from tests.stages.test_abstract_learn import FAR, TOUR


@pytest.fixture
def specs(tmp_path: Path) -> Path:
    write_yaml(tmp_path / "abstract" / "nav.yaml", NAV_ABSTRACTION)
    write_yaml(tmp_path / "abstract" / "nav_far.yaml", FAR)
    write_yaml(tmp_path / "learn" / "nav_time.yaml",
               NAV_LEARNING.replace("programmed(start, goal)", "programmed_navigation_time(start, goal)"))
    return tmp_path


def _statements(engine: sa.Engine) -> list[str]:
    seen: list[str] = []

    @sa.event.listens_for(engine, "before_cursor_execute")
    def _log(conn: Any, cursor: Any, statement: str, *args: Any) -> None:
        seen.append(statement)

    return seen


def test_warm_calls_ask_the_store_nothing_about_models(store_url: str, specs: Path) -> None:
    from roll_cli.world.toy import ToyWorld

    lp = specs / "learn" / "nav_time.yaml"
    world = ToyWorld()
    with open_store(store_url) as st:
        write_run(st, random_navs(40, seed=11))
        for _ in range(3):
            learn(lp, store_url)
        fns = learned_functions_on_store(st, [lp], world.functions())
        f = fns["nav_time"].fn
        assert isinstance(f, LearnedFunction)
        s, g = Pose(0.0, 0.0), Pose(3.0, 4.0)
        first = f(None, s, g, False)
        seen = _statements(st.engine)
        for _ in range(50):
            assert f(None, s, g, False) == first
        assert f.last_version == 3
        assert [q for q in seen if "models" in q] == [], seen[:3]
        assert len(seen) <= 50  # at most the change token, once a call


def test_one_run_uses_each_model_stored_while_it_runs(store_url: str, specs: Path) -> None:
    """v1 exists when the run starts; ``roll learn`` (its own connection) stores v2 when
    the first trip ends: the second trip of the same run calls v2, and the run's learned
    calls say one call per version."""
    from roll_cli.plan import Interpreter, PlanListener, load_library
    from roll_cli.world.toy import ToyWorld

    lp = specs / "learn" / "nav_time.yaml"
    plan_file = write_yaml(specs / "tour.yaml", TOUR)
    world = ToyWorld()
    with open_store(store_url) as st:
        write_run(st, random_navs(40, seed=11))
        assert learn(lp, store_url).version == 1
        fns = learned_functions_on_store(st, [lp], world.functions())
        impl = fns["nav_time"].fn
        assert isinstance(impl, LearnedFunction)
        f0 = impl(None, Pose(0.0, 0.0), Pose(3.0, 4.0), False)  # warm before the run
        versions: list[int | None] = []
        before = learned_calls(fns)

        class TrainWhenFirstTripEnds(PlanListener):
            def on_task_end(self, event) -> None:  # type: ignore[no-untyped-def]
                if event.task.label in ("first", "second"):
                    versions.append(impl.last_version)
                if event.task.label == "first":
                    write_run(st, random_navs(60, seed=12))
                    assert learn(lp, store_url).version == 2

        lib = load_library(plan_file, primitives=world.primitives(), functions=tuple({**world.functions(), **fns}))
        summary = Interpreter(lib, world, listeners=[TrainWhenFirstTripEnds()], functions=fns).run(
            "tour", {"a": Pose(3.0, 4.0), "b": Pose(0.0, 0.0)}, seed=0)
        after = learned_calls(fns)
    assert summary.listener_errors == () and str(summary.status) == "succeeded"
    assert versions == [1, 2]
    assert {k: n - before.get(k, 0) for k, n in after.items() if n != before.get(k, 0)} == {
        ("nav_time", "nav_time", 1): 1, ("nav_time", "nav_time", 2): 1}
    assert summary.result[0] == pytest.approx(f0)


class _Reads:
    """Counts the rows the store's row-reading methods hand back (each one decoded)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.rows = 0
        self.full_reads: list[str] = []
        orig_abs, orig_exp = ExperienceStore.abstract_rows, ExperienceStore.experiences
        reads = self

        def abstract_rows(store: ExperienceStore, abstraction: str, content_hash: str,
                          after_source: int | None = None) -> Any:
            got = orig_abs(store, abstraction, content_hash, after_source=after_source)
            reads.rows += len(got)
            if after_source is None:
                reads.full_reads.append(abstraction)
            return got

        def experiences(store: ExperienceStore, *args: Any, **kw: Any) -> Any:
            got = orig_exp(store, *args, **kw)
            reads.rows += len(got) + sum(len(e.children) for e in got)
            return got

        monkeypatch.setattr(ExperienceStore, "abstract_rows", abstract_rows)
        monkeypatch.setattr(ExperienceStore, "experiences", experiences)


def test_incremental_abstraction_reads_only_new_rows(store_url: str, specs: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    with open_store(store_url) as st:
        for seed in range(4):
            write_run(st, random_navs(30, seed=seed))
        a = compile_on_store(st, specs / "abstract" / "nav_far.yaml")
        first = update(st, a)
        assert first.below[0].total == 120
        reads = _Reads(monkeypatch)
        again = update(st, a)  # nothing new
        assert reads.rows == 0 and again.total == first.total and again.below[0].total == 120
        write_run(st, random_navs(5, seed=9))
        res = update(st, a)
        assert res.below[0].written == 5 and res.below[0].total == 125 and res.total == first.total + res.written
        assert reads.rows <= 2 * 5 and reads.full_reads == []


def test_learn_reads_its_training_rows_once(store_url: str, specs: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with open_store(store_url) as st:
        write_run(st, random_navs(40, seed=1))
    reads = _Reads(monkeypatch)
    res = learn(specs / "learn" / "nav_time.yaml", store_url)
    assert res.n_rows == 40 and reads.full_reads == ["nav"]
