"""The automata page (``automata.html``): one section per automaton, with its activation
counts, a histogram of its durations, a sample of its experiences and a CSV export of them
(``automata/<id>.csv``, written beside the page).

The sample and the export are the flat table of ``roll store export`` (one row per
activation of the automaton's newest spec version), read in three queries by
:func:`roll_cli.report.data.flat_table`, with one difference: an interval datum (a pose
trace, say) is its number of samples, not the samples, so the report stays small and fast
however long the traces are. The export holds the newest :data:`EXPORT_LIMIT` rows; the
page gives the ``roll store export`` command for the whole table with every sample.
"""

from __future__ import annotations

import csv
import io
import math
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.report.context import slug

if TYPE_CHECKING:
    from roll_cli.report.context import ReportContext
    from roll_cli.report.data import AutomatonSummary

#: Experiences shown in an automaton's sample (the newest of its newest spec version).
SAMPLE = 12
#: Rows at most in an automaton's CSV export.
EXPORT_LIMIT = 100_000
#: Durations at most in a histogram (the newest activations).
HIST_LIMIT = 50_000
#: Characters at most of a sample cell (the CSV has the whole value).
CELL_CHARS = 60
OUTCOME_COLOURS = {"succeeded": "#3c9a5f", "failed": "#d64c4c", "cancelled": "#c9a227", "running": "#9a9a9a"}


#: Types the csv writer writes exactly as :func:`cell` does (``type(v)``: not bool, not subclasses).
_CSV_PLAIN = frozenset({str, int, float, type(None)})


def cell(value: Any) -> str:
    """A flat-table value as CSV text: numbers as they are, timestamps ISO 8601, poses,
    lists and structures as strict JSON, ``None`` empty."""
    from roll_cli.core.values import strict_json

    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | str):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, datetime):
        return value.isoformat()
    return strict_json(value)


def shown(value: Any) -> str:
    """A flat-table value for a sample cell: floats to 6 significant digits, long values cut."""
    if isinstance(value, float) and math.isfinite(value):
        return f"{value:.6g}"
    return _short(cell(value))


def _short(text: str) -> str:
    return text if len(text) <= CELL_CHARS else text[:CELL_CHARS - 1] + "…"


def histogram(name: str, durations: list[float], outcomes: list[str]) -> dict[str, Any]:
    """Durations as a stacked histogram, one trace per outcome."""
    by: dict[str, list[float]] = {}
    for d, o in zip(durations, outcomes, strict=True):
        by.setdefault(o, []).append(d)
    data = [{"type": "histogram", "x": xs, "name": o, "marker": {"color": OUTCOME_COLOURS.get(o, "#777777")},
             "nbinsx": 30} for o, xs in sorted(by.items())]
    return {"data": data, "layout": {"barmode": "stack", "title": {"text": f"{name}: durations"},
                                     "xaxis": {"title": {"text": "duration [simulated s]"}},
                                     "yaxis": {"title": {"text": "activations"}},
                                     "legend": {"orientation": "h", "y": -0.25}}}


def _sample_row(cols: list[str], row: list[Any]) -> list[str]:
    out = []
    for c, v in zip(cols, row, strict=True):
        if c == "spec_hash" and isinstance(v, str):
            out.append(v[:12])
        elif isinstance(v, datetime):
            out.append(v.strftime("%Y-%m-%d %H:%M:%S"))
        else:
            out.append(shown(v))
    return out


def export_command(automaton: str, store_url: str) -> str:
    """The ``roll store export`` command line for an automaton's whole table (shell-quoted)."""
    import shlex

    name = automaton.replace("/", "-") + ".csv"
    return shlex.join(["roll", "store", "export", "-a", automaton, "--store", store_url, "--out", name])


class AutomataPage:
    """``automata.html`` and ``automata/<id>.csv``."""

    name = "automata"
    title = "Automata"

    def available(self, ctx: ReportContext) -> bool:
        """Always (a store without activations says so)."""
        return True

    def write(self, ctx: ReportContext) -> list[Path]:
        """Write the page and one CSV per automaton."""
        from roll_cli.report.data import automaton_summaries, durations, flat_table

        summaries: list[AutomatonSummary] = ctx.cache.get("automata") or automaton_summaries(ctx.store)
        ctx.cache["automata"] = summaries
        written: list[Path] = []
        sections = []
        for s in summaries:
            sid = slug(s.automaton)
            durs, outs = durations(ctx.store, s.automaton, HIST_LIMIT)
            chart = ctx.chart(histogram(s.automaton, durs, outs), f"hist-{sid}", height=300) if durs else None
            versions = ctx.store.spec_hashes(s.automaton)
            newest = versions[0] if versions else (None, 0)
            cols, rows = flat_table(ctx.store, s.automaton, newest[0], EXPORT_LIMIT) if newest[0] else ([], [])
            buf = io.StringIO()
            w = csv.writer(buf, lineterminator="\n")
            w.writerow(cols)
            # a row of plain values (most rows) goes to the csv writer as it is: it writes str, int and
            # float as cell() does (str(), which is repr() for a float) and None empty; others go through cell()
            w.writerows(row if all(type(v) in _CSV_PLAIN for v in row) else [cell(v) for v in row] for row in rows)
            n = len(rows)
            cut = newest[1] > n
            sample = rows[-SAMPLE:]
            csv_rel = f"automata/{sid}.csv"
            written.append(ctx.asset(csv_rel, buf.getvalue()))
            sections.append({
                "s": s, "id": sid, "chart": chart, "hist_n": len(durs), "csv": csv_rel, "exported": n, "cut": cut,
                "columns": cols, "sample": [_sample_row(cols, r) for r in reversed(sample)],
                "export_cmd": export_command(s.automaton, ctx.store.url),
                "spec_hash": newest[0], "spec_rows": newest[1], "versions": len(versions)})
        total = sum(s.activations for s in summaries)
        ctx.cache.setdefault("counts", {})["automata"] = len(summaries)
        written.insert(0, ctx.render("automata.html.j2", "automata.html", sections=sections, summaries=summaries,
                                     total=total, hist_limit=HIST_LIMIT, export_limit=EXPORT_LIMIT,
                                     store_url=ctx.store.url))
        return written


PAGE = AutomataPage()
