"""Typed rows the store returns (frozen; plain data inside)."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, NamedTuple

from roll_cli.core.enums import DataEvent, RunStatus, TaskStatus
from roll_cli.core.records import Datum, Experience


@dataclass(frozen=True, slots=True)
class RunRow:
    """One run as stored.

    A run that is ``RUNNING`` with no ``wall_end`` was cut off (crash or kill) or is
    still being executed: it is :attr:`incomplete`, never complete.
    """

    id: int
    plan: str
    plan_file: str | None
    world: str
    seed: int
    args: dict[str, Any]
    roll_version: str
    wall_start: datetime
    wall_end: datetime | None
    sim_time: float | None
    ticks: int | None
    status: RunStatus
    failure_class: str | None
    failure_message: str | None
    result: Any
    listener_errors: tuple[str, ...]
    host: str | None
    n_experiences: int = 0
    #: The roll command that made the run (run, collect, evaluate, experiment); ``None``
    #: for runs stored before schema revision 0004.
    command: str | None = None
    #: When ``roll store prune --drop-task-trees`` removed the run's task rows (its
    #: experiences stay); ``None`` while it has them.
    tasks_dropped: datetime | None = None
    #: The world's seconds per control tick; ``None`` for runs stored before revision
    #: 0006 and runs of commands that do not record it.
    tick: float | None = None
    #: The interval rate (Hz) each automaton with interval data was sampled at in the
    #: run, by ``SPEC/AUTOMATON``: what its spec asked for, at most one sample per tick.
    #: ``None`` when not recorded (before revision 0006).
    sample_rates: dict[str, float] | None = None

    @property
    def complete(self) -> bool:
        """The run finished and its experiences were committed."""
        return self.status is not RunStatus.RUNNING and self.wall_end is not None

    @property
    def incomplete(self) -> bool:
        """The run was cut off (or is still running)."""
        return not self.complete

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json`` output."""
        return {
            "id": self.id, "plan": self.plan, "plan_file": self.plan_file, "world": self.world,
            "seed": self.seed, "args": self.args, "roll_version": self.roll_version,
            "wall_start": self.wall_start.isoformat(),
            "wall_end": self.wall_end.isoformat() if self.wall_end else None,
            "sim_time": self.sim_time, "ticks": self.ticks, "status": str(self.status),
            "complete": self.complete, "failure_class": self.failure_class,
            "failure_message": self.failure_message, "result": self.result,
            "listener_errors": list(self.listener_errors), "host": self.host,
            "n_experiences": self.n_experiences, "command": self.command,
            "tasks_dropped": self.tasks_dropped.isoformat() if self.tasks_dropped else None,
            "tick": self.tick, "sample_rates": self.sample_rates,
        }


@dataclass(frozen=True, slots=True)
class StoredExperience:
    """One stored activation of an experience automaton, with its descendants."""

    id: int
    run_id: int
    spec_hash: str
    automaton: str
    parent_id: int | None
    occurrence: int
    task_id: int | None
    t_begin: float
    t_end: float | None
    outcome: TaskStatus
    failure_class: str | None
    collected_at: datetime
    data: tuple[Datum, ...] = ()
    children: tuple[StoredExperience, ...] = field(default_factory=tuple)
    #: Values and children left out of a bounded read (``roll store show --limit``).
    data_omitted: int = 0
    children_omitted: int = 0

    @property
    def duration(self) -> float | None:
        """Simulated seconds from begin to end, ``None`` if it was cut off."""
        return None if self.t_end is None else self.t_end - self.t_begin

    def value(self, name: str, event: DataEvent | str = DataEvent.END, default: Any = None) -> Any:
        """The value of datum ``name`` at ``event`` (the first sample for intervals)."""
        for d in self.data:
            if d.name == name and d.event == event:
                return d.value
        return default

    def samples(self, name: str) -> list[Datum]:
        """The interval samples of datum ``name`` in order."""
        return [d for d in self.data if d.name == name and d.event == DataEvent.INTERVAL]

    def to_experience(self) -> Experience:
        """The core record (``key`` is the store id, ``parent_key`` the parent's id)."""
        return Experience(key=self.id, automaton=self.automaton, spec_hash=self.spec_hash,
                          parent_key=self.parent_id, occurrence=self.occurrence, task_id=self.task_id,
                          t_begin=self.t_begin, t_end=self.t_end, outcome=self.outcome,
                          failure_class=self.failure_class, data=self.data)

    def walk(self) -> list[StoredExperience]:
        """This activation and all its descendants, depth first."""
        out = [self]
        for c in self.children:
            out.extend(c.walk())
        return out

    def to_json(self) -> dict[str, Any]:
        """Plain data (values via :func:`roll_cli.core.values.to_plain`)."""
        from roll_cli.core.values import to_plain

        return {
            "id": self.id, "run_id": self.run_id, "automaton": self.automaton, "spec_hash": self.spec_hash,
            "parent_id": self.parent_id, "occurrence": self.occurrence, "task_id": self.task_id,
            "t_begin": self.t_begin, "t_end": self.t_end, "duration": self.duration,
            "outcome": str(self.outcome), "failure_class": self.failure_class,
            "collected_at": self.collected_at.isoformat(),
            "data": [{"name": d.name, "event": str(d.event), "seq": d.seq, "t": d.t, "value": to_plain(d.value)}
                     for d in self.data],
            "children": [c.to_json() for c in self.children],
            **({"data_omitted": self.data_omitted} if self.data_omitted else {}),
            **({"children_omitted": self.children_omitted} if self.children_omitted else {}),
        }


class AbstractRow(NamedTuple):
    """One stored row of an abstraction."""

    source_id: int
    features: dict[str, Any]
    collected_at: datetime


@dataclass(frozen=True, slots=True)
class ModelRow:
    """One stored model version (``blob`` holds skops bytes)."""

    id: int
    name: str
    version: int
    spec_hash: str
    blob: bytes
    metrics: dict[str, Any]
    trained_on: tuple[int, ...]
    meta: dict[str, Any]
    created_at: datetime


@dataclass(frozen=True, slots=True)
class EvaluationRow:
    """One stored evaluation."""

    id: int
    name: str
    run_id: int | None
    rows: list[dict[str, Any]]
    created_at: datetime
    #: What was scored: ``models`` (name → version), ``baselines``, ``plan``, ``seeds``
    #: (empty for evaluations stored before revision 0003).
    meta: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class StoreStats:
    """Counts over the whole store."""

    url: str
    backend: str
    revision: str
    runs: int
    runs_incomplete: int
    experiences: int
    data_values: int
    specs: int
    abstract_rows: int
    models: int
    evaluations: int
    by_automaton: dict[str, int]
    #: Task rows (every run's task tree; typically most of a store's rows).
    tasks: int = 0

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json`` output."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}
