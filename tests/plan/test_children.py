"""Plan steps know their children (``Step.children``, as py_trees' ``iterate``): every
walker of the plan tree (static checks, cycle check, ``bind`` targets) is built on them,
so a construct with other attribute names is never skipped."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import ClassVar

import pytest

from roll_cli.core.enums import TaskKind
from roll_cli.core.errors import SpecError
from roll_cli.plan import ast, check_against_world
from roll_cli.plan.parser import PlanLibrary, _can_end_plan, _check_cycles
from tests.plan.recording import load, write


@dataclass(frozen=True, slots=True, kw_only=True)
class Twice(ast.Step):
    """A construct of a third party whose sub-steps are not called steps/body/then/orelse."""

    kind: ClassVar[TaskKind] = TaskKind.SEQ
    keyword: ClassVar[str] = "twice"
    blocks: ClassVar[tuple[tuple[str, str], ...]] = (("do", "actions"),)
    actions: tuple[ast.Step, ...]


def _prim(name: str) -> ast.CallPrimitive:
    return ast.CallPrimitive(name=name, args=(), file="p.yaml", line=3)


def _library(body: tuple[ast.Step, ...]) -> PlanLibrary:
    plan = ast.PlanDef(name="main", params=(), defaults=MappingProxyType({}), variables=frozenset(), body=body,
                       file="p.yaml", line=1)
    return PlanLibrary(plans=MappingProxyType({"main": plan}), default_plan="main", files=("p.yaml",),
                       primitives=MappingProxyType({}), functions=frozenset(), expressions=())


def test_keywords_are_the_constructs() -> None:
    assert ast.KEYWORDS == {"seq", "par", "pursue", "try-in-order", "with-retry", "if", "loop", "for-each",
                            "let", "set", "wait-for", "wait", "fail", "return", "call"}
    assert all(cls.keyword == kw for kw, cls in ast.CONSTRUCTS.items())


def test_children_in_written_order(tmp_path: Path) -> None:
    lib = load(write(tmp_path, """
        plans:
          main:
            body:
              - if:
                  cond: "true"
                  then: [{beep: null}, {count: {n: 1}}]
                  else: [{wait: 1}]
              - with-retry: {times: 1, body: [{beep: null}]}
              - loop: {times: 2, body: [{wait: 1}]}
              - seq: [{par: [{beep: null}, {beep: null}]}]
        """))
    body = lib.get("main").body
    assert [c.kind for c in body[0].children()] == [TaskKind.PRIMITIVE, TaskKind.PRIMITIVE, TaskKind.WAIT]
    assert [type(c).__name__ for c in body[1].children()] == ["CallPrimitive"]
    assert [type(c).__name__ for c in body[2].children()] == ["Wait"]
    assert [type(s).__name__ for s in ast.walk_steps(body)] == [
        "If", "CallPrimitive", "CallPrimitive", "Wait", "WithRetry", "CallPrimitive", "Loop", "Wait",
        "Seq", "Par", "CallPrimitive", "CallPrimitive"]
    assert body[1].children()[0].children() == ()


def test_check_against_world_sees_a_primitive_inside_any_construct() -> None:
    lib = _library((Twice(actions=(_prim("zap"),), file="p.yaml", line=2),))
    with pytest.raises(SpecError, match="primitive 'zap' is not offered by the world 'toy'"):
        check_against_world(lib, functions=(), fluent_names=(), primitives=("beep",), world_name="toy")


def test_the_cycle_check_sees_a_fail_inside_any_construct() -> None:
    fail = ast.Fail(failure_class="stop", file="p.yaml", line=2)
    twice = Twice(actions=(fail,), file="p.yaml", line=2)
    assert _can_end_plan(twice)
    call = ast.CallPlan(name="main", args=(), file="p.yaml", line=3)
    # the call after a construct that may end the plan is not unconditional: no cycle error
    _check_cycles(_library((twice, call)).plans)
    with pytest.raises(SpecError, match="calls itself unconditionally"):
        _check_cycles(_library((Twice(actions=(), file="p.yaml", line=2), call)).plans)
