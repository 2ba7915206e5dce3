"""``roll report``: a self-contained HTML report of a store.

Only :mod:`roll_cli.stages.report` is called, inside the command, so ``roll --help``
imports neither jinja2 nor plotly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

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


@user_errors
def report(
    out: Annotated[Path, typer.Option("--out", "-o", help="The report directory (new or empty, or a previous "
                                                          "report with --force); index.html is its front page.")],
    store: StoreOpt = None,
    figure7: Annotated[Path | None, typer.Option(
        "--figure7", metavar="DIR", help="Add the Figure 7 page from this `roll experiment figure7 --out` "
                                         "directory.")] = None,
    runs: Annotated[int | None, typer.Option(
        "--runs", "-n", min=1, help="Write pages for the newest N runs only (default: every run).")] = None,
    force: ForceOpt = False,
    lock_wait: LockTimeoutOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Write a self-contained HTML report of the store: an overview, a page per run
    (task tree, timeline, driven path), the automata, the models, behaviour models and
    (with --figure7) Figure 7. Open DIR/index.html in a browser; it needs no server and
    no network. The store is only read."""
    from roll_cli.stages.report import write_store_report

    res = write_store_report(store_url(store), out, figure7=figure7, force=force, run_limit=runs,
                             lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(res.to_json())
        return
    from rich.console import Console
    from rich.markup import escape

    pages = ", ".join(res.pages) or "none"
    Console(highlight=False).print(f"wrote {len(res.files)} files to {escape(str(res.out))} in {res.seconds:.1f} s "
                                   f"(pages: {escape(pages)}); open {escape(str(res.index))}")
