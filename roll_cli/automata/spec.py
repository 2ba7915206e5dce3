"""Experience specs: YAML -> JSON Schema -> frozen dataclasses, with static checks.

An experience spec defines a tree of experience automata (see ``docs/automata.md``).
Loading validates the file against ``experience.schema.json``, compiles every
expression once with :func:`roll_cli.expr.compile_expr`, and checks statically, with the
file and line, everything that can be known before a run: unknown fluents, unknown
locals of plan-anchored automata, unknown enclosing automata, data sources used at the
wrong event, bad task-path patterns and positions, duplicate sibling names. What is
valid but can match nothing in the plans known (a task path no plan produces, a position
no plan call reaches) is a warning, with the file and line (``warnings=``).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Collection, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.core.enums import SEP, AnchorKind, DataEvent
from roll_cli.core.errors import SpecError
from roll_cli.expr import Compiled, Function, compile_expr
from roll_cli.plan.paths import Site, compile_task_path, library_sites
from roll_cli.spec.loader import load_yaml_text, read_yaml
from roll_cli.spec.schemas import validate
from roll_cli.world.base import PrimitiveSpec

from .anchors import PROGRAM_ANCHORS, Invariant
from .sources import SOURCE_FUNCTIONS, _EnvFactory, _Static

if TYPE_CHECKING:  # the plan package is only needed for type hints and duck-typed access
    from roll_cli.plan.parser import PlanLibrary

__all__ = [
    "DEFAULT_RATE", "SOURCE_FUNCTIONS", "AutomatonSpec", "DatumSpec", "ExperienceSpec",
    "Invariant", "PlanSites", "compile_task_path", "load_experience_spec", "load_experience_text",
    "plan_sites", "recompile",
]

#: Default sampling rate of interval data, in Hz of simulated time.
DEFAULT_RATE = 10.0

#: A fluent anchor that is just a name (``person-in-kitchen``) reads that fluent.
_BARE_FLUENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")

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
        rate_line: Line of the interval's ``rate`` (else of the interval, or ``None``).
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
    rate_line: int | None = None

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``roll spec show --json``: the anchor (with ``position`` for a
        positional one), the data (name, event, expression, line) and the children."""
        inv = self.invariant
        anchor: dict[str, Any] = {"kind": inv.kind.value, "target": inv.target, "fluent": inv.fluent}
        if inv.position is not None:  # only a positional anchor has the key
            anchor["position"] = inv.position
        return {
            "name": self.name, "path": self.path, "line": self.line,
            "anchor": anchor,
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
            inv = replace(inv, condition=cond)
            st.invariant = inv
        guard = None
        if "guard" in d:
            guard = self.compile(st, "guard", d["guard"], lines.get("guard", line))
        begin = self.data(st, d.get("begin"), DataEvent.BEGIN, "begin", lines.get("begin", line))
        interval_doc = d.get("interval") or {}
        rate = float(interval_doc.get("rate", DEFAULT_RATE))
        rate_line = getattr(interval_doc, "lines", {}).get("rate", lines.get("interval"))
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
                             str(d.get("doc", "")), rate_line)

    def rebind(self, a: AutomatonSpec, parent: _Static | None) -> AutomatonSpec:
        """``a`` (and its children) with its expressions compiled again from their
        source, in the order :meth:`automaton` compiles them."""
        inv = a.invariant
        st = _Static(a.name, a.path, inv, parent)
        if inv.condition is not None:
            inv = replace(inv, condition=self.compile(st, "condition", inv.condition.source, inv.condition.line))
        guard = self.compile(st, "guard", a.guard.source, a.guard.line) if a.guard is not None else None
        begin = self.redata(st, a.begin, "begin")
        interval = self.redata(st, a.interval, "interval")
        end = self.redata(st, a.end, "end")
        children = tuple(self.rebind(c, st) for c in a.children)
        return replace(a, invariant=inv, guard=guard, begin=begin, interval=interval, end=end, children=children)

    def redata(self, st: _Static, data: tuple[DatumSpec, ...], phase: str) -> tuple[DatumSpec, ...]:
        """Data compiled again from their source (begin data become known in order)."""
        out = []
        for dsp in data:
            expr = self.compile(st, phase, dsp.source, dsp.line)
            out.append(replace(dsp, expr=expr))
            if dsp.event is DataEvent.BEGIN:
                st.begin_names.append(dsp.name)
        return tuple(out)

    def invariant(self, d: Mapping[str, Any], line: int | None) -> Invariant:
        program: AnchorKind | None = None
        target: str | None = None
        regex = None
        position = None
        for anchor in PROGRAM_ANCHORS:  # the schema allows at most one
            if anchor.key in d:
                program, target = anchor.kind, str(d[anchor.key])
                try:
                    target, regex, position = anchor.parse(target)
                except ValueError as exc:
                    raise self.err(f"{anchor.key} {target!r}: {exc}", line) from None
        fluent = d.get("fluent")
        inv = Invariant(program, target, None if fluent is None else str(fluent), None, regex, line, position)
        msg = self.factory.check_target(inv)
        if msg:
            raise self.err(msg, line)
        for warning in self.factory.anchor_warnings(inv):
            self.factory.warnings.append(str(SpecError(warning, file=self.file, line=line)))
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
                         unknown_targets: list[str] | None = None,
                         sites: PlanSites | None = None,
                         warnings: list[str] | None = None) -> ExperienceSpec:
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
        sites: The tasks some plans can begin (:func:`plan_sites`: those of ``plans``,
            or the shipped plans when the plan is not known): an anchor that matches none
            of them, or a position none of their calls reaches, is a warning.
        warnings: Receives the warnings, each ``file:line: message``.

    Returns:
        The frozen spec tree.

    Raises:
        SpecError: malformed YAML, schema violations, unknown names, bad anchors, with
            the file and the line.
    """
    p = Path(path)
    doc, text = read_yaml(p)
    factory = _EnvFactory(functions=functions, fluent_names=fluent_names, plans=plans,
                          primitives=primitives, permissive=functions is None, strict_targets=strict_targets,
                          sites=sites)
    spec = _build_spec(doc, text, str(path), factory)
    if unknown_targets is not None:
        unknown_targets.extend(factory.unknown_targets)
    if warnings is not None:
        warnings.extend(factory.warnings)
    return spec


@dataclass(frozen=True, slots=True)
class PlanSites:
    """The tasks a set of plans can begin, for the static warnings of experience specs.

    Attributes:
        sites: Every call site (:func:`roll_cli.plan.paths.library_sites`).
        where: What the warnings call these plans, e.g. ``the plans of set_table.yaml``.
    """

    sites: list[Site]
    where: str


def plan_sites(plans: Mapping[str, Any], where: str) -> PlanSites:
    """The :class:`PlanSites` of a plan library's ``plans`` (name -> plan definition)."""
    return PlanSites(library_sites(plans), where)


def recompile(spec: ExperienceSpec, functions: Mapping[str, Function] | None) -> ExperienceSpec:
    """``spec`` with every expression compiled again against ``functions`` (the world's
    and learned functions a listener binds; the spec was loaded with placeholders).

    The expressions are compiled from their source by the same :class:`_Builder` steps
    as at load time (same phases, same checks of the data sources, same errors), without
    the checks against a plan library or a world (they were made when it was loaded).

    Raises:
        SpecError: a function the spec calls is not in ``functions`` or the stdlib.
    """
    factory = _EnvFactory(functions=functions, fluent_names=None, plans=None, primitives=None,
                          permissive=False)
    b = _Builder(spec.file, factory)
    return replace(spec, automata=tuple(b.rebind(a, None) for a in spec.automata))
