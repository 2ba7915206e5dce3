"""A recording listener and small helpers shared by the plan tests."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

from roll_cli.core.records import RunInfo, RunSummary, TaskBegan, TaskEnded, Tick, VariableSet
from roll_cli.plan import Interpreter, PlanLibrary, PlanListener, load_library
from roll_cli.world.toy import ToyWorld


def t(x: float) -> float:
    """Round a simulated time for exact comparisons."""
    return round(x, 6)


class Recorder(PlanListener):
    """Records every event as a plain tuple, in order.

    ``("begin", path, time)``, ``("end", path, status, time)`` (plus the failure class when
    there is one), ``("var", name, value, time, new)``, ``("tick", index, time)``.
    """

    def __init__(self, ticks: bool = True) -> None:
        self.events: list[tuple[Any, ...]] = []
        self.began: list[TaskBegan] = []
        self.ended: list[TaskEnded] = []
        self.runs: list[RunInfo] = []
        self.summaries: list[RunSummary] = []
        if not ticks:
            self.on_tick = PlanListener.on_tick.__get__(self)  # type: ignore[method-assign]

    def on_run_begin(self, run: RunInfo) -> None:
        self.runs.append(run)
        self.events.append(("run-begin", run.plan))

    def on_task_begin(self, event: TaskBegan) -> None:
        self.began.append(event)
        self.events.append(("begin", event.task.path, t(event.time)))

    def on_task_end(self, event: TaskEnded) -> None:
        self.ended.append(event)
        e: tuple[Any, ...] = ("end", event.task.path, str(event.status), t(event.time))
        if event.failure_class:
            e = (*e, event.failure_class)
        self.events.append(e)

    def on_variable(self, event: VariableSet) -> None:
        self.events.append(("var", event.name, event.value, t(event.time), event.new))

    def on_tick(self, event: Tick) -> None:
        self.events.append(("tick", event.index, t(event.time)))

    def on_run_end(self, summary: RunSummary) -> None:
        self.summaries.append(summary)
        self.events.append(("run-end", str(summary.status)))

    def task_events(self) -> list[tuple[Any, ...]]:
        """The events without ticks and run begin/end."""
        return [e for e in self.events if e[0] in ("begin", "end", "var")]


def write(tmp_path: Path, text: str, name: str = "plans.yaml") -> Path:
    """Write a plan file (dedented) and return its path."""
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
    return p


def load(path: Path, world: ToyWorld | None = None) -> PlanLibrary:
    """Load a plan file for the toy world."""
    w = world or ToyWorld()
    return load_library(path, primitives=w.primitives(), functions=w.functions().keys())


def run(tmp_path: Path, text: str, plan: str | None = None, args: dict[str, Any] | None = None, *,
        world: ToyWorld | None = None, seed: int = 0, ticks: bool = True,
        **kwargs: Any) -> tuple[RunSummary, Recorder]:
    """Load ``text`` as a plan file and run ``plan`` (the first) in a toy world."""
    w = world or ToyWorld()
    lib = load(write(tmp_path, text), w)
    rec = Recorder(ticks=ticks)
    interp = Interpreter(lib, w, listeners=[rec], **kwargs)
    return interp.run(plan or lib.default_plan, args, seed=seed), rec
