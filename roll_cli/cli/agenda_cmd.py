"""``roll agenda``: the learning agenda found in the stored runs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from roll_cli.cli.common import (
    ForceOpt,
    JsonOpt,
    LockTimeoutOpt,
    StoreOpt,
    lock_timeout,
    print_json,
    store_url,
    user_errors,
)


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


@user_errors
def agenda(
    store: StoreOpt = None,
    lock_wait: LockTimeoutOpt = None,
    min_count: Annotated[int, typer.Option("--min-count", min=1, help="Fewest tasks in a context (and elsewhere) to test it.")] = 5,
    alpha: Annotated[float, typer.Option("--alpha", min=0.0, max=1.0, help="Adjusted p-value for a finding.")] = 0.05,
    correction: Annotated[Literal["bh", "holm"], typer.Option(
        "--correction", help="Multiple-testing correction: bh (Benjamini-Hochberg) or holm.")] = "bh",
    plan: Annotated[str | None, typer.Option("--plan", help="Only runs of this plan (name).")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Write one experience spec per finding into this directory.")] = None,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
) -> None:
    """The learning agenda: tasks that fail more often or take longer in one context, with specs to learn them."""
    from roll_cli.stages.agenda import agenda as stage

    result = stage(store_url(store), min_count=min_count, alpha=alpha, correction=correction, out=out, plan=plan,
                   force=force, lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(result.to_json())
        return
    from rich.table import Table

    from roll_cli.cli.render import console

    t = Table(title=f"learning agenda: {len(result.findings)} finding(s) from {result.tested} tests over "
                    f"{result.tasks} tasks of {result.runs} runs ({result.correction}, alpha {result.alpha})")
    t.add_column("#", justify="right")
    t.add_column("task in context", overflow="fold")
    t.add_column("failed here / elsewhere")
    t.add_column("median s (ok) here / elsewhere")
    t.add_column("test", overflow="fold")
    t.add_column("adj. p", justify="right")
    for f in result.findings:
        a, b = f.evidence["context"], f.evidence["other_contexts"]
        t.add_row(str(f.rank), f"{f.task} in {f.context}", f"{a['failures']}/{a['n']} / {b['failures']}/{b['n']}",
                  f"{_s(a['median_duration'])} / {_s(b['median_duration'])}",
                  f"{f.evidence['strongest']} ({f.direction})", f"{f.strength:.2g}")
    console.print(t)
    if result.identical_runs:
        dropped = sum(len(v) for v in result.identical_runs.values())
        console.print(f"note: {dropped} run(s) identical to another (plan, world, seed, arguments) counted once: "
                      + "; ".join(f"run {k} stands for {', '.join(map(str, v))}" for k, v in sorted(result.identical_runs.items())),
                      markup=False, soft_wrap=True)
    for f in result.findings:
        console.print(f"{f.rank}. {f.task} in {f.context} ({f.direction}): record with task-path "
                      f"{', '.join(f.anchor.splitlines())}", soft_wrap=True, markup=False)
    for p in result.written:
        console.print(f"wrote {p}", markup=False)
