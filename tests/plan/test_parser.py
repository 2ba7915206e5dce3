"""Loading plan files: the AST, schema errors and static checks with file and line."""

from __future__ import annotations

from pathlib import Path

import pytest

from roll_cli.core.errors import SpecError
from roll_cli.plan import Interpreter, load_library
from roll_cli.plan import ast as A
from roll_cli.world.toy import ToyWorld
from tests.plan.recording import load, write


def error_of(tmp_path: Path, text: str, **files: str) -> SpecError:
    for name, body in files.items():
        write(tmp_path, body, name.replace("_", "-") + ".yaml")
    with pytest.raises(SpecError) as info:
        load(write(tmp_path, text))
    return info.value


GOOD = """
    imports: [lib.yaml]
    plans:
      main:
        doc: The main plan.
        params: {n: 2, who: "'cup'"}
        body:
          - let: {k: n + 1}
          - for-each:
              var: i
              in: "[1, 2]"
              body:
                - set: {k: k + i}
          - fetch: {what: who}
            bind: got
            label: fetching
          - return: got
      second:
        params: [a]
        body:
          - beep: null
    """
LIB = """
    plans:
      fetch:
        params: [what]
        body:
          - with-retry:
              times: 2
              on: grip-out-of-reach
              body:
                - grip: {object: what}
    """


def test_load_builds_the_ast(tmp_path: Path) -> None:
    write(tmp_path, LIB, "lib.yaml")
    lib = load(write(tmp_path, GOOD))
    assert lib.default_plan == "main"
    assert lib.files == (str(tmp_path / "plans.yaml"), str(tmp_path / "lib.yaml"))
    assert set(lib.plans) == {"main", "second", "fetch"}
    main = lib.get("main")
    assert main.params == ("n", "who") and main.required == ()
    assert main.defaults["n"].source == "2" and main.defaults["who"].source == "'cup'"
    assert main.variables == frozenset({"n", "who", "k", "i", "got"})
    assert (main.file, main.line, main.doc) == (str(tmp_path / "plans.yaml"), 3, "The main plan.")
    let, for_each, call, ret = main.body
    assert isinstance(let, A.Let) and let.line == 7 and let.bindings[0][0] == "k"
    assert isinstance(for_each, A.ForEach) and for_each.var == "i" and for_each.line == 8
    assert isinstance(for_each.body[0], A.Set) and for_each.body[0].line == 12
    assert isinstance(call, A.CallPlan) and (call.name, call.label, call.bind, call.line) == (
        "fetch", "fetching", "got", 13)
    assert isinstance(ret, A.Return)
    fetch = lib.get("fetch")
    assert fetch.file == str(tmp_path / "lib.yaml")
    retry = fetch.body[0]
    assert isinstance(retry, A.WithRetry) and retry.times == 2 and retry.on == frozenset({"grip-out-of-reach"})
    grip = retry.body[0]
    assert isinstance(grip, A.CallPrimitive) and grip.name == "grip" and [a for a, _ in grip.args] == ["object"]
    assert lib.get("second").required == ("a",)


def test_get_unknown_plan_lists_known(tmp_path: Path) -> None:
    write(tmp_path, LIB, "lib.yaml")
    lib = load(write(tmp_path, GOOD))
    with pytest.raises(SpecError, match=r"unknown plan 'nope' \(known plans: fetch, main, second\)"):
        lib.get("nope")


def test_malformed_yaml(tmp_path: Path) -> None:
    e = error_of(tmp_path, "plans:\n  main:\n    body: [beep: null\n")
    assert e.file == str(tmp_path / "plans.yaml") and e.line == 4 and "malformed YAML" in e.message


@pytest.mark.parametrize("text, line, words", [
    ("plans:\n  main:\n    bdy: []\n", 2, "'body' is a required property"),
    ("plans:\n  main:\n    body:\n      - seq: 3\n", 4, "is not of type 'array'"),
    ("plans:\n  main:\n    body:\n      - wait: 1\n        lable: x\n", 5, "'x' is not valid"),
    ("plans:\n  ok:\n    body: [{wait: 1}]\n  Main Plan:\n    body:\n      - beep: null\n", 4,
     "plan name 'Main Plan' is not valid"),
    ("plans:\n  main:\n    body:\n      - if: {cond: 'true', then: [{beep: null}], ells: []}\n", 4, "ells"),
    ("plans:\n  main:\n    body:\n      - let: {1x: 2}\n", 4, "does not match"),
    ("plans:\n  main:\n    body: []\n", 3, "should be non-empty"),
    ("plns: {}\n", 1, "'plans' is a required property"),
])
def test_schema_errors_have_lines(tmp_path: Path, text: str, line: int, words: str) -> None:
    e = error_of(tmp_path, text)
    assert e.line == line, e
    assert "schema violation" in e.message and words in e.message


@pytest.mark.parametrize("body, line, words", [
    ("- {beep: null, wait: 1}", 4, "exactly one construct or call (found 'beep', 'wait')"),
    ("- label: x", 4, "exactly one construct or call (found none)"),
    ("- fly: {to: 1}", 4, "unknown plan or primitive 'fly' (plans: main; primitives: beep, count, grip, move"),
    ("- navigate: {goal: 1, speed: 2}", 4, "primitive 'navigate' has no parameter 'speed' (its parameters: goal)"),
    ("- navigate: null", 4, "call of primitive 'navigate' misses argument(s) 'goal'"),
    ("- wait: \"frobnicate(1)\"", 4, "unknown function 'frobnicate'"),
    ("- wait: \"x + 1\"", 4, "variable 'x' is never bound in plan 'main' (its variables: none)"),
    ("- set: {y: 1}", 4, "set: variable 'y' is never bound in plan 'main'"),
    ("- wait: \"1 +\"", 4, "syntax error"),
    ("- let: {pi: 1}", 1, "'pi' is a constant and cannot be a variable"),
    ("- let: {true: 1}", 4, "True is not of type 'string'"),
])
def test_static_errors_have_lines(tmp_path: Path, body: str, line: int, words: str) -> None:
    e = error_of(tmp_path, f"plans:\n  main:\n    body:\n      {body}\n")
    assert e.file == str(tmp_path / "plans.yaml")
    assert words in e.message, e.message
    if line != 1:
        assert e.line == line, e


def test_variable_bound_later_in_the_plan_is_accepted(tmp_path: Path) -> None:
    lib = load(write(tmp_path, """
        plans:
          main:
            body:
              - loop:
                  times: 2
                  body:
                    - if:
                        cond: "n > 0"
                        then: [{beep: null}]
                    - let: {n: 1}
        """))
    assert lib.get("main").variables == frozenset({"n"})


def test_plan_call_argument_checks(tmp_path: Path) -> None:
    e = error_of(tmp_path, """
        plans:
          main:
            body:
              - helper: {a: 1}
          helper:
            params: [a, b]
            body:
              - beep: null
        """)
    assert (e.line, e.message) == (4, "call of plan 'helper' misses argument(s) 'b'")
    e = error_of(tmp_path, """
        plans:
          main:
            body:
              - helper: {c: 1}
          helper:
            params: {a: 1}
            body:
              - beep: null
        """)
    assert e.line == 4 and "plan 'helper' has no parameter 'c' (its parameters: a)" in e.message


def test_import_cycle(tmp_path: Path) -> None:
    e = error_of(tmp_path, "imports: [b.yaml]\nplans:\n  main:\n    body:\n      - beep: null\n",
                 b="imports: [c.yaml]\nplans:\n  pb:\n    body:\n      - beep: null\n",
                 c="imports: [plans.yaml]\nplans:\n  pc:\n    body:\n      - beep: null\n")
    assert "import cycle: plans.yaml -> b.yaml -> c.yaml -> plans.yaml" in e.message
    assert e.file == str(tmp_path / "c.yaml") and e.line == 1


def test_missing_import(tmp_path: Path) -> None:
    e = error_of(tmp_path, "imports: [x.yaml, nope.yaml]\nplans:\n  main:\n    body:\n      - beep: null\n",
                 x="plans:\n  px:\n    body:\n      - beep: null\n")
    assert e.line == 1 and "nope.yaml" in e.message and "does not exist" in e.message


def test_duplicate_plan_across_files(tmp_path: Path) -> None:
    e = error_of(tmp_path, "imports: [b.yaml]\nplans:\n  main:\n    body:\n      - beep: null\n",
                 b="plans:\n  other:\n    body:\n      - beep: null\n  main:\n    body:\n      - beep: null\n")
    assert e.file == str(tmp_path / "b.yaml") and e.line == 5
    assert f"plan 'main' is defined twice: here and in {tmp_path / 'plans.yaml'}:3" in e.message


def test_unconditional_call_cycle_is_rejected(tmp_path: Path) -> None:
    e = error_of(tmp_path, """
        plans:
          a:
            body:
              - beep: null
              - b: null
          b:
            body:
              - par:
                  - beep: null
                  - a: null
        """)
    assert e.line == 10
    assert "plan 'a' calls itself unconditionally (a -> b -> a)" in e.message


def test_guarded_recursion_is_accepted(tmp_path: Path) -> None:
    lib = load(write(tmp_path, """
        plans:
          a:
            params: [n]
            body:
              - try-in-order:
                  - fail: {class: x}
                  - a: {n: n - 1}
              - if:
                  cond: n > 0
                  then: [{a: {n: n - 1}}]
              - return: n
              - a: {n: 0}
        """))
    assert "a" in lib.plans


def test_plan_named_like_a_primitive_or_keyword(tmp_path: Path) -> None:
    e = error_of(tmp_path, "plans:\n  beep:\n    body:\n      - wait: 1\n")
    assert e.line == 2 and "has the name of a primitive" in e.message
    e = error_of(tmp_path, "plans:\n  seq:\n    body:\n      - wait: 1\n")
    assert e.line == 2 and "is a keyword" in e.message


def test_world_checks_at_interpreter_creation(tmp_path: Path) -> None:
    world = ToyWorld()
    lib = load(write(tmp_path, "plans:\n  main:\n    body:\n      - wait-for: \"fluent('roboto')\"\n"), world)
    with pytest.raises(SpecError) as info:
        Interpreter(lib, world)
    assert info.value.line == 4 and "unknown fluent 'roboto'" in info.value.message
    lib = load_library(write(tmp_path, "plans:\n  main:\n    body:\n      - call: \"learned(1)\"\n"),
                       primitives=world.primitives(), functions=["learned"])
    assert lib.functions == frozenset({"learned"})
    with pytest.raises(SpecError) as info:
        Interpreter(lib, world)
    assert info.value.line == 4 and "function 'learned' is used by the plans" in info.value.message


def test_yaml_on_key_is_not_a_boolean(tmp_path: Path) -> None:
    lib = load(write(tmp_path, LIB))
    assert lib.get("fetch").body[0].on == frozenset({"grip-out-of-reach"})  # type: ignore[attr-defined]
