"""Rich rendering of results: task trees, per-automaton tables, progress."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table
from rich.tree import Tree

from roll_cli.core.records import RunInfo, TaskBegan, Tick
from roll_cli.plan.listener import PlanListener

console = Console(highlight=False)
err_console = Console(stderr=True, highlight=False)

_STATUS_STYLE = {"succeeded": "green", "failed": "red", "cancelled": "yellow", "running": "cyan", "error": "red"}


def status_text(status: Any) -> str:
    """A status word in its colour."""
    s = str(status)
    return f"[{_STATUS_STYLE.get(s, 'white')}]{s}[/]"


def task_tree(summary: Any, *, max_depth: int = 6, only_named: bool = True) -> Tree:
    """The task tree of a run as a rich Tree: plans and primitives with simulated
    durations and failures (control constructs folded away unless ``only_named`` is False)."""
    tasks = summary.tasks
    children: dict[int | None, list[Any]] = {}
    for t in tasks:
        children.setdefault(t.parent_id, []).append(t)

    def label(t: Any) -> str:
        dur = (t.t_end - t.t_begin) if t.t_end is not None else None
        d = f"{dur:7.2f} s" if dur is not None else "   —   "
        lab = f" [dim]\\[{t.label}][/]" if t.label else ""
        fail = f" [red]{t.failure_class}[/]" if t.failure_class and str(t.status) == "failed" else ""
        kind = "" if str(t.kind) in ("plan", "primitive") else f"[dim]{t.kind}[/] "
        return f"{kind}[bold]{t.name}[/]{lab}  {d}  {status_text(t.status)}{fail}"

    root_tasks = children.get(None, [])
    tree = Tree(f"run of [bold]{summary.info.plan}[/] (seed {summary.info.seed}): "
                f"{status_text(summary.status)}, {summary.sim_time:.2f} simulated s, {len(tasks)} tasks")

    def add(node: Tree, t: Any, depth: int) -> None:
        named = str(t.kind) in ("plan", "primitive")
        if named or not only_named:
            node = node.add(label(t))
            depth += 1
        if depth >= max_depth:
            return
        for c in children.get(t.id, []):
            add(node, c, depth)

    for t in root_tasks:
        add(tree, t, 0)
    return tree


def collect_table(counts: dict[str, dict[str, int]]) -> Table:
    """Per automaton: activations, data values, failures."""
    table = Table(title="experiences collected")
    table.add_column("automaton")
    table.add_column("activations", justify="right")
    table.add_column("data values", justify="right")
    table.add_column("failed", justify="right")
    for name, c in counts.items():
        table.add_row(name, str(c["activations"]), str(c["data"]), str(c["failures"]))
    if not counts:
        table.add_row("[dim](none)[/]", "0", "0", "0")
    return table


def kv_table(title: str, rows: Sequence[tuple[str, Any]]) -> Table:
    """A two-column table."""
    table = Table(title=title, show_header=False)
    table.add_column("key", style="bold")
    table.add_column("value")
    for k, v in rows:
        table.add_row(k, str(v))
    return table


def rows_table(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> Table:
    """A table with a header row."""
    table = Table(title=title)
    for c in columns:
        table.add_column(c)
    for r in rows:
        table.add_row(*[f"{v:.3f}" if isinstance(v, float) else str(v) for v in r])
    return table


@contextmanager
def progress_bar(description: str, total: int | None, *, enabled: bool = True) -> Iterator[Any]:
    """A rich progress bar on stderr; yields a callable ``advance(n=1, description=None)``.

    The bar is drawn from the first call of ``advance`` (``advance(0)`` draws it without
    counting), so a command that refuses its input before it starts prints no bar.
    """
    if not enabled:
        yield lambda n=1, description=None: None
        return
    prog = Progress(TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), console=err_console, transient=False)
    task = prog.add_task(description, total=total)
    started = False

    def advance(n: int = 1, description: str | None = None) -> None:
        nonlocal started
        if not started:
            prog.start()
            started = True
        if description:
            prog.update(task, description=description)
        prog.update(task, advance=n)

    try:
        yield advance
    finally:
        if started:
            prog.stop()


class SimProgress(PlanListener):
    """A plan listener that shows the simulated time of a running plan on stderr.

    It updates a rich status line every ``every`` ticks, so it costs next to nothing on
    the interpreter's hot path.
    """

    def __init__(self, status: Any, every: int = 20) -> None:
        self.status = status
        self.every = every
        self.plan = ""
        self.tasks = 0

    def on_run_begin(self, run: RunInfo) -> None:
        """Remember the plan's name."""
        self.plan = run.plan
        self.tasks = 0

    def on_task_begin(self, event: TaskBegan) -> None:
        """Count tasks."""
        self.tasks += 1

    def on_tick(self, event: Tick) -> None:
        """Update the status line now and then."""
        if event.index % self.every == 0:
            self.status.update(f"running [bold]{self.plan}[/]: {event.time:7.1f} simulated s, {self.tasks} tasks")


def print_warnings(lines: Sequence[str], *, limit: int = 10) -> None:
    """Listener and automaton errors of runs, on stderr: each distinct line once, at most
    ``limit`` of them, then how many more."""
    from rich.markup import escape

    distinct = list(dict.fromkeys(lines))
    for line in distinct[:limit]:
        err_console.print(f"[yellow]warning:[/] {escape(line)}")
    if len(distinct) > limit:
        err_console.print(f"[yellow]warning:[/] ... and {len(distinct) - limit} more (see roll store show --run ID)")

