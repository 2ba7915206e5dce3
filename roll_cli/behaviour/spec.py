"""The behaviour model spec (``behaviour-model:``): conditional tables of a PHHA.

```yaml
behaviour-model:
  automaton: place               # optional: the default automaton of `roll model`
  conditions:
    - node: place/grip
      given: "distance(begin('robot'), begin('object'))"
      bins: [0, 0.5, 0.7, 1.0]
```

``given`` is an expression of the safe expression language (``roll_cli.expr``), compiled
once at load time, over one activation of ``node``:

| source | value |
|---|---|
| ``begin(name)``, ``end(name)`` | the activation's begin / end datum (``null`` if missing) |
| ``interval(name)`` | the list of its interval samples, in order |
| ``parent(name)`` | the parent activation's begin datum |
| ``duration``, ``t_begin``, ``t_end`` | simulated seconds |
| ``outcome``, ``failure_class`` | how it ended |
| ``n_children`` | how many child activations it has |

With ``learned: [learning spec files]`` (relative to the spec), ``given`` may also call
those problems' learned functions, served from the store's newest models: e.g. the
success of ``grip`` given the probability the ``grip_success`` classifier predicted,
``grip_success(begin('robot'), begin('object'))`` with ``bins: [0, 0.5, 0.8, 1]``.
Without a model the call fails and the activation falls into ``missing``.

With ``bins`` (increasing edges) values fall into ``[e_i, e_{i+1})`` (the last bin is
closed), values outside into ``<e_0`` and ``>=e_last``; without ``bins`` every distinct
value is its own group. A value that is not a number (with bins), or an evaluation
error, falls into ``missing``.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roll_cli.core.enums import DataEvent
from roll_cli.core.errors import SpecError
from roll_cli.expr import STDLIB, Compiled, ExprEnv, Function, compile_expr
from roll_cli.spec import load_yaml, validate
from roll_cli.spec.files import reference, scope_of

MISSING = "missing"
NAMES = frozenset({"duration", "t_begin", "t_end", "outcome", "failure_class", "n_children"})


@dataclass(frozen=True)
class _Ctx:
    activation: Any
    parent: Any


def _datum(a: Any, name: Any, event: DataEvent) -> Any:
    if a is None:
        return None
    for d in a.data:
        if d.name == name and str(d.event) == event:
            return d.value
    return None


def _lookup(ctx: _Ctx, name: str) -> Any:
    a = ctx.activation
    if name == "duration":
        return None if a.t_end is None else a.t_end - a.t_begin
    if name == "outcome":
        return str(a.outcome)
    if name == "n_children":
        return len(a.children)
    return getattr(a, name)


FUNCTIONS: dict[str, Function] = {
    **STDLIB,
    "begin": Function(lambda ctx, n: _datum(ctx.activation, n, DataEvent.BEGIN), 1, 1, needs_ctx=True,
                      doc="begin datum of the activation"),
    "end": Function(lambda ctx, n: _datum(ctx.activation, n, DataEvent.END), 1, 1, needs_ctx=True,
                    doc="end datum of the activation"),
    "interval": Function(lambda ctx, n: [d.value for d in sorted(
        (d for d in ctx.activation.data if d.name == n and str(d.event) == DataEvent.INTERVAL), key=lambda d: d.seq)],
        1, 1, needs_ctx=True, doc="interval samples of the activation"),
    "parent": Function(lambda ctx, n: _datum(ctx.parent, n, DataEvent.BEGIN), 1, 1, needs_ctx=True,
                       doc="begin datum of the parent activation"),
}
ENV = ExprEnv(functions=FUNCTIONS, names=NAMES, lookup=_lookup)


@dataclass(frozen=True)
class Condition:
    """One conditional table: outcome and duration of ``node`` given ``given``.

    Attributes:
        node: The automaton path of the node.
        given: The expression's source text.
        bins: Increasing bin edges, or ``None`` for a categorical grouping.
        compiled: The compiled expression.
        name: A label.
        file: The spec file.
        line: The line of the condition in ``file``.
    """

    node: str
    given: str
    bins: tuple[float, ...] | None
    compiled: Compiled
    name: str | None = None
    file: str | None = None
    line: int | None = None

    def evaluate(self, activation: Any, parent: Any = None) -> Any:
        """The value of ``given`` for one activation (and its parent activation)."""
        return self.compiled(_Ctx(activation, parent))

    def bin_of(self, value: Any) -> str:
        """The group label of a value."""
        if value is None:
            return MISSING
        if self.bins is None:
            if isinstance(value, float):
                return f"{value:g}"
            return str(value)
        if isinstance(value, bool) or not isinstance(value, int | float):
            return MISSING
        e = self.bins
        if value < e[0]:
            return f"<{e[0]:g}"
        if value > e[-1]:
            return f">{e[-1]:g}"
        i = min(bisect.bisect_right(e, value) - 1, len(e) - 2)
        close = "]" if i == len(e) - 2 else ")"
        return f"[{e[i]:g}, {e[i + 1]:g}{close}"

    def bin_order(self, groups: Mapping[str, Any]) -> list[str]:
        """Group labels in display order (bins by edge, then ``missing``)."""
        if self.bins is None:
            return sorted(groups, key=lambda k: (k == MISSING, k))
        e = self.bins
        labels = [f"<{e[0]:g}"] + [f"[{e[i]:g}, {e[i + 1]:g}{']' if i == len(e) - 2 else ')'}"
                                   for i in range(len(e) - 1)] + [f">{e[-1]:g}", MISSING]
        return [lab for lab in labels if lab in groups]


@dataclass(frozen=True)
class BehaviourSpec:
    """A loaded behaviour model spec."""

    file: str
    name: str
    automaton: str | None
    plan: str | None
    conditions: tuple[Condition, ...]


def compile_condition(node: str, given: str, bins: Sequence[float] | None = None, *, name: str | None = None,
                      file: str | None = None, line: int | None = None,
                      functions: Mapping[str, Function] | None = None) -> Condition:
    """Compile one condition (checks the expression and the bin edges).

    Args:
        functions: More functions ``given`` may call (learned functions).

    Raises:
        SpecError: bad expression (unknown function or name) or bins not increasing.
    """
    env = ENV if not functions else ExprEnv(functions={**FUNCTIONS, **functions}, names=NAMES, lookup=_lookup)
    compiled = compile_expr(given, env, file=file, line=line)
    edges = None
    if bins is not None:
        edges = tuple(float(b) for b in bins)
        if len(edges) < 2 or any(b >= c for b, c in zip(edges, edges[1:], strict=False)):
            raise SpecError(f"condition on {node!r}: bins must be at least two strictly increasing edges, "
                            f"got {list(bins)}", file=file, line=line)
    return Condition(node=node, given=given, bins=edges, compiled=compiled, name=name, file=file, line=line)


def learned_specs_of(path: str | Path) -> list[Path]:
    """The learning spec files a behaviour model spec names under ``learned:`` (resolved
    against its directory, symlinks followed, inside the roots of
    :func:`roll_cli.spec.files.allowed_roots`; each a regular ``.yaml`` file).

    Raises:
        SpecError: malformed YAML, schema violation, a missing file.
    """
    file = str(path)
    doc = load_yaml(path)
    validate(doc, "behaviour", file)
    items = doc["behaviour-model"].get("learned") or []
    scope = scope_of(path)
    out = []
    for i, ref in enumerate(items):
        line = items.lines[i] if hasattr(items, "lines") and i < len(items.lines) else None
        out.append(reference(ref, scope, relative_to=Path(file).parent, what="learned: learning spec", file=file,
                             line=line))
    return out


def load_behaviour_spec(path: str | Path, functions: Mapping[str, Function] | None = None) -> BehaviourSpec:
    """Load and check a behaviour model spec file.

    Args:
        path: The spec file.
        functions: The learned functions of its ``learned:`` specs (see
            :func:`learned_specs_of`); a condition calling one without it is an unknown
            function.

    Raises:
        SpecError: malformed YAML, schema violation (with the line), bad expression or bins.
    """
    file = str(path)
    doc = load_yaml(path)
    validate(doc, "behaviour", file)
    body = doc["behaviour-model"]
    conds = []
    items = body.get("conditions") or []
    for i, c in enumerate(items):
        line = getattr(items, "lines", [None] * len(items))[i] if hasattr(items, "lines") else None
        conds.append(compile_condition(c["node"], c["given"], c.get("bins"), name=c.get("name"), file=file,
                                       line=line, functions=functions))
    automaton = body.get("automaton")
    if automaton is not None:
        for c in conds:
            if c.node != automaton and not c.node.startswith(automaton + "/"):
                raise SpecError(f"condition node {c.node!r} is not {automaton!r} or one of its modes",
                                file=file, line=c.line)
    return BehaviourSpec(file=file, name=body.get("name") or Path(file).stem, automaton=automaton,
                         plan=body.get("plan"), conditions=tuple(conds))
