"""Helpers the report's pages share (the runs, read once per report)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from roll_cli.report.context import ReportContext
    from roll_cli.store import RunRow


def runs_of(ctx: ReportContext) -> list[RunRow]:
    """Every run of the store, newest first (read once per report)."""
    runs = ctx.cache.get("runs")
    if runs is None:
        from roll_cli.report.data import all_runs

        runs = ctx.cache["runs"] = all_runs(ctx.store)
    return runs


def run_page_ids(ctx: ReportContext) -> set[int]:
    """The runs that get a page: all, or the newest ``--runs N``."""
    ids = ctx.cache.get("run_pages")
    if ids is None:
        limit = ctx.cache.get("run_limit")
        runs = runs_of(ctx)
        ids = ctx.cache["run_pages"] = {r.id for r in (runs if limit is None else runs[:limit])}
    return ids


def run_status(run: RunRow) -> str:
    """``incomplete`` for a cut-off run, else its status."""
    return "incomplete" if run.incomplete else str(run.status)


def run_href(run_id: int) -> str:
    """A run page, relative to the report root."""
    return f"runs/{int(run_id)}.html"
