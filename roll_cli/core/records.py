"""Frozen records: the plan interpreter's events and the experiences automata produce.

The interpreter publishes the event records below to its listeners (see
:mod:`roll_cli.plan.listener`). They are frozen: a listener cannot change the plan it
watches. Mappings inside them are read-only views (:class:`types.MappingProxyType`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Protocol

from roll_cli.core.enums import DataEvent, RunStatus, TaskKind, TaskStatus

EMPTY: Mapping[str, Any] = MappingProxyType({})


class FluentReader(Protocol):
    """Read access to the world's fluents (named state variables)."""

    def fluent(self, name: str) -> Any:
        """Current value of fluent ``name``; raises ``KeyError`` if there is none."""
        ...

    def fluent_names(self) -> frozenset[str]:
        """All fluent names this world supplies."""
        ...


@dataclass(frozen=True, slots=True)
class TaskInfo:
    """One node of the task tree, as seen by listeners.

    Attributes:
        id: Unique within a run; ids increase in the order tasks begin (the root is 1).
        parent_id: The enclosing task, ``None`` for the root.
        path: ``/``-separated names of the enclosing plan and primitive tasks and this
            task's own name, from the root, e.g. ``/set-the-table/fetch/go-to/navigate``.
            Control constructs appear by their keyword (``seq``, ``par``, ...).
        kind: The construct the task executes.
        name: Plan name, primitive name, or the construct keyword.
        label: The task's label, when the plan gave it one.
        args: The arguments it was called with (plans and primitives), read-only.
        depth: Number of ancestors.
        plan_file: The plan file the task's code comes from.
    """

    id: int
    parent_id: int | None
    path: str
    kind: TaskKind
    name: str
    label: str | None = None
    args: Mapping[str, Any] = field(default_factory=lambda: EMPTY)
    depth: int = 0
    plan_file: str | None = None


@dataclass(frozen=True, slots=True)
class RunInfo:
    """Metadata of one run, published when it begins.

    Attributes:
        command: The roll command that made the run (``run``, ``collect``, ``evaluate``,
            ``experiment``), kept with the run in the store; ``None`` when unknown.
    """

    plan: str
    plan_file: str | None
    world: str
    seed: int
    args: Mapping[str, Any] = field(default_factory=lambda: EMPTY)
    command: str | None = None


@dataclass(frozen=True, slots=True)
class TaskBegan:
    """A task began.

    Attributes:
        task: The task.
        time: Simulated seconds since the run began.
        scope: Read-only live view of the variables visible to the task (for a plan task,
            its parameters and locals). Listeners may keep it to read values later.
    """

    task: TaskInfo
    time: float
    scope: Mapping[str, Any] = field(default_factory=lambda: EMPTY)


@dataclass(frozen=True, slots=True)
class TaskEnded:
    """A task ended.

    Attributes:
        task: The task.
        time: Simulated seconds.
        status: How it ended.
        failure_class: The failure class when it failed (or was cancelled by a failure).
        failure_message: Human-readable detail of the failure.
        result: The task's return value (plans: their ``return``; primitives: the action's
            result).
        scope: Read-only view of the task's variables as they are at the end.
    """

    task: TaskInfo
    time: float
    status: TaskStatus
    failure_class: str | None = None
    failure_message: str | None = None
    result: Any = None
    scope: Mapping[str, Any] = field(default_factory=lambda: EMPTY)


@dataclass(frozen=True, slots=True)
class VariableSet:
    """A local variable was bound (``new``) or assigned.

    Attributes:
        task: The task whose frame holds the variable (a plan or a ``let``).
        name: Variable name.
        value: Its new value.
        time: Simulated seconds.
        new: True for a binding, False for an assignment to an existing variable.
    """

    task: TaskInfo
    name: str
    value: Any
    time: float
    new: bool = True


@dataclass(frozen=True, slots=True)
class Tick:
    """One control tick of the simulation clock has passed.

    Attributes:
        index: Tick number since the run began (1 for the first).
        time: Simulated seconds after the tick.
        fluents: Read access to the fluents as they are now.
    """

    index: int
    time: float
    fluents: FluentReader


@dataclass(frozen=True, slots=True)
class TaskRecord:
    """A finished (or cut-off) task as the store keeps it."""

    id: int
    parent_id: int | None
    path: str
    kind: TaskKind
    name: str
    label: str | None
    args: Mapping[str, Any]
    status: TaskStatus
    failure_class: str | None
    failure_message: str | None
    t_begin: float
    t_end: float | None
    result: Any = None
    #: Plan calls: the local variables the plan bound (``let``, bind) and the parameters
    #: it assigned (``set``), as they were when it ended; its arguments as called are in
    #: ``args``. Empty for other tasks.
    locals: Mapping[str, Any] = field(default_factory=lambda: EMPTY)


@dataclass(frozen=True, slots=True)
class RunSummary:
    """The outcome of one run, returned by the interpreter."""

    info: RunInfo
    status: RunStatus
    sim_time: float
    ticks: int
    tasks: tuple[TaskRecord, ...]
    result: Any = None
    failure_class: str | None = None
    failure_message: str | None = None
    listener_errors: tuple[str, ...] = ()
    #: The learned models the run's plans called: one mapping per function, model
    #: version and how it was chosen (``function``, ``model``, ``version``, ``chosen``:
    #: pinned, newest, explicit or fallback, ``calls``); stored as ``runs.models``.
    models: tuple[Mapping[str, Any], ...] = ()


@dataclass(frozen=True, slots=True)
class Datum:
    """One recorded value of an experience.

    Attributes:
        name: The datum's name, unique within its automaton.
        event: Begin, end, or an interval sample.
        t: Simulated seconds when it was recorded.
        value: The value (numbers, bools, strings, poses, lists, dicts).
        seq: Sample index for interval data, 0 for begin and end.
    """

    name: str
    event: DataEvent
    t: float
    value: Any
    seq: int = 0


@dataclass(frozen=True, slots=True)
class Experience:
    """The data trace of one activation of an experience automaton.

    Attributes:
        key: Id of the activation, unique within the run (assigned by the automata).
        automaton: The automaton's path, e.g. ``place/grip``.
        spec_hash: Content hash of the spec that defined it.
        parent_key: The enclosing activation (``None`` for a root automaton).
        occurrence: 0-based index among the activations of the same automaton under the
            same parent activation (the third grip inside the second place is 2).
        task_id: The anchoring task, ``None`` for a world-anchored automaton.
        t_begin: Simulated seconds at the begin event.
        t_end: Simulated seconds at the end event, ``None`` if the run was cut off.
        outcome: The anchoring task's status, or ``succeeded`` for a fluent activation
            that ended normally, ``cancelled`` if the run ended while it was active.
        failure_class: The anchoring task's failure class, if any.
        data: The recorded values.
    """

    key: int
    automaton: str
    spec_hash: str
    parent_key: int | None
    occurrence: int
    task_id: int | None
    t_begin: float
    t_end: float | None
    outcome: TaskStatus
    failure_class: str | None = None
    data: tuple[Datum, ...] = field(default_factory=tuple)

    def value(self, name: str, event: DataEvent | str = DataEvent.END, default: Any = None) -> Any:
        """The value of datum ``name`` at ``event`` (the first one for intervals)."""
        for d in self.data:
            if d.name == name and d.event == event:
                return d.value
        return default


__all__ = [
    "Datum",
    "Experience",
    "FluentReader",
    "RunInfo",
    "RunStatus",
    "RunSummary",
    "TaskBegan",
    "TaskEnded",
    "TaskInfo",
    "TaskRecord",
    "Tick",
    "VariableSet",
]
