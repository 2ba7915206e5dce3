"""Experience specs: YAML -> JSON Schema -> frozen dataclasses, with static checks.

An experience spec defines a tree of experience automata (see ``docs/automata.md``).
Loading validates the file against ``experience.schema.json``, compiles every
expression once with :func:`roll_cli.expr.compile_expr`, and checks statically, with the
file and line, everything that can be known before a run: unknown fluents, unknown
locals of plan-anchored automata, unknown enclosing automata, data sources used at the
wrong event, bad task-path patterns, duplicate sibling names.
"""

from __future__ import annotations

import ast
import hashlib
import re
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.core.enums import SEP, AnchorKind, DataEvent, TaskKind
from roll_cli.core.errors import EvaluationError, SpecError
from roll_cli.expr import STDLIB, Compiled, ExprEnv, Function, compile_expr
from roll_cli.spec.loader import load_yaml_text, read_yaml
from roll_cli.spec.schemas import validate
from roll_cli.world.base import PrimitiveSpec

if TYPE_CHECKING:  # the plan package is only needed for type hints and duck-typed access
    from roll_cli.plan.parser import PlanLibrary

#: Default sampling rate of interval data, in Hz of simulated time.
DEFAULT_RATE = 10.0

#: A fluent anchor that is just a name (``person-in-kitchen``) reads that fluent.
_BARE_FLUENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")

#: Names of the data-source functions automata add to the expression language.
SOURCE_FUNCTIONS = ("fluent", "local", "begin", "parent", "status", "failure", "result", "duration")


@dataclass(frozen=True, slots=True)
class Invariant:
    """The anchor of an automaton.

    Attributes:
        program: The program anchor (plan-execution, task-label or task-path), or
            ``None`` for a pure fluent anchor.
        target: The plan/primitive name, the label, or the path pattern.
        fluent: The fluent condition as written (a bare fluent name or an expression),
            or ``None``. Combined with a program anchor, the automaton is active while
            the task runs and the condition holds.
        condition: The compiled fluent condition.
        path_regex: The compiled task-path pattern (task-path anchors only).
        line: Line of the invariant in the spec file.
    """

    program: AnchorKind | None
    target: str | None
    fluent: str | None
    condition: Compiled | None
    path_regex: re.Pattern[str] | None = None
    line: int | None = None

    @property
    def kind(self) -> AnchorKind:
        """The program anchor's kind, or :attr:`AnchorKind.FLUENT` for a pure fluent anchor."""
        return self.program if self.program is not None else AnchorKind.FLUENT

    @property
    def has_task(self) -> bool:
        """True if activations are anchored to a task (a program anchor)."""
        return self.program is not None

    def describe(self) -> str:
        """One-line text form, e.g. ``plan-execution: navigate, fluent: carrying``."""
        parts = []
        if self.program is not None:
            parts.append(f"{self.program.value}: {self.target}")
        if self.fluent is not None:
            parts.append(f"fluent: {self.fluent}")
        return ", ".join(parts)


@dataclass(frozen=True, slots=True)
class DatumSpec:
    """One named datum of an automaton.

    Attributes:
        name: Unique within its automaton and event.
        event: When it is recorded.
        source: The expression text.
        expr: The compiled expression.
        line: Line in the spec file.
    """

    name: str
    event: DataEvent
    source: str
    expr: Compiled
    line: int | None = None


@dataclass(frozen=True, slots=True)
class AutomatonSpec:
    """One experience automaton and its children.

    Attributes:
        name: The automaton's name, unique among its siblings.
        path: ``/``-joined names from the root automaton, e.g. ``place/grip``.
        invariant: Its anchor.
        guard: Condition evaluated at each would-be begin; a false guard means that
            activation does not count (no experience, no children).
        begin: Data recorded at the begin event, in order.
        end: Data recorded at the end event, in order.
        interval: Data sampled while active.
        rate: Sampling rate of interval data, Hz of simulated time.
        children: The sub-automata.
        line: Line of the automaton in the spec file.
        doc: Free text.
    """

    name: str
    path: str
    invariant: Invariant
    guard: Compiled | None
    begin: tuple[DatumSpec, ...]
    end: tuple[DatumSpec, ...]
    interval: tuple[DatumSpec, ...]
    rate: float
    children: tuple[AutomatonSpec, ...]
    line: int | None = None
    doc: str = ""

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``roll spec show --json``: the anchor, the data (name, event,
        expression, line) and the children."""
        inv = self.invariant
        return {
            "name": self.name, "path": self.path, "line": self.line,
            "anchor": {"kind": inv.kind.value, "target": inv.target, "fluent": inv.fluent},
            "guard": self.guard.source if self.guard is not None else None,
            "data": [{"name": d.name, "event": d.event.value, "expr": d.source, "line": d.line}
                     for d in (*self.begin, *self.end, *self.interval)],
            "rate_hz": self.rate if self.interval else None,
            "children": [c.to_json() for c in self.children],
        }

    def walk(self) -> list[AutomatonSpec]:
        """This automaton and all its descendants, depth first (parents first)."""
        out = [self]
        for c in self.children:
            out.extend(c.walk())
        return out


@dataclass(frozen=True, slots=True)
class ExperienceSpec:
    """A loaded experience spec file.

    Attributes:
        file: The file it was loaded from.
        name: The spec's ``name`` key, else the file's stem.
        content_hash: sha256 of the file's text (experiences of different versions of a
            spec never mix in the store).
        text: The file's text.
        automata: The root automata.
        doc: Free text.
    """

    file: str
    name: str
    content_hash: str
    text: str
    automata: tuple[AutomatonSpec, ...]
    doc: str = ""

    def walk(self) -> list[AutomatonSpec]:
        """All automata, depth first."""
        out: list[AutomatonSpec] = []
        for a in self.automata:
            out.extend(a.walk())
        return out

    def find(self, path: str) -> AutomatonSpec:
        """The automaton with ``path`` (``place/grip``); raises ``KeyError``."""
        for a in self.walk():
            if a.path == path:
                return a
        raise KeyError(path)


# --------------------------------------------------------------------------- task paths


def compile_task_path(pattern: str) -> re.Pattern[str]:
    """Compile a task-path glob to a regular expression over :attr:`TaskInfo.path`.

    Semantics: the pattern is split at ``/`` into segments. ``**`` matches zero or more
    whole segments; ``*`` matches any run of characters inside one segment and ``?`` one
    character; everything else matches itself. A pattern starting with ``/`` is anchored
    at the root task; one without a leading ``/`` may match starting at any depth (as if
    it began with ``/**/``). The whole path must match, so the last segment names the
    task itself.

    Raises:
        ValueError: empty segments, or ``**`` inside a segment.
    """
    pat = pattern.strip()
    anchored = pat.startswith(SEP)
    body = pat.strip(SEP)
    if not body:
        raise ValueError("the pattern is empty")
    segs = body.split(SEP)
    parts: list[str] = [] if anchored else [r"(?:/[^/]+)*"]
    for seg in segs:
        if not seg:
            raise ValueError("the pattern has an empty segment ('//')")
        if seg == "**":
            parts.append(r"(?:/[^/]+)*")
            continue
        if "**" in seg:
            raise ValueError(f"'**' must be a whole segment, not part of {seg!r}")
        out = ["/"]
        for ch in seg:
            if ch == "*":
                out.append("[^/]*")
            elif ch == "?":
                out.append("[^/]")
            else:
                out.append(re.escape(ch))
        parts.append("".join(out))
    return re.compile("".join(parts) + r"\Z")


# --------------------------------------------------------------------------- data sources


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
    """Builds the expression environment of one automaton at one phase, with the static
    checks of the data sources (they run at compile time with the literal arguments)."""

    #: Phases: when an expression is evaluated.
    PHASES = ("condition", "guard", "begin", "interval", "end")

    def __init__(self, *, functions: Mapping[str, Function] | None,
                 fluent_names: Collection[str] | None,
                 plans: PlanLibrary | None,
                 primitives: Mapping[str, PrimitiveSpec] | None,
                 permissive: bool, strict_targets: bool = True) -> None:
        self.strict_targets = strict_targets
        self.unknown_targets: list[str] = []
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
        if that cannot be known statically."""
        if inv.program is not AnchorKind.PLAN_EXECUTION:
            return None
        # a primitive's locals are its parameters, known from the world alone (no plan
        # may be named like a primitive), so they are checked with or without plans
        if self.primitives is not None and inv.target in self.primitives:
            return frozenset(self.primitives[inv.target].params)
        if self.plans is None:
            return None
        plan_map = getattr(self.plans, "plans", None)
        plan = plan_map.get(inv.target) if plan_map is not None else None
        if plan is not None:
            variables = getattr(plan, "variables", None)
            return frozenset(variables) if variables is not None else None
        return None

    def check_target(self, inv: Invariant) -> str | None:
        """Error message if a plan-execution target names no known plan or primitive."""
        if self.plans is None or inv.program is not AnchorKind.PLAN_EXECUTION:
            return None
        plan_map = getattr(self.plans, "plans", None) or {}
        prims = self.primitives or {}
        if inv.target in plan_map or inv.target in prims:
            return None
        if not self.strict_targets:
            self.unknown_targets.append(inv.target)
            return None
        known = ", ".join(sorted([*plan_map, *prims])) or "none"
        return f"plan-execution: unknown plan or primitive {inv.target!r} (known: {known})"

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


# --------------------------------------------------------------------------- loading


class _Builder:
    def __init__(self, file: str, factory: _EnvFactory) -> None:
        self.file = file
        self.factory = factory

    def err(self, msg: str, line: int | None) -> SpecError:
        return SpecError(msg, file=self.file, line=line)

    def automaton(self, d: Mapping[str, Any], parent: _Static | None) -> AutomatonSpec:
        lines: Mapping[Any, int] = getattr(d, "lines", {})
        line = getattr(d, "line", None)
        name = str(d["automaton"])
        path = f"{parent.path}{SEP}{name}" if parent is not None else name
        inv = self.invariant(d["invariant"], lines.get("invariant", line))
        st = _Static(name, path, inv, parent)
        if inv.fluent is not None:
            cond = self.compile(st, "condition", self._condition_source(inv.fluent), lines.get("invariant", line))
            inv = Invariant(inv.program, inv.target, inv.fluent, cond, inv.path_regex, inv.line)
            st.invariant = inv
        guard = None
        if "guard" in d:
            guard = self.compile(st, "guard", d["guard"], lines.get("guard", line))
        begin = self.data(st, d.get("begin"), DataEvent.BEGIN, "begin", lines.get("begin", line))
        interval_doc = d.get("interval") or {}
        rate = float(interval_doc.get("rate", DEFAULT_RATE))
        interval = self.data(st, interval_doc.get("data"), DataEvent.INTERVAL, "interval",
                             lines.get("interval", line))
        end = self.data(st, d.get("end"), DataEvent.END, "end", lines.get("end", line))
        children: list[AutomatonSpec] = []
        seen: dict[str, int | None] = {}
        kids = d.get("children") or []
        kid_lines = getattr(kids, "lines", [])
        for i, c in enumerate(kids):
            cline = kid_lines[i] if i < len(kid_lines) else line
            cname = str(c["automaton"])
            if cname in seen:
                raise self.err(f"automaton {path!r} has two children named {cname!r} "
                               f"(the other at line {seen[cname]})", cline)
            seen[cname] = cline
            children.append(self.automaton(c, st))
        return AutomatonSpec(name, path, inv, guard, begin, end, interval, rate, tuple(children), line,
                             str(d.get("doc", "")))

    def invariant(self, d: Mapping[str, Any], line: int | None) -> Invariant:
        program: AnchorKind | None = None
        target: str | None = None
        for key, kind in (("plan-execution", AnchorKind.PLAN_EXECUTION),
                          ("task-label", AnchorKind.TASK_LABEL),
                          ("task-path", AnchorKind.TASK_PATH)):
            if key in d:
                program, target = kind, str(d[key])
        regex = None
        if program is AnchorKind.TASK_PATH:
            assert target is not None
            try:
                regex = compile_task_path(target)
            except ValueError as exc:
                raise self.err(f"task-path {target!r}: {exc}", line) from None
        fluent = d.get("fluent")
        inv = Invariant(program, target, None if fluent is None else str(fluent), None, regex, line)
        msg = self.factory.check_target(inv)
        if msg:
            raise self.err(msg, line)
        return inv

    @staticmethod
    def _condition_source(fluent: str) -> str:
        text = fluent.strip()
        if _BARE_FLUENT.match(text) and text not in ("true", "false", "True", "False", "null", "None"):
            return f"fluent({text!r})"
        return text

    def data(self, st: _Static, d: Mapping[str, Any] | None, event: DataEvent, phase: str,
             line: int | None) -> tuple[DatumSpec, ...]:
        if not d:
            return ()
        lines: Mapping[Any, int] = getattr(d, "lines", {})
        out = []
        for name, src in d.items():
            dline = lines.get(name, line)
            expr = self.compile(st, phase, src, dline)
            out.append(DatumSpec(str(name), event, expr.source, expr, dline))
            if event is DataEvent.BEGIN:
                st.begin_names.append(str(name))
        return tuple(out)

    def compile(self, st: _Static, phase: str, source: Any, line: int | None) -> Compiled:
        env = self.factory.env(st, phase, source)
        try:
            return compile_expr(source, env, file=self.file, line=line)
        except SpecError as exc:
            where = f"automaton {st.path!r}, {phase}"
            raise SpecError(f"{where}: {exc.message}", file=self.file, line=line) from None


def _build_spec(doc: Any, text: str, file: str, factory: _EnvFactory) -> ExperienceSpec:
    validate(doc, "experience", file)
    b = _Builder(file, factory)
    if "automata" in doc:
        items = doc["automata"]
        item_lines = getattr(items, "lines", [])
        name = str(doc.get("name") or Path(file).stem)
        spec_doc = str(doc.get("doc", ""))
    else:
        items = [doc]
        item_lines = [getattr(doc, "line", None)]
        name = Path(file).stem
        spec_doc = ""
    seen: dict[str, int | None] = {}
    roots: list[AutomatonSpec] = []
    for i, item in enumerate(items):
        iline = item_lines[i] if i < len(item_lines) else None
        aname = str(item["automaton"])
        if aname in seen:
            raise SpecError(f"two root automata are named {aname!r} (the other at line {seen[aname]})",
                            file=file, line=iline)
        seen[aname] = iline
        roots.append(b.automaton(item, None))
    content_hash = hashlib.sha256(text.encode("utf-8")).hexdigest()
    return ExperienceSpec(file, name, content_hash, text, tuple(roots), spec_doc)


def load_experience_text(text: str, file: str = "<string>", *,
                         plans: PlanLibrary | None = None,
                         primitives: Mapping[str, PrimitiveSpec] | None = None,
                         fluent_names: Collection[str] | None = None,
                         functions: Mapping[str, Function] | None = None) -> ExperienceSpec:
    """Load an experience spec from text (see :func:`load_experience_spec`)."""
    doc = load_yaml_text(text, file=file)
    factory = _EnvFactory(functions=functions, fluent_names=fluent_names, plans=plans,
                          primitives=primitives, permissive=functions is None)
    return _build_spec(doc, text, file, factory)


def load_experience_spec(path: str | Path, *,
                         plans: PlanLibrary | None = None,
                         primitives: Mapping[str, PrimitiveSpec] | None = None,
                         fluent_names: Collection[str] | None = None,
                         functions: Mapping[str, Function] | None = None,
                         strict_targets: bool = True,
                         unknown_targets: list[str] | None = None) -> ExperienceSpec:
    """Load, validate and statically check an experience spec file.

    Args:
        path: The YAML file (top-level ``automata:`` list, or a single ``automaton:``).
        plans: The plan library; when given, plan-execution targets must be known plans
            or primitives and literal ``local("x")`` names are checked against the plan's
            variables (or the primitive's parameters). ``None`` skips these checks.
        primitives: The world's primitives (their parameters are the locals of a
            primitive-anchored automaton).
        fluent_names: The world's fluents; literal ``fluent("x")`` names are checked
            against them. ``None`` skips the check.
        functions: The world's (and learned) functions expressions may call besides the
            stdlib. ``None`` accepts any function name at load time (it must then be
            supplied to :class:`~roll_cli.automata.AutomataListener`).
        strict_targets: With ``plans``, a plan-execution target that is neither a plan of
            the library nor a primitive is an error (a typo). ``False`` accepts it (the
            automaton then never activates in this library's runs: a spec may describe
            experience of plans that are not run now) and appends it to ``unknown_targets``.
        unknown_targets: Receives the unknown targets when ``strict_targets`` is False.

    Returns:
        The frozen spec tree.

    Raises:
        SpecError: malformed YAML, schema violations, unknown names, bad anchors, with
            the file and the line.
    """
    p = Path(path)
    doc, text = read_yaml(p)
    factory = _EnvFactory(functions=functions, fluent_names=fluent_names, plans=plans,
                          primitives=primitives, permissive=functions is None, strict_targets=strict_targets)
    spec = _build_spec(doc, text, str(path), factory)
    if unknown_targets is not None:
        unknown_targets.extend(factory.unknown_targets)
    return spec


def recompile(spec: ExperienceSpec, functions: Mapping[str, Function] | None
              ) -> dict[int, tuple[Compiled | None, Compiled | None, tuple[Compiled, ...],
                                   tuple[Compiled, ...], tuple[Compiled, ...]]]:
    """Compile every expression of ``spec`` again against ``functions``.

    Returns, per automaton (keyed by ``id()`` of its :class:`AutomatonSpec`), the
    condition, guard, begin, interval and end expressions.

    Raises:
        SpecError: a function the spec calls is not in ``functions`` or the stdlib.
    """
    factory = _EnvFactory(functions=functions, fluent_names=None, plans=None, primitives=None,
                          permissive=False)
    out: dict[int, Any] = {}

    def one(st: _Static, phase: str, source: str, line: int | None) -> Compiled:
        try:
            return compile_expr(source, factory.env(st, phase, source), file=spec.file, line=line)
        except SpecError as exc:
            raise SpecError(f"automaton {st.path!r}, {phase}: {exc.message}", file=spec.file,
                            line=line) from None

    def walk(a: AutomatonSpec, parent: _Static | None) -> None:
        st = _Static(a.name, a.path, a.invariant, parent)
        inv = a.invariant
        cond = (one(st, "condition", inv.condition.source, inv.condition.line)
                if inv.condition is not None else None)
        guard = one(st, "guard", a.guard.source, a.guard.line) if a.guard is not None else None
        begin = []
        for dsp in a.begin:
            begin.append(one(st, "begin", dsp.source, dsp.line))
            st.begin_names.append(dsp.name)
        interval = tuple(one(st, "interval", dsp.source, dsp.line) for dsp in a.interval)
        end = tuple(one(st, "end", dsp.source, dsp.line) for dsp in a.end)
        out[id(a)] = (cond, guard, tuple(begin), interval, end)
        for c in a.children:
            walk(c, st)

    for root in spec.automata:
        walk(root, None)
    return out
