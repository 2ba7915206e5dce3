"""The ``roll`` command.

Imports stay light here: the stages (and with them pybullet, scikit-learn and
SQLAlchemy) are imported inside the commands, so ``roll --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path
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
from roll_cli.core.enums import RunStatus

app = typer.Typer(
    name="roll",
    help="RoLL, the Robot Learning Language: collect experience with automata while the robot "
    "works, abstract it, learn from it, and evaluate what was learned.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
    cls=RollGroup,
    context_settings={"help_option_names": ["-h", "--help"]},  # inherited by every command
)
spec_app = typer.Typer(help="Validate and show specs and plans.", no_args_is_help=True, cls=RollGroup)
world_app = typer.Typer(help="Look at worlds.", no_args_is_help=True, cls=RollGroup)
experiment_app = typer.Typer(help="Reproduce the paper's experiments.", no_args_is_help=True, cls=RollGroup)
app.add_typer(spec_app, name="spec")
app.add_typer(world_app, name="world")
app.add_typer(experiment_app, name="experiment")


def _mount_store() -> None:
    """``roll store``; its module imports SQLAlchemy and the stages only inside the commands.
    An ImportError here is a broken install and must show (it is not swallowed)."""
    from roll_cli.cli.store_cmd import store_app

    app.add_typer(store_app, name="store", help="Inspect, export, prune and migrate the experience store.")


_mount_store()

WorldOpt = Annotated[str | None, typer.Option("--world", help="A registered world by name (kitchen, the default; kitchen_l; kitchen_small; toy; a plug-in's: see roll world list), or a path to a kitchen layout file.")]
SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the (first) run.")]
PlanNameOpt = Annotated[str | None, typer.Option("--plan-name", help="Plan to run (default: the file's first plan).")]
ArgsOpt = Annotated[str | None, typer.Option("--args", help="Plan arguments as a YAML mapping, e.g. '{n: 30}'.")]
LearnedOpt = Annotated[list[Path] | None, typer.Option("--learned", help="Learning specs whose learned functions the plans may call, besides those the plan file declares under 'learned:' (one providing the same function replaces the declared one). FILE@pinned, FILE@newest or FILE@N chooses the model version (default: the pinned one, else the newest).")]


@app.command()
@user_errors
def run(
    plan: Annotated[Path, typer.Argument(help="Plan file, e.g. plans/set_table.yaml.")],
    plan_name: PlanNameOpt = None,
    args: ArgsOpt = None,
    world: WorldOpt = None,
    seed: SeedOpt = 0,
    store: StoreOpt = None,
    lock_wait: LockTimeoutOpt = None,
    gui: Annotated[bool, typer.Option("--gui", help="Open pybullet's GUI (needs a display).")] = False,
    record_all: Annotated[bool, typer.Option("--record-all", help="Log every fluent at every tick (the XAVIER approach, for comparison).")] = False,
    learned: LearnedOpt = None,
    trace: Annotated[bool, typer.Option("--trace/--no-trace", help="Record the driven path (robot pose at 2 Hz) for 'roll world show --run'.")] = True,
    json_out: JsonOpt = False,
) -> None:
    """Run a plan in the world and record the run and its task tree in the store."""
    from roll_cli.cli.render import SimProgress, console, err_console, print_warnings, task_tree
    from roll_cli.stages import run as stage
    from roll_cli.stages.session import parse_args_yaml

    wait = lock_timeout(lock_wait)
    with err_console.status("starting", spinner="dots") as status:
        listeners = [] if json_out else [SimProgress(status)]
        result = stage.run(plan, store_url(store), plan_name=plan_name, seed=seed, world_file=world,
                           args=parse_args_yaml(args), gui=gui, learned_specs=learned or (), record_all=record_all,
                           listeners=listeners, trace=trace, lock_timeout=wait)
    if json_out:
        print_json(result.to_json())
    else:
        from roll_cli.cli.render import run_report

        console.print(task_tree(result.summary, run_id=result.run_id))
        for line in run_report(result):
            console.print(line)
        print_warnings(result.summary.listener_errors)
        console.print(f"stored as run [bold]{result.run_id}[/] in {escape(store_url(store))}")
    if result.summary.status != RunStatus.SUCCEEDED:
        from roll_cli.cli.render import run_failure

        err_console.print(run_failure(result.summary), soft_wrap=True, markup=False, emoji=False)
        raise typer.Exit(1)


@app.command()
@user_errors
def collect(
    spec: Annotated[list[Path] | None, typer.Option("--spec", help="Experience spec file (repeatable; not with --resume).")] = None,
    plan: Annotated[Path | None, typer.Option("--plan", help="Plan file to run (not with --resume).")] = None,
    plan_name: PlanNameOpt = None,
    runs: Annotated[int, typer.Option("--runs", min=1, help="How many runs (a campaign; run i has seed SEED+i).")] = 1,
    seed: SeedOpt = 0,
    world: WorldOpt = None,
    args: ArgsOpt = None,
    store: StoreOpt = None,
    lock_wait: LockTimeoutOpt = None,
    learned: LearnedOpt = None,
    trace: Annotated[bool, typer.Option("--trace/--no-trace", help="Record each run's driven path (robot pose at 2 Hz) for 'roll world show --run'.")] = True,
    jobs: Annotated[int, typer.Option("--jobs", min=1, help="Workers running the campaign's runs (1: in this process).")] = 1,
    executor: Annotated[str, typer.Option("--executor", help="Where workers run: local (a process pool) or ray.")] = "local",
    ray_address: Annotated[str | None, typer.Option("--ray-address", metavar="ADDR", help="Ray cluster to use (default: RAY_ADDRESS, else a local one).")] = None,
    resume: Annotated[int | None, typer.Option("--resume", metavar="CAMPAIGN", min=1, help="Run only the missing or cut-off runs of this campaign.")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Run a plan N times with experience automata attached; store their experiences."""
    from roll_cli.cli.campaign_cmd import run_collect
    from roll_cli.stages.session import parse_args_yaml

    run_collect(spec=spec, plan=plan, plan_name=plan_name, runs=runs, seed=seed, world=world,
                plan_args=parse_args_yaml(args), store=store_url(store), lock_wait=lock_timeout(lock_wait),
                learned=learned, trace=trace, json_out=json_out, jobs=jobs, executor=executor,
                ray_address=ray_address, resume=resume)


@app.command()
@user_errors
def abstract(
    spec: Annotated[Path, typer.Option("--spec", help="Abstraction spec file.")],
    store: StoreOpt = None,
    lock_wait: LockTimeoutOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Turn raw experiences into abstract ones (incrementally) and store them."""
    from roll_cli.cli.render import abstract_report
    from roll_cli.stages.abstract import abstract as stage

    _show(stage(spec, store_url(store), lock_timeout=lock_timeout(lock_wait)).to_json(), json_out, abstract_report)


@app.command()
@user_errors
def learn(
    spec: Annotated[Path, typer.Option("--spec", help="Learning problem spec file.")],
    store: StoreOpt = None,
    lock_wait: LockTimeoutOpt = None,
    fit_budget: Annotated[float | None, typer.Option(
        "--fit-budget", min=0.001, metavar="SECONDS",
        help="Seconds the learner may train (cross-validation and fit) before it is stopped and nothing is "
             "stored (default: the spec's learner.fit-budget, else 600).")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Train a learning problem's model on its experience and store it (skops)."""
    from roll_cli.cli.render import learn_report
    from roll_cli.stages.learn import learn as stage

    _show(stage(spec, store_url(store), lock_timeout=lock_timeout(lock_wait),
                fit_budget=fit_budget).to_json(), json_out, learn_report)


def _show(data: dict[str, Any], json_out: bool, words: Any) -> None:
    """A stage result as JSON, or in words (``words(data)``: lines of rich markup)."""
    if json_out:
        print_json(data)
        return
    from roll_cli.cli.render import console

    for line in words(data):
        console.print(line)


@app.command()
@user_errors
def evaluate(
    model: Annotated[list[str], typer.Option("--model", help="Learning spec file or learned model name (repeatable); NAME@N, FILE@pinned or FILE@newest scores that version (several versions of one problem are named NAME@N).")],
    plan: Annotated[Path, typer.Option("--plan", help="Plan file to run.")],
    plan_name: PlanNameOpt = None,
    baseline: Annotated[list[str] | None, typer.Option("--baseline", help="Programmed function to compare (repeatable).")] = None,
    runs: Annotated[int, typer.Option("--runs", min=1, help="How many evaluation runs (seeds SEED, SEED+1, ...).")] = 1,
    seed: Annotated[int | None, typer.Option(
        "--seed", help="Seed of the first evaluation run (default 1000000, which roll run and roll collect, "
                       "starting at 0, never reach by default).")] = None,
    world: WorldOpt = None,
    store: StoreOpt = None,
    lock_wait: LockTimeoutOpt = None,
    allow_training_runs: Annotated[bool, typer.Option(
        "--allow-training-runs",
        help="Score even on runs that repeat a scored model's training runs (same plan, world, seed and "
             "arguments) or when they cannot be known; stored with the evaluation.")] = False,
    jobs: Annotated[int, typer.Option("--jobs", min=1, help="Workers running the evaluation's runs (1: in this process).")] = 1,
    executor: Annotated[str, typer.Option("--executor", help="Where workers run: local (a process pool) or ray.")] = "local",
    ray_address: Annotated[str | None, typer.Option("--ray-address", metavar="ADDR", help="Ray cluster to use (default: RAY_ADDRESS, else a local one).")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Run a plan and compare learned models and programmed functions with what happened.

    Refused (exit 2) if an evaluation run would repeat one of a scored model's training runs."""
    from roll_cli.cli.render import console, print_warnings, rows_table
    from roll_cli.stages.evaluate import evaluate as stage

    result = stage(model, plan, store_url(store), plan_name=plan_name, baselines=baseline or (), runs=runs,
                   seed=seed, world_file=world, lock_timeout=lock_timeout(lock_wait),
                   allow_training_runs=allow_training_runs, jobs=jobs, executor=executor, ray_address=ray_address)
    warnings = [f"--allow-training-runs: scored on {len(result.held_out.repeats)} run(s) that repeat training "
                f"runs ({', '.join(sorted({f'{r.model} v{r.version}' for r in result.held_out.repeats}))}): "
                "these errors are not held-out errors"] if result.held_out.repeats else []
    warnings += [f"--allow-training-runs: {u}" for u in result.held_out.unknown]
    if json_out:
        print_json(result.to_json())
    else:
        seeds = [r.summary.info.seed for r in result.runs]
        console.print(rows_table("prediction error", ["predictor", "n", "MAE (s)", "RMSE (s)"],
                                 [(p.name, p.n, p.mae, p.rmse) for p in result.predictors]))
        console.print(f"{len(seeds)} evaluation run(s), seed(s) {', '.join(map(str, seeds))}: "
                      + ("held out from every scored model's training runs" if result.held_out.clean
                         else "[yellow]NOT held out[/]"))
    print_warnings(warnings)  # on stderr, with --json too


@experiment_app.command("figure7")
@user_errors
def figure7(
    seeds: Annotated[str, typer.Option("--seeds", help="Seeds: comma-separated seeds and ranges, e.g. 1-10 or 1,3,5-7; each runs the whole protocol on its own store.")] = "1,2,3",
    iterations: Annotated[int, typer.Option("--iterations", min=1, help="Learning iterations per seed (collect, abstract, learn, evaluate).")] = 30,
    switch_at: Annotated[int, typer.Option("--switch-at", min=0, help="Iterations with set-the-table before cook-pasta.")] = 15,
    out: Annotated[Path, typer.Option("--out", help="Directory for figure7.csv, figure7.png, report.md and the per-seed stores.")] = Path("data/results/figure7"),
    jobs: Annotated[int, typer.Option("--jobs", min=1, help="Processes: seeds run in parallel (with one seed, its artificial collection runs beside the natural one).")] = 2,
    executor: Annotated[str, typer.Option("--executor", help="Where workers run: local (a process pool) or ray (seeds, and each iteration's artificial collection beside the natural one, as Ray tasks).")] = "local",
    ray_address: Annotated[str | None, typer.Option("--ray-address", metavar="ADDR", help="Ray cluster to use (default: RAY_ADDRESS, else a local one).")] = None,
    artificial: Annotated[int, typer.Option("--artificial", min=1, help="Random navigation tasks per iteration.")] = 30,
    world: WorldOpt = None,
    strict: Annotated[bool, typer.Option("--strict", help="Exit 1 when a claim of the paper fails (without it the exit code is 0 whatever the claims; the report says PASS or FAIL).")] = False,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """Reproduce Figure 7: natural against artificial experience against the programmed function.

    Exit code: 0 when the protocol ran, whether or not the paper's claims hold (each is reported PASS or FAIL); with --strict, 1 when a claim fails; 2 on bad input.
    """
    from roll_cli.cli.render import console, progress_bar
    from roll_cli.stages.experiment import figure7 as stage
    from roll_cli.stages.experiment import parse_seeds

    seed_list = parse_seeds(seeds)
    with progress_bar(f"figure 7 ({len(seed_list)} seed(s))", iterations * len(seed_list),
                      enabled=not json_out) as advance:
        result = stage(seed_list, iterations=iterations, switch_at=switch_at, out=out, jobs=jobs,
                       artificial=artificial, force=force, world=world, strict=strict,
                       on_iteration=lambda s, i: advance(1, f"seed {s}, iteration {i}"),
                       executor=executor, ray_address=ray_address)
    if json_out:
        print_json(result.to_json())
    else:
        console.print(result.table())
        second = ", second-reading.csv" if result.second_rows else ""
        console.print(f"wrote {escape(str(out))}/figure7.csv{second}, figure7.png, report.md, report.html")
    if strict and not result.passed:
        raise typer.Exit(1)


@spec_app.command("validate")
@user_errors
def spec_validate(
    files: Annotated[list[Path], typer.Argument(help="Spec, plan or world files.")],
    learned: LearnedOpt = None,
    plan: Annotated[Path | None, typer.Option(
        "--plan", help="Check experience specs against this plan file, as roll collect --plan does.")] = None,
    world: WorldOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Check spec, plan and world files against their JSON Schemas and load them fully
    (names, expressions, references). Every file is checked; exit 2 if one is invalid."""
    from rich.text import Text

    from roll_cli.cli.render import console, err_console, print_warnings
    from roll_cli.core.errors import USER_ERROR_EXIT
    from roll_cli.stages.specs import check_file

    # the kind of a failed file too, told from its top-level key
    results = [check_file(f, learned or (), plan=plan, world=world).to_json() for f in files]
    if json_out:
        print_json(results)
    else:
        for r in results:
            if r["ok"]:
                console.print(f"[green]ok[/] {escape(r['file'])} ({r['kind']})")
                print_warnings(r["warnings"], limit=len(r["warnings"]))
            else:
                err_console.print(Text.assemble(("error:", "bold red"), " ", r["error"]), soft_wrap=True, emoji=False)
    if not all(r["ok"] for r in results):
        raise typer.Exit(USER_ERROR_EXIT)


@spec_app.command("show")
@user_errors
def spec_show(
    file: Annotated[Path, typer.Argument(help="Experience spec file.")],
    fmt: Annotated[Literal["tree", "mermaid"], typer.Option(
        "--format", help="tree (the automaton tree) or mermaid (a Mermaid state diagram).")] = "tree",
    json_out: JsonOpt = False,
) -> None:
    """Print an experience spec's automaton tree (or a Mermaid diagram)."""
    from roll_cli.cli.render import console
    from roll_cli.stages.specs import show_spec

    out = show_spec(file, "json" if json_out else fmt)
    if json_out:
        print_json(out)
    elif isinstance(out, str):
        typer.echo(out)
    else:
        console.print(out)


@world_app.command("show")
@user_errors
def world_show(
    out: Annotated[Path, typer.Option("--out", help="PNG file to write.")],
    world: WorldOpt = None,
    run_id: Annotated[int | None, typer.Option("--run", help="Draw this stored run: its driven path (the robot-path trace of roll run and roll collect), or, for a run without a trace, its navigation end poses as markers.")] = None,
    force: ForceOpt = False,
    store: StoreOpt = None,
    lock_wait: LockTimeoutOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Draw a top-down map of a world (furniture, places, objects, a run's path) as PNG; --world toy draws the toy world."""
    from roll_cli.stages.specs import draw_world_map

    drawn = draw_world_map(world, out, run_id=run_id, store_url=store_url(store), force=force,
                           lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(drawn.to_json())
    else:
        typer.echo(f"wrote {drawn.out}")


@world_app.command("list")
@user_errors
def world_list(json_out: JsonOpt = False) -> None:
    """List the registered worlds (entry-point group roll.worlds) with their fluents and primitives (--json: with the fluents' types)."""
    from roll_cli.stages.specs import list_worlds

    rows = list_worlds()
    if json_out:
        print_json([r.to_json() for r in rows])
        return
    from rich.table import Table

    from roll_cli.cli.render import console

    table = Table(title="registered worlds", show_lines=True)
    for col in ("world", "from", "fluents", "primitives"):
        table.add_column(col, overflow="fold")
    for r in rows:
        if r.error is not None:
            table.add_row(escape(r.name), escape(r.entry_point), f"[red]error:[/] {escape(r.error)}", "")
            continue
        fluents = ", ".join(sorted(r.fluents))  # their types: --json
        table.add_row(escape(r.name) + (f"\n[dim]{escape(r.doc)}[/]" if r.doc else ""),
                      escape(r.distribution or r.entry_point), escape(fluents), escape(", ".join(r.primitives)))
    console.print(table)


def _mount_behaviour() -> None:
    """``roll model`` (a sub-app: learn, ``simulate``) and ``roll agenda``; their modules
    import scipy and the stages only inside the commands."""
    from roll_cli.cli.agenda_cmd import agenda
    from roll_cli.cli.model_cmd import model_app

    app.add_typer(model_app, name="model")
    app.command("agenda")(agenda)


_mount_behaviour()


def _mount_registry_and_report() -> None:
    """``roll models`` (the model registry) and ``roll report``; their modules import the
    stages, jinja2 and plotly only inside the commands."""
    from roll_cli.cli.models_cmd import models_app
    from roll_cli.cli.report_cmd import report

    app.add_typer(models_app, name="models")
    app.command("report", short_help="Write a self-contained HTML report of the store (open DIR/index.html).")(report)


_mount_registry_and_report()


def _print_version(value: bool) -> None:
    if value:
        from roll_cli import __version__

        typer.echo(f"roll {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", help="Print roll's version and exit.", callback=_print_version,
                                          is_eager=True)] = False,
) -> None:
    # roll's own options, before any command (the app's help is Typer(help=...)).
    pass


@app.command()
@user_errors
def init(
    directory: Annotated[Path, typer.Argument(metavar="DIR", help="The project directory (made if missing; it may hold other files).")],
    force: ForceOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """Write a starter project to edit: plans/, specs/ (with abstract/ and learn/), worlds/kitchen.yaml and a README saying what to run."""
    from roll_cli.stages.project import init_project

    project = init_project(directory, force=force)
    if json_out:
        print_json(project.to_json())
        return
    typer.echo(f"wrote {len(project.files)} files to {project.root}: plans/, specs/, worlds/kitchen.yaml, README.md")
    typer.echo(f"next: cd {project.root} and follow README.md")


def main() -> None:
    """Console-script entry point. A warning roll itself issues (a deprecated key in a
    world file, say) is one ``warning:`` line on stderr, like every other warning."""
    import warnings

    default_show = warnings.showwarning

    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
             file: Any = None, line: str | None = None) -> None:
        if Path(filename).resolve().is_relative_to(Path(__file__).resolve().parents[1]):
            from roll_cli.cli.render import print_warnings

            print_warnings([str(message)])
        else:  # a library's warning keeps Python's form
            default_show(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():
        warnings.showwarning = show  # restored when the command ends
        app()


if __name__ == "__main__":
    main()
