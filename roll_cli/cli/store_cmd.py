"""``roll store``: create, migrate, inspect, export and prune the experience store.

Only :mod:`roll_cli.stages.store_admin` is called; it (and SQLAlchemy) is imported inside
the commands so ``roll --help`` stays fast.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import typer
from rich.markup import escape

from roll_cli.cli.common import (
    ForceOpt,
    JsonOpt,
    LockTimeoutOpt,
    RollGroup,
    StoreOpt,
    lock_timeout,
    print_json,
    store_url,
    user_errors,
)
from roll_cli.core.errors import SpecError

store_app = typer.Typer(
    help="Inspect, export, prune and migrate the experience store (SQLite file or PostgreSQL URL).",
    no_args_is_help=True,
    cls=RollGroup,
)


_STYLE = {"succeeded": "green", "failed": "red", "cancelled": "yellow", "running": "cyan", "error": "red"}


def _console() -> Any:
    from rich.console import Console

    return Console(highlight=False)


def _status(s: Any, incomplete: bool = False) -> str:
    text = str(s)
    if incomplete:
        return "[bold yellow]incomplete[/]"
    return f"[{_STYLE.get(text, 'white')}]{text}[/]"


def _ts(v: Any) -> str:
    return v.strftime("%Y-%m-%d %H:%M:%S") if v is not None else "—"


@store_app.command("init")
@user_errors
def init_cmd(store: StoreOpt = None, lock_wait: LockTimeoutOpt = None, json_out: JsonOpt = False) -> None:
    """Create the store (all migrations); an existing store is only checked."""
    from roll_cli.stages import store_admin

    res = store_admin.init_store(store_url(store), lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(res)
        return
    verb = "created" if res["created"] else "already initialized"
    _console().print(f"store {res['store']} ({res['backend']}) {verb}, schema revision {res['revision']}")


@store_app.command("upgrade")
@user_errors
def upgrade_cmd(store: StoreOpt = None, lock_wait: LockTimeoutOpt = None, json_out: JsonOpt = False) -> None:
    """Upgrade the store's schema to this roll's (a new store is created)."""
    from roll_cli.stages import store_admin

    res = store_admin.upgrade_store(store_url(store), lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(res)
        return
    if res["before"] == res["after"]:
        _console().print(f"store {res['store']} is up to date (schema revision {res['after']})")
    else:
        _console().print(f"store {res['store']} upgraded from {res['before'] or 'empty'} to {res['after']}")


@store_app.command("runs")
@user_errors
def runs_cmd(store: StoreOpt = None, lock_wait: LockTimeoutOpt = None,
             limit: Annotated[int | None, typer.Option(
                 "--limit", "-n", min=1, help="Show the newest N runs (default 50).")] = None,
             show_all: Annotated[bool, typer.Option("--all", help="Show every run (no limit).")] = False,
             json_out: JsonOpt = False) -> None:
    """List runs, newest first (the newest 50 unless --limit or --all), with the command
    that made each; cut-off runs show as incomplete."""
    from roll_cli.stages import store_admin

    if show_all and limit is not None:
        raise SpecError("give --limit N or --all, not both")
    n = None if show_all else (limit if limit is not None else store_admin.RUNS_LIMIT)
    rows, total = store_admin.list_runs_counted(store_url(store), limit=n, lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json([r.to_json() for r in rows])
        return
    con = _console()
    con.print(runs_table(rows, total=total))
    if total > len(rows):
        con.print(f"[dim]… {total - len(rows)} older runs (--limit N, --all)[/]")


@store_app.command("campaigns")
@user_errors
def campaigns_cmd(store: StoreOpt = None, lock_wait: LockTimeoutOpt = None, json_out: JsonOpt = False) -> None:
    """List collection campaigns, newest first, with their done, failed, running and
    missing runs (missing: never run or cut off; 'roll collect --resume ID' runs them)."""
    from rich import box
    from rich.table import Table

    from roll_cli.stages import store_admin

    rows = store_admin.list_campaigns(store_url(store), lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json([r.to_json() for r in rows])
        return
    t = Table(title=f"campaigns ({len(rows)})", box=box.SIMPLE_HEAD, padding=(0, 1), collapse_padding=True,
              pad_edge=False)
    for c in ("id", "plan", "seed", "runs", "done", "failed", "running", "missing", "created (UTC)"):
        t.add_column(c, justify="left" if c in ("plan", "created (UTC)") else "right", overflow="fold")
    for r in rows:
        plan = r.parameters.get("plan") or r.parameters.get("plan_file", "")
        t.add_row(str(r.id), escape(str(plan).rsplit("/", 1)[-1]), str(r.seed), str(r.runs), str(r.done),
                  str(r.failed), str(r.running), str(r.missing), _ts(r.created_at))
    _console().print(t)


def runs_table(rows: Any, total: int | None = None) -> Any:
    """``roll store runs`` as a table that wraps, never cuts, at 80 columns: the start
    time wraps after its date, long plan names fold (``roll store show`` has the end
    time, the host and the failure). ``total``: the store's number of runs, when only
    the newest are shown."""
    from rich import box
    from rich.table import Table

    shown = f"newest {len(rows)} of {total}" if total is not None and total > len(rows) else str(len(rows))
    t = Table(title=f"runs ({shown})", box=box.SIMPLE_HEAD, padding=(0, 1), collapse_padding=True,
              pad_edge=False, caption="exp.: experiences stored with the run", caption_justify="left")
    right = {"id", "seed", "sim s", "exp."}
    widths = {"status": len("incomplete"), "command": len("experiment"), "started (UTC)": len("2026-12-15"),
              "plan": 10, "world": len("kitchen")}
    for c in ("id", "plan", "world", "seed", "command", "status", "started (UTC)", "sim s", "exp."):
        t.add_column(c, justify="right" if c in right else "left", overflow="fold", min_width=widths.get(c))
    for r in rows:
        t.add_row(str(r.id), escape(r.plan), escape(r.world), str(r.seed), escape(r.command or "—"),
                  _status(r.status, r.incomplete), _ts(r.wall_start),
                  f"{r.sim_time:.1f}" if r.sim_time is not None else "—", str(r.n_experiences))
    return t


@store_app.command("show")
@user_errors
def show_cmd(ref: Annotated[str, typer.Argument(metavar="RUN_OR_EXPERIENCE",
                                                help="run:12, exp:40, or a bare run id")],
             limit: Annotated[int, typer.Option("--limit", "-n", min=0,
                                                help="At most N tasks, or N values and N children per activation.")] = 100,
             show_all: Annotated[bool, typer.Option("--all", help="Everything, streamed (no limit).")] = False,
             store: StoreOpt = None, lock_wait: LockTimeoutOpt = None, json_out: JsonOpt = False) -> None:
    """Show a run (metadata, task tree, experiences) or one experience with its children.
    Output is bounded by --limit; what is left out is counted ("... N more")."""
    from rich.table import Table
    from rich.tree import Tree

    from roll_cli.stages import store_admin

    url = store_url(store)
    kind, ident = store_admin.parse_ref(ref)
    if show_all and kind == "experience":
        events = store_admin.stream_experience(url, ident, lock_timeout=lock_timeout(lock_wait))
        if json_out:
            import sys

            store_admin.write_experience_json(events, sys.stdout.write)
        else:
            _print_experience_stream(events)
        return
    shown = store_admin.show(url, ref, limit=None if show_all else limit, lock_timeout=lock_timeout(lock_wait))
    used = None
    if shown.kind == "run":  # the learned models it called: version, and pinned / newest / explicit
        from roll_cli.stages.models import run_models

        used = run_models(url, shown.run.id, lock_timeout=lock_timeout(lock_wait))
    if json_out:
        data = shown.to_json()
        if shown.kind == "run":
            data["models"] = used or []
        print_json(data)
        return
    con = _console()
    if shown.kind == "run":
        r = shown.run
        t = Table(title=f"run {r.id}", show_header=False)
        t.add_column("key", style="bold")
        t.add_column("value")
        from roll_cli.cli.render import human, tasks_tree

        for k, v in (("plan", r.plan), ("plan file", r.plan_file or "—"), ("world", r.world), ("seed", r.seed),
                     ("args", human(r.args)), ("command", r.command or "—"),
                     ("failure", f"{r.failure_class or ''} {r.failure_message or ''}".strip() or "—"),
                     ("result", human(r.result)),
                     ("started (UTC)", _ts(r.wall_start)), ("ended (UTC)", _ts(r.wall_end)),
                     ("sim time", f"{r.sim_time:.2f} s" if r.sim_time is not None else "—"),
                     ("roll", r.roll_version), ("host", r.host or "—")):
            t.add_row(k, escape(str(v)))
            if k == "command":
                t.add_row("status", _status(r.status, r.incomplete))
        for a, n in shown.experience_counts:
            t.add_row(f"experiences {escape(a)}", str(n))
        for m in used or ():
            who = (f"v{m['version']} ({m.get('chosen') or '?'})" if m.get("version") is not None
                   else "the programmed fallback (no model yet)")
            t.add_row(f"learned {escape(str(m.get('function')))}",
                      escape(f"{m.get('model')} {who}, {m.get('calls')} call(s)"))
        con.print(t)
        if r.tasks_dropped is not None:
            con.print(f"[dim]task tree dropped {_ts(r.tasks_dropped)} UTC (roll store prune --drop-task-trees); "
                      "the experiences are kept[/]")
        if shown.tasks:
            con.print(tasks_tree(f"task tree of run {r.id}", shown.tasks, omitted=shown.tasks_omitted,
                                 more_hint=" (--limit, --all)"))
        return
    e = shown.experience

    def add(node: Any, x: Any) -> None:
        for d in x.data:
            node.add(_datum_line(d))
        if x.data_omitted:
            node.add(f"[dim]… {x.data_omitted} more values (--limit, --all)[/]")
        for c in x.children:
            add(node.add(_exp_label(c)), c)
        if x.children_omitted:
            node.add(f"[dim]… {x.children_omitted} more children (--limit, --all)[/]")

    root = Tree(_exp_label(e))
    add(root, e)
    con.print(root)


def _exp_label(x: Any) -> str:
    dur = f"{x.duration:.2f} s" if x.duration is not None else "cut off"
    return (f"[bold]{escape(x.automaton)}[/] #{x.id} (run {x.run_id}, occurrence {x.occurrence})  {dur}  "
            f"{_status(x.outcome)}")


def _datum_line(d: Any) -> str:
    seq = f"[{d.seq}]" if str(d.event) == "interval" else ""
    from roll_cli.cli.render import human

    return f"[cyan]{escape(d.name)}@{d.event}{escape(seq)}[/] t={d.t:.2f}: {escape(human(d.value))}"


def _print_experience_stream(events: Any) -> None:
    """``show exp:N --all``: one line per activation and value, indented by depth, printed
    as it is read (a rich tree would hold everything in memory first)."""
    con = _console()
    for ev in events:
        if ev.kind == "begin":
            con.print("  " * ev.depth + _exp_label(ev.experience), soft_wrap=True)
        elif ev.kind == "datum":
            con.print("  " * (ev.depth + 1) + _datum_line(ev.datum), soft_wrap=True)


@store_app.command("stats")
@user_errors
def stats_cmd(store: StoreOpt = None, lock_wait: LockTimeoutOpt = None, json_out: JsonOpt = False) -> None:
    """Counts of runs, experiences per automaton, data values, models."""
    from rich.table import Table

    from roll_cli.stages import store_admin

    st = store_admin.store_stats(store_url(store), lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(st.to_json())
        return
    t = Table(title=f"store {st.url} ({st.backend}, schema {st.revision})", show_header=False)
    t.add_column("what", style="bold")
    t.add_column("count", justify="right")
    for k in ("runs", "runs_incomplete", "tasks", "experiences", "data_values", "specs", "abstract_rows", "models",
              "evaluations"):
        t.add_row(k.replace("_", " "), str(getattr(st, k)))
    con = _console()
    con.print(t)
    if st.by_automaton:
        by = Table(title="experiences by automaton")
        by.add_column("automaton", overflow="fold")
        by.add_column("activations", justify="right")
        for a, n in st.by_automaton.items():
            by.add_row(escape(a), str(n))
        con.print(by)


@store_app.command("export")
@user_errors
def export_cmd(automaton: Annotated[str | None, typer.Option("--automaton", "-a", help="The automaton's path, e.g. place/grip: one row per activation.")] = None,
               abstraction: Annotated[str | None, typer.Option("--abstraction", help="Export this abstraction's feature rows instead of an automaton's experiences, e.g. navigation.")] = None,
               run_id: Annotated[int | None, typer.Option("--run", min=1, help="With --format mcap: the run to export (roll store runs lists them).")] = None,
               fmt: Annotated[Literal["csv", "jsonl", "parquet", "mcap"], typer.Option(
                   "--format", "-f", help="csv, jsonl (one JSON object a line), parquet (typed columns; needs pyarrow) or mcap (one --run, for Foxglove; needs --out).")] = "csv",
               out: Annotated[str | None, typer.Option("--out", "-o", help="Output file (default: stdout; mcap and parquet need one).")] = None,
               spec_hash: Annotated[str | None, typer.Option("--spec-hash", help="Spec version (default: the newest); with --abstraction, the abstraction's version (a prefix is enough).")] = None,
               all_fluents: Annotated[bool, typer.Option("--all-fluents", help="With --format mcap: also every fluent at every tick, for a run recorded with roll run --record-all.")] = False,
               force: ForceOpt = False, store: StoreOpt = None, lock_wait: LockTimeoutOpt = None,
               json_out: JsonOpt = False) -> None:
    """Export one row per activation of an automaton (columns datum@event), or the feature
    rows of an abstraction. Parquet columns are typed: numbers, booleans, text, poses as
    structs (x, y, z, yaw), timestamps; a datum null in every row is left out. With
    --format mcap --run ID, one run for Foxglove: robot pose, task log, activations and
    data on JSON channels in simulated time (docs/mcap.md). With --out and --json, the
    summary is printed as JSON."""
    import sys

    from roll_cli.stages import store_admin

    if json_out and out is None:
        raise SpecError("--json summarises an export to a file: give --out (without it the rows go to stdout)")
    if fmt != "mcap" and (automaton is None) == (abstraction is None):
        raise SpecError("give one of --automaton/-a AUTOMATON and --abstraction NAME (or --format mcap --run ID)")
    res = store_admin.export(store_url(store), automaton, fmt, out, spec_hash=spec_hash, stdout=sys.stdout,
                             force=force, lock_timeout=lock_timeout(lock_wait), abstraction=abstraction,
                             run_id=run_id, all_fluents=all_fluents)
    if fmt == "mcap":
        if json_out:
            print_json(res)
            return
        from rich.console import Console

        Console(stderr=True, highlight=False).print(
            f"wrote run {res['run']}: {res['messages']} messages on {len(res['channels'])} channels "
            f"(pose from {res['pose_source'] or 'nothing: no trace'}) to {escape(res['out'])}")
        return
    if json_out:
        print_json({"out": res["out"], "rows": res["rows"], "columns": list(res["columns"]),
                    "null_columns": res["null_columns"]})
    elif res["out"] is not None:
        from rich.console import Console

        left = (f"; left out {len(res['null_columns'])} column(s) null in every row: "
                f"{', '.join(res['null_columns'])}") if res["null_columns"] else ""
        Console(stderr=True, highlight=False).print(f"wrote {res['rows']} rows x {len(res['columns'])} columns "
                                                    f"to {escape(res['out'])}{escape(left)}")


@store_app.command("prune")
@user_errors
def prune_cmd(older_than: Annotated[str | None, typer.Option("--older-than", help="e.g. 7d, 12h, 30m.")] = None,
              keep_last: Annotated[int | None, typer.Option("--keep-last", help="Keep the newest N activations.")] = None,
              automaton: Annotated[str | None, typer.Option("--automaton", "-a",
                                                            help="Only this automaton (default: the root activations of all).")] = None,
              models_keep: Annotated[int | None, typer.Option(
                  "--models-keep", min=1,
                  help="Remove model versions but the newest K of each model, pinned ones and evaluated ones.")] = None,
              model_name: Annotated[str | None, typer.Option(
                  "--model", help="With --models-keep: only this model's versions.")] = None,
              drop_task_trees: Annotated[bool, typer.Option(
                  "--drop-task-trees",
                  help="Remove the task trees of runs that ended --older-than ago; keep their experiences.")] = False,
              store: StoreOpt = None, lock_wait: LockTimeoutOpt = None, json_out: JsonOpt = False) -> None:
    """Remove old activations with their children and data, old model versions
    (--models-keep) or old runs' task trees (--drop-task-trees); each in one transaction."""
    from roll_cli.stages import store_admin

    res = store_admin.prune_all(store_url(store), older_than=older_than, keep_last=keep_last, automaton=automaton,
                                models_keep=models_keep, model=model_name, drop_task_trees=drop_task_trees,
                                lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(res)
        return
    con = _console()
    if "removed" in res:
        con.print(f"removed {res['removed']} experiences")
    if "models_removed" in res:
        gone = res["models_removed"]
        listed = ", ".join(f"{escape(m['name'])} v{m['version']}" for m in gone[:10])
        more = f", … {len(gone) - 10} more" if len(gone) > 10 else ""
        con.print(f"removed {len(gone)} model versions" + (f": {listed}{more}" if gone else ""))
    if "task_trees_dropped" in res:
        d = res["task_trees_dropped"]
        con.print(f"dropped the task trees of {d['runs']} runs ({d['tasks']} task rows); their experiences are kept")
