"""The Figure 7 page (``figure7.html``), with ``roll report --figure7 DIR`` only: the
claims of an experiment's ``--out`` directory with their pass and fail marks and measured
ratios, claim 3's second reading, the robustness over seeds, the figure (the
experiment's PNG, copied into the report, and the same rows as an interactive chart)
and the exact command. The content is :func:`roll_cli.report.figure7_html.read_figure7`'s,
as in the ``report.html`` the experiment writes beside ``report.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from roll_cli.report.context import ReportContext
    from roll_cli.report.figure7_html import Figure7View

_STYLE = {"programmed": {"color": "black", "symbol": "line-ns-open", "size": 12, "label": "programmed function"},
          "natural": {"color": "#1f77b4", "symbol": "diamond", "size": 8, "label": "natural experience"},
          "artificial": {"color": "#d62728", "symbol": "triangle-up", "size": 9, "label": "artificial experience"}}


def figure(view: Figure7View) -> dict[str, Any]:
    """The rows as a plotly figure, styled as ``figure7.png``: the mean error per
    iteration over the seeds, a min..max band with several seeds, the switch marked."""
    data: list[dict[str, Any]] = []
    several = len(view.seeds) > 1
    for p, pts in view.series().items():
        st = _STYLE.get(p, {"color": "#7f7f7f", "symbol": "circle", "size": 7, "label": p})
        xs = [i for i, *_ in pts]
        if several:
            data.append({"type": "scatter", "mode": "lines", "x": xs + xs[::-1],
                         "y": [hi for *_, hi in pts] + [lo for _, _, lo, _ in pts][::-1], "fill": "toself",
                         "fillcolor": st["color"], "opacity": 0.15, "line": {"width": 0}, "hoverinfo": "skip",
                         "showlegend": False, "name": f"{p} range"})
        data.append({"type": "scatter", "mode": "lines+markers", "name": st["label"], "x": xs,
                     "y": [m for _, m, *_ in pts], "line": {"color": st["color"], "width": 1.5},
                     "marker": {"color": st["color"], "symbol": st["symbol"], "size": st["size"]},
                     "hovertemplate": f"{p}, iteration %{{x}}: %{{y:.3f}} s<extra></extra>"})
    shapes, notes = [], []
    if view.iterations > view.switch_at:
        shapes.append({"type": "line", "x0": view.switch_at + 0.5, "x1": view.switch_at + 0.5, "y0": 0, "y1": 1,
                       "yref": "paper", "line": {"color": "grey", "dash": "dot", "width": 1}})
        notes.append({"x": view.switch_at + 0.6, "y": 1, "yref": "paper", "xanchor": "left", "showarrow": False,
                      "text": "set the table → cook pasta", "font": {"size": 11, "color": "grey"}})
    seeds = ", ".join(map(str, view.seeds))
    return {"data": data, "layout": {
        "title": {"text": f"navigation time prediction (seed{'s' if several else ''} {seeds})", "font": {"size": 14}},
        "xaxis": {"title": {"text": "iteration"}, "dtick": 1 if view.iterations <= 30 else None},
        "yaxis": {"title": {"text": "mean absolute prediction error [s]"}, "rangemode": "tozero"},
        "shapes": shapes, "annotations": notes, "legend": {"orientation": "h", "y": -0.2}}}


class Figure7Page:
    """``figure7.html``."""

    name = "figure7"
    title = "Figure 7"

    def available(self, ctx: ReportContext) -> bool:
        """Only with ``roll report --figure7 DIR``."""
        return ctx.figure7_dir is not None

    def write(self, ctx: ReportContext) -> list[Path]:
        """Write ``figure7.html`` (and the PNG beside it, as ``figure7/figure7.png``).

        Raises:
            Figure7DirError: ``--figure7`` is not an experiment's output directory.
        """
        from roll_cli.report.figure7_html import PNG, figure7_values, read_figure7

        assert ctx.figure7_dir is not None
        view = read_figure7(ctx.figure7_dir)
        written: list[Path] = []
        png_src = None
        if view.png is not None:
            p = ctx.copy_asset(f"figure7/{PNG}", view.png)
            png_src = ctx.rel(p)
            written.append(p)
        values = figure7_values(view, png_src=png_src)
        values["f7_chart"] = ctx.chart(figure(view), "figure7-chart", height=420)
        written.append(ctx.render("figure7.html.j2", "figure7.html", **values))
        return written


PAGE = Figure7Page()
