"""Compiled abstractions: turn source rows into abstract rows, and call arguments into
features (input conversion) with the very same compiled feature expressions."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from types import MappingProxyType
from typing import Any

from roll_cli.abstraction.rows import META_COLUMNS, SourceRow
from roll_cli.abstraction.spec import (
    AbstractionSpec,
    AbstractSource,
    JoinTake,
    Step,
    StepKind,
    canonical_hash,
)
from roll_cli.core.errors import EvaluationError, SpecError
from roll_cli.core.values import to_plain
from roll_cli.expr import STDLIB, Compiled, ExprEnv, Function, compile_expr

#: Functions that read data a call of a learned function cannot supply.
_ROW_FUNCTIONS = frozenset({"col", "each"})
#: Prefix of the parent's columns in rows made by ``join`` with ``take: each``.
PARENT_PREFIX = "parent/"


class _Ctx:
    """Evaluation context of one row: computed features, then inputs, then columns."""

    __slots__ = ("inputs", "row", "values")

    def __init__(self, row: SourceRow, inputs: Mapping[str, str], values: dict[str, Any]) -> None:
        self.row = row
        self.inputs = inputs
        self.values = values


def _lookup(ctx: _Ctx, name: str) -> Any:
    v = ctx.values
    if name in v:
        return v[name]
    col = ctx.inputs.get(name)
    if col is not None:
        return ctx.row.columns[col]
    return ctx.row.columns[name]


def _col(ctx: _Ctx, name: Any) -> Any:
    try:
        return ctx.row.columns[name]
    except KeyError:
        raise EvaluationError(f"the row has no column {name!r}") from None


def _each(ctx: _Ctx, mode: Any, column: Any) -> list[Any]:
    out = []
    for c in ctx.row.children.get(mode, ()):
        if column not in c.columns:
            raise EvaluationError(f"a child of mode {mode!r} has no column {column!r}")
        out.append(c.columns[column])
    return out


def _str_arg(i: int, what: str) -> Any:
    def check(lits: list[Any]) -> str | None:
        return None if i >= len(lits) or lits[i] is None or isinstance(lits[i], str) else f"{what} must be text"
    return check


ROW_FUNCTIONS: dict[str, Function] = {
    "col": Function(_col, 1, 1, needs_ctx=True, check=_str_arg(0, "col(name): name"),
                    doc="col('name@event'): a column of the current row by its full name"),
    "each": Function(_each, 2, 2, needs_ctx=True, check=_str_arg(0, "each(mode, column): mode"),
                     doc="each(mode, column): that column of the row's child activations of a mode, in order"),
}


@dataclass(frozen=True, slots=True)
class AbstractRow:
    """One abstract experience: features keyed by the source experience id."""

    source_id: int
    features: Mapping[str, Any]
    collected_at: datetime | None = None


@dataclass(frozen=True, slots=True)
class ApplyResult:
    """What :meth:`Abstraction.apply` produced.

    Attributes:
        rows: The abstract rows.
        seen: Source rows consumed.
        filtered: Rows a ``filter`` dropped (or a ``join`` found no child for).
        skipped: Rows whose expressions failed (missing data, bad types).
        errors: The first few error messages of skipped rows.
    """

    rows: list[AbstractRow]
    seen: int
    filtered: int
    skipped: int
    errors: list[str] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class _CStep:
    step: Step
    expr: Compiled | None = None
    features: tuple[tuple[str, Compiled], ...] = ()


class Abstraction:
    """A compiled abstraction, one link of a chain.

    Args:
        spec: The parsed spec.
        source: The compiled abstraction this one derives from, or, for raw sources, the
            content hash of the raw (collect) spec version the rows come from.
        extra_functions: More functions features may call (pure ones only).

    Attributes:
        content_hash: The version: hash of the spec's content and of its source's version.
        lineage: Content hashes from the raw spec up to this abstraction.
        code_hash: Hash of the chain's spec contents only, without the raw data version.
        feature_names: The output columns, in order.
    """

    def __init__(self, spec: AbstractionSpec, source: Abstraction | str,
                 extra_functions: Mapping[str, Function] | None = None) -> None:
        self.spec = spec
        self.name = spec.name
        self.parent: Abstraction | None = source if isinstance(source, Abstraction) else None
        if isinstance(spec.source, AbstractSource) and self.parent is None:
            raise SpecError(f"abstraction {spec.name!r} derives from abstraction {spec.source.ref!r}, "
                            "so it needs that compiled abstraction as its source", file=spec.file)
        if self.parent is not None and not isinstance(spec.source, AbstractSource):
            raise SpecError(f"abstraction {spec.name!r} reads raw experience, not another abstraction",
                            file=spec.file)
        source_hash = self.parent.content_hash if self.parent is not None else str(source)
        self.content_hash = canonical_hash(spec.doc_hash, source_hash)
        self.lineage: tuple[str, ...] = ((*self.parent.lineage, self.content_hash) if self.parent is not None
                                         else (source_hash, self.content_hash))
        #: Hash of the chain's code only (the specs' contents, not the raw data version):
        #: equal code hashes mean equal feature computations.
        self.code_hash = canonical_hash(spec.doc_hash, self.parent.code_hash if self.parent is not None else "")
        self.inputs: Mapping[str, str] = MappingProxyType({k: v for k, v, _ in spec.inputs})
        self._functions = {**STDLIB, **ROW_FUNCTIONS, **(extra_functions or {})}
        if self.parent is not None:
            base_names = set(self.parent.feature_names) | {"id"}
        else:
            base_names = set(META_COLUMNS)
        known = set(self.inputs) | base_names
        steps: list[_CStep] = []
        feats: list[str] = []
        modes_ok = self.parent is None
        for st in spec.steps:
            if st.kind in (StepKind.COMBINE, StepKind.SPLIT, StepKind.JOIN) and not modes_ok:
                raise SpecError(f"'{st.kind}' works on the child modes of raw experience; abstraction "
                                f"{spec.name!r} reads abstract rows, which have none", file=spec.file, line=st.line)
            if st.kind is StepKind.FILTER:
                steps.append(_CStep(st, expr=self._compile(st.expr, frozenset(known), st.line)))
            elif st.kind is StepKind.SPLIT:
                steps.append(_CStep(st, expr=self._compile(st.expr, frozenset(META_COLUMNS), st.line)))
            elif st.kind is StepKind.FEATURES:
                cf = []
                for name, expr, line in st.features:
                    cf.append((name, self._compile(expr, frozenset(known), line)))
                    known.add(name)
                    feats.append(name)
                steps.append(_CStep(st, features=tuple(cf)))
            else:
                steps.append(_CStep(st))
        self._steps = tuple(steps)
        self.feature_names: tuple[str, ...] = tuple(feats)
        self._feature_exprs: dict[str, Compiled] = {n: c for s in steps for n, c in s.features}

    def _compile(self, expr: Any, names: frozenset[str], line: int | None) -> Compiled:
        env = ExprEnv(functions=self._functions, names=names, lookup=_lookup)
        return compile_expr(expr, env, file=self.spec.file, line=line)

    # -- applying ---------------------------------------------------------------------

    def apply(self, rows: Iterable[SourceRow], *, max_errors: int = 5) -> ApplyResult:
        """Transform source rows into abstract rows.

        Rows a filter rejects are dropped; rows whose expressions fail (missing data, a run
        that was cut off, bad types) are skipped and counted, never fatal.
        """
        out: list[AbstractRow] = []
        seen = filtered = skipped = 0
        errors: list[str] = []
        for src in rows:
            seen += 1
            try:
                produced = self._apply_one(src)
            except EvaluationError as exc:
                skipped += 1
                if len(errors) < max_errors:
                    errors.append(f"experience {src.id}: {exc.message}")
                continue
            if not produced:
                filtered += 1
            for row, values in produced:
                out.append(AbstractRow(row.id, MappingProxyType({n: to_plain(values[n]) for n in self.feature_names}),
                                       row.collected_at))
        return ApplyResult(out, seen, filtered, skipped, errors)

    def _apply_one(self, src: SourceRow) -> list[tuple[SourceRow, dict[str, Any]]]:
        current: list[tuple[SourceRow, dict[str, Any]]] = [(src, {})]
        inputs = self.inputs
        for cs in self._steps:
            st = cs.step
            nxt: list[tuple[SourceRow, dict[str, Any]]] = []
            for row, values in current:
                if st.kind is StepKind.FILTER:
                    assert cs.expr is not None
                    if cs.expr(_Ctx(row, inputs, values)):
                        nxt.append((row, values))
                elif st.kind is StepKind.FEATURES:
                    ctx = _Ctx(row, inputs, values)
                    for name, c in cs.features:
                        v = values[name] = c(ctx)
                        if type(v) is float and v - v != 0.0:  # inf, nan: the row is skipped (strict JSON)
                            raise EvaluationError(f"feature {name!r} is {v!r}, not a finite number")
                    nxt.append((row, values))
                elif st.kind is StepKind.COMBINE:
                    nxt.append((_combine(row, st.modes, st.into[0]), values))
                elif st.kind is StepKind.SPLIT:
                    assert cs.expr is not None
                    nxt.append((_split(row, st.modes[0], cs.expr, st.into), values))
                else:
                    nxt.extend((r, dict(values)) for r in _join(row, st.modes[0], st.take))
            current = nxt
            if not current:
                break
        return current

    def source_rows(self, stored: Iterable[tuple[int, Mapping[str, Any], datetime | None]]) -> list[SourceRow]:
        """Rows of *this* abstraction, as stored, in the form the next link consumes."""
        return [SourceRow(sid, at, MappingProxyType({**feats, "id": sid})) for sid, feats, at in stored]

    # -- input conversion -------------------------------------------------------------

    def chain(self) -> list[Abstraction]:
        """The chain from the link on raw experience to this one."""
        out: list[Abstraction] = []
        a: Abstraction | None = self
        while a is not None:
            out.append(a)
            a = a.parent
        out.reverse()
        return out

    def conversion(self, params: Sequence[str], wanted: Sequence[str], *, file: str | None = None,
                   line: int | None = None) -> InputConversion:
        """The input conversion of a learned function: from its raw arguments to features.

        Args:
            params: The function's parameters; each names an input of the chain's first
                abstraction (the raw datum it stands for, e.g. ``start`` for ``start@begin``).
            wanted: The features to compute, outputs of this abstraction.
            file: The learning spec, for error messages.
            line: Its line, for error messages.

        Raises:
            SpecError: a parameter is not a raw input, a feature is unknown, or a feature
                needs data a call cannot supply (meta columns, child data, other columns).
        """
        return InputConversion(self, tuple(params), tuple(wanted), file=file, line=line)


def _combine(row: SourceRow, modes: Sequence[str], into: str) -> SourceRow:
    kids = dict(row.children)
    merged = [c for m in modes for c in kids.pop(m, ())]
    merged.extend(kids.pop(into, ()))
    kids[into] = tuple(sorted(merged, key=lambda r: (r.columns.get("t_begin") or 0.0)))
    return SourceRow(row.id, row.collected_at, row.columns, MappingProxyType(kids))


def _split(row: SourceRow, mode: str, cond: Compiled, into: Sequence[str]) -> SourceRow:
    kids = dict(row.children)
    yes, no = [], []
    for c in kids.pop(mode, ()):
        (yes if cond(_Ctx(c, {}, {})) else no).append(c)
    kids[into[0]] = (*kids.get(into[0], ()), *yes)
    kids[into[1]] = (*kids.get(into[1], ()), *no)
    return SourceRow(row.id, row.collected_at, row.columns, MappingProxyType(kids))


def _join(row: SourceRow, mode: str, take: JoinTake) -> list[SourceRow]:
    kids = row.children.get(mode, ())
    if not kids:
        return []
    if take is JoinTake.EACH:
        parent_cols = {PARENT_PREFIX + k: v for k, v in row.columns.items()}
        return [SourceRow(c.id, row.collected_at, MappingProxyType({**parent_cols, **c.columns}), c.children)
                for c in kids]
    c = kids[0] if take is JoinTake.FIRST else kids[-1]
    cols = {**row.columns, **{f"{mode}/{k}": v for k, v in c.columns.items()}}
    return [SourceRow(row.id, row.collected_at, MappingProxyType(cols), row.children)]


class InputConversion:
    """Raw call arguments -> the features of a learned function (see
    :meth:`Abstraction.conversion`). Satisfies :class:`roll_cli.learning.InputConverter`."""

    def __init__(self, top: Abstraction, params: tuple[str, ...], wanted: tuple[str, ...], *,
                 file: str | None = None, line: int | None = None) -> None:
        self.params = params
        self.feature_names = wanted
        chain = top.chain()
        self._chain = chain
        bottom = chain[0]
        for p in params:
            if p not in bottom.inputs:
                known = ", ".join(bottom.inputs) or "none"
                raise SpecError(f"parameter {p!r} is not an input of abstraction {bottom.name!r} "
                                f"(its inputs: {known})", file=file, line=line)
        for w in wanted:
            if w not in top.feature_names:
                raise SpecError(f"{w!r} is not a feature of abstraction {top.name!r} "
                                f"(its features: {', '.join(top.feature_names)})", file=file, line=line)
        # Plan top-down which features each link must compute.
        plans: list[list[tuple[str, Compiled]]] = []
        need = set(wanted)
        for level, a in enumerate(reversed(chain)):
            is_bottom = level == len(chain) - 1
            order = {n: i for i, n in enumerate(a.feature_names)}
            # (name, position): the name as read by a feature at that position, which sees
            # only the features defined before it, then inputs and source columns.
            todo: list[tuple[str, int, str]] = [(n, len(order), n) for n in need]
            compute: set[str] = set()
            below: set[str] = set()
            while todo:
                n, limit, wanted_by = todo.pop()
                idx = order.get(n)
                if idx is not None and idx < limit:
                    if n in compute:
                        continue
                    c = a._feature_exprs[n]
                    bad = [f for f, _ in c.calls if f in _ROW_FUNCTIONS]
                    if bad:
                        raise SpecError(f"feature {n!r} of {a.name!r} reads row data with {bad[0]}(), which a "
                                        "call cannot supply", file=file, line=line)
                    compute.add(n)
                    todo.extend((d, idx, n) for d in c.names)
                    continue
                if n in a.inputs:
                    if is_bottom:
                        if n not in params:
                            raise SpecError(f"feature input {n!r} of {a.name!r} ({a.inputs[n]}) is needed but "
                                            f"is not a parameter of the function", file=file, line=line)
                    else:
                        below.add(a.inputs[n])
                    continue
                if is_bottom:
                    raise SpecError(f"feature {wanted_by!r} of abstraction {a.name!r} needs {n!r}, which a call "
                                    "cannot supply (only the parameters are known)", file=file, line=line)
                below.add(n)
            plans.append([(n, c) for n, c in ((n, a._feature_exprs[n]) for n in a.feature_names) if n in compute])
            need = below
        plans.reverse()
        self._plans = plans
        self._bottom_inputs = {p: bottom.inputs[p] for p in params}

    def features(self, args: Mapping[str, Any]) -> dict[str, Any]:
        """Compute the wanted features from the parameters' values.

        Raises:
            EvaluationError: an argument is missing or a feature expression fails.
        """
        try:
            cols: dict[str, Any] = {self._bottom_inputs[p]: args[p] for p in self.params}
        except KeyError as exc:
            raise EvaluationError(f"missing argument {exc.args[0]!r}") from None
        values: dict[str, Any] = {}
        for a, plan in zip(self._chain, self._plans, strict=True):
            row = SourceRow(0, None, cols)
            values = {}
            ctx = _Ctx(row, a.inputs, values)
            for n, c in plan:
                values[n] = c(ctx)
            cols = values
        return {w: values[w] for w in self.feature_names}

    def args_from_columns(self, columns: Mapping[str, Any]) -> dict[str, Any]:
        """The parameters' values read from a raw row's columns (``start@begin`` -> ``start``).

        Raises:
            EvaluationError: the row lacks one of the columns.
        """
        try:
            return {p: columns[c] for p, c in self._bottom_inputs.items()}
        except KeyError as exc:
            raise EvaluationError(f"the raw row has no column {exc.args[0]!r}") from None


def compile_chain(specs: Sequence[AbstractionSpec], raw_spec_hash: str,
                  extra_functions: Mapping[str, Function] | None = None) -> Abstraction:
    """Compile a chain (first on raw experience, last the wanted one); returns the last link."""
    if not specs:
        raise SpecError("empty abstraction chain")
    a = Abstraction(specs[0], raw_spec_hash, extra_functions)
    for s in specs[1:]:
        a = Abstraction(s, a, extra_functions)
    return a


def check_abstraction(path: str | Path) -> Abstraction:
    """Load and fully check an abstraction and its chain (schema, references, every
    expression's names and functions) without a store; for ``roll spec validate``."""
    from roll_cli.abstraction.spec import load_chain

    return compile_chain(load_chain(path), "unchecked-raw-version")
