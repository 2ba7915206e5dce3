"""The data sources of automata expressions and their static checks.

Automata expressions read the world and the plan through eight functions (``fluent``,
``local``, ``begin``, ``parent``, ``status``, ``failure``, ``result``, ``duration``). Each
has its run-time implementation here (``_rt_*``, called with the activation as context)
and a compile-time check of its literal arguments, made by :class:`_EnvFactory` for one
automaton at one phase (condition, guard, begin, interval, end): unknown fluents,
unknown locals of the anchored task, ``begin()`` before it is recorded, ``status()``
outside end data. Split from :mod:`roll_cli.automata.spec` (which builds the spec tree
and calls this for every expression it compiles).
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Collection, Mapping
from typing import TYPE_CHECKING, Any

from roll_cli.core.enums import TaskKind
from roll_cli.core.errors import EvaluationError, SpecError
from roll_cli.expr import STDLIB, ExprEnv, Function
from roll_cli.world.base import PrimitiveSpec

from .anchors import Invariant

if TYPE_CHECKING:  # the plan package is only needed for type hints and duck-typed access
    from roll_cli.plan.parser import PlanLibrary

    from .spec import PlanSites

#: Names of the data-source functions automata add to the expression language.
SOURCE_FUNCTIONS = ("fluent", "local", "begin", "parent", "status", "failure", "result", "duration")


class _Static:
    """What static checks know about an automaton while its spec is built."""

    __slots__ = ("begin_names", "invariant", "name", "parent", "path")

    def __init__(self, name: str, path: str, invariant: Invariant, parent: _Static | None) -> None:
        self.name = name
        self.path = path
        self.invariant = invariant
        self.parent = parent
        self.begin_names: list[str] = []


def _rt_fluent(ctx: Any, name: Any) -> Any:
    reader = ctx.rt.fluents
    if reader is None:
        raise EvaluationError(f"fluent({name!r}): no fluents are readable yet "
                              "(pass fluents= to AutomataListener)")
    return reader.fluent(name)


def _rt_local(ctx: Any, name: Any, automaton: Any = None) -> Any:
    frame = ctx
    if automaton is not None:
        while frame is not None and frame.node.name != automaton:
            frame = frame.parent
        if frame is None:
            raise EvaluationError(f"local({name!r}, {automaton!r}): no enclosing automaton {automaton!r}")
    task = frame.task
    if task is None:
        raise EvaluationError(f"local({name!r}): automaton {frame.node.path!r} is anchored to no task")
    if task.kind is TaskKind.PRIMITIVE:
        args = task.args
        if name in args:
            return args[name]
        scope = frame.scope
        if name in scope:
            return scope[name]
    else:
        scope = frame.scope
        if name in scope:
            return scope[name]
        args = task.args
        if name in args:
            return args[name]
    raise EvaluationError(f"local({name!r}): task {task.path} has no variable {name!r}")


def _rt_begin(ctx: Any, name: Any) -> Any:
    try:
        return ctx.begin_values[name]
    except KeyError:
        raise EvaluationError(f"begin({name!r}): no such begin datum was recorded") from None


def _rt_parent(ctx: Any, name: Any) -> Any:
    p = ctx.parent
    if p is None:
        raise EvaluationError(f"parent({name!r}): the automaton has no parent")
    try:
        return p.begin_values[name]
    except KeyError:
        raise EvaluationError(f"parent({name!r}): the parent has no begin datum {name!r}") from None


def _rt_status(ctx: Any) -> Any:
    return None if ctx.outcome is None else str(ctx.outcome)


def _rt_failure(ctx: Any) -> Any:
    return ctx.failure_class


def _rt_result(ctx: Any) -> Any:
    return ctx.result


def _rt_duration(ctx: Any) -> Any:
    return None if ctx.t_end is None else ctx.t_end - ctx.t_begin


class _EnvFactory:
    """Builds the expression environment of one automaton at one phase (when the
    expression is evaluated: ``condition``, ``guard``, ``begin``, ``interval``, ``end``),
    with the static checks of the data sources (they run at compile time with the
    literal arguments)."""

    def __init__(self, *, functions: Mapping[str, Function] | None,
                 fluent_names: Collection[str] | None,
                 plans: PlanLibrary | None,
                 primitives: Mapping[str, PrimitiveSpec] | None,
                 permissive: bool, strict_targets: bool = True, sites: PlanSites | None = None) -> None:
        self.strict_targets = strict_targets
        self.unknown_targets: list[str] = []
        self.sites = sites
        self.warnings: list[str] = []
        self.functions = dict(STDLIB)
        clash = set(functions or {}) & set(SOURCE_FUNCTIONS)
        if clash:
            raise SpecError(f"world/learned functions may not be named like automaton data sources: "
                            f"{', '.join(sorted(clash))}")
        self.functions.update(functions or {})
        self.fluent_names = frozenset(fluent_names) if fluent_names is not None else None
        self.plans = plans
        if primitives is None and plans is not None:
            primitives = getattr(plans, "primitives", None)  # a PlanLibrary knows its primitives
        self.primitives = primitives
        self.permissive = permissive

    # -- static knowledge ------------------------------------------------------------

    def anchor_variables(self, inv: Invariant) -> frozenset[str] | None:
        """Variable names a ``local`` of a task anchored by ``inv`` may read, or ``None``
        if that cannot be known statically (the anchor kind knows: :meth:`Anchor.variables`)."""
        plan_map = getattr(self.plans, "plans", None) if self.plans is not None else None
        return inv.anchor.variables(inv.target, plan_map, self.primitives)

    def check_target(self, inv: Invariant) -> str | None:
        """Error message if the anchor's target names nothing known (checked with a plan
        library only: :meth:`Anchor.check_target`); with ``strict_targets`` off the target
        is noted in ``unknown_targets`` instead."""
        if self.plans is None:
            return None
        plan_map = getattr(self.plans, "plans", None) or {}
        msg = inv.anchor.check_target(inv.target, plan_map, self.primitives or {})
        if msg is None:
            return None
        if not self.strict_targets:
            self.unknown_targets.append(inv.target)  # type: ignore[arg-type]
            return None
        return msg

    def anchor_warnings(self, inv: Invariant) -> list[str]:
        """What the anchor can never match in the known plans (:meth:`Anchor.warnings`);
        ``[]`` without ``sites``."""
        if self.sites is None or inv.program is None:
            return []
        return inv.anchor.warnings(inv, self.sites.sites, self.sites.where)

    # -- environments ----------------------------------------------------------------

    def env(self, st: _Static, phase: str, source: Any) -> ExprEnv:
        """The environment for an expression of automaton ``st`` evaluated at ``phase``."""
        fns = dict(self.functions)
        fns.update(self._sources(st, phase))
        if self.permissive and isinstance(source, str):
            for name in _called_names(source):
                if name not in fns:
                    fns[name] = Function(fn=_unbound(name), min_args=0, max_args=None,
                                         doc="placeholder: bound when the listener is created")
        return ExprEnv(functions=fns, names=_no_bare_names)

    def _sources(self, st: _Static, phase: str) -> dict[str, Function]:
        fluent_names = self.fluent_names

        def check_fluent(lits: list[Any]) -> str | None:
            n = lits[0]
            if n is None:
                return None
            if not isinstance(n, str):
                return f"fluent() takes a fluent name (text), got {n!r}"
            if fluent_names is not None and n not in fluent_names:
                return f"unknown fluent {n!r} (known: {', '.join(sorted(fluent_names)) or 'none'})"
            return None

        def check_local(lits: list[Any]) -> str | None:
            n = lits[0]
            auto = lits[1] if len(lits) > 1 else None
            if n is not None and not isinstance(n, str):
                return f"local() takes a variable name (text), got {n!r}"
            target: _Static | None = st
            if len(lits) > 1:
                if auto is None:
                    return None  # computed automaton name: checked at run time
                target = st
                while target is not None and target.name != auto:
                    target = target.parent
                if target is None:
                    chain = []
                    s: _Static | None = st
                    while s is not None:
                        chain.append(s.name)
                        s = s.parent
                    return (f"local({n!r}, {auto!r}): {auto!r} is not this automaton or an enclosing one "
                            f"(enclosing: {', '.join(chain)})")
            assert target is not None
            if not target.invariant.has_task:
                return (f"local({n!r}): automaton {target.name!r} is anchored to a fluent, not a task, so "
                        "it has no local variables; name an enclosing automaton: local(name, automaton)")
            if n is None:
                return None
            variables = self.anchor_variables(target.invariant)
            if variables is not None and n not in variables:
                return (f"unknown local {n!r} of {target.invariant.target!r} "
                        f"(known: {', '.join(sorted(variables)) or 'none'})")
            return None

        def check_begin(lits: list[Any]) -> str | None:
            if phase in ("condition", "guard"):
                return f"begin() cannot be used in a {phase}: begin data is recorded after it"
            n = lits[0]
            if n is None:
                return None
            if n not in st.begin_names:
                if phase == "begin":
                    return f"begin({n!r}): no begin datum {n!r} is defined before this one"
                return f"begin({n!r}): automaton {st.name!r} has no begin datum {n!r}"
            return None

        def check_parent(lits: list[Any]) -> str | None:
            if st.parent is None:
                return f"parent() cannot be used in root automaton {st.name!r}: it has no parent"
            n = lits[0]
            if n is not None and n not in st.parent.begin_names:
                return f"parent({n!r}): parent automaton {st.parent.name!r} has no begin datum {n!r}"
            return None

        def end_only(fname: str) -> Callable[[list[Any]], str | None]:
            def check(_lits: list[Any]) -> str | None:
                if phase != "end":
                    return f"{fname}() is only available in end data, not in {phase}"
                return None
            return check

        return {
            "fluent": Function(_rt_fluent, 1, 1, True, check_fluent, "value of a fluent"),
            "local": Function(_rt_local, 1, 2, True, check_local,
                              "local(name, automaton=this): variable of an anchored task"),
            "begin": Function(_rt_begin, 1, 1, True, check_begin, "this activation's begin datum"),
            "parent": Function(_rt_parent, 1, 1, True, check_parent, "the parent activation's begin datum"),
            "status": Function(_rt_status, 0, 0, True, end_only("status"), "outcome at end"),
            "failure": Function(_rt_failure, 0, 0, True, end_only("failure"), "failure class at end"),
            "result": Function(_rt_result, 0, 0, True, end_only("result"), "the task's result at end"),
            "duration": Function(_rt_duration, 0, 0, True, end_only("duration"), "t_end - t_begin at end"),
        }


def _no_bare_names(name: str) -> str | None:
    return (f"unknown name {name!r}: automata read fluents with fluent({name!r}) "
            f"and task variables with local({name!r})")


def _unbound(name: str) -> Callable[..., Any]:
    def fn(*_args: Any) -> Any:
        raise EvaluationError(f"function {name!r} was not bound (load the spec with functions=)")
    return fn


def _called_names(source: str) -> set[str]:
    """Names of the functions an expression calls (for permissive loading)."""
    try:
        tree = ast.parse(source.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return set()  # compile_expr reports it properly
    return {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
