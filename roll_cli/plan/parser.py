"""Load plan files: YAML (with lines) -> JSON Schema -> AST -> compiled expressions ->
static checks. Every problem is a :class:`SpecError` naming the file and line."""

from __future__ import annotations

import re
from collections.abc import Collection, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from roll_cli.core.errors import SpecError
from roll_cli.expr.compiler import _CONSTANT_NAMES, Compiled, ExprEnv, Function, compile_expr
from roll_cli.expr.stdlib import STDLIB
from roll_cli.plan import ast
from roll_cli.plan.builtins import BUILTIN_FUNCTIONS, late_bound
from roll_cli.spec.files import Scope, quote, real_path, reference, scope_of
from roll_cli.spec.loader import LineDict, LineList, load_yaml
from roll_cli.spec.schemas import validate
from roll_cli.world.base import PrimitiveSpec

_PLAN_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")

#: Most plan files one library may load.
MAX_FILES = 256


@dataclass(frozen=True, slots=True)
class PlanLibrary:
    """All plans of a main plan file and the files it imports.

    Attributes:
        plans: Every plan by name (one namespace across all files).
        default_plan: The first plan of the main file.
        files: The loaded files, the main file first.
        primitives: The primitives the plans were checked against.
        functions: The names of the late-bound functions (world, learned, caller's) the
            plans may call; the interpreter must supply each one.
        expressions: Every compiled expression, for checks against a concrete world.
        learned: The learning spec files the files declare under ``learned:`` (resolved,
            the main file's first, each once): data only -- the stages load them (see
            :func:`declared_learning_specs`).
    """

    plans: Mapping[str, ast.PlanDef]
    default_plan: str
    files: tuple[str, ...]
    primitives: Mapping[str, PrimitiveSpec]
    functions: frozenset[str]
    expressions: tuple[Compiled, ...]
    learned: tuple[str, ...] = ()

    def get(self, name: str) -> ast.PlanDef:
        """The plan called ``name``.

        Raises:
            SpecError: there is no such plan; the message lists the known ones.
        """
        try:
            return self.plans[name]
        except KeyError:
            known = ", ".join(sorted(self.plans)) or "none"
            raise SpecError(f"unknown plan {name!r} (known plans: {known})", file=self.files[0]) from None


@dataclass(slots=True)
class _RawPlan:
    name: str
    doc: LineDict
    file: str
    line: int | None


def _err(msg: str, file: str, line: int | None) -> SpecError:
    return SpecError(msg, file=file, line=line)


@dataclass(slots=True)
class _Files:
    order: list[str]
    plans: dict[str, _RawPlan]
    main_plans: list[str]
    learned: list[Path]
    #: The ``@`` alias of each of ``learned`` (``pinned``, ``newest``, ``3``; ``None``: none).
    aliases: list[str | None]


#: The ``@`` model aliases (docs/models.md): the stages give them their meaning.
_MODEL_ALIAS = re.compile(r"pinned|newest|[1-9][0-9]*")


def split_model_alias(ref: str) -> tuple[str, str | None]:
    """A reference to a learning problem without its ``@`` model alias, and the alias's
    text (``spec.yaml@3`` -> ``("spec.yaml", "3")``; ``None`` when there is none). The
    alias is what follows the last ``@`` when that holds no ``/``, ``\\`` or ``.``, so a
    file named ``a@b.yaml`` stays a file; the stages check the alias's value
    (``pinned``, ``newest`` or a version number, docs/models.md)."""
    head, at, tail = ref.rpartition("@")
    if not at or not head or any(c in tail for c in "/\\."):
        return ref, None
    return head, tail


def _load_files(main: Path, scope: Scope) -> _Files:
    """Load the main file and its imports (depth first), validating each one.

    Imports and ``learned:`` learning specs resolve (symlinks followed, relative to the
    file that names them) into the scope's roots
    (:func:`roll_cli.spec.files.allowed_roots`) and must be regular ``.yaml`` files;
    errors about an imported file show none of its values. Learning specs are only
    located here, never read (the plan layer knows nothing of learning).
    """
    order: list[str] = []
    plans: dict[str, _RawPlan] = {}
    main_plans: list[str] = []
    learned: list[Path] = []
    aliases: list[str | None] = []
    done: set[Path] = set()

    def visit(path: Path, stack: tuple[Path, ...], via: tuple[str, int | None] | None) -> None:
        if path in stack:
            chain = " -> ".join(p.name for p in (*stack[stack.index(path):], path))
            file, line = via if via else (str(path), None)
            raise _err(f"import cycle: {chain}", file, line)
        if path in done:
            return
        if len(done) >= MAX_FILES:
            raise _err(f"more than {MAX_FILES} plan files are imported", str(main), None)
        file = str(path)
        named = via is None
        doc = load_yaml(path, named=named, what="imported plan file", ref_file=via[0] if via else None,
                        ref_line=via[1] if via else None)
        _normalize(doc)
        if isinstance(doc, LineDict) and isinstance(doc.get("plans"), LineDict):
            for name in doc["plans"]:
                if not isinstance(name, str) or not _PLAN_NAME.match(name):
                    raise _err(f"schema violation: plan name {quote(name) if named else '(not shown)'} is not valid "
                               "(letters, digits, "
                               "'-' and '_', starting with a letter)", file, doc["plans"].lines.get(name))
        validate(doc, "plan", file, named=named)
        done.add(path)
        order.append(file)
        for name in doc["plans"]:
            line = doc["plans"].lines.get(name)
            if name in plans:
                other = plans[name]
                raise _err(f"plan {name!r} is defined twice: here and in {other.file}:{other.line}", file, line)
            if name in ast.KEYWORDS or name in ast.STEP_OPTIONS:
                raise _err(f"plan name {name!r} is a keyword of the plan language", file, line)
            plans[name] = _RawPlan(name, doc["plans"][name], file, line)
            if not stack:
                main_plans.append(name)
        declared: LineList = doc.get("learned", LineList())
        for i, rel in enumerate(declared):
            line = declared.lines[i] if i < len(declared.lines) else None
            ref, alias = split_model_alias(str(rel))
            if alias is not None and not _MODEL_ALIAS.fullmatch(alias):
                raise _err(f"learned: model alias @{alias[:40]!r}: expected @pinned, @newest or @N "
                           "(a model version >= 1)", file, line)
            spec = reference(ref, scope, relative_to=path.parent, what="learned: learning spec", file=file,
                             line=line)
            if spec not in learned:
                learned.append(spec)
                aliases.append(alias)
            elif aliases[learned.index(spec)] != alias:
                raise _err(f"learned: learning spec {ref!r} is declared with two model aliases "
                           f"(@{aliases[learned.index(spec)] or ''} and @{alias or ''})", file, line)
        imports: LineList = doc.get("imports", LineList())
        for i, rel in enumerate(imports):
            line = imports.lines[i] if i < len(imports.lines) else None
            target = reference(rel, scope, relative_to=path.parent, what="import", file=file, line=line)
            visit(target, (*stack, path), (file, line))

    visit(real_path(main), (), None)
    return _Files(order, plans, main_plans, learned, aliases)


def declared_learning_specs(path: str | Path, *, scope: Scope | None = None) -> tuple[Path, ...]:
    """The learning spec files a plan file and the files it imports declare under
    ``learned:`` (resolved relative to the declaring file, symlinks followed, inside the
    roots of :func:`roll_cli.spec.files.allowed_roots`; the main file's first, each once).

    The stages load them before the library (:func:`load_library` must know the learned
    functions' names), as if they had been given with ``--learned``.

    Raises:
        SpecError: malformed YAML, a schema violation, an import cycle, a learning spec
            that is missing, not a ``.yaml`` file or outside the allowed directories.
    """
    return tuple(_load_files(Path(path), scope if scope is not None else scope_of(path)).learned)


def declared_learned(path: str | Path, *, scope: Scope | None = None) -> tuple[tuple[Path, str | None], ...]:
    """:func:`declared_learning_specs` with each one's ``@`` model alias text
    (``learned: [../specs/learn/navigation_time.yaml@pinned]``; ``None``: none)."""
    files = _load_files(Path(path), scope if scope is not None else scope_of(path))
    return tuple(zip(files.learned, files.aliases, strict=True))


def _normalize(node: Any) -> None:
    """Undo YAML 1.1's reading of the key ``on`` (of ``with-retry``) as the boolean true."""
    if isinstance(node, LineDict):
        wr = node.get("with-retry")
        if isinstance(wr, LineDict) and True in wr and "on" not in wr:
            line = wr.lines.pop(True, None)
            items = [("on" if k is True else k, v) for k, v in wr.items()]
            wr.clear()
            wr.update(items)
            if line is not None:
                wr.lines["on"] = line
        for v in node.values():
            _normalize(v)
    elif isinstance(node, LineList):
        for v in node:
            _normalize(v)


def _iter_steps(steps: Any) -> Iterator[LineDict]:
    """Every step dict in a (validated) list of steps, recursively: the YAML side of
    :func:`roll_cli.plan.ast.walk_steps`, led by the same ``blocks`` of each construct."""
    for step in steps or ():
        yield step
        for key, val in step.items():
            cls = ast.CONSTRUCTS.get(key)
            if cls is not None:
                for sub, _attr in cls.blocks:
                    yield from _iter_steps(val.get(sub) if sub else val)


class _Builder:
    """Builds the AST of one plan, compiling its expressions."""

    def __init__(self, raw: _RawPlan, all_plans: Mapping[str, _RawPlan],
                 primitives: Mapping[str, PrimitiveSpec], functions: Mapping[str, Function],
                 sink: list[Compiled]) -> None:
        self.raw = raw
        self.file = raw.file
        self.all_plans = all_plans
        self.primitives = primitives
        self.sink = sink
        params_doc = raw.doc.get("params", [])
        self.params = tuple(params_doc)  # a list of names, or a mapping of names to defaults
        self.params_doc = params_doc
        bound: set[str] = set(self.params)
        set_targets: list[tuple[str, int | None]] = []
        for step in _iter_steps(raw.doc["body"]):
            if "bind" in step:
                bound.add(step["bind"])
            if "let" in step:
                bound.update(step["let"])
            if "for-each" in step:
                bound.add(step["for-each"]["var"])
            if "set" in step:
                set_targets.extend((n, step["set"].lines.get(n)) for n in step["set"])
        for name in bound:
            if name in _CONSTANT_NAMES:
                raise _err(f"{name!r} is a constant and cannot be a variable", self.file, raw.line)
        for name, line in set_targets:
            if name not in bound:
                raise _err(f"set: variable {name!r} is never bound in plan {raw.name!r} "
                           "(bind it with let, a parameter, for-each or bind first)", self.file, line)
        self.variables = frozenset(bound)
        plan_name = raw.name
        variables = self.variables

        def check_name(name: str) -> str | None:
            if name in variables:
                return None
            known = ", ".join(sorted(variables)) or "none"
            return f"variable {name!r} is never bound in plan {plan_name!r} (its variables: {known})"

        self.env = ExprEnv(functions=functions, names=check_name)

    def expr(self, source: Any, line: int | None) -> Compiled:
        c = compile_expr(source, self.env, file=self.file, line=line)
        self.sink.append(c)
        return c

    def plan(self) -> ast.PlanDef:
        defaults: dict[str, Compiled] = {}
        if isinstance(self.params_doc, dict):
            for name, src in self.params_doc.items():
                defaults[name] = self.expr(src, self.params_doc.lines.get(name))
        body = self.steps(self.raw.doc["body"])
        return ast.PlanDef(
            name=self.raw.name, params=self.params, defaults=MappingProxyType(defaults),
            variables=self.variables, body=body, file=self.file, line=self.raw.line,
            doc=str(self.raw.doc.get("doc", "")),
            required=tuple(p for p in self.params if p not in defaults),
        )

    def steps(self, items: LineList) -> tuple[ast.Step, ...]:
        return tuple(self.step(s) for s in items)

    def step(self, d: LineDict) -> ast.Step:
        f = self.file
        constructs = [k for k in d if k not in ast.STEP_OPTIONS]
        if len(constructs) != 1:
            what = ", ".join(repr(k) for k in constructs) if constructs else "none"
            raise _err(f"a step needs exactly one construct or call (found {what})", f, d.line)
        key = constructs[0]
        val = d[key]
        line = d.lines.get(key, d.line)
        common: dict[str, Any] = {"file": f, "line": line, "label": d.get("label"), "bind": d.get("bind")}
        if key in ("seq", "par", "pursue", "try-in-order"):
            cls = {"seq": ast.Seq, "par": ast.Par, "pursue": ast.Pursue, "try-in-order": ast.TryInOrder}[key]
            return cls(steps=self.steps(val), **common)
        if key == "with-retry":
            on = val.get("on")
            if isinstance(on, str):
                on = [on]
            return ast.WithRetry(times=int(val.get("times", 1)), on=frozenset(on) if on else None,
                                 body=self.steps(val["body"]), **common)
        if key == "if":
            return ast.If(cond=self.expr(val["cond"], val.lines.get("cond", line)),
                          then=self.steps(val["then"]),
                          orelse=self.steps(val["else"]) if "else" in val else (), **common)
        if key == "loop":
            cond = self.expr(val["while"], val.lines.get("while", line)) if "while" in val else None
            times = self.expr(val["times"], val.lines.get("times", line)) if "times" in val else None
            return ast.Loop(cond=cond, times=times, body=self.steps(val["body"]), **common)
        if key == "for-each":
            return ast.ForEach(var=val["var"], items=self.expr(val["in"], val.lines.get("in", line)),
                               body=self.steps(val["body"]), **common)
        if key in ("let", "set"):
            bindings = tuple((n, self.expr(src, val.lines.get(n, line))) for n, src in val.items())
            return (ast.Let if key == "let" else ast.Set)(bindings=bindings, **common)
        if key == "wait-for":
            if isinstance(val, dict):
                timeout = (self.expr(val["timeout"], val.lines.get("timeout", line))
                           if val.get("timeout") is not None else None)
                return ast.WaitFor(cond=self.expr(val["cond"], val.lines.get("cond", line)),
                                   timeout=timeout, **common)
            return ast.WaitFor(cond=self.expr(val, line), **common)
        if key == "wait":
            return ast.Wait(seconds=self.expr(val, line), **common)
        if key == "fail":
            val = val or {}
            return ast.Fail(failure_class=str(val.get("class", "user-failure")), message=val.get("message"),
                            **common)
        if key == "return":
            return ast.Return(value=self.expr(val, line), **common)
        if key == "call":
            return ast.CallFunction(expr=self.expr(val, line), **common)
        return self.call(key, val or {}, common)

    def call(self, name: str, val: LineDict, common: dict[str, Any]) -> ast.Step:
        f, line = self.file, common["line"]
        if name in self.all_plans:
            params = tuple(self.all_plans[name].doc.get("params", []))
            required: list[str] = []  # checked once every plan's defaults are known
            kind = "plan"
            cls: type[ast.CallPlan] | type[ast.CallPrimitive] = ast.CallPlan
        elif name in self.primitives:
            spec = self.primitives[name]
            params = spec.params
            required = list(spec.required)
            kind = "primitive"
            cls = ast.CallPrimitive
        else:
            plans = ", ".join(sorted(self.all_plans)) or "none"
            prims = ", ".join(sorted(self.primitives)) or "none"
            raise _err(f"unknown plan or primitive {name!r} (plans: {plans}; primitives: {prims})", f, line)
        for arg in val:
            if arg not in params:
                raise _err(f"{kind} {name!r} has no parameter {arg!r} (its parameters: "
                           f"{', '.join(params) or 'none'})", f, val.lines.get(arg, line))
        missing = [p for p in required if p not in val]
        if missing:
            raise _err(f"call of {kind} {name!r} misses argument(s) {', '.join(map(repr, missing))}", f, line)
        args = tuple((a, self.expr(src, val.lines.get(a, line))) for a, src in val.items())
        return cls(name=name, args=args, **common)


def _unconditional_calls(steps: tuple[ast.Step, ...]) -> Iterator[ast.CallPlan]:
    """Plan calls that every execution of ``steps`` reaches unless something fails first
    (each construct says which of its sub-steps always begin: :meth:`ast.Step.unconditional`)."""
    for s in steps:
        if isinstance(s, ast.CallPlan):
            yield s
        else:
            yield from _unconditional_calls(s.unconditional())
        if isinstance(s, ast.Return | ast.Fail) or _can_end_plan(s):
            return


def _can_end_plan(s: ast.Step) -> bool:
    """Whether a step contains a ``return`` or ``fail`` that may end the plan early."""
    if isinstance(s, ast.Return | ast.Fail):
        return True
    return any(_can_end_plan(c) for c in s.children())


def _check_cycles(plans: Mapping[str, ast.PlanDef]) -> None:
    edges = {name: list(_unconditional_calls(p.body)) for name, p in plans.items()}
    state: dict[str, int] = {}  # 1 = on stack, 2 = done

    def visit(name: str, stack: list[tuple[str, ast.CallPlan | None]]) -> None:
        state[name] = 1
        for call in edges[name]:
            if state.get(call.name) == 1:
                names = [n for n, _ in stack] + [name]
                chain = " -> ".join(names[names.index(call.name):] + [call.name])
                raise _err(f"plan {call.name!r} calls itself unconditionally ({chain}): it can never "
                           "terminate; guard the call with if, loop or try-in-order", call.file, call.line)
            if state.get(call.name) is None:
                visit(call.name, [*stack, (name, call)])
        state[name] = 2

    for name in plans:
        if name not in state:
            visit(name, [])


def load_library(path: str | Path, *, primitives: Mapping[str, PrimitiveSpec],
                 functions: Collection[str] = (), scope: Scope | None = None) -> PlanLibrary:
    """Load a plan file and everything it imports, and check it statically.

    Args:
        path: The main plan file.
        primitives: The primitives of the world the plans will run in (``world.primitives()``).
        functions: Names of further functions the plans may call: the world's functions,
            learned functions, the caller's own. The expression stdlib and the
            interpreter's functions (``fluent``, ``uniform``, ``randint``, ``choice``,
            ``time``) are always known. The interpreter must supply every name given here
            that a plan uses.
        scope: Where imports may resolve to (default: the scope of ``path`` as a file the
            user named, :func:`roll_cli.spec.files.scope_of`).

    Returns:
        The library.

    Raises:
        SpecError: malformed YAML, a schema violation, an import cycle, a duplicate or
            unknown plan, an unknown primitive, function or variable, unknown or missing
            arguments, a call cycle that can never terminate; with file and line.
    """
    loaded = _load_files(Path(path), scope if scope is not None else scope_of(path))
    files, raw_plans, main_plans = loaded.order, loaded.plans, loaded.main_plans
    for name in raw_plans:
        if name in primitives:
            rp = raw_plans[name]
            raise _err(f"plan {name!r} has the name of a primitive of the world", rp.file, rp.line)
    fns: dict[str, Function] = {n: late_bound(n) for n in functions}
    fns.update(STDLIB)
    fns.update(BUILTIN_FUNCTIONS)
    sink: list[Compiled] = []
    plans: dict[str, ast.PlanDef] = {}
    for name, raw in raw_plans.items():
        plans[name] = _Builder(raw, raw_plans, primitives, fns, sink).plan()
    # Fix up required arguments of plan calls now that every plan's defaults are known.
    for p in plans.values():
        for s in ast.walk_steps(p.body):
            if isinstance(s, ast.CallPlan):
                target = plans[s.name]
                given = {a for a, _ in s.args}
                missing = [r for r in target.required if r not in given]
                if missing:
                    raise _err(f"call of plan {s.name!r} misses argument(s) {', '.join(map(repr, missing))}",
                               s.file, s.line)
    _check_cycles(plans)
    used = {c[0] for e in sink for c in e.calls}
    return PlanLibrary(
        plans=MappingProxyType(plans), default_plan=main_plans[0], files=tuple(files),
        primitives=MappingProxyType(dict(primitives)),
        functions=frozenset(n for n in functions if n in used and n not in STDLIB and n not in BUILTIN_FUNCTIONS),
        expressions=tuple(sink),
        learned=tuple(str(p) for p in loaded.learned),
    )
