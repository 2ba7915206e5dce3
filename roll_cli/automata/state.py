"""The automata runtime's state: nodes (compiled automata), activations, fluent watches.

Split from :mod:`roll_cli.automata.runtime` (the listener that creates and ends them):
the classes here are plain slotted records the listener's hot paths read and write;
they hold no logic beyond building an :class:`~roll_cli.core.records.Experience`.
Recorded values are copied (:func:`snapshot`) and checked (:func:`_check_number`) here too.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from re import Pattern
from typing import TYPE_CHECKING, Any

from roll_cli.core.enums import AnchorKind, DataEvent, TaskKind, TaskStatus
from roll_cli.core.errors import EvaluationError
from roll_cli.core.geometry import Pose
from roll_cli.core.records import Datum, Experience, TaskInfo

from .spec import AutomatonSpec, ExperienceSpec

if TYPE_CHECKING:
    from .runtime import AutomataListener

_SCALARS = (str, int, float, bool, type(None), Pose)


@dataclass(frozen=True, slots=True)
class AutomatonError:
    """A run-time error of an automaton expression; the plan went on.

    Attributes:
        spec: The spec file.
        automaton: The automaton's path.
        datum: The datum's name, or ``guard`` / ``invariant``.
        event: The event of the datum (``None`` for guards and conditions).
        t: Simulated seconds.
        message: What went wrong.
    """

    spec: str
    automaton: str
    datum: str
    event: DataEvent | None
    t: float
    message: str

    def __str__(self) -> str:
        at = f" at {self.event.value}" if self.event is not None else ""
        return f"{self.spec}: automaton {self.automaton!r}, {self.datum}{at} (t={self.t:.3f}): {self.message}"


def snapshot(value: Any) -> Any:
    """An immutable-or-private copy of a recorded value: scalars and poses as they are,
    mappings as new dicts, lists and tuples copied element by element, anything else
    deep-copied. Later changes of the plan's variables never alter what was recorded."""
    if isinstance(value, _SCALARS) or isinstance(value, Enum):
        return value
    if isinstance(value, Mapping):
        return {k: snapshot(v) for k, v in value.items()}
    if isinstance(value, list):
        return [snapshot(v) for v in value]
    if isinstance(value, tuple):
        return tuple(snapshot(v) for v in value)
    if isinstance(value, set | frozenset):
        return frozenset(snapshot(v) for v in value)
    return copy.deepcopy(value)


def _check_number(value: Any) -> Any:
    """``value``, unless it is a number (or a pose's coordinate) the store cannot hold as
    one: inf, nan, or an integer too large for a float (docs/decisions.md, "non-finite
    numbers"). Numbers inside lists and mappings are stored by the JSON convention."""
    if isinstance(value, float):
        if not math.isfinite(value):
            raise EvaluationError(f"the value is {value!r}, not a finite number")
    elif isinstance(value, int) and not isinstance(value, bool):
        if value.bit_length() > _FLOAT_BITS:
            raise EvaluationError(f"the value is an integer of {value.bit_length()} bits, too large for a number")
    elif isinstance(value, Pose) and not all(math.isfinite(c) for c in (value.x, value.y, value.z, value.yaw)):
        raise EvaluationError("the value is a pose with a coordinate that is not a finite number")
    return value


#: Integers of more bits than this have no float value.
_FLOAT_BITS = 1024


class _Node:
    """Runtime form of one automaton: its compiled expressions and its place in the tree."""

    __slots__ = ("begin", "children", "condition", "end", "file", "fluent_children", "guard", "index",
                 "interval", "kinds", "name", "parent", "path", "period", "position", "program", "regex",
                 "spec", "spec_hash", "target")

    def __init__(self, spec: AutomatonSpec, exp: ExperienceSpec, index: int, parent: _Node | None) -> None:
        self.spec = spec
        self.file = exp.file
        self.spec_hash = exp.content_hash
        self.index = index
        self.name = spec.name
        self.path = spec.path
        self.parent = parent
        self.program: AnchorKind | None = spec.invariant.program
        self.target = spec.invariant.target
        self.regex: Pattern[str] | None = spec.invariant.path_regex
        self.position: int | None = spec.invariant.position
        self.kinds: frozenset[TaskKind] | None = spec.invariant.anchor.task_kinds
        self.condition = spec.invariant.condition
        self.guard = spec.guard
        self.begin = tuple((d.name, d.expr) for d in spec.begin)
        self.interval = tuple((d.name, d.expr) for d in spec.interval)
        self.end = tuple((d.name, d.expr) for d in spec.end)
        self.period = 1.0 / spec.rate
        self.children: list[_Node] = []
        self.fluent_children: list[_Node] = []

    def __repr__(self) -> str:
        return f"<automaton {self.path}>"


class _Frame:
    """What data-source functions read: the runtime, the node, the enclosing activation,
    the anchored task and its variables. Activations and watches are frames."""

    __slots__ = ("node", "parent", "rt", "scope", "task")

    def __init__(self, rt: AutomataListener, node: _Node, parent: _Activation | None,
                 task: TaskInfo | None, scope: Mapping[str, Any]) -> None:
        self.rt = rt
        self.node = node
        self.parent = parent
        self.task = task
        self.scope = scope


class _Activation(_Frame):
    """One active (or finished) state of an automaton: the future Experience."""

    __slots__ = ("anchor_tid", "begin_values", "children", "counts", "data", "done", "failure_class",
                 "failure_message", "key", "next_sample", "occurrence", "outcome", "result", "seq",
                 "t_begin", "t_end", "watch", "watches")

    def __init__(self, rt: AutomataListener, node: _Node, parent: _Activation | None,
                 task: TaskInfo | None, scope: Mapping[str, Any], t: float) -> None:
        super().__init__(rt, node, parent, task, scope)
        self.t_begin = t
        self.t_end: float | None = None
        self.key = 0
        self.occurrence = 0
        self.outcome: TaskStatus | None = None
        self.failure_class: str | None = None
        self.failure_message: str | None = None
        self.result: Any = None
        self.begin_values: dict[str, Any] = {}
        self.data: list[Datum] = []
        self.children: list[_Activation] = []
        self.watches: list[_Watch] = []
        self.counts: dict[_Node, int] = {}
        self.done = False
        self.seq = 0
        self.next_sample = math.inf
        self.anchor_tid: int | None = None
        self.watch: _Watch | None = None

    def experience(self) -> Experience:
        return Experience(
            key=self.key,
            automaton=self.node.path,
            spec_hash=self.node.spec_hash,
            parent_key=self.parent.key if self.parent is not None else None,
            occurrence=self.occurrence,
            task_id=self.task.id if self.task is not None else None,
            t_begin=self.t_begin,
            t_end=self.t_end,
            outcome=self.outcome if self.outcome is not None else TaskStatus.CANCELLED,
            failure_class=self.failure_class,
            data=tuple(self.data),
        )


class _Watch(_Frame):
    """A fluent condition being watched: for a root or child fluent anchor (no task), or
    for a combined anchor (one watch per matching task)."""

    __slots__ = ("active", "dead", "holding", "reported")

    def __init__(self, rt: AutomataListener, node: _Node, parent: _Activation | None,
                 task: TaskInfo | None, scope: Mapping[str, Any]) -> None:
        super().__init__(rt, node, parent, task, scope)
        self.active: _Activation | None = None
        self.holding = False
        self.dead = False
        self.reported = False
