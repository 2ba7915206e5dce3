"""Positional task anchors (``go-to[2]``), construct names in task paths, and the static
warnings of anchors that can match nothing (issue 17, part 2)."""

from __future__ import annotations

from pathlib import Path

import pytest

from roll_cli.automata import AutomataListener, load_experience_spec, load_experience_text, plan_sites
from roll_cli.core.enums import RunStatus
from roll_cli.core.errors import SpecError
from roll_cli.plan.interpreter import Interpreter
from roll_cli.plan.parser import load_library
from roll_cli.plan.paths import library_sites, split_position
from roll_cli.world.toy import ToyWorld

PLAN = """\
plans:
  tour:
    body:
      - hop: {target: "'counter'"}
      - par:
          - hop: {target: "'table'"}
          - wait: 0.1
      - hop: {target: "'sink'"}
      - visit: {}
  hop:
    params: [target]
    body:
      - navigate: {goal: "place_pose(target)"}
  visit:
    body:
      - hop: {target: "'door'"}
      - loop:
          times: 2
          body:
            - hop: {target: "'start'"}
"""


@pytest.fixture
def setup(tmp_path: Path):  # type: ignore[no-untyped-def]
    plan = tmp_path / "tour.yaml"
    plan.write_text(PLAN)
    w = ToyWorld()
    lib = load_library(plan, primitives=w.primitives(), functions=list(w.functions()))
    yield tmp_path, w, lib
    w.close()


def collect(setup, text: str):  # type: ignore[no-untyped-def]
    tmp, w, lib = setup
    f = tmp / "spec.yaml"
    f.write_text(text)
    warnings: list[str] = []
    spec = load_experience_spec(f, plans=lib, primitives=w.primitives(), fluent_names=w.fluent_names(),
                                functions=w.functions(), sites=plan_sites(lib.plans, "the plans of tour.yaml"),
                                warnings=warnings)
    lst = AutomataListener([spec], functions=w.functions(), fluents=w)
    summary = Interpreter(lib, w, listeners=[lst]).run("tour", {}, seed=0)
    assert summary.status is RunStatus.SUCCEEDED, summary.failure_message
    assert lst.errors == []
    return summary, lst.experiences(), warnings


def goals(summary, exps) -> list[str]:  # type: ignore[no-untyped-def]
    by_id = {t.id: t for t in summary.tasks}
    return [by_id[e.task_id].args["target"] for e in exps]


def one(anchor: str, data: str = "") -> str:
    """A one-automaton spec; the invariant in block style, where ``go-to[2]`` needs no
    quotes (in a flow mapping, ``{task-path: 'go-to[2]'}``, it does)."""
    return f"automaton: a\ninvariant:\n  {anchor}\n{data}"


def test_task_path_position_picks_the_nth_call_of_each_enclosing_plan(setup) -> None:  # type: ignore[no-untyped-def]
    # tour's hops: counter (1), table (2: inside the par, still a task of tour), sink (3)
    summary, exps, warnings = collect(setup, one("task-path: /tour/hop[2]"))
    assert goals(summary, exps) == ["table"] and warnings == []
    summary, exps, _ = collect(setup, one("task-path: /tour/hop[3]"))
    assert goals(summary, exps) == ["sink"]
    summary, exps, _ = collect(setup, one("task-path: /tour/hop"))
    assert goals(summary, exps) == ["counter", "table", "sink"]


def test_position_counts_per_plan_call_and_repeats_count(setup) -> None:  # type: ignore[no-untyped-def]
    # unanchored: the second hop of every plan call -- tour's (table) and visit's (the loop's first)
    summary, exps, _ = collect(setup, one("task-path: hop[2]"))
    assert goals(summary, exps) == ["table", "start"]
    summary, exps, _ = collect(setup, one("task-path: /tour/visit/hop[3]"))
    assert goals(summary, exps) == ["start"]  # the loop's second round
    assert exps[0].t_begin > 0


def test_plan_execution_position_checks_locals(setup) -> None:  # type: ignore[no-untyped-def]
    summary, exps, _ = collect(setup, one("plan-execution: hop[1]", 'begin: {to: local("target")}'))
    assert goals(summary, exps) == ["counter", "door"]  # the first hop of tour and of visit
    assert [e.data[0].value for e in exps] == ["counter", "door"]
    tmp, w, lib = setup
    with pytest.raises(SpecError, match="unknown local 'nope'"):
        load_experience_text(one("plan-execution: hop[2]", 'begin: {x: local("nope")}'), plans=lib,
                             primitives=w.primitives())


def test_positional_child_inside_its_parent(setup) -> None:  # type: ignore[no-untyped-def]
    text = ("automaton: v\ninvariant: {plan-execution: visit}\nchildren:\n"
            "  - automaton: second\n    invariant: {task-path: 'hop[2]'}\n")
    summary, exps, _ = collect(setup, text)
    assert [e.automaton for e in exps] == ["v", "v/second"]
    assert goals(summary, exps[1:]) == ["start"]


def test_a_guard_does_not_shift_the_count(setup) -> None:  # type: ignore[no-untyped-def]
    text = one("task-path: /tour/hop[2]") + 'guard: local("target") != "table"\n'
    _, exps, _ = collect(setup, text)
    assert exps == []  # the second hop is the table; the guard refuses it, the third is not "[2]"


@pytest.mark.parametrize(("target", "message"), [
    ("go-to[0]", "count from 1"),
    ("go-to[-1]", "whole number"),
    ("go-to[x]", "whole number"),
    ("go-to[1.5]", "whole number"),
    ("go-to[2][3]", "once"),
    ("a[2]/go-to", "very end"),
    ("/a/**[2]", "named last segment"),
    ("/a/[2]", "named last segment"),
])
def test_bad_positions(target: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        split_position(target)
    with pytest.raises(SpecError, match=message):
        load_experience_text(one(f"task-path: '{target}'"))


def test_positions_only_on_plan_and_path_anchors() -> None:
    with pytest.raises(SpecError, match="only allowed on plan-execution and task-path"):
        load_experience_text(one("task-label: 'drive[2]'"))
    with pytest.raises(SpecError, match="a pattern is a task-path anchor|schema violation"):
        load_experience_text(one("plan-execution: 'a/go-to[2]'"))
    spec = load_experience_text(one("task-path: 'place-object/go-to[2]'"))
    inv = spec.automata[0].invariant
    assert (inv.target, inv.position, inv.describe()) == ("place-object/go-to", 2,
                                                           "task-path: place-object/go-to[2]")
    assert spec.automata[0].to_json()["anchor"]["position"] == 2


def test_a_construct_in_the_middle_of_a_path_is_an_error() -> None:
    with pytest.raises(SpecError, match="'par' is a construct") as exc:
        load_experience_text(one("task-path: /set-the-table/par/pick-up"), file="s.yaml")
    assert exc.value.line == 2  # the invariant's line
    load_experience_text(one("task-path: /set-the-table/par"))  # the construct's own task: fine


def test_static_warnings_against_the_plans(setup) -> None:  # type: ignore[no-untyped-def]
    tmp, w, lib = setup
    sites = plan_sites(lib.plans, "the plans of tour.yaml")

    def warns(anchor: str) -> list[str]:
        out: list[str] = []
        f = tmp / "w.yaml"
        f.write_text("# a comment\n" + one(anchor))
        load_experience_spec(f, plans=lib, primitives=w.primitives(), sites=sites, warnings=out)
        return out

    assert warns("task-path: /tour/hop[3]") == []
    [msg] = warns("task-path: /tour/hop[4]")
    assert msg.startswith(f"{tmp / 'w.yaml'}:3: task-path '/tour/hop[4]': no plan call of the plans of tour.yaml "
                          "begins 4 tasks")
    assert warns("task-path: /tour/visit/hop[9]") == []  # the loop repeats it: any position can occur
    [msg] = warns("task-path: /tour/navigate")
    assert "matches no task of the plans of tour.yaml" in msg
    [msg] = warns("plan-execution: visit[2]")
    assert "no plan call" in msg
    assert warns("plan-execution: hop[2]") == []


def test_shipped_library_sites_have_no_construct_segments() -> None:
    root = Path(__file__).resolve().parents[2]
    w = ToyWorld()
    try:
        lib = load_library(root / "tests" / "automata" / "plans" / "place.yaml", primitives=w.primitives(),
                           functions=list(w.functions()))
    finally:
        w.close()
    paths = {s.path for s in library_sites(lib.plans)}
    assert "/set-table/place-object/navigate" in paths
    assert "/household/clean-floor/for-each" in paths
    assert not any("/for-each/" in p for p in paths)
