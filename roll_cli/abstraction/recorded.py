"""What a pinned collect spec records, and the check of an abstraction's inputs against it.

An abstraction on raw experience may pin the collect (experience) spec its rows come from
(``source: {experience: place, collect: ../place.yaml}``). Then every column an input
names (``start@begin``, ``parent/used-arm@end``, ``grip/t_end``) can be checked when the
abstraction is loaded: a name the automaton never records is a typo, not missing data,
and would otherwise only show as every row skipped. The same holds for the child modes
``combine``, ``split`` and ``join`` name.

The collect spec is read as data (its YAML, checked against the experience schema); its
expressions are compiled by the automata package when it is collected. Without a pinned
collect spec nothing is known about the raw data, and nothing is checked here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roll_cli.abstraction.rows import META_COLUMNS, mode_of
from roll_cli.core.enums import SEP
from roll_cli.core.errors import SpecError
from roll_cli.spec.loader import load_yaml
from roll_cli.spec.schemas import validate

#: The phases a datum column is addressed by (``name@phase``), in display order.
PHASES = ("begin", "end", "interval", "interval_t")


@dataclass(frozen=True, slots=True)
class RecordedAutomaton:
    """The data one automaton of a collect spec records.

    Attributes:
        path: ``/``-joined names from the root automaton (``place/grip``).
        begin: Names recorded at the begin event.
        end: Names recorded at the end event.
        interval: Names sampled while active.
        children: The sub-automata.
    """

    path: str
    begin: tuple[str, ...] = ()
    end: tuple[str, ...] = ()
    interval: tuple[str, ...] = ()
    children: tuple[RecordedAutomaton, ...] = ()

    def columns(self) -> dict[str, str]:
        """The columns of one of its activations (as :func:`experience_columns` makes them),
        each mapped to this automaton's path."""
        cols = dict.fromkeys(META_COLUMNS, self.path)
        cols.update({f"{n}@begin": self.path for n in self.begin})
        cols.update({f"{n}@end": self.path for n in self.end})
        for n in self.interval:
            cols[f"{n}@interval"] = cols[f"{n}@interval_t"] = self.path
        return cols

    def walk(self) -> list[RecordedAutomaton]:
        """This automaton and its descendants, parents first."""
        out = [self]
        for c in self.children:
            out.extend(c.walk())
        return out


def load_recorded(path: str | Path, *, named: bool = False) -> list[RecordedAutomaton]:
    """The automata of a collect spec file with the data each records.

    Args:
        path: The collect spec (a file referenced by an abstraction, so by default one
            the user did not name: errors about it show none of its values).
        named: ``True`` for a file the user named.

    Raises:
        SpecError: the file is not valid YAML or violates the experience schema.
    """
    doc = load_yaml(path, named=named)
    validate(doc, "experience", str(path), named=named)
    roots = doc["automata"] if isinstance(doc, Mapping) and "automata" in doc else [doc]
    return [_recorded(a, "") for a in roots]


def _recorded(a: Mapping[str, Any], prefix: str) -> RecordedAutomaton:
    path = f"{prefix}{a['automaton']}"
    interval = a.get("interval") or {}
    return RecordedAutomaton(
        path=path,
        begin=tuple(str(k) for k in (a.get("begin") or {})),
        end=tuple(str(k) for k in (a.get("end") or {})),
        interval=tuple(str(k) for k in (interval.get("data") or {})),
        children=tuple(_recorded(c, f"{path}{SEP}") for c in (a.get("children") or ())),
    )


@dataclass(slots=True)
class _Shape:
    """The columns (name -> automaton path) and child modes of rows at one step."""

    columns: dict[str, str]
    modes: dict[str, list[RecordedAutomaton]]


def _modes(children: Sequence[RecordedAutomaton]) -> dict[str, list[RecordedAutomaton]]:
    out: dict[str, list[RecordedAutomaton]] = {}
    for c in children:
        out.setdefault(mode_of(c.path), []).append(c)
    return out


def _mode_columns(kids: Sequence[RecordedAutomaton]) -> dict[str, str]:
    cols: dict[str, str] = {}
    for k in kids:
        for c, p in k.columns().items():
            cols[c] = p if c not in cols or cols[c] == p else f"{cols[c]}, {p}"
    return cols


def check_against_recorded(spec: Any, automaton: RecordedAutomaton, collect: str) -> None:
    """Check an abstraction's inputs and child modes against what its source records.

    The columns a row can have change along the steps (``join`` makes one row per child
    with the parent's columns as ``parent/<column>``, or adds ``<mode>/<column>``), and an
    input may be read at any step, so an input is accepted if any step's rows have its
    column.

    Args:
        spec: The :class:`~roll_cli.abstraction.spec.AbstractionSpec` (its ``inputs``,
            ``steps`` and ``file``).
        automaton: The source automaton as the collect spec defines it.
        collect: The collect spec file, for messages.

    Raises:
        SpecError: an input names a column no row of the source has, or a step names a
            child mode the rows do not have; with the abstraction file and the line.
    """
    from roll_cli.abstraction.spec import StepKind

    shape = _Shape(automaton.columns(), _modes(automaton.children))
    seen: dict[str, str] = dict(shape.columns)
    for st in spec.steps:
        if st.kind not in (StepKind.COMBINE, StepKind.SPLIT, StepKind.JOIN):
            continue
        for m in st.modes:
            if m not in shape.modes:
                have = ", ".join(sorted(shape.modes)) or "none"
                raise SpecError(f"{st.kind} names child mode {m!r}, but the rows of automaton "
                                f"{automaton.path!r} ({collect}) have no such children here (their modes: {have})",
                                file=spec.file, line=st.line)
        if st.kind is StepKind.COMBINE:
            merged = [k for m in dict.fromkeys(st.modes) for k in shape.modes.pop(m)]
            shape.modes[st.into[0]] = [*shape.modes.get(st.into[0], ()), *merged]
        elif st.kind is StepKind.SPLIT:
            kids = shape.modes.pop(st.modes[0])
            for into in st.into:
                shape.modes[into] = [*shape.modes.get(into, ()), *kids]
        else:
            kids = shape.modes[st.modes[0]]
            child_cols = _mode_columns(kids)
            if st.take.value == "each":
                from roll_cli.abstraction.engine import PARENT_PREFIX

                cols = {PARENT_PREFIX + c: p for c, p in shape.columns.items()}
                cols.update(child_cols)
                shape = _Shape(cols, _modes([g for k in kids for g in k.children]))
            else:
                cols = dict(shape.columns)
                cols.update({f"{st.modes[0]}{SEP}{c}": p for c, p in child_cols.items()})
                shape = _Shape(cols, shape.modes)
        for c, p in shape.columns.items():
            seen.setdefault(c, p)
    for name, ref, line in spec.inputs:
        if ref not in seen:
            raise SpecError(f"input {name!r} reads {ref!r}, which the source never has: "
                            f"{_describe(ref, seen, automaton.path, collect)}", file=spec.file, line=line)


def _split_column(col: str) -> tuple[str, str, str | None]:
    """``parent/used-arm@end`` -> (``parent/``, ``used-arm``, ``end``); meta columns have
    no phase."""
    prefix, _, rest = col.rpartition(SEP)
    name, at, phase = rest.partition("@")
    return (f"{prefix}{SEP}" if prefix else ""), name, (phase if at else None)


def _describe(ref: str, seen: Mapping[str, str], source: str, collect: str) -> str:
    """What the rows do have under the prefix of ``ref``: the recorded data per phase."""
    prefix, _, phase = _split_column(ref)
    prefixes = sorted({_split_column(c)[0] for c in seen})
    if prefix not in prefixes:
        others = ", ".join(repr(p) for p in prefixes if p) or "none (there is no join)"
        return (f"there are no columns {prefix!r}... (automaton {source!r} of {collect}; column prefixes "
                f"the steps make: {others})")
    groups: dict[str, dict[str, list[str]]] = {}
    for c, p in seen.items():
        pre, name, ph = _split_column(c)
        if pre == prefix and ph in PHASES[:3]:
            for one in p.split(", "):
                groups.setdefault(one, {}).setdefault(ph, []).append(name)
    parts = []
    for path, by_phase in groups.items():
        recorded = "; ".join(f"at {ph}: {', '.join(by_phase[ph])}" for ph in PHASES[:3] if ph in by_phase)
        parts.append(f"automaton {path!r} records {recorded}")
    who = (" and ".join(parts) or f"automaton {source!r} records no data") + f" ({collect}"
    who += f", read as {prefix}<column>)" if prefix else ")"
    hint = ""
    if phase is None:
        hint = (f"; a recorded datum is name@begin, name@end, name@interval or name@interval_t, and the meta "
                f"columns are {', '.join(sorted(META_COLUMNS))}")
    elif phase not in PHASES:
        hint = f"; {phase!r} is not a phase (phases: {', '.join(PHASES)})"
    return f"{who}{hint}"
