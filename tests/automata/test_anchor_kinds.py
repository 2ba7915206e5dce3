"""Anchor kinds in one place (automata/anchors.py), one compile path (``recompile``),
and the listener as a :class:`~roll_cli.core.recording.Recorder` (``error_lines``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from roll_cli.automata import AutomataListener, load_experience_text
from roll_cli.automata.spec import ExperienceSpec, recompile
from roll_cli.core.enums import AnchorKind, TaskKind
from roll_cli.core.errors import SpecError
from roll_cli.expr import Function
from tests.automata._driver import Driver, Fluents

SCHEMA = Path(__file__).resolve().parents[2] / "roll_cli" / "spec" / "schemas" / "experience.schema.json"

FOUR_KINDS = """
automata:
  - automaton: by-name
    invariant: {plan-execution: grip}
    begin: {t: fluent("timestep")}
    children:
      - automaton: inner-fluent
        invariant: {fluent: carrying}
  - automaton: by-label
    invariant: {task-label: fetch-it}
  - automaton: by-path
    invariant: {task-path: "/set-table/**/grip"}
  - automaton: by-fluent
    invariant: {fluent: carrying}
"""


def test_every_anchor_kind_has_one_entry_and_the_schema_knows_its_key() -> None:
    from roll_cli.automata.anchors import ANCHORS, PROGRAM_ANCHORS

    assert set(ANCHORS) == set(AnchorKind)
    assert all(ANCHORS[k].kind is k for k in AnchorKind)
    schema = json.loads(SCHEMA.read_text())
    text = json.dumps(schema)
    for anchor in PROGRAM_ANCHORS:
        assert f'"{anchor.key}"' in text, anchor.key
    assert [a.kind for a in PROGRAM_ANCHORS] == [AnchorKind.PLAN_EXECUTION, AnchorKind.TASK_LABEL,
                                                 AnchorKind.TASK_PATH]


def test_each_kind_files_its_automata_in_the_runtime_index() -> None:
    spec = load_experience_text(FOUR_KINDS, "four.yaml")
    assert [a.invariant.anchor.kind for a in spec.automata] == [
        AnchorKind.PLAN_EXECUTION, AnchorKind.TASK_LABEL, AnchorKind.TASK_PATH, AnchorKind.FLUENT]
    lst = AutomataListener([spec])
    by_path = {n.path: n for n in lst.nodes}
    idx = lst._index
    assert idx.by_name == {"grip": (by_path["by-name"],)}
    assert idx.by_label == {"fetch-it": (by_path["by-label"],)}
    assert idx.path_nodes == (by_path["by-path"],)
    assert idx.root_fluent == (by_path["by-fluent"],)
    assert by_path["by-name"].fluent_children == [by_path["by-name/inner-fluent"]]


def test_a_bad_task_path_is_reported_with_the_anchors_key() -> None:
    with pytest.raises(SpecError, match=r"task-path 'a//b': the pattern has an empty segment"):
        load_experience_text("automaton: x\ninvariant: {task-path: 'a//b'}\n", "bad.yaml")


def test_recompile_gives_the_same_tree_with_expressions_bound_to_the_functions() -> None:
    text = """
automata:
  - automaton: nav
    invariant: {plan-execution: navigate, fluent: "speed() > 1"}
    guard: speed() < 10
    begin: {a: speed(), b: begin("a") + 1}
    interval: {rate: 2, data: {c: speed() * 2}}
    end: {d: duration()}
    children:
      - automaton: sub
        invariant: {task-label: x}
        begin: {e: parent("a")}
"""
    spec = load_experience_text(text, "nav.yaml")  # no functions: placeholders
    fns = {"speed": Function(fn=lambda: 3.0, min_args=0, max_args=0)}
    bound = recompile(spec, fns)
    assert isinstance(bound, ExperienceSpec)
    assert (bound.file, bound.name, bound.content_hash, bound.text) == (spec.file, spec.name, spec.content_hash,
                                                                        spec.text)
    assert [a.path for a in bound.walk()] == [a.path for a in spec.walk()] == ["nav", "nav/sub"]
    nav = bound.automata[0]
    assert nav.invariant.condition is not None and nav.invariant.condition(None) is True
    assert nav.guard is not None and nav.guard(None) is True
    assert [(d.name, d.source, d.line) for d in nav.begin] == [(d.name, d.source, d.line)
                                                               for d in spec.automata[0].begin]
    assert nav.interval[0].expr(None) == 6.0
    with pytest.raises(Exception, match="was not bound"):
        spec.automata[0].interval[0].expr(None)  # the loaded spec keeps its placeholders


def test_recompile_reports_a_missing_function_like_loading_does() -> None:
    spec = load_experience_text("automaton: x\ninvariant: {fluent: carrying}\nbegin: {a: speed()}\n", "x.yaml")
    with pytest.raises(SpecError, match=r"x.yaml:3: automaton 'x', begin: .*speed"):
        recompile(spec, {})


ERRORS = """
automata:
  - automaton: nav
    invariant: {plan-execution: navigate}
    begin: {goal: local("goal")}
    interval: {rate: 10, data: {bad: local("nope")}}
"""


def test_the_listener_is_a_recorder_with_error_lines() -> None:
    from roll_cli.core.recording import Recorder

    lst = AutomataListener([load_experience_text(ERRORS, "errors.yaml")])
    assert isinstance(lst, Recorder)
    f = Fluents()
    d = Driver(lst, f)
    d.run_begin()
    nav = d.begin("navigate", kind=TaskKind.PRIMITIVE, args={"goal": "table"})
    d.tick(3)
    d.end(nav)
    d.run_end()
    lines = lst.error_lines()
    assert lines == (
        f"automaton error: {lst.errors[0]} (4 times in this run)",
    )
    assert lines[0].startswith("automaton error: errors.yaml: automaton 'nav', bad at interval (t=0.000): ")
    lst.reset()
    assert lst.error_lines() == ()


def test_error_lines_are_what_the_stage_computed_from_errors_and_counts() -> None:
    lst = AutomataListener([load_experience_text(ERRORS, "errors.yaml")])
    f = Fluents()
    d = Driver(lst, f)
    d.run_begin()
    for _ in range(2):
        nav = d.begin("navigate", kind=TaskKind.PRIMITIVE, args={})
        d.end(nav)
    d.run_end()
    expected = []  # the formatting of roll_cli/stages/run.py:automaton_errors (before issue 14)
    for err in lst.errors:
        n = lst.error_counts.get((err.spec, err.automaton, err.datum, err.event), 1)
        expected.append(f"automaton error: {err}" + (f" ({n} times in this run)" if n > 1 else ""))
    assert len(expected) == 2 and all("(2 times in this run)" in e for e in expected)
    assert lst.error_lines() == tuple(expected)
