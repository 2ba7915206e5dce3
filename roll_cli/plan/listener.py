"""The one narrow listener protocol through which the interpreter publishes its events.

The interpreter never imports its listeners: experience automata, recorders and progress
displays all subclass :class:`PlanListener` elsewhere and are handed to the interpreter.
Every hook does nothing by default. Events are frozen records (see
:mod:`roll_cli.core.records`); a listener cannot change the plan it watches. A listener
that raises is reported in the run summary and detached; the plan goes on.

Order of events in a run (the contract tests check): ``on_run_begin``; then, for each
task, ``on_task_begin`` before any event of its subtasks and ``on_task_end`` after all
of them; ``on_variable`` when a variable is bound or assigned; ``on_tick`` after each
control tick, once the world has stepped; ``on_run_end`` last. Within one tick, tasks
advance in a fixed order (depth first, branches left to right), so runs are
deterministic.
"""

from __future__ import annotations

from roll_cli.core.records import RunInfo, RunSummary, TaskBegan, TaskEnded, Tick, VariableSet


class PlanListener:
    """Base class of everything that observes plan execution. Override what you need."""

    def on_run_begin(self, run: RunInfo) -> None:
        """A run begins, before its root task.

        Args:
            run: The run's metadata.
        """

    def on_task_begin(self, event: TaskBegan) -> None:
        """A task began: called before any of its subtasks begin.

        Args:
            event: The task and a read-only live view of its variables.
        """

    def on_variable(self, event: VariableSet) -> None:
        """A variable was bound or assigned in a plan or ``let`` frame.

        Args:
            event: The frame's task, the name and the new value.
        """

    def on_tick(self, event: Tick) -> None:
        """One control tick passed (the world stepped by ``dt``).

        Args:
            event: Tick index, simulated time and read access to the fluents. Called once
                per tick; keep it cheap, it is the hot path.
        """

    def on_task_end(self, event: TaskEnded) -> None:
        """A task ended: called after all its subtasks ended.

        Args:
            event: The task, its status, failure and result, and its final variables.
        """

    def on_run_end(self, summary: RunSummary) -> None:
        """The run ended, after its root task.

        Args:
            summary: Status, simulated time and the whole task tree.
        """
