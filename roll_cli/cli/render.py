"""Rich rendering of results: task trees, per-automaton tables, progress."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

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

from roll_cli.core.records import RunInfo, RunSummary, TaskBegan, Tick
from roll_cli.plan.listener import PlanListener

if TYPE_CHECKING:
    from roll_cli.stages.run import RunResult

console = Console(highlight=False)
err_console = Console(stderr=True, highlight=False)

_STATUS_STYLE = {"succeeded": "green", "failed": "red", "cancelled": "yellow", "running": "cyan", "error": "red"}


def status_text(status: Any) -> str:
    """A status word in its colour."""
    s = str(status)
    return f"[{_STATUS_STYLE.get(s, 'white')}]{s}[/]"


#: Tasks ``roll run`` draws; a larger tree ends in "… N more tasks" (``roll store show``).
RUN_TREE_LIMIT = 300


_POSE_KEYS = ({"x", "y", "z", "yaw"}, {"x", "y", "yaw"})


def human(value: Any, *, items: int = 8) -> str:
    """A value as a person reads it: numbers rounded (``1.38``), a pose as
    ``(1.38, 2.10, yaw 0.52)``, mappings as ``k: v``, long lists shortened."""
    import math

    from roll_cli.core.geometry import Pose

    if value is None:
        return "—"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        a = abs(value)
        if a == 0:
            return "0"
        if a >= 1e6 or a < 0.01:
            return f"{value:.2g}"
        return f"{value:.1f}" if a >= 100 else f"{value:.2f}"
    if isinstance(value, Pose):
        z = f", z {human(value.z)}" if value.z else ""
        return f"({human(value.x)}, {human(value.y)}{z}, yaw {human(value.yaw)})"
    if isinstance(value, str):
        return value
    if isinstance(value, Mapping) and set(value) in _POSE_KEYS and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value.values()):
        return human(Pose.from_json(dict(value)))  # a pose as plain data (run arguments, results)
    if isinstance(value, Mapping):
        if not value:
            return "—"
        parts = [f"{k}: {human(v, items=items)}" for k, v in list(value.items())[:items]]
        more = f", … {len(value) - items} more" if len(value) > items else ""
        return ", ".join(parts) + more
    if isinstance(value, Sequence | set | frozenset):
        seq = list(value)
        parts = [human(v, items=items) for v in seq[:items]]
        more = f", … {len(seq) - items} more" if len(seq) > items else ""
        return "[" + ", ".join(parts) + more + "]"
    return str(value)


def task_label(t: Any, *, message: bool = True) -> str:
    """One task of a task tree: the name (a control construct dim, its keyword once),
    the label, the simulated duration, the status, and a failure's class (and message,
    unless ``message`` is False: a parent that only passes its child's failure on)."""
    from rich.markup import escape

    kind = str(t.kind)
    if kind in ("plan", "primitive"):
        name = f"[bold]{escape(t.name)}[/]"
    elif t.name == kind:
        name = f"[dim]{escape(kind)}[/]"
    else:
        name = f"[dim]{escape(kind)}[/] [bold]{escape(t.name)}[/]"
    lab = f" [dim]\\[{escape(t.label)}][/]" if t.label else ""
    dur = f"{t.t_end - t.t_begin:.2f} s" if t.t_end is not None else "cut off"
    fail = ""
    if t.failure_class and str(t.status) == "failed":
        msg = f": {escape(t.failure_message)}" if t.failure_message and message else ""
        fail = f" [red]{escape(t.failure_class)}{msg}[/]"
    return f"{name}{lab}  {dur}  {status_text(t.status)}{fail}"


def tasks_tree(title: str, tasks: Sequence[Any], *, omitted: int = 0, more_hint: str = "") -> Tree:
    """A task tree (tasks in the order they began, parents first), every task drawn;
    ``omitted`` tasks left out are counted at the end ("… N more tasks")."""
    tree = Tree(title)
    by_id = {t.id: t for t in tasks}
    passed_on: set[int] = set()  # failed tasks whose child failed the same way: the message is the child's
    for t in tasks:
        p = by_id.get(t.parent_id) if t.parent_id is not None else None
        if p is not None and t.failure_class and (p.failure_class, p.failure_message) == (
                t.failure_class, t.failure_message):
            passed_on.add(p.id)
    nodes: dict[int, Tree] = {}
    for t in tasks:
        parent = nodes.get(t.parent_id) if t.parent_id is not None else None
        nodes[t.id] = (parent or tree).add(task_label(t, message=t.id not in passed_on))
    if omitted:
        tree.add(f"[dim]… {omitted} more tasks{more_hint}[/]")
    return tree


def task_tree(summary: RunSummary, *, limit: int | None = None, run_id: int | None = None) -> Tree:
    """The task tree of a run (``roll run``): every task it counts, plans and primitives
    bold, control constructs dim; past ``limit`` tasks the rest are counted."""
    from rich.markup import escape

    tasks = summary.tasks
    limit = RUN_TREE_LIMIT if limit is None else limit
    title = (f"run of [bold]{escape(summary.info.plan)}[/] (seed {summary.info.seed}): "
             f"{status_text(summary.status)}, {summary.sim_time:.2f} simulated s, {len(tasks)} tasks")
    hint = f" (roll store show {run_id} --all)" if run_id is not None else ""
    return tasks_tree(title, tasks[:limit], omitted=max(0, len(tasks) - limit), more_hint=hint)


def run_report(result: RunResult) -> list[str]:
    """What ``roll run`` computed, below its task tree: the plan's result, the model
    versions that answered its learned functions, and what was stored with the run
    (rich markup)."""
    from rich.markup import escape

    value = result.summary.result
    lines = [f"result: {escape(human(value))}" if value is not None else "result: none (the plan returns no value)"]
    chosen: dict[tuple[str, int | None], set[str]] = {}
    for m in result.summary.models:  # how each version was chosen (pinned, newest, explicit)
        chosen.setdefault((str(m["function"]), m["version"]), set()).add(str(m["chosen"]))
    for c in result.learned_calls:
        how = ", ".join(sorted(chosen.get((c.function, c.version), ())))
        who = (f"model [bold]{escape(c.model)}[/] v{c.version}" + (f" ({escape(how)})" if how else "")
               if c.version is not None else f"the programmed fallback (no model of {escape(c.model)} yet)")
        lines.append(f"learned {escape(c.function)}(): {c.calls} call(s) answered by {who}")
    stored = ", ".join(f"{n} {escape(a)}" for a, n in sorted(result.stored_by_automaton.items()))
    if stored:
        lines.append(f"experiences stored with the run: {stored}"
                     + (" (the driven path, for roll world show --run)" if "robot-path" in result.stored_by_automaton
                        else ""))
    return lines


def run_failure(summary: RunSummary) -> str:
    """The one line a failed run prints on stderr: its failure class and message, and the
    task that failed."""
    failed = [t for t in summary.tasks if str(t.status) == "failed" and t.failure_class]
    where = f" in {failed[-1].path}" if failed else ""
    msg = f": {summary.failure_message}" if summary.failure_message else ""
    return f"run {summary.status}{where}: {summary.failure_class or 'failure'}{msg}"


def abstract_report(data: Mapping[str, Any]) -> list[str]:
    """``roll abstract`` in words (rich markup): per link of the chain, bottom first, what
    was read and stored, and how many rows the abstraction holds; hashes and the
    watermark are in ``--json``."""
    from rich.markup import escape

    lines: list[str] = []
    for link in [*data.get("below", ()), data]:
        kind, _, src = str(link["source"]).partition(":")
        line = (f"abstraction [bold]{escape(link['name'])}[/] (from {escape(kind)} {escape(src)}): "
                f"{link['processed']} new source row(s) read, {link['written']} abstract row(s) stored")
        dropped = [f"{link['filtered']} left out by its filter" if link["filtered"] else "",
                   f"{link['skipped']} skipped because an expression failed" if link["skipped"] else ""]
        dropped = [d for d in dropped if d]
        if dropped:
            line += f" ({', '.join(dropped)})"
        lines.append(line + f"; it now holds {link['total_rows']} row(s) of this version")
        for e in link.get("errors", ())[:3]:
            lines.append(f"  [yellow]skipped:[/] {escape(str(e))}")
    if not data["processed"] and not data["written"]:
        lines.append("nothing new to abstract: every source row was read by an earlier roll abstract")
    lines.append(f"features: {escape(', '.join(data['features']))}")
    return lines


def learn_report(data: Mapping[str, Any]) -> list[str]:
    """``roll learn`` in words (rich markup): the model stored, what it was trained on,
    its cross-validated error, and what updating the abstraction first did."""
    from rich.markup import escape

    metrics = {k[3:]: v for k, v in data.items() if k.startswith("cv_")}
    folds = metrics.pop("folds", None)
    lines = [f"learned [bold]{escape(data['function'])}[/]: stored as model {escape(data['name'])} "
             f"version {data['version']}",
             f"{escape(data['learner'])} ({escape(data['kind'])}) trained on {data['training_rows']} row(s) of "
             f"abstraction {escape(data['experience'])}"
             + (f"; {data['dropped_rows']} row(s) left out for a missing feature or target"
                if data["dropped_rows"] else "")]
    if metrics:
        shown = ", ".join(f"{k.upper()} {human(v)}" for k, v in metrics.items())
        lines.append(f"{folds}-fold cross-validation: {shown}" if folds else f"cross-validation: {shown}")
    new = data["new_experience_rows"]
    lines.append(f"the abstraction was brought up to date first: {new} new row(s)" if new else
                 "the abstraction was up to date: no new rows since the last roll abstract")
    return lines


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
def progress_bar(description: str, total: int | None, *, enabled: bool = True,
                 unit: str | None = None) -> Iterator[Any]:
    """A rich progress bar on stderr; yields a callable ``advance(n=1, description=None)``.

    With ``unit`` (e.g. ``"run"``) the bar reads "DESCRIPTION: run k of N" (k the one
    under way) and ``description`` of ``advance`` is a note on the last one finished;
    without it, ``description`` replaces the bar's text. The ETA is the time remaining
    at the rate so far.

    The bar is drawn from the first call of ``advance`` (``advance(0)`` draws it without
    counting), so a command that refuses its input before it starts prints no bar.
    """
    if not enabled:
        yield lambda n=1, description=None: None
        return
    prog = Progress(TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=err_console,
                    transient=False)

    def text(done: int, note: str | None) -> str:
        if unit is None or total is None:
            return note or description
        k = min(done + 1, total)
        return f"{description}: {unit} {k} of {total}" + (f" [dim](last: {note})[/]" if note else "")

    task = prog.add_task(text(0, None), total=total)
    started = False
    done = 0

    def advance(n: int = 1, description: str | None = None) -> None:
        nonlocal started, done
        if not started:
            prog.start()
            started = True
        done += n
        if description or unit is not None:
            prog.update(task, description=text(done, description))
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

