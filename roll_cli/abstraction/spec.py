"""Abstraction specs: YAML -> JSON Schema -> frozen dataclasses (see docs/learning.md)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

from roll_cli.core.errors import SpecError
from roll_cli.data import shipped
from roll_cli.spec.files import Scope, inside, real_path, reference, regular_file, scope_of
from roll_cli.spec.loader import line_of, read_yaml
from roll_cli.spec.schemas import validate

KEY = "abstraction"


class StepKind(StrEnum):
    """The operations of an abstraction, applied in the order given."""

    FILTER = "filter"
    FEATURES = "features"
    COMBINE = "combine"
    SPLIT = "split"
    JOIN = "join"


class JoinTake(StrEnum):
    """Which child activations a ``join`` takes."""

    EACH = "each"
    FIRST = "first"
    LAST = "last"


@dataclass(frozen=True, slots=True)
class RawSource:
    """The source is the raw experience of an automaton.

    Attributes:
        automaton: The automaton path, e.g. ``navigation`` or ``place/grip``.
        collect: The collect spec file that pins the raw spec version, if given.
    """

    automaton: str
    collect: Path | None = None


@dataclass(frozen=True, slots=True)
class AbstractSource:
    """The source is another abstraction, resolved to its file."""

    ref: str
    file: Path


@dataclass(frozen=True, slots=True)
class Step:
    """One operation.

    Attributes:
        kind: What it does.
        line: Its line in the spec file.
        expr: The condition of ``filter`` / ``split``.
        features: ``(name, expression, line)`` of a ``features`` step, in order.
        modes: The modes a ``combine`` merges, or the one mode of ``split`` / ``join``.
        into: The merged mode of ``combine``; the two result modes of ``split``.
        take: Which children a ``join`` takes.
    """

    kind: StepKind
    line: int | None
    expr: Any = None
    features: tuple[tuple[str, Any, int | None], ...] = ()
    modes: tuple[str, ...] = ()
    into: tuple[str, ...] = ()
    take: JoinTake = JoinTake.EACH


@dataclass(frozen=True, slots=True)
class AbstractionSpec:
    """A parsed abstraction spec.

    Attributes:
        name: The abstraction's name.
        file: The spec file.
        source: Where its rows come from.
        inputs: Bare name -> source column (``start: start@begin``), with lines.
        steps: The operations in order.
        doc_hash: SHA-256 of the spec's own content (canonical JSON of the document);
            the version's content hash also covers the source's hash.
        doc: Documentation text.
        text: The spec file's text.
    """

    name: str
    file: str
    source: RawSource | AbstractSource
    inputs: tuple[tuple[str, str, int | None], ...]
    steps: tuple[Step, ...]
    doc_hash: str
    doc: str = ""
    text: str = ""


def canonical_hash(doc: Any, *extra: str) -> str:
    """SHA-256 of the canonical JSON of ``doc`` followed by ``extra`` strings."""
    h = hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str).encode())
    for e in extra:
        h.update(b"\0" + e.encode())
    return h.hexdigest()


def resolve_ref(ref: str, from_file: str | Path, kind_dir: str, *, line: int | None = None,
                scope: Scope | None = None) -> Path:
    """Find the spec file a reference names.

    A reference ending in ``.yaml``/``.yml`` is a path relative to the referencing file. A
    bare name ``N`` is looked up as ``N.yaml`` in ``<kind_dir>/`` beside the referencing
    file's directory (``specs/learn/x.yaml`` -> ``specs/abstract/N.yaml``), in the
    referencing file's own directory when that is a ``<kind_dir>`` directory (or has no
    such sibling), and then among the specs shipped with roll (``<kind_dir>/N.yaml`` in
    :func:`roll_cli.data.shipped_dir`). The working directory plays no part.

    The file found must resolve (symlinks followed) into the scope's roots (default: the
    scope of ``from_file`` as a file the user named; see
    :func:`roll_cli.spec.files.allowed_roots`) and be a regular file.

    Raises:
        SpecError: no such file; outside the roots; not a regular file.
    """
    scope = scope if scope is not None else scope_of(from_file)
    base = Path(from_file).parent
    file = str(from_file)
    if ref.endswith((".yaml", ".yml")):
        return reference(ref, scope, relative_to=base, what="referenced file", file=file, line=line)
    tried = [base.parent / kind_dir / f"{ref}.yaml", base / kind_dir / f"{ref}.yaml"]
    if base.name == kind_dir or not (base.parent / kind_dir).is_dir():
        tried.insert(0, base / f"{ref}.yaml")
    tried.append(shipped("specs", f"{kind_dir}/{ref}.yaml"))  # then the specs shipped with roll
    own = real_path(from_file)
    for p in tried:
        if (p.exists() or p.is_symlink()) and real_path(p) != own:
            real = inside(p, scope, what=f"{kind_dir} spec", ref=ref, file=file, line=line)
            regular_file(real, what=f"{kind_dir} spec", file=file, line=line, shown=repr(str(p)))
            return real
    raise SpecError(f"no {kind_dir} spec named {ref!r} (looked for {', '.join(str(t) for t in tried)})",
                    file=file, line=line)


def load_abstraction_spec(path: str | Path, *, scope: Scope | None = None, named: bool = True) -> AbstractionSpec:
    """Load, validate and parse one abstraction spec file.

    Args:
        path: The file.
        scope: Where its references may resolve to (default: its own scope as a file the
            user named).
        named: ``False`` for a file the user did not name (errors show none of its values).

    Raises:
        SpecError: malformed YAML, schema violations, duplicate feature names, bad references.
    """
    file = str(path)
    scope = scope if scope is not None else scope_of(path)
    doc, text = read_yaml(path, named=named)
    validate(doc, "abstraction", file, named=named)
    spec = parse_abstraction(doc, file, scope=scope)
    return replace(spec, text=text)


def parse_abstraction(doc: Any, file: str, *, scope: Scope | None = None) -> AbstractionSpec:
    """Turn a validated document into an :class:`AbstractionSpec` (references resolve
    within ``scope``, by default the scope of ``file`` as a file the user named)."""
    scope = scope if scope is not None else scope_of(file)
    a = doc[KEY]
    src = a["source"]
    source: RawSource | AbstractSource
    if "experience" in src:
        collect = None
        if "collect" in src:
            collect = reference(src["collect"], scope, relative_to=Path(file).parent, what="collect spec", file=file,
                                line=line_of(doc, [KEY, "source", "collect"]))
        source = RawSource(src["experience"], collect)
    else:
        ref = src["abstraction"]
        source = AbstractSource(ref, resolve_ref(ref, file, "abstract", line=line_of(doc, [KEY, "source"]),
                                                 scope=scope))
    inputs = tuple((k, v, line_of(doc, [KEY, "inputs", k])) for k, v in (a.get("inputs") or {}).items())
    steps: list[Step] = []
    seen: set[str] = set()
    for i, s in enumerate(a.get("steps") or []):
        line = line_of(doc, [KEY, "steps", i])
        if "filter" in s:
            steps.append(Step(StepKind.FILTER, line, expr=s["filter"]))
        elif "features" in s:
            feats = []
            for name, expr in s["features"].items():
                fline = line_of(doc, [KEY, "steps", i, "features", name])
                if name in seen:
                    raise SpecError(f"feature {name!r} is defined twice",
                                    file=file, line=fline)
                seen.add(name)
                feats.append((name, expr, fline))
            steps.append(Step(StepKind.FEATURES, line, features=tuple(feats)))
        elif "combine" in s:
            c = s["combine"]
            steps.append(Step(StepKind.COMBINE, line, modes=tuple(c["modes"]), into=(c["into"],)))
        elif "split" in s:
            c = s["split"]
            if c["into"][0] == c["into"][1]:
                raise SpecError("split needs two different mode names in 'into'", file=file, line=line)
            steps.append(Step(StepKind.SPLIT, line, expr=c["when"], modes=(c["mode"],), into=tuple(c["into"])))
        else:
            c = s["join"]
            steps.append(Step(StepKind.JOIN, line, modes=(c["mode"],), take=JoinTake(c.get("take", "each"))))
    if not any(st.kind is StepKind.FEATURES for st in steps):
        raise SpecError("an abstraction needs at least one 'features' step (its rows are its features)",
                        file=file, line=line_of(doc, [KEY, "steps"]) or line_of(doc, [KEY]))
    spec = AbstractionSpec(name=a["name"], file=file, source=source, inputs=inputs, steps=tuple(steps),
                           doc_hash=canonical_hash(doc), doc=a.get("doc", ""))
    if isinstance(source, RawSource) and source.collect is not None:
        _check_collect(spec, source.automaton, source.collect, line_of(doc, [KEY, "source", "experience"]))
    return spec


def _check_collect(spec: AbstractionSpec, automaton: str, collect: Path, line: int | None) -> None:
    """Check the inputs and modes of an abstraction against its pinned collect spec.

    Raises:
        SpecError: the collect spec has no such automaton, or an input or a mode names
            data it never records.
    """
    from roll_cli.abstraction.recorded import check_against_recorded, load_recorded

    autos = {a.path: a for root in load_recorded(collect) for a in root.walk()}
    if automaton not in autos:
        raise SpecError(f"collect spec {str(collect)!r} has no automaton {automaton!r} "
                        f"(its automata: {', '.join(autos)})", file=spec.file, line=line)
    check_against_recorded(spec, autos[automaton], str(collect))


def load_chain(path: str | Path, *, scope: Scope | None = None, named: bool = True) -> list[AbstractionSpec]:
    """Load an abstraction and, recursively, the abstractions it derives from.

    Every reference of the chain resolves within ``scope`` (default: the scope of
    ``path`` as a file the user named); the files after ``path`` are not named by the
    user (their errors show none of their values), nor is ``path`` when ``named`` is false.

    Returns:
        The chain from the one on raw experience (first) to ``path`` (last).

    Raises:
        SpecError: a cycle of abstractions, or any problem of one of the files.
    """
    chain: list[AbstractionSpec] = []
    seen: set[Path] = set()
    ref_name: str | None = None
    from_file: Path = Path(path)
    p: Path | None = Path(path)
    scope = scope if scope is not None else scope_of(path)
    while p is not None:
        rp = real_path(p)
        if rp in seen:
            raise SpecError("abstractions derive from each other in a cycle", file=str(path))
        seen.add(rp)
        spec = load_abstraction_spec(p, scope=scope, named=named and not chain)
        if ref_name is not None and spec.name != ref_name:
            raise SpecError(f"{p} defines abstraction {spec.name!r}, not {ref_name!r}", file=str(from_file))
        chain.append(spec)
        from_file, ref_name = p, None
        if isinstance(spec.source, AbstractSource) and not spec.source.ref.endswith((".yaml", ".yml")):
            ref_name = spec.source.ref
        p = spec.source.file if isinstance(spec.source, AbstractSource) else None
    chain.reverse()
    return chain
