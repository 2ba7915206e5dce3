"""Loading experience specs: the frozen tree, and every error with its file and line."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from rich.console import Console

from roll_cli.automata import (
    AutomataListener,
    compile_task_path,
    load_experience_spec,
    render_tree,
    to_mermaid,
)
from roll_cli.core.enums import AnchorKind, DataEvent
from roll_cli.core.errors import SpecError
from roll_cli.plan.parser import load_library
from roll_cli.world.toy import ToyWorld

SPECS = Path(__file__).resolve().parents[2] / "specs"
PLANS = Path(__file__).resolve().parent / "plans"
WORLD = ToyWorld()


def write(tmp_path: Path, text: str, name: str = "spec.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text.lstrip("\n"), encoding="utf-8")
    return p


def load_err(tmp_path: Path, text: str, **kw: object) -> SpecError:
    p = write(tmp_path, text)
    with pytest.raises(SpecError) as info:
        load_experience_spec(p, **kw)  # type: ignore[arg-type]
    assert info.value.file == str(p)
    return info.value


@pytest.fixture(scope="module")
def library():  # type: ignore[no-untyped-def]
    return load_library(PLANS / "place.yaml", primitives=WORLD.primitives(), functions=list(WORLD.functions()))


def test_all_shipped_specs_load_and_the_tree_is_frozen_data() -> None:
    names = sorted(p.name for p in SPECS.glob("*.yaml"))
    assert names == ["grip.yaml", "heavy_lift.yaml", "navigation_time.yaml", "navigation_while_cleaning.yaml",
                     "person_in_kitchen.yaml", "place.yaml", "set_table_episode.yaml"]
    for p in SPECS.glob("*.yaml"):
        load_experience_spec(p)
    spec = load_experience_spec(SPECS / "place.yaml")
    assert spec.name == "place"
    assert spec.content_hash == hashlib.sha256((SPECS / "place.yaml").read_bytes()).hexdigest()
    assert [a.path for a in spec.walk()] == ["place", "place/grip", "place/release"]
    grip = spec.find("place/grip")
    assert grip.invariant.kind is AnchorKind.PLAN_EXECUTION and grip.invariant.target == "grip"
    assert [(d.name, d.event) for d in grip.begin + grip.end] == [
        ("robot", DataEvent.BEGIN), ("object", DataEvent.BEGIN), ("time", DataEvent.BEGIN),
        ("time", DataEvent.END)]
    lines = (SPECS / "place.yaml").read_text().splitlines()
    assert grip.line == lines.index("      - automaton: grip") + 1
    assert grip.begin[0].line == lines.index('          robot: pose(fluent("robot"))') + 1
    with pytest.raises(AttributeError):
        grip.name = "x"  # type: ignore[misc]
    pik = load_experience_spec(SPECS / "person_in_kitchen.yaml").automata[0]
    assert pik.invariant.kind is AnchorKind.FLUENT and pik.invariant.condition is not None
    assert pik.invariant.condition.source == "fluent('person-in-kitchen')"
    assert pik.rate == 2.0 and [d.name for d in pik.interval] == ["person"]


def test_shipped_specs_check_against_the_toy_world(library) -> None:  # type: ignore[no-untyped-def]
    # place-object and navigate are known: plan variables and primitive params check out
    for name in ("place.yaml", "navigation_time.yaml", "grip.yaml", "heavy_lift.yaml"):
        load_experience_spec(SPECS / name, plans=library, primitives=WORLD.primitives(),
                             fluent_names=WORLD.fluent_names(), functions=WORLD.functions())


def test_single_automaton_form_and_name_from_file(tmp_path: Path) -> None:
    p = write(tmp_path, """
automaton: nav
invariant: {plan-execution: navigate}
begin: {goal: local("goal")}
""", "my_nav.yaml")
    spec = load_experience_spec(p)
    assert spec.name == "my_nav" and [a.path for a in spec.automata] == ["nav"]


def test_unknown_fluent_names_the_line(tmp_path: Path) -> None:
    e = load_err(tmp_path, """
automata:
  - automaton: nav
    invariant: {plan-execution: navigate}
    begin:
      start: fluent("robot")
      speed: fluent("robot-speed")
""", fluent_names=WORLD.fluent_names())
    assert e.line == 6
    assert "unknown fluent 'robot-speed'" in e.message and "robot-velocity" in e.message


def test_unknown_fluent_in_an_anchor(tmp_path: Path) -> None:
    e = load_err(tmp_path, """
automaton: visit
invariant: {fluent: persn-in-kitchen}
""", fluent_names=WORLD.fluent_names())
    assert e.line == 2 and "unknown fluent 'persn-in-kitchen'" in e.message


def test_unknown_local_of_a_plan_and_of_a_primitive(tmp_path: Path, library) -> None:  # type: ignore[no-untyped-def]
    e = load_err(tmp_path, """
automata:
  - automaton: place
    invariant: {plan-execution: place-object}
    begin:
      hand: local("hand")
      arm: local("arm")
""", plans=library, primitives=WORLD.primitives())
    assert e.line == 6
    assert "unknown local 'arm' of 'place-object' (known: goal, hand, object, spot)" in e.message
    e = load_err(tmp_path, """
automaton: nav
invariant: {plan-execution: navigate}
end: {target: local("target")}
""", plans=library, primitives=WORLD.primitives())
    assert e.line == 3 and "unknown local 'target' of 'navigate' (known: goal)" in e.message


def test_local_of_a_named_enclosing_automaton(tmp_path: Path, library) -> None:  # type: ignore[no-untyped-def]
    text = """
automaton: place
invariant: {plan-execution: place-object}
children:
  - automaton: grip
    invariant: {plan-execution: grip}
    begin:
      hand: local("hand")
      goal: local("goal", "place")
      spot: local("spotty", "place")
"""
    e = load_err(tmp_path, text, plans=library, primitives=WORLD.primitives())
    assert e.line == 9 and "unknown local 'spotty' of 'place-object'" in e.message
    e = load_err(tmp_path, text.replace('"spotty", "place"', '"spot", "placing"'))
    assert e.line == 9 and "'placing' is not this automaton or an enclosing one (enclosing: grip, place)" in e.message


def test_unknown_plan_execution_target(tmp_path: Path, library) -> None:  # type: ignore[no-untyped-def]
    e = load_err(tmp_path, """
automata:
  - automaton: x
    invariant:
      plan-execution: place-objects
""", plans=library, primitives=WORLD.primitives())
    assert e.line == 3 and "unknown plan or primitive 'place-objects'" in e.message


def test_duplicate_datum_name(tmp_path: Path) -> None:
    e = load_err(tmp_path, """
automaton: grip
invariant: {plan-execution: grip}
begin:
  time: fluent("timestep")
  hand: local("hand")
  time: fluent("time")
""")
    assert e.line == 6 and "duplicate key 'time'" in e.message


def test_duplicate_sibling_automata(tmp_path: Path) -> None:
    e = load_err(tmp_path, """
automaton: place
invariant: {plan-execution: place-object}
children:
  - automaton: grip
    invariant: {plan-execution: grip}
  - automaton: grip
    invariant: {plan-execution: release}
""")
    assert e.line == 6 and "two children named 'grip' (the other at line 4)" in e.message


@pytest.mark.parametrize(("invariant", "line", "words"), [
    ("{plan-execution: grip, task-label: g}", 2, "should not be valid"),
    ("{plan-exec: grip}", 2, "'plan-exec' was unexpected"),
    ("{}", 2, "should be non-empty"),
    ("{task-path: /clean-floor/**x/navigate}", 2, "'**' must be a whole segment"),
    ("{task-path: /a//b}", 2, "empty segment"),
    ("{plan-execution: a/b}", 2, "does not match"),
])
def test_bad_anchors(tmp_path: Path, invariant: str, line: int, words: str) -> None:
    e = load_err(tmp_path, f"automaton: a\ninvariant: {invariant}\n")
    assert e.line == line and words in e.message


@pytest.mark.parametrize(("datum", "words"), [
    ('begin: {s: status()}', "status() is only available in end data, not in begin"),
    ('end: {s: begin("nope")}', "automaton 'a' has no begin datum 'nope'"),
    ('begin: {s: parent("x")}', "parent() cannot be used in root automaton 'a'"),
    ('begin: {s: robot}', "automata read fluents with fluent('robot')"),
    ('begin: {s: fluent(3)}', "fluent() takes a fluent name"),
    ('begin: {s: "pose("}', "syntax error"),
    ('begin: {s: unknown_fn(1)}', "unknown function 'unknown_fn'"),
    ('guard: begin("s")', "begin() cannot be used in a guard"),
])
def test_bad_data_sources(tmp_path: Path, datum: str, words: str) -> None:
    e = load_err(tmp_path, f"automaton: a\ninvariant: {{plan-execution: grip}}\n{datum}\n",
                 functions=WORLD.functions())
    assert e.line == 3 and words in e.message and "automaton 'a'" in e.message


def test_local_in_a_fluent_automaton(tmp_path: Path) -> None:
    e = load_err(tmp_path, """
automaton: visit
invariant: {fluent: person-in-kitchen}
begin: {x: local("hand")}
""")
    assert e.line == 3 and "anchored to a fluent, not a task" in e.message


def test_malformed_yaml_and_schema_violation(tmp_path: Path) -> None:
    e = load_err(tmp_path, "automata:\n  - automaton: a\n    invariant: {plan-execution: grip\n")
    assert e.line is not None and "malformed YAML" in e.message
    e = load_err(tmp_path, """
automata:
  - automaton: a
    invariant: {plan-execution: grip}
    interval: {rate: -1, data: {x: 1}}
""")
    assert e.line == 4 and "schema violation" in e.message


def test_listener_needs_the_functions_the_spec_calls() -> None:
    spec = load_experience_spec(SPECS / "heavy_lift.yaml")   # loaded without functions: accepted
    with pytest.raises(SpecError) as info:
        AutomataListener([spec])
    assert info.value.file == str(SPECS / "heavy_lift.yaml") and info.value.line == 7
    assert "unknown function 'object_mass'" in info.value.message
    AutomataListener([spec], functions=WORLD.functions())


@pytest.mark.parametrize(("pattern", "path", "hit"), [
    ("/clean-floor/**/navigate", "/clean-floor/navigate", True),
    ("/clean-floor/**/navigate", "/clean-floor/loop/go-to/navigate", True),
    ("/clean-floor/**/navigate", "/household/clean-floor/navigate", False),
    ("/clean-floor/**/navigate", "/clean-floor/navigate/move", False),
    ("/clean-floor/**/navigate", "/set-table/go-to/navigate", False),
    ("go-to/navigate", "/set-table/fetch/go-to/navigate", True),
    ("go-to/navigate", "/set-table/go-to/seq/navigate", False),
    ("**/nav*", "/a/navigate", True),
    ("/*/nav?gate", "/x/navigate", True),
    ("/*/nav?gate", "/x/y/navigate", False),
    ("/a.b/c", "/aXb/c", False),
])
def test_task_path_globs(pattern: str, path: str, hit: bool) -> None:
    assert bool(compile_task_path(pattern).match(path)) is hit


def test_render_tree_and_mermaid() -> None:
    spec = load_experience_spec(SPECS / "heavy_lift.yaml")
    console = Console(record=True, width=200)
    console.print(render_tree(spec))
    text = console.export_text()
    lines = text.splitlines()
    assert lines[0].startswith("heavy-lift  ") and "sha256:" + spec.content_hash[:12] in lines[0]
    assert 'heavy-lift  plan-execution: grip  guard: object_mass(local("object")) > 2' in lines[1]
    assert "begin: object = local(\"object\")" in text and "time-needed = duration()" in text
    mm = to_mermaid(load_experience_spec(SPECS / "place.yaml"))
    assert mm.splitlines() == [
        "flowchart TD",
        '  a0["<b>place</b><br/>plan-execution: place-object<br/>begin: object-goal<br/>end: used-arm, outcome"]',
        '  a1["<b>grip</b><br/>plan-execution: grip<br/>begin: robot, object, time<br/>end: time"]',
        "  a0 --> a1",
        '  a2["<b>release</b><br/>plan-execution: release<br/>begin: time<br/>end: reached, time"]',
        "  a0 --> a2",
    ]
