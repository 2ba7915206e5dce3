"""``roll models``: the model registry (list, show, pin, unpin), in MLflow's spirit.

Only :mod:`roll_cli.stages.models` is called; it (and SQLAlchemy) is imported inside the
commands so ``roll --help`` stays fast.
"""

from __future__ import annotations

from typing import Annotated, Any

import typer
from rich.markup import escape

from roll_cli.cli.common import (
    JsonOpt,
    LockTimeoutOpt,
    RollGroup,
    StoreOpt,
    lock_timeout,
    print_json,
    store_url,
    user_errors,
)

models_app = typer.Typer(
    help="The model registry: each learning problem's versions, their metrics and lineage; pin a version.",
    no_args_is_help=True,
    cls=RollGroup,
)


def _console() -> Any:
    from rich.console import Console

    return Console(highlight=False)


def _ts(v: Any) -> str:
    return v.strftime("%Y-%m-%d %H:%M") if v is not None else "—"


def _num(v: Any, digits: int = 3) -> str:
    return "—" if not isinstance(v, int | float) or isinstance(v, bool) else f"{v:.{digits}f}"


@models_app.command("list")
@user_errors
def list_cmd(name: Annotated[str | None, typer.Argument(metavar="NAME", help="Only this learning problem.")] = None,
             limit: Annotated[int, typer.Option("--limit", "-n", min=1,
                                                help="The newest N versions of each problem (the pinned one too).")] = 10,
             show_all: Annotated[bool, typer.Option("--all", help="Every version.")] = False,
             store: StoreOpt = None, lock_wait: LockTimeoutOpt = None, json_out: JsonOpt = False) -> None:
    """List each learning problem's versions with their metrics, newest and pinned.

    Newest first: training rows, cross-validated MAE/RMSE or accuracy, when trained."""
    from rich import box
    from rich.table import Table

    from roll_cli.stages import models

    rows = models.list_models(store_url(store), limit=None if show_all else limit, name=name,
                              lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json([r.to_json() for r in rows])
        return
    con = _console()
    if not rows:
        con.print("no models in the store (roll learn trains one)")
        return
    for r in rows:
        pin = f"pinned v{r.pinned} ({_ts(r.pinned_at)} UTC)" if r.pinned is not None else "not pinned"
        fn = f" {escape(r.function)}()" if r.function else ""
        con.print(f"[bold]{escape(r.name)}[/]{fn}: {r.total} version(s), newest v{r.newest}, {pin}")
        t = Table(box=box.SIMPLE_HEAD, padding=(0, 1), collapse_padding=True, pad_edge=False)
        classify = any("accuracy" in v.metrics for v in r.versions)
        cols = ["ver", "", "rows", *(["cv acc"] if classify else ["cv MAE", "cv RMSE"]), "trained (UTC)"]
        for c in cols:
            t.add_column(c, justify="left" if c in ("", "trained (UTC)") else "right", overflow="fold")
        for v in r.versions:
            marks = [m for m, on in (("pinned", v.version == r.pinned), ("newest", v.version == r.newest)) if on]
            n = v.metrics.get("n_train")
            scores = ([_num(v.metrics.get("accuracy"))] if classify
                      else [_num(v.metrics.get("mae")), _num(v.metrics.get("rmse"))])
            t.add_row(f"v{v.version}", ", ".join(marks), str(int(n)) if isinstance(n, int | float) else "—",
                      *scores, _ts(v.created_at))
        if r.omitted:
            t.caption = f"… {r.omitted} older version(s) (--all, --limit)"
            t.caption_justify = "left"
        con.print(t)


@models_app.command("show")
@user_errors
def show_cmd(ref: Annotated[str, typer.Argument(metavar="NAME[@VERSION]",
                                                help="A learning problem: NAME (pinned, else newest), NAME@3, "
                                                     "NAME@pinned or NAME@newest.")],
             store: StoreOpt = None, lock_wait: LockTimeoutOpt = None, json_out: JsonOpt = False) -> None:
    """Show one version: parameters, metrics, lineage and the evaluations that scored it.

    Lineage: spec and code hash, abstraction, training runs."""
    from rich.table import Table

    from roll_cli.cli.render import human
    from roll_cli.stages import models

    d = models.show_model(store_url(store), ref, lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(d.to_json())
        return
    con = _console()
    marks = [m for m, on in (("pinned", d.version == d.pinned), ("newest", d.version == d.newest)) if on]
    t = Table(title=f"model {escape(d.name)} v{d.version} ({', '.join(marks) or d.chosen})", show_header=False,
              title_justify="left")
    t.add_column("key", style="bold", no_wrap=True)
    t.add_column("value", overflow="fold")
    t.add_row("trained (UTC)", _ts(d.created_at))
    t.add_row("chosen", f"{d.chosen} (newest v{d.newest}, pinned {'v' + str(d.pinned) if d.pinned else '—'})")
    for k, v in d.parameters().items():
        t.add_row(k, escape(human(v)))
    for k, v in models._metrics(d.metrics).items():
        t.add_row(f"cv {k}" if k not in ("n_train", "folds") else {"n_train": "training rows"}.get(k, k),
                  _num(v, 4) if isinstance(v, float) else escape(str(v)))
    lin = d.lineage()
    runs = lin["training_runs"]
    shown_runs = ", ".join(map(str, runs[:20])) + (f" … ({len(runs)} runs)" if len(runs) > 20 else "")
    for k, v in (("spec hash", (lin["spec_hash"] or "")[:16]), ("code hash", (lin["code_hash"] or "—")[:16]),
                 ("abstraction", f"{lin['experience']} ({(lin['experience_hash'] or '')[:12]})"),
                 ("lineage", " ← ".join(h[:12] for h in lin["lineage"]) or "—"),
                 ("spec file", lin["spec_file"] or "—"),
                 ("trained on", f"{lin['trained_on_experiences']} experience(s)"
                                + (f", {lin['trained_on_missing']} pruned since" if lin["trained_on_missing"] else "")),
                 ("training runs", shown_runs or "—")):
        t.add_row(k, escape(str(v)))
    con.print(t)
    if not d.evaluations:
        con.print("[dim]no evaluation scored this version (roll evaluate --model ...)[/]")
        return
    from rich import box

    e = Table(title="evaluations that scored it", title_justify="left", box=box.SIMPLE_HEAD, padding=(0, 1),
              collapse_padding=True, pad_edge=False)
    for c in ("id", "name", "run", "label", "n", "MAE", "RMSE", "held-out", "when (UTC)"):
        e.add_column(c, justify="left" if c in ("name", "label", "held-out", "when (UTC)") else "right",
                     overflow="fold")
    for x in d.evaluations:
        held = "—" if x.held_out is None else ("yes" if x.held_out else "[yellow]no: training runs[/]")
        e.add_row(str(x.id), escape(x.name), str(x.run_id) if x.run_id is not None else "—", escape(x.label),
                  str(x.n), _num(x.mae), _num(x.rmse), held, _ts(x.created_at))
    con.print(e)


@models_app.command("pin")
@user_errors
def pin_cmd(name: Annotated[str, typer.Argument(metavar="NAME", help="The learning problem (model name).")],
            version: Annotated[int, typer.Argument(metavar="VERSION", min=1, max=2**63 - 1, help="The version to pin.")],
            store: StoreOpt = None, lock_wait: LockTimeoutOpt = None, json_out: JsonOpt = False) -> None:
    """Pin a version: plans use it from their next call on (rolling back: pin an older one).

    Plans that name the problem without @VERSION use it, and prune keeps it."""
    from roll_cli.stages import models

    res = models.pin(store_url(store), name, version, lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(res)
        return
    before = f" (was v{res['previous']})" if res["previous"] not in (None, version) else ""
    _console().print(f"pinned {escape(name)} v{version}{before}; newest is v{res['newest']}")


@models_app.command("unpin")
@user_errors
def unpin_cmd(name: Annotated[str, typer.Argument(metavar="NAME", help="The learning problem (model name).")],
              store: StoreOpt = None, lock_wait: LockTimeoutOpt = None, json_out: JsonOpt = False) -> None:
    """Remove a pin: plans use the newest version again."""
    from roll_cli.stages import models

    res = models.unpin(store_url(store), name, lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(res)
        return
    _console().print(f"unpinned {escape(name)} (was v{res['unpinned']}); plans use the newest version")
