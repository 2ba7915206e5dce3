"""The plan language's abstract syntax: one frozen dataclass per construct.

Every node knows the file and line it came from. Expressions are compiled once, at load
time (:class:`roll_cli.expr.Compiled`); the interpreter only calls them.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import ClassVar

from roll_cli.core.enums import TaskKind
from roll_cli.expr.compiler import Compiled

Bindings = tuple[tuple[str, Compiled], ...]


@dataclass(frozen=True, slots=True, kw_only=True)
class Step:
    """Base of all steps.

    Attributes:
        file: The plan file the step is written in.
        line: Its 1-based line.
        label: The label the plan gave the step, if any.
        bind: Local variable that receives the step's result, if any.
    """

    kind: ClassVar[TaskKind]
    #: The construct's keyword in a plan file (``""`` for a call of a plan or primitive).
    keyword: ClassVar[str] = ""
    #: Where the construct's sub-steps are, in order: pairs of (the key inside the
    #: construct's YAML value, ``""`` when the value itself is the list of steps; the
    #: attribute of the node). The one declaration :meth:`children`, :func:`walk_steps`
    #: and the parser's walk over the YAML read.
    blocks: ClassVar[tuple[tuple[str, str], ...]] = ()
    file: str
    line: int | None
    label: str | None = None
    bind: str | None = None

    def children(self) -> tuple[Step, ...]:
        """The step's direct sub-steps, in written order (``()`` for a leaf), as
        py_trees' ``children``: every walker of the plan tree is built on it."""
        if not self.blocks:
            return ()
        out: tuple[Step, ...] = ()
        for _key, attr in self.blocks:
            out += getattr(self, attr)
        return out

    def unconditional(self) -> tuple[Step, ...]:
        """The sub-steps every execution of this step begins unless something fails or
        returns first (the cycle check follows them); ``()`` unless a construct says so."""
        return ()


@dataclass(frozen=True, slots=True, kw_only=True)
class Seq(Step):
    """``seq: [steps]``: run the steps in order."""

    kind: ClassVar[TaskKind] = TaskKind.SEQ
    keyword: ClassVar[str] = "seq"
    blocks: ClassVar[tuple[tuple[str, str], ...]] = (("", "steps"),)
    steps: tuple[Step, ...]

    def unconditional(self) -> tuple[Step, ...]:
        """All of its steps."""
        return self.steps


@dataclass(frozen=True, slots=True, kw_only=True)
class Par(Step):
    """``par: [steps]``: run all branches concurrently; fail as soon as one fails."""

    kind: ClassVar[TaskKind] = TaskKind.PAR
    keyword: ClassVar[str] = "par"
    blocks: ClassVar[tuple[tuple[str, str], ...]] = (("", "steps"),)
    steps: tuple[Step, ...]

    def unconditional(self) -> tuple[Step, ...]:
        """All of its branches (they all begin)."""
        return self.steps


@dataclass(frozen=True, slots=True, kw_only=True)
class Pursue(Step):
    """``pursue: [steps]``: run concurrently, end with the first branch that ends."""

    kind: ClassVar[TaskKind] = TaskKind.PURSUE
    keyword: ClassVar[str] = "pursue"
    blocks: ClassVar[tuple[tuple[str, str], ...]] = (("", "steps"),)
    steps: tuple[Step, ...]


@dataclass(frozen=True, slots=True, kw_only=True)
class TryInOrder(Step):
    """``try-in-order: [steps]``: try each alternative until one succeeds."""

    kind: ClassVar[TaskKind] = TaskKind.TRY_IN_ORDER
    keyword: ClassVar[str] = "try-in-order"
    blocks: ClassVar[tuple[tuple[str, str], ...]] = (("", "steps"),)
    steps: tuple[Step, ...]

    def unconditional(self) -> tuple[Step, ...]:
        """Its first alternative."""
        return self.steps[:1]


@dataclass(frozen=True, slots=True, kw_only=True)
class WithRetry(Step):
    """``with-retry``: run ``body``; on a failure of a class in ``on`` (any if ``None``)
    run it again, at most ``times`` more times."""

    kind: ClassVar[TaskKind] = TaskKind.WITH_RETRY
    keyword: ClassVar[str] = "with-retry"
    blocks: ClassVar[tuple[tuple[str, str], ...]] = (("body", "body"),)
    times: int
    on: frozenset[str] | None
    body: tuple[Step, ...]

    def unconditional(self) -> tuple[Step, ...]:
        """Its body."""
        return self.body


@dataclass(frozen=True, slots=True, kw_only=True)
class If(Step):
    """``if: {cond, then, else}``."""

    kind: ClassVar[TaskKind] = TaskKind.IF
    keyword: ClassVar[str] = "if"
    blocks: ClassVar[tuple[tuple[str, str], ...]] = (("then", "then"), ("else", "orelse"))
    cond: Compiled
    then: tuple[Step, ...]
    orelse: tuple[Step, ...] = ()


@dataclass(frozen=True, slots=True, kw_only=True)
class Loop(Step):
    """``loop: {while, times, body}``: repeat while ``cond`` holds and at most ``times``
    times (``times`` is evaluated once, when the loop begins)."""

    kind: ClassVar[TaskKind] = TaskKind.LOOP
    keyword: ClassVar[str] = "loop"
    blocks: ClassVar[tuple[tuple[str, str], ...]] = (("body", "body"),)
    cond: Compiled | None
    times: Compiled | None
    body: tuple[Step, ...]


@dataclass(frozen=True, slots=True, kw_only=True)
class ForEach(Step):
    """``for-each: {var, in, body}``: bind ``var`` to each item of a list in turn."""

    kind: ClassVar[TaskKind] = TaskKind.FOR_EACH
    keyword: ClassVar[str] = "for-each"
    blocks: ClassVar[tuple[tuple[str, str], ...]] = (("body", "body"),)
    var: str
    items: Compiled
    body: tuple[Step, ...]


@dataclass(frozen=True, slots=True, kw_only=True)
class Let(Step):
    """``let: {name: expr, ...}``: bind locals in the plan's frame, in order."""

    kind: ClassVar[TaskKind] = TaskKind.LET
    keyword: ClassVar[str] = "let"
    bindings: Bindings


@dataclass(frozen=True, slots=True, kw_only=True)
class Set(Step):
    """``set: {name: expr, ...}``: assign existing locals, in order."""

    kind: ClassVar[TaskKind] = TaskKind.SET
    keyword: ClassVar[str] = "set"
    bindings: Bindings


@dataclass(frozen=True, slots=True, kw_only=True)
class WaitFor(Step):
    """``wait-for``: block until ``cond`` holds (checked each tick); fail with
    ``timeout`` after ``timeout`` simulated seconds."""

    kind: ClassVar[TaskKind] = TaskKind.WAIT_FOR
    keyword: ClassVar[str] = "wait-for"
    cond: Compiled
    timeout: Compiled | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class Wait(Step):
    """``wait: seconds``: let simulated time pass."""

    kind: ClassVar[TaskKind] = TaskKind.WAIT
    keyword: ClassVar[str] = "wait"
    seconds: Compiled


@dataclass(frozen=True, slots=True, kw_only=True)
class Fail(Step):
    """``fail: {class, message}``: fail with a failure class."""

    kind: ClassVar[TaskKind] = TaskKind.FAIL
    keyword: ClassVar[str] = "fail"
    failure_class: str
    message: str | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class Return(Step):
    """``return: expr``: end the enclosing plan with a value. Not a task of its own."""

    kind: ClassVar[TaskKind] = TaskKind.PLAN  # never used: a return is not a task
    keyword: ClassVar[str] = "return"
    value: Compiled


@dataclass(frozen=True, slots=True, kw_only=True)
class CallFunction(Step):
    """``call: expr``: evaluate an expression (a world or learned function) as a task of
    its own; its value is the task's result (``bind`` it)."""

    kind: ClassVar[TaskKind] = TaskKind.CALL
    keyword: ClassVar[str] = "call"
    expr: Compiled


@dataclass(frozen=True, slots=True, kw_only=True)
class CallPlan(Step):
    """``NAME: {param: expr}`` where NAME is a plan."""

    kind: ClassVar[TaskKind] = TaskKind.PLAN
    name: str
    args: Bindings


@dataclass(frozen=True, slots=True, kw_only=True)
class CallPrimitive(Step):
    """``NAME: {param: expr}`` where NAME is a primitive of the world."""

    kind: ClassVar[TaskKind] = TaskKind.PRIMITIVE
    name: str
    args: Bindings


@dataclass(frozen=True, slots=True)
class PlanDef:
    """A named plan.

    Attributes:
        name: The plan's name.
        params: Parameter names, in order.
        defaults: Default-value expressions of the optional parameters (evaluated at call
            time in the new frame, so they may use earlier parameters).
        variables: Every name the plan can bind: parameters, ``let`` and ``set``
            targets, ``for-each`` variables and ``bind`` targets.
        body: The steps, run in sequence.
        file: The file the plan is defined in.
        line: The line of its name.
        doc: Its documentation.
    """

    name: str
    params: tuple[str, ...]
    defaults: Mapping[str, Compiled]
    variables: frozenset[str]
    body: tuple[Step, ...]
    file: str
    line: int | None
    doc: str = ""
    required: tuple[str, ...] = field(default=())


#: The constructs by keyword. A new construct is a :class:`Step` subclass with its
#: ``keyword`` and ``blocks``, listed here (see docs/plan-interpreter.md, "Where to add a
#: plan construct").
CONSTRUCTS: Mapping[str, type[Step]] = {cls.keyword: cls for cls in (
    Seq, Par, Pursue, TryInOrder, WithRetry, If, Loop, ForEach, Let, Set, WaitFor, Wait, Fail, Return,
    CallFunction)}
#: The construct keywords of a step (everything else is a call of a plan or primitive).
KEYWORDS: frozenset[str] = frozenset(CONSTRUCTS)
#: Keys of a step that are not its construct.
STEP_OPTIONS: frozenset[str] = frozenset({"label", "bind"})


def walk_steps(steps: tuple[Step, ...]) -> Iterator[Step]:
    """Every step of ``steps`` and their descendants, depth first, parents first (as
    py_trees' ``iterate``), built on :meth:`Step.children`."""
    for s in steps:
        yield s
        yield from walk_steps(s.children())
