"""Builders of runs and experiences for the store tests (plain core records)."""

from __future__ import annotations

from typing import Any

from roll_cli.core.enums import DataEvent, RunStatus, TaskKind, TaskStatus
from roll_cli.core.geometry import Pose
from roll_cli.core.records import Datum, Experience, RunInfo, RunSummary, TaskRecord

SPEC_TEXT = "automata:\n  place: {}\n"


def info(plan: str = "set-the-table", seed: int = 7, **args: Any) -> RunInfo:
    """A run's metadata."""
    return RunInfo(plan=plan, plan_file="plans/kitchen.yaml", world="kitchen", seed=seed, args=args)


def task_tree() -> tuple[TaskRecord, ...]:
    """A small task tree: a plan with two primitives (one failed)."""
    return (
        TaskRecord(1, None, "/set-the-table", TaskKind.PLAN, "set-the-table", None, {"n": 2}, TaskStatus.FAILED,
                   "grip-too-heavy", "too heavy", 0.0, 4.5, None, {"placed": 1, "left": ["cup", "fork"]}),
        TaskRecord(2, 1, "/set-the-table/navigate", TaskKind.PRIMITIVE, "navigate", "drive",
                   {"goal": {"x": 1.0, "y": 2.0, "z": 0.0, "yaw": 0.5}}, TaskStatus.SUCCEEDED, None, None, 0.0, 2.0,
                   True),
        TaskRecord(3, 1, "/set-the-table/grip", TaskKind.PRIMITIVE, "grip", None, {"obj": "cup"}, TaskStatus.FAILED,
                   "grip-too-heavy", "too heavy", 2.0, 4.5, None),
    )


def summary(status: RunStatus = RunStatus.FAILED, tasks: tuple[TaskRecord, ...] | None = None) -> RunSummary:
    """A run's outcome."""
    return RunSummary(info=info(), status=status, sim_time=4.5, ticks=45, tasks=task_tree() if tasks is None else tasks,
                      result={"placed": 1}, failure_class="grip-too-heavy", failure_message="too heavy",
                      listener_errors=("a listener failed",))


def tree(spec_hash: str, n_places: int = 2, grips_per_place: int = 2, tag: str = "", key0: int = 1
         ) -> list[Experience]:
    """``n_places`` root ``place`` activations, each with ``grips_per_place`` ``place/grip``
    children; every activation carries values of all kinds and a ``tag`` datum naming it."""
    out: list[Experience] = []
    key = key0
    for p in range(n_places):
        pk = key
        key += 1
        children = []
        for g in range(grips_per_place):
            children.append(Experience(
                key=key, automaton="place/grip", spec_hash=spec_hash, parent_key=pk, occurrence=g, task_id=3,
                t_begin=2.0 + g, t_end=None if g == grips_per_place - 1 and p == n_places - 1 else 2.5 + g,
                outcome=TaskStatus.FAILED if g % 2 else TaskStatus.SUCCEEDED,
                failure_class="grip-too-heavy" if g % 2 else None,
                data=(Datum("tag", DataEvent.BEGIN, 2.0 + g, f"{tag}p{p}g{g}"),
                      Datum("force", DataEvent.END, 2.5 + g, 10.0 * g + p),
                      Datum("dist", DataEvent.INTERVAL, 2.1 + g, 0.3, seq=0),
                      Datum("dist", DataEvent.INTERVAL, 2.2 + g, 0.2, seq=1),
                      Datum("dist", DataEvent.INTERVAL, 2.3 + g, 0.1, seq=2)),
            ))
            key += 1
        out.append(Experience(
            key=pk, automaton="place", spec_hash=spec_hash, parent_key=None, occurrence=p, task_id=1,
            t_begin=float(p), t_end=float(p) + 4.0, outcome=TaskStatus.SUCCEEDED,
            data=(Datum("tag", DataEvent.BEGIN, float(p), f"{tag}p{p}"),
                  Datum("robot", DataEvent.BEGIN, float(p), Pose(1.0 + p, 2.0, 0.0, 0.25)),
                  Datum("count", DataEvent.BEGIN, float(p), 3),
                  Datum("ok", DataEvent.END, p + 4.0, True),
                  Datum("none", DataEvent.END, p + 4.0, None),
                  Datum("where", DataEvent.END, p + 4.0, {"place": "table", "xs": [1, 2.5, "a"]}),
                  Datum("nan", DataEvent.END, p + 4.0, float("nan")),
                  Datum("robot", DataEvent.END, p + 4.0, Pose(3.0 + p, -1.5, 0.1, -3.0))),
        ))
        # children after their parent in one place, before it in the other: order must not matter
        if p % 2:
            out[-1:0] = children
        else:
            out.extend(children)
    return out
