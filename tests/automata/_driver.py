"""Drive an AutomataListener with hand-made event sequences (no interpreter)."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from roll_cli.core.enums import RunStatus, TaskKind, TaskStatus
from roll_cli.core.geometry import Pose
from roll_cli.core.records import RunInfo, RunSummary, TaskBegan, TaskEnded, TaskInfo, Tick
from roll_cli.expr import Function
from roll_cli.plan.listener import PlanListener


class Fluents:
    """A tiny fluent reader over a dict (the test changes ``values`` between ticks)."""

    def __init__(self, **values: Any) -> None:
        self.values: dict[str, Any] = {k.replace("_", "-"): v for k, v in values.items()}

    def fluent(self, name: str) -> Any:
        return self.values[name]

    def fluent_names(self) -> frozenset[str]:
        return frozenset(self.values)

    def set(self, **values: Any) -> None:
        self.values.update({k.replace("_", "-"): v for k, v in values.items()})


class Driver:
    """Publishes events the way the interpreter does: ids in begin order, paths from
    the parent's path, ``timestep`` fluent = simulated time, ticks of ``dt``."""

    def __init__(self, listener: PlanListener, fluents: Fluents, dt: float = 0.1) -> None:
        self.listener = listener
        self.fluents = fluents
        self.dt = dt
        self.ticks = 0
        self.next_id = 1
        self.scopes: dict[int, dict[str, Any]] = {}
        self.fluents.set(timestep=0.0)

    @property
    def time(self) -> float:
        return round(self.ticks * self.dt, 9)

    def run_begin(self) -> None:
        self.listener.on_run_begin(RunInfo(plan="test", plan_file=None, world="fake", seed=0))

    def begin(self, name: str, parent: TaskInfo | None = None, *, kind: TaskKind = TaskKind.PLAN,
              label: str | None = None, args: Mapping[str, Any] | None = None,
              scope: dict[str, Any] | None = None) -> TaskInfo:
        tid = self.next_id
        self.next_id += 1
        path = f"{parent.path if parent else ''}/{name}"
        task = TaskInfo(id=tid, parent_id=parent.id if parent else None, path=path, kind=kind, name=name,
                        label=label, args=MappingProxyType(dict(args or {})),
                        depth=(parent.depth + 1) if parent else 0)
        live = scope if scope is not None else dict(args or {})
        self.scopes[tid] = live
        self.listener.on_task_begin(TaskBegan(task=task, time=self.time, scope=MappingProxyType(live)))
        return task

    def end(self, task: TaskInfo, status: TaskStatus = TaskStatus.SUCCEEDED, *,
            failure: str | None = None, result: Any = None) -> None:
        self.listener.on_task_end(TaskEnded(task=task, time=self.time, status=status, failure_class=failure,
                                            result=result, scope=MappingProxyType(self.scopes[task.id])))

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            self.ticks += 1
            self.fluents.set(timestep=self.time)
            self.listener.on_tick(Tick(index=self.ticks, time=self.time, fluents=self.fluents))

    def run_end(self, status: RunStatus = RunStatus.SUCCEEDED) -> None:
        info = RunInfo(plan="test", plan_file=None, world="fake", seed=0)
        self.listener.on_run_end(RunSummary(info=info, status=status, sim_time=self.time, ticks=self.ticks,
                                            tasks=()))


#: Named places of the fake world, and its functions the shipped specs call.
PLACES = {"table": Pose(2.0, 3.0), "sink": Pose(-1.0, 2.0)}


def fake_functions(**more: Function) -> dict[str, Function]:
    """``is_place`` and ``place_pose`` over :data:`PLACES`, plus ``more``."""
    fns = {
        "is_place": Function(fn=lambda x: isinstance(x, str) and x in PLACES, min_args=1, max_args=1),
        "place_pose": Function(fn=lambda x: PLACES[x], min_args=1, max_args=1),
    }
    fns.update(more)
    return fns
