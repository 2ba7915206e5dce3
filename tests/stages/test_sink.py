"""Recording versus writing at the stage seam (issue 14): recorders record, the
experience sink writes, and each run's RunInfo is built once, for both."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path

import pytest

from roll_cli.core.errors import SpecError
from roll_cli.core.recording import ExperienceSink, Recorder
from roll_cli.core.records import Experience, RunInfo, RunSummary
from roll_cli.plan.listener import PlanListener
from roll_cli.stages.record_all import RecordAllListener
from roll_cli.stages.run import _path_trace, execute, load_specs, spec_rows
from roll_cli.stages.session import Session, StoreSink, open_session
from roll_cli.store import open_store
from tests.hardening.helpers import Project, make_project

pytestmark = pytest.mark.timeout(120)


class ListSink:
    """An ExperienceSink that keeps what it is given."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, object]] = []

    def register_specs(self, specs: Sequence[tuple[str, str, str, str]]) -> Mapping[str, int]:
        self.calls.append(("register", [s[2] for s in specs]))
        return {h: i for i, (_k, _n, h, _t) in enumerate(specs, 1)}

    def begin(self, info: RunInfo, started: datetime) -> int:
        self.calls.append(("begin", info))
        return 100 + len(self.calls)

    def finish(self, run_id: int, summary: RunSummary, experiences: Sequence[Experience],
               spec_ids: Mapping[str, int], ended: datetime) -> None:
        self.calls.append(("finish", (run_id, summary.info.seed, [e.automaton for e in experiences], dict(spec_ids))))


class Seen(PlanListener):
    def __init__(self) -> None:
        self.infos: list[RunInfo] = []

    def on_run_begin(self, run: RunInfo) -> None:
        self.infos.append(run)


@pytest.fixture
def project(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Project:
    monkeypatch.chdir(tmp_path)
    return make_project(tmp_path)


@pytest.fixture
def session(project: Project) -> Session:
    s = open_session(project.plan, world_file="toy")
    yield s  # type: ignore[misc]
    s.close()


def test_the_stage_recorders_and_sinks_conform() -> None:
    assert isinstance(RecordAllListener(), Recorder)
    assert RecordAllListener().error_lines() == ()
    assert isinstance(ListSink(), ExperienceSink)
    assert isinstance(StoreSink(object()), ExperienceSink)  # type: ignore[arg-type]


def test_the_robot_path_recorder_conforms(session: Session) -> None:
    (recorder,), _rows, _specs = _path_trace(session)
    assert isinstance(recorder, Recorder)
    assert recorder.error_lines() == ()


def test_execute_registers_the_specs_once_then_begins_and_finishes_each_run(session: Session) -> None:
    recorders, rows, _specs = _path_trace(session)
    sink = ListSink()
    results = execute(session, sink, "tour", {"n": 1}, [4, 5], recorders=recorders, specs=rows, command="collect")
    (h,) = [r[2] for r in rows]
    kinds = [k for k, _v in sink.calls]
    assert kinds == ["register", "begin", "finish", "begin", "finish"]
    assert sink.calls[0] == ("register", [h])
    begun = [v for k, v in sink.calls if k == "begin"]
    assert [(i.plan, i.seed, i.command, i.plan_file) for i in begun] == [  # type: ignore[attr-defined]
        ("tour", 4, "collect", str(session.plan_file)), ("tour", 5, "collect", str(session.plan_file))]
    finished = [v for k, v in sink.calls if k == "finish"]
    assert finished == [(102, 4, ["robot-path"], {h: 1}), (104, 5, ["robot-path"], {h: 1})]
    assert [r.run_id for r in results] == [102, 104]


def test_bad_arguments_reach_no_sink(session: Session) -> None:
    sink = ListSink()
    with pytest.raises(SpecError, match="no parameter"):
        execute(session, sink, "tour", {"m": 1}, [0])
    assert sink.calls == []


def test_the_run_info_is_built_once_for_the_sink_and_the_listeners(session: Session) -> None:
    seen = Seen()
    sink = ListSink()
    execute(session, sink, "tour", {"n": 1}, [7], listeners=[seen], command="run")
    begun = [v for k, v in sink.calls if k == "begin"]
    assert seen.infos == begun
    assert seen.infos[0].command == "run"


def test_the_store_sink_writes_runs_and_experiences(project: Project, session: Session) -> None:
    specs = load_specs([project.spec], session)
    from roll_cli.automata import AutomataListener

    automata = AutomataListener(specs, functions=session.functions, fluents=session.world)
    store = open_store(str(project.db))
    try:
        (r,) = execute(session, StoreSink(store), "tour", {"n": 1}, [3], automata=automata, specs=spec_rows(specs),
                       command="collect")
        assert r.stored_experiences == 2 and len(r.experiences) == 2
        row = store.run(r.run_id)
        assert (row.plan, row.seed, row.command, str(row.status)) == ("tour", 3, "collect", "succeeded")
        assert store.stats().by_automaton == {"navigation": 2}
    finally:
        store.close()
