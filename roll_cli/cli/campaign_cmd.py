"""``roll collect`` as a campaign: options checked, the campaign run by
:mod:`roll_cli.stages.campaign`, one progress bar over all workers (done, failed,
running, ETA, read from the store), and on Ctrl-C the ``--resume`` command."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

import typer
from rich.markup import escape

from roll_cli.cli.common import print_json
from roll_cli.core.errors import RollError


def run_collect(*, spec: list[Path] | None, plan: Path | None, plan_name: str | None, runs: int, seed: int,
                world: str | None, plan_args: dict[str, Any], store: str, lock_wait: float | None,
                learned: list[Path] | None, trace: bool, json_out: bool, jobs: int, executor: str,
                ray_address: str | None, resume: int | None) -> None:
    """The body of ``roll collect`` (see :func:`roll_cli.cli.app.collect`)."""
    from roll_cli.cli.render import collect_table, console, err_console, print_warnings
    from roll_cli.stages import campaign as stage

    if resume is not None:
        if spec or plan is not None:
            raise RollError("--resume takes the campaign's own specs and plan: give no --spec or --plan")
        given = _given(CAMPAIGN_OPTIONS)
        if given:
            raise RollError(f"--resume runs campaign {resume} as it was created: give no {given[0]} "
                            f"(only {', '.join(RESUME_OPTIONS)})")
        params, warnings = stage.campaign_params(store, resume, lock_wait)
        for w in warnings:
            err_console.print(f"[yellow]warning:[/] {escape(w)}", soft_wrap=True)
    else:
        if not spec or plan is None:  # click's usage error: both are required without --resume
            from roll_cli.cli.common import _click

            raise _click().exceptions.UsageError(f"Missing option '{'--spec' if not spec else '--plan'}'.")
        params = stage.CampaignParams(
            specs=tuple(stage.absolute(s) for s in spec), plan_file=stage.absolute(plan), plan_name=plan_name,
            world=None if world is None else stage.absolute(world), args=plan_args, seed=seed, runs=runs,
            learned=tuple(stage.absolute(s) for s in learned or ()), trace=trace, lock_timeout=lock_wait)
        stage.check_runs(runs)
    bar = _Bar(enabled=not json_out)
    try:
        with bar:
            out = stage.run_campaign(params, store, jobs=jobs, executor=executor, ray_address=ray_address,
                                     resume=resume, on_progress=bar.update, on_start=bar.start)
    except stage.Interrupted as exc:
        cmd = f"roll collect --resume {exc.campaign_id} --store {shlex.quote(store)}"
        why = "interrupted" if exc.reason is None else exc.reason
        if json_out:
            print_json(interrupted_json(exc, cmd, stage.campaign_row(store, exc.campaign_id, lock_wait)))
        err_console.print(f"{why}: pending runs cancelled; resume with\n  {escape(cmd)}", soft_wrap=True)
        raise typer.Exit(130 if exc.reason is None else 1) from None
    result = out.result
    if json_out:
        if result is not None:
            print_warnings(result.warnings, limit=len(result.warnings))
        print_json(out.to_json())
        return
    c = out.campaign
    if result is not None:
        console.print(collect_table(result.counts()))
        print_warnings(result.warnings, limit=len(result.warnings))
        print_warnings(result.listener_errors())
        console.print(f"{len(result.runs)} run(s), {result.succeeded} succeeded; stored in {escape(store)}")
    console.print(f"campaign {c.id}: {c.done} of {c.runs} done, {c.failed} failed, {c.missing} missing")


#: ``roll collect`` options that define a campaign (refused with ``--resume``), by parameter name.
CAMPAIGN_OPTIONS = ("plan_name", "runs", "seed", "world", "args", "learned", "trace")
#: What ``--resume`` takes besides the campaign id (they do not change the campaign).
RESUME_OPTIONS = ("--store", "--jobs", "--executor", "--ray-address", "--lock-timeout", "--json")


def _given(names: tuple[str, ...]) -> list[str]:
    """Which of these parameters of the running command were given on its command line
    (as the option is spelled there), in ``names``' order; none outside a click command."""
    import importlib

    from roll_cli.cli.common import _click

    ctx = importlib.import_module(f"{_click().__name__}.globals").get_current_context(silent=True)
    if ctx is None:
        return []
    out = []
    for p in ctx.command.params:
        if p.name not in names:
            continue
        source = ctx.get_parameter_source(p.name)
        if source is None or source.name in ("DEFAULT", "DEFAULT_MAP"):
            continue
        opts = list(p.opts)
        if getattr(p, "secondary_opts", None) and not ctx.params.get(p.name, True):
            opts = list(p.secondary_opts)  # --no-trace
        out.append((names.index(p.name), opts[0]))
    return [o for _, o in sorted(out)]


def interrupted_json(exc: Any, resume: str, row: Any) -> dict[str, Any]:
    """The ``--json`` of a campaign that stopped early (Ctrl-C, a dead worker): the
    error object of every command (``message``, ``file``, ``line``), with the campaign
    (its id and counts, ``None`` if they could not be read), why it stopped, and the
    command that resumes it."""
    from roll_cli.cli.common import error_json

    why = "interrupted" if exc.reason is None else exc.reason
    out = error_json(f"campaign {exc.campaign_id} {why}: pending runs cancelled", None, None)
    out["error"].update({"reason": "interrupted" if exc.reason is None else "worker_died",
                         "campaign_id": exc.campaign_id, "campaign": None if row is None else row.to_json(),
                         "resume": resume})
    return out


class _Bar:
    """One rich progress bar on stderr over every worker's runs (from the store)."""

    def __init__(self, *, enabled: bool) -> None:
        self.enabled = enabled
        self._prog: Any = None
        self._task: Any = None
        self._base = 0

    def __enter__(self) -> _Bar:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._prog is not None:
            self._prog.stop()

    def start(self, campaign_id: int, n: int) -> None:
        """Draw the bar once everything is checked: ``n`` runs to do."""
        if not self.enabled:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        from roll_cli.cli.render import err_console

        self._prog = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                              TextColumn("{task.fields[note]}"), TextColumn("ETA"), TimeRemainingColumn(),
                              console=err_console, transient=False)
        self._task = self._prog.add_task(f"campaign {campaign_id}", total=n, note="")
        self._n = n
        self._base = -1
        self._prog.start()

    def update(self, row: Any) -> None:
        """The campaign's counts now (a :class:`~roll_cli.store.campaigns.CampaignRow`)."""
        if self._prog is None:
            return
        if self._base < 0:  # runs complete before this execution (a resume) are not counted
            self._base = row.runs - self._n
        self._prog.update(self._task, completed=max(0, row.done - self._base),
                          note=f"{row.failed} failed, {row.running} running")
