"""Automata beside the real interpreter in the toy world: what is recorded and what not,
and anchoring that survives plan transformation."""

from __future__ import annotations

from pathlib import Path

import pytest

from roll_cli.automata import AutomataListener, load_experience_spec, load_experience_text
from roll_cli.core.enums import DataEvent, RunStatus, TaskStatus
from roll_cli.core.geometry import Pose
from roll_cli.core.records import RunSummary, TaskRecord
from roll_cli.plan.interpreter import Interpreter
from roll_cli.plan.parser import load_library
from roll_cli.world.toy import DEFAULT_OBJECTS, DEFAULT_PLACES, ToyWorld

SPECS = Path(__file__).resolve().parents[2] / "specs"
PLANS = Path(__file__).resolve().parent / "plans"
B, E, IV = DataEvent.BEGIN, DataEvent.END, DataEvent.INTERVAL


class CleaningToy(ToyWorld):
    """The toy world plus the kitchen's floor-wetness fluent (constant here)."""

    def fluent(self, name: str):  # type: ignore[no-untyped-def]
        return 0.25 if name == "floor-wetness" else super().fluent(name)

    def fluent_names(self) -> frozenset[str]:
        return super().fluent_names() | {"floor-wetness"}


def run(plan_file: str, plan: str, spec_files: list[str], world: ToyWorld | None = None,
        extra_specs: tuple = ()) -> tuple[RunSummary, AutomataListener]:  # type: ignore[type-arg]
    w = world or ToyWorld()
    lib = load_library(PLANS / plan_file, primitives=w.primitives(), functions=list(w.functions()))
    specs = [load_experience_spec(SPECS / f, plans=lib, primitives=w.primitives(),
                                  fluent_names=w.fluent_names(), functions=w.functions())
             for f in spec_files] + list(extra_specs)
    lst = AutomataListener(specs, functions=w.functions(), fluents=w)
    summary = Interpreter(lib, w, listeners=[lst]).run(plan, {}, seed=0)
    assert summary.status is RunStatus.SUCCEEDED, summary.failure_message
    assert summary.listener_errors == ()
    assert lst.errors == []
    return summary, lst


def ancestors(tasks: tuple[TaskRecord, ...], t: TaskRecord) -> list[TaskRecord]:
    by_id = {x.id: x for x in tasks}
    out = []
    p = t.parent_id
    while p is not None:
        out.append(by_id[p])
        p = by_id[p].parent_id
    return out


def expected_place(tasks: tuple[TaskRecord, ...]) -> list[tuple[str, int]]:
    """What place.yaml must record, derived from the interpreter's task tree."""
    out = []
    for t in sorted(tasks, key=lambda x: x.id):
        if t.name == "place-object":
            out.append(("place", t.id))
        elif t.name in ("grip", "release") and any(a.name == "place-object" for a in ancestors(tasks, t)):
            out.append((f"place/{t.name}", t.id))
    return out


def check_against_tasks(summary: RunSummary, lst: AutomataListener) -> None:
    by_id = {t.id: t for t in summary.tasks}
    exps = lst.experiences()
    by_key = {e.key: e for e in exps}
    for e in exps:
        t = by_id[e.task_id]
        assert (e.t_begin, e.t_end, e.outcome, e.failure_class) == (t.t_begin, t.t_end, t.status, t.failure_class)
        if e.parent_key is not None:  # the parent is the nearest enclosing anchored task
            parent_task = by_id[by_key[e.parent_key].task_id]
            assert parent_task in ancestors(summary.tasks, t)


def test_place_spec_in_set_table() -> None:
    summary, lst = run("place.yaml", "set-table", ["place.yaml"])
    got = [(e.automaton, e.task_id) for e in lst.experiences()]
    assert got == expected_place(summary.tasks)
    assert [(e.automaton, e.parent_key, e.occurrence) for e in lst.experiences()] == [
        ("place", None, 0), ("place/grip", 1, 0), ("place/release", 1, 0),
        ("place", None, 1), ("place/grip", 4, 0), ("place/release", 4, 0)]
    check_against_tasks(summary, lst)
    exps = lst.experiences()
    table = DEFAULT_PLACES["table"]
    assert [e.value("object-goal", B) for e in exps if e.automaton == "place"] == [table, table]
    assert [e.value("used-arm", E) for e in exps if e.automaton == "place"] == ["right", "right"]
    grips = [e for e in exps if e.automaton == "place/grip"]
    assert [g.value("object", B) for g in grips] == [DEFAULT_OBJECTS["cup"][0], DEFAULT_OBJECTS["plate"][0]]
    assert [g.value("robot", B) for g in grips] == [Pose(2.5, 0.0), Pose(2.5, 0.3)]
    releases = [e for e in exps if e.automaton == "place/release"]
    assert [r.value("reached", E) for r in releases] == [table, table]
    # the timestep fluent (simulated seconds) read at begin/end agrees with the event times
    for e in exps[1:3]:
        assert e.value("time", B) == pytest.approx(e.t_begin) and e.value("time", E) == pytest.approx(e.t_end)


def test_anchoring_survives_plan_transformation() -> None:
    """The unchanged specs record every matching task of the transformed plan: reordered
    place-object calls, steps wrapped in with-retry and par, extra steps inserted."""
    s1, l1 = run("place.yaml", "set-table", ["place.yaml", "navigation_time.yaml"])
    s2, l2 = run("place_transformed.yaml", "set-table", ["place.yaml", "navigation_time.yaml"])
    for summary, lst in ((s1, l1), (s2, l2)):
        place = [(e.automaton, e.task_id) for e in lst.experiences() if e.automaton.startswith("place")]
        assert place == expected_place(summary.tasks)
        navs = [e.task_id for e in lst.experiences() if e.automaton == "navigation"]
        assert navs == [t.id for t in sorted(summary.tasks, key=lambda x: x.id) if t.name == "navigate"]
        check_against_tasks(summary, lst)
    shape = [e.automaton for e in l1.experiences()]
    assert shape == [e.automaton for e in l2.experiences()]
    assert shape.count("place") == 2 and shape.count("navigation") == 6
    # the transformed plan grips with the left hand and places the plate first
    assert [e.value("used-arm", E) for e in l2.experiences() if e.automaton == "place"] == ["left", "left"]
    assert [e.value("object", B) for e in l2.experiences() if e.automaton == "place/grip"] == [
        DEFAULT_OBJECTS["plate"][0], DEFAULT_OBJECTS["cup"][0]]
    # with the extra steps the transformed grips inside place-object begin later
    g1 = [e.t_begin for e in l1.experiences() if e.automaton == "place/grip"]
    g2 = [e.t_begin for e in l2.experiences() if e.automaton == "place/grip"]
    assert g1 != g2


def test_navigation_time_records_start_goal_carrying() -> None:
    summary, lst = run("place.yaml", "set-table", ["navigation_time.yaml"])
    navs = lst.experiences()
    assert [e.value("carrying", B) for e in navs] == [False, False, True, False, True, False]
    assert [e.value("goal", B) for e in navs] == [
        DEFAULT_PLACES["sink"], DEFAULT_OBJECTS["cup"][0], DEFAULT_PLACES["table"],
        DEFAULT_OBJECTS["plate"][0], DEFAULT_PLACES["table"], DEFAULT_PLACES["start"]]
    # each navigation starts where the previous one ended
    for a, b in zip(navs, navs[1:], strict=False):
        assert b.value("start", B) == a.value("reached", E)
    assert all(e.value("outcome", E) == "succeeded" for e in navs)
    check_against_tasks(summary, lst)


def test_heavy_lift_only_the_pot() -> None:
    summary, lst = run("place.yaml", "cook", ["heavy_lift.yaml", "grip.yaml"])
    heavy = [e for e in lst.experiences() if e.automaton == "heavy-lift"]
    grips = [e for e in lst.experiences() if e.automaton == "grip"]
    assert [e.value("object", B) for e in grips] == ["pot", "cup"]
    assert [(e.value("object", B), e.value("mass", B), e.occurrence) for e in heavy] == [("pot", 2.5, 0)]
    assert heavy[0].task_id == grips[0].task_id
    assert heavy[0].value("held-right", E) == "pot" and heavy[0].value("both-hands", E) is False
    assert heavy[0].value("time-needed", E) == pytest.approx(1.0)   # the toy grip takes 1 s
    check_against_tasks(summary, lst)


def test_navigation_only_while_cleaning_the_floor() -> None:
    summary, lst = run("place.yaml", "household", ["navigation_while_cleaning.yaml"], world=CleaningToy())
    exps = lst.experiences()
    assert [e.automaton for e in exps] == ["cleaning", "cleaning/navigation", "cleaning/navigation"]
    assert exps[0].value("wetness", B) == 0.25
    all_navs = sorted((t for t in summary.tasks if t.name == "navigate"), key=lambda t: t.id)
    assert len(all_navs) == 4
    inside = [t.id for t in all_navs if any(a.name == "clean-floor" for a in ancestors(summary.tasks, t))]
    assert [e.task_id for e in exps[1:]] == inside and len(inside) == 2
    assert [e.value("goal", B) for e in exps[1:]] == [DEFAULT_PLACES["sink"], DEFAULT_PLACES["counter"]]
    # 10 Hz interval samples: one per tick (dt = 0.1) from begin until the end
    for e in exps[1:]:
        ts = [d.t for d in e.data if d.event is IV]
        assert ts == pytest.approx([e.t_begin + 0.1 * k for k in range(len(ts))])
        assert ts[-1] <= e.t_end and e.t_end - ts[-1] < 0.1 - 1e-9   # sampled up to the last tick
    check_against_tasks(summary, lst)


def test_fluent_anchor_in_the_toy_world() -> None:
    spec = load_experience_text("""
automaton: visit
invariant: {fluent: person-in-kitchen}
begin: {robot: pose(fluent("robot"))}
interval: {rate: 2, data: {v: fluent("robot-velocity")}}
end: {stayed: duration()}
""", "visit.yaml", fluent_names=ToyWorld().fluent_names())
    w = ToyWorld(person_schedule=[(1.0, 2.5), (15.0, 30.0)])
    summary, lst = run("place.yaml", "set-table", [], world=w, extra_specs=(spec,))
    rows = [(e.automaton, e.t_begin, e.t_end, e.outcome, e.task_id) for e in lst.experiences()]
    assert rows == [("visit", 1.0, 2.5, TaskStatus.SUCCEEDED, None),
                    ("visit", 15.0, summary.sim_time, TaskStatus.CANCELLED, None)]
    first = lst.experiences()[0]
    assert [d.t for d in first.data if d.event is IV] == [1.0, 1.5, 2.0]
    assert first.value("stayed", E) == pytest.approx(1.5)
