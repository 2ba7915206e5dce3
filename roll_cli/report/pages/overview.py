"""The store overview (``index.html``): runs per plan and world over time, success rates,
the commands that made the runs, campaigns, the newest runs and links to everything else."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.report.shared import run_page_ids, run_status, runs_of

if TYPE_CHECKING:
    from roll_cli.report.context import ReportContext
    from roll_cli.store import RunRow

#: Runs listed on the overview itself (all of them are on ``runs.html``).
RECENT = 25
#: The commands that make runs, in the order the overview lists them.
COMMANDS = ("run", "collect", "evaluate", "experiment")


@dataclass(frozen=True, slots=True)
class PlanWorld:
    """Success counts of one plan in one world."""

    plan: str
    world: str
    runs: int
    succeeded: int
    failed: int
    error: int
    cancelled: int
    incomplete: int

    @property
    def rate(self) -> float | None:
        """Succeeded among the complete runs (``None``: none complete)."""
        done = self.runs - self.incomplete
        return None if done == 0 else self.succeeded / done


def success_table(runs: list[RunRow]) -> list[PlanWorld]:
    """Per plan and world: runs and their outcomes (linear in the runs)."""
    groups: dict[tuple[str, str], Counter[str]] = {}
    for r in runs:
        c = groups.setdefault((r.plan, r.world), Counter())
        c["runs"] += 1
        c[run_status(r)] += 1
    return [PlanWorld(p, w, c["runs"], c["succeeded"], c["failed"], c["error"], c["cancelled"], c["incomplete"])
            for (p, w), c in sorted(groups.items())]


def runs_over_time(runs: list[RunRow]) -> dict[str, Any]:
    """A stacked histogram of the runs' start times, one trace per plan @ world."""
    series: dict[str, list[str]] = {}
    for r in sorted(runs, key=lambda r: r.wall_start):
        series.setdefault(f"{r.plan} @ {r.world}", []).append(r.wall_start.strftime("%Y-%m-%d %H:%M:%S"))
    data = [{"type": "histogram", "x": xs, "name": name, "nbinsx": 40} for name, xs in series.items()]
    return {"data": data, "layout": {"barmode": "stack", "title": {"text": "Runs over time, by plan @ world"},
                                     "xaxis": {"title": {"text": "run start (UTC)"}},
                                     "yaxis": {"title": {"text": "runs"}},
                                     "legend": {"orientation": "h", "y": -0.25}}}


class OverviewPage:
    """``index.html``."""

    name = "index"
    title = "Overview"

    def available(self, ctx: ReportContext) -> bool:
        """Always."""
        return True

    def write(self, ctx: ReportContext) -> list[Path]:
        """Write ``index.html``."""
        runs = runs_of(ctx)
        pages = run_page_ids(ctx)
        commands = Counter(r.command or "unknown" for r in runs)
        cmd_rows = [(c, commands[c]) for c in COMMANDS if commands[c]] + \
                   [(c, n) for c, n in sorted(commands.items()) if c not in COMMANDS]
        campaigns = ctx.store.campaigns()
        automata = ctx.cache.get("automata")
        if automata is None:
            from roll_cli.report.data import automaton_summaries

            automata = ctx.cache["automata"] = automaton_summaries(ctx.store)
        totals = {"runs": len(runs), "complete": sum(1 for r in runs if r.complete),
                  "incomplete": sum(1 for r in runs if r.incomplete),
                  "activations": sum(r.n_experiences for r in runs), "automata": len(automata),
                  "campaigns": len(campaigns)}
        ctx.cache.setdefault("counts", {}).update({"runs": len(runs), "activations": totals["activations"]})
        chart = ctx.chart(runs_over_time(runs), "runs-over-time", height=340) if runs else None
        return [ctx.render("overview.html.j2", "index.html", store_url=ctx.store.url, totals=totals, chart=chart,
                           success=success_table(runs), commands=cmd_rows, campaigns=campaigns,
                           recent=runs[:RECENT], pages=pages, automata=automata, run_status=run_status,
                           more=max(0, len(runs) - RECENT))]


PAGE = OverviewPage()
