"""Rows of experience as the abstraction sees them: flat columns plus child modes.

A raw activation (a :class:`roll_cli.core.records.Experience`) becomes a
:class:`SourceRow` whose columns are

* ``name@begin`` and ``name@end`` for begin and end data,
* ``name@interval`` (the list of samples, in order) and ``name@interval_t`` (their times),
* the meta columns of :data:`META_COLUMNS` (``id``, ``t_begin``, ``duration``, ``outcome``, ...),

and whose children are grouped by *mode*: the last segment of the child automaton's path
(``place/grip`` is mode ``grip``), each group ordered by ``t_begin``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from types import MappingProxyType
from typing import Any

from roll_cli.core.enums import SEP, DataEvent
from roll_cli.core.records import Experience

#: Columns every raw row has, readable by bare name in expressions.
META_COLUMNS: frozenset[str] = frozenset(
    {"id", "run_id", "plan", "automaton", "occurrence", "t_begin", "t_end", "duration", "outcome",
     "failure_class"}
)

_EMPTY_CHILDREN: Mapping[str, tuple[SourceRow, ...]] = MappingProxyType({})


@dataclass(frozen=True, slots=True)
class SourceRow:
    """One row an abstraction consumes.

    Attributes:
        id: The source experience id (a raw experience id in the store; abstract rows keep
            the id of the raw experience they derive from).
        collected_at: Wall-clock time the source experience was collected.
        columns: Column name to value.
        children: Child activations by mode, each ordered by ``t_begin``.
    """

    id: int
    collected_at: datetime | None
    columns: Mapping[str, Any]
    children: Mapping[str, tuple[SourceRow, ...]] = field(default_factory=lambda: _EMPTY_CHILDREN)


def mode_of(automaton: str) -> str:
    """The mode name of an automaton path: its last segment."""
    return automaton.rsplit(SEP, 1)[-1]


def experience_columns(exp: Experience, *, id: int, run_id: int | None = None,
                       plan: str | None = None) -> dict[str, Any]:
    """The columns of one raw activation (see the module docstring); ``plan`` is the name
    of the plan the run executed."""
    cols: dict[str, Any] = {
        "id": id,
        "run_id": run_id,
        "plan": plan,
        "automaton": exp.automaton,
        "occurrence": exp.occurrence,
        "t_begin": exp.t_begin,
        "t_end": exp.t_end,
        "duration": (exp.t_end - exp.t_begin) if exp.t_end is not None else None,
        "outcome": str(exp.outcome),
        "failure_class": exp.failure_class,
    }
    samples: dict[str, list[tuple[int, float, Any]]] = {}
    for d in exp.data:
        if d.event == DataEvent.INTERVAL:
            samples.setdefault(d.name, []).append((d.seq, d.t, d.value))
        else:
            cols[f"{d.name}@{DataEvent(d.event).value}"] = d.value
    for name, items in samples.items():
        items.sort(key=lambda s: s[0])
        cols[f"{name}@interval"] = [v for _, _, v in items]
        cols[f"{name}@interval_t"] = [t for _, t, _ in items]
    return cols


def group_children(children: Iterable[SourceRow]) -> Mapping[str, tuple[SourceRow, ...]]:
    """Group child rows by mode (from their ``automaton`` column), ordered by ``t_begin``."""
    groups: dict[str, list[SourceRow]] = {}
    for c in children:
        groups.setdefault(mode_of(str(c.columns.get("automaton", ""))), []).append(c)
    return MappingProxyType({m: tuple(sorted(rs, key=_t_begin)) for m, rs in groups.items()})


def _t_begin(r: SourceRow) -> float:
    t = r.columns.get("t_begin")
    return float(t) if t is not None else 0.0


def row_from_experience(exp: Experience, *, id: int, run_id: int | None = None, plan: str | None = None,
                        collected_at: datetime | None = None,
                        children: Sequence[SourceRow] = ()) -> SourceRow:
    """Build a source row from a core experience record and its already converted children."""
    cols = experience_columns(exp, id=id, run_id=run_id, plan=plan)
    return SourceRow(id=id, collected_at=collected_at, columns=MappingProxyType(cols),
                     children=group_children(children))


def row_from_stored(stored: Any, plan: str | None = None) -> SourceRow:
    """Build a source row from a stored experience (duck-typed: ``id``, ``run_id``,
    ``collected_at``, ``children`` and ``to_experience()`` giving the core record)."""
    exp = stored.to_experience() if hasattr(stored, "to_experience") else getattr(stored, "experience", stored)
    kids = [row_from_stored(c, plan) for c in (getattr(stored, "children", None) or ())]
    return row_from_experience(exp, id=stored.id, run_id=getattr(stored, "run_id", None), plan=plan,
                               collected_at=getattr(stored, "collected_at", None), children=kids)
