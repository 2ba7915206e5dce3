"""The shipped specs with the real plans in the real pybullet kitchen (DIRECT mode)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from roll_cli.automata import AutomataListener, load_experience_spec
from roll_cli.core.enums import DataEvent, RunStatus
from roll_cli.plan.interpreter import Interpreter
from roll_cli.plan.parser import load_library

ROOT = Path(__file__).resolve().parents[2]
B, E, IV = DataEvent.BEGIN, DataEvent.END, DataEvent.INTERVAL


@pytest.fixture(scope="module")
def world() -> Iterator[object]:
    from roll_cli.world.kitchen import load_world

    w = load_world(ROOT / "data" / "worlds" / "kitchen.yaml")
    yield w
    w.close()


def run(world, plan_file: Path, plan: str, specs: list[str]):  # type: ignore[no-untyped-def]
    lib = load_library(plan_file, primitives=world.primitives(), functions=tuple(world.functions()))
    loaded = [load_experience_spec(ROOT / "specs" / s, plans=lib, primitives=world.primitives(),
                                   fluent_names=world.fluent_names(), functions=world.functions())
              for s in specs]
    lst = AutomataListener(loaded, functions=world.functions(), fluents=world)
    summary = Interpreter(lib, world, listeners=[lst]).run(plan, {}, seed=3)
    assert summary.status is RunStatus.SUCCEEDED, summary.failure_message
    assert summary.listener_errors == () and lst.errors == []
    return summary, lst


def test_navigation_while_cleaning_in_the_kitchen(world) -> None:  # type: ignore[no-untyped-def]
    summary, lst = run(world, ROOT / "tests" / "automata" / "plans" / "kitchen_household.yaml", "household",
                       ["navigation_while_cleaning.yaml", "navigation_time.yaml"])
    by_id = {t.id: t for t in summary.tasks}

    def inside_cleaning(tid: int) -> bool:
        p = by_id[tid].parent_id
        while p is not None:
            if by_id[p].name == "clean-floor":
                return True
            p = by_id[p].parent_id
        return False

    navs = sorted(t.id for t in summary.tasks if t.name == "navigate")
    inside = [t for t in navs if inside_cleaning(t)]
    assert 0 < len(inside) < len(navs)     # navigation before and after cleaning too
    exps = lst.experiences()
    assert [e.task_id for e in exps if e.automaton == "navigation"] == navs
    assert [e.task_id for e in exps if e.automaton == "cleaning/navigation"] == inside
    assert [e.automaton for e in exps].count("cleaning") == 1
    for e in exps:
        t = by_id[e.task_id]
        assert (e.t_begin, e.t_end, e.outcome) == (t.t_begin, t.t_end, t.status)
    for e in exps:
        if e.automaton == "navigation":   # Figure 7's inputs are all recorded, none is None
            assert None not in [e.value(n, B) for n in ("start", "goal", "carrying", "time")]
            assert e.value("time", E) - e.value("time", B) == pytest.approx(e.t_end - e.t_begin)
        if e.automaton == "cleaning/navigation":
            samples = [d for d in e.data if d.event is IV]
            assert len(samples) >= int((e.t_end - e.t_begin) * 10) and samples[0].t == e.t_begin


def test_place_and_heavy_lift_in_cook_pasta(world) -> None:  # type: ignore[no-untyped-def]
    summary, lst = run(world, ROOT / "plans" / "cook_pasta.yaml", "cook-pasta", ["place.yaml", "heavy_lift.yaml"])
    exps = lst.experiences()
    by_id = {t.id: t for t in summary.tasks}
    places = [e for e in exps if e.automaton == "place"]
    assert [e.task_id for e in places] == sorted(t.id for t in summary.tasks if t.name == "place-object")
    heavy = [e for e in exps if e.automaton == "heavy-lift"]
    grips = sorted(t.id for t in summary.tasks if t.name == "grip")
    assert heavy and len(heavy) < len(grips)    # only grips of objects over 2 kg
    for e in heavy:
        assert e.value("mass", B) > 2 and by_id[e.task_id].name == "grip"
        assert e.value("time-needed", E) == pytest.approx(e.t_end - e.t_begin)
    for e in exps:
        if e.automaton in ("place/grip", "place/release"):
            parent = next(p for p in places if p.key == e.parent_key)
            assert parent.t_begin <= e.t_begin and e.t_end <= parent.t_end
            assert by_id[e.task_id].name == e.automaton.split("/")[1]


def test_grip_spec_records_every_grip_and_nothing_else(world) -> None:  # type: ignore[no-untyped-def]
    """specs/grip.yaml: one experience per grip task, wherever it runs, with the task's
    object and hand, the robot's pose at begin and the timing and outcome at end."""
    summary, lst = run(world, ROOT / "plans" / "set_table.yaml", "set-the-table", ["grip.yaml"])
    exps = lst.experiences()
    grips = [t for t in summary.tasks if t.name == "grip"]
    assert len(grips) >= 4
    assert [e.task_id for e in exps] == [t.id for t in grips]   # every grip, no other task
    assert {e.automaton for e in exps} == {"grip"}
    for e, t in zip(exps, grips, strict=True):
        assert e.value("object", B) == t.args["object"] and e.value("hand", B) == t.args["hand"]
        assert e.value("time", B) == pytest.approx(t.t_begin) and e.value("time", E) == pytest.approx(t.t_end)
        assert e.value("duration", E) == pytest.approx(t.t_end - t.t_begin) and e.value("duration", E) > 0
        assert e.value("outcome", E) == str(t.status) and e.value("failure", E) == t.failure_class
        robot = e.value("robot", B)
        assert 0 < robot.x < 10 and 0 < robot.y < 10   # a pose inside the kitchen, not a default
    assert len({(e.value("robot", B).x, e.value("robot", B).y) for e in exps}) == len(exps)  # the robot moved
