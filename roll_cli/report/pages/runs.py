"""One page per run (``runs/<id>.html``) and the list of all runs (``runs.html``,
``runs-2.html``, ...).

A run page shows the task tree (collapsible), a timeline in simulated time (one bar per
task in the trace ``tasks``, laid out as a flame chart by depth, and one lane per
automaton with its activations), the driven path, the automata's errors and the plan's
result or failure.

The driven path is the run's ``robot-path`` trace (pose samples taken while the robot
drove), drawn as a line; a run without a trace shows its navigation end poses as markers
with no line between them (the robot drove around the furniture, not straight between
them), as ``roll world show --run`` does. Every run's path chart lies on the world's own
map: the world's drawer (matplotlib) draws its plain map once per world per report, with
no axes or margins so that its pixels span its metric extents exactly, and each path
chart carries it as a plotly layout image (a relative file, ``assets/map-<world>.png``)
placed at those extents. So every run is drawn on the map, at the cost of one map a world.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.report.shared import run_page_ids, run_status, runs_of

if TYPE_CHECKING:
    from roll_cli.report.context import ReportContext
    from roll_cli.report.data import Activation, RunData, TaskRow
    from roll_cli.store import RunRow

#: Runs per page of the run list.
LIST_PAGE = 200
#: Tasks shown in a run's tree (a larger tree is cut, with a note); the timeline shows all.
TREE_LIMIT = 3000
#: Colours of task bars by status.
STATUS_COLOURS = {"succeeded": "#4c8bd6", "failed": "#d64c4c", "cancelled": "#c9a227", "running": "#9a9a9a"}
#: Colour of automaton activations by outcome.
OUTCOME_COLOURS = {"succeeded": "#3c9a5f", "failed": "#d64c4c", "cancelled": "#c9a227", "running": "#9a9a9a"}

DRIVEN_LABEL = "driven path (robot-path trace)"
ENDS_LABEL = "navigation end poses (no trace: not the path driven)"


@dataclass(slots=True)
class Node:
    """A task with its children, for the tree."""

    task: TaskRow
    children: list[Node] = field(default_factory=list)

    @property
    def failed(self) -> bool:
        """The task failed."""
        return self.task.status == "failed"


def task_tree(tasks: Sequence[TaskRow], limit: int = TREE_LIMIT) -> tuple[list[Node], int]:
    """The roots of a run's task tree (children in task-id order), at most ``limit``
    tasks, and how many were left out. Linear in the tasks."""
    nodes: dict[int, Node] = {}
    roots: list[Node] = []
    shown = 0
    for t in tasks:  # by task id: a parent's id is smaller than its children's
        if shown >= limit:
            break
        n = Node(t)
        parent = nodes.get(t.parent_id) if t.parent_id is not None else None
        if t.parent_id is not None and parent is None:
            roots.append(n)  # its parent was cut or is not stored: shown at the top
        elif parent is not None:
            parent.children.append(n)
        else:
            roots.append(n)
        nodes[t.task_id] = n
        shown += 1
    return roots, len(tasks) - shown


def tree_events(roots: Sequence[Node], open_all: bool = False) -> list[tuple[str, Node | None, bool]]:
    """The tree as a flat list for the template: ``("open", node, expanded)`` (a node with
    children), ``("leaf", node, False)`` and ``("close", None, False)``, in document order.
    A node is expanded when ``open_all``, when it is one of the top two levels, or when a
    task below it failed (so every failure is in sight). A loop over this list renders a
    tree of thousands of tasks without a recursive macro (fast, and no recursion limit)."""
    failing: set[int] = set()
    post: list[Node] = []
    stack = list(roots)
    while stack:  # children before parents (reversed pre-order), to mark the failing subtrees
        n = stack.pop()
        post.append(n)
        stack.extend(n.children)
    for n in reversed(post):
        if n.failed or any(id(c) in failing for c in n.children):
            failing.add(id(n))
    out: list[tuple[str, Node | None, bool]] = []
    todo: list[tuple[Node, int]] = [(n, 0) for n in reversed(roots)]
    closes: list[int] = []  # the depth of each open node, innermost last
    while todo:
        n, depth = todo.pop()
        while closes and closes[-1] >= depth:
            closes.pop()
            out.append(("close", None, False))
        if n.children:
            expanded = open_all or depth < 2 or any(id(c) in failing for c in n.children)
            out.append(("open", n, expanded))
            closes.append(depth)
            todo.extend((c, depth + 1) for c in reversed(n.children))
        else:
            out.append(("leaf", n, False))
    out.extend(("close", None, False) for _ in closes)
    return out


def tree_html(events: Sequence[tuple[str, Node | None, bool]]) -> Any:
    """The task tree's HTML from :func:`tree_events` (``<details class="roll-node">`` per
    task with children, a ``div.roll-leaf`` per leaf), every stranger's text escaped.

    Written here rather than as a template loop: a run page of a large store has thousands
    of tasks, and this is about five times faster than the same loop in jinja2 (the report's
    largest cost after the data; decision in docs/report.md)."""
    import markupsafe

    from roll_cli.report.context import format_seconds

    esc = markupsafe.escape
    out: list[str] = []
    add = out.append
    for ev, n, expanded in events:
        if ev == "close" or n is None:
            add("</details>\n")
            continue
        t = n.task
        attrs = f'data-path="{esc(t.path)}" data-task="{int(t.task_id)}" data-status="{esc(t.status)}"'
        head = []
        if t.kind != t.name:
            head.append(f'<span class="kind">{esc(t.kind)}</span>')
        cls = ' class="failed"' if t.status == "failed" else ""
        head.append(f"<span{cls}>{esc(t.label or t.name)}</span>")
        if t.label and t.label != t.name:
            head.append(f' <span class="muted">({esc(t.name)})</span>')
        if t.t_end is not None:
            d = t.t_end - t.t_begin
            head.append(f'<span class="dur" data-value="{d}">{esc(format_seconds(d))}</span>')
        else:
            head.append('<span class="dur">never ended</span>')
        if t.status != "succeeded":
            head.append(f' <span class="status-{esc(t.status)}">{esc(t.status)}</span>')
        if t.failure_class or t.failure_message:
            why = esc(t.failure_class or "") + (f": {esc(t.failure_message)}" if t.failure_message else "")
            head.append(f'<span class="why">{why}</span>')
        if ev == "open":
            add(f'<details class="roll-node" {attrs}{" open" if expanded else ""}><summary>{"".join(head)}</summary>\n')
        else:
            add(f'<div class="leaf roll-leaf" {attrs}>{"".join(head)}</div>\n')
    return markupsafe.Markup("".join(out))


#: A tree of at most this many tasks is shown fully expanded.
OPEN_ALL = 80


def _depths(tasks: Sequence[TaskRow]) -> dict[int, int]:
    depth: dict[int, int] = {}
    for t in tasks:
        depth[t.task_id] = depth.get(t.parent_id, -1) + 1 if t.parent_id is not None else 0
    return depth


def _end(t_end: float | None, t_begin: float, run_end: float) -> tuple[float, bool]:
    """A bar's end: its own, or the run's end for one that never ended (marked open)."""
    if t_end is None:
        return max(run_end, t_begin), True
    return t_end, False


def _label(t: TaskRow) -> str:
    return t.label or t.name


def timeline(data: RunData) -> dict[str, Any]:
    """The run's timeline: the trace ``tasks`` (one bar per stored task, lane = depth in
    the tree) and one trace per automaton (its activations in its own lane)."""
    run = data.run
    tasks = data.tasks
    run_end = run.sim_time if run.sim_time is not None else max(
        [t.t_end or t.t_begin for t in tasks] + [a.t_end or a.t_begin for a in data.activations] + [0.0])
    depth = _depths(tasks)
    levels = max(depth.values(), default=-1) + 1
    task_lanes = [f"tasks · level {d}" for d in range(levels)]
    xs, bases, ys, colours, texts, hovers = [], [], [], [], [], []
    edges, edge_w = [], []
    for t in tasks:
        end, open_ = _end(t.t_end, t.t_begin, run_end)
        bases.append(t.t_begin)
        xs.append(end - t.t_begin)
        ys.append(task_lanes[depth[t.task_id]])
        colour = STATUS_COLOURS.get(t.status, "#9a9a9a")
        colours.append(colour)
        instant = end - t.t_begin <= 0.0  # an instant (let, set, a fail at once): drawn as its edge
        edges.append(colour if instant else "#ffffff")
        edge_w.append(2.0 if instant else 0.5)
        texts.append(_label(t))
        dur = "still running when the run ended" if open_ else f"{end - t.t_begin:.3f} s"
        why = f"<br>{t.failure_class}: {t.failure_message}" if t.failure_class or t.failure_message else ""
        hovers.append(f"{t.kind} {_label(t)}<br>{t.path}<br>{t.t_begin:.3f} s → {end:.3f} s ({dur})<br>"
                      f"{t.status}{why}")
    data_: list[dict[str, Any]] = [{
        "type": "bar", "orientation": "h", "name": "tasks", "base": bases, "x": xs, "y": ys,
        "marker": {"color": colours, "line": {"color": edges, "width": edge_w}},
        "text": texts, "textposition": "inside", "insidetextanchor": "start", "textangle": 0,
        "hovertext": hovers, "hoverinfo": "text", "showlegend": True}]
    by_automaton: dict[str, list[Activation]] = {}
    for a in data.activations:
        by_automaton.setdefault(a.automaton, []).append(a)
    lanes = list(task_lanes)
    for name, acts in sorted(by_automaton.items()):
        lane = f"⚙ {name}"
        lanes.append(lane)
        b, w, c, h = [], [], [], []
        for a in acts:
            end, open_ = _end(a.t_end, a.t_begin, run_end)
            b.append(a.t_begin)
            w.append(end - a.t_begin)
            c.append(OUTCOME_COLOURS.get(a.outcome, "#9a9a9a"))
            note = " (cut off)" if open_ else ""
            h.append(f"{name} #{a.id}<br>{a.t_begin:.3f} s → {end:.3f} s{note}<br>{a.outcome}"
                     + (f" ({a.failure_class})" if a.failure_class else ""))
        data_.append({"type": "bar", "orientation": "h", "name": name, "base": b, "x": w, "y": [lane] * len(acts),
                      "marker": {"color": c, "opacity": 0.85}, "hovertext": h, "hoverinfo": "text",
                      "showlegend": False})
    height = 120 + 34 * max(1, len(lanes))
    layout = {"barmode": "overlay", "bargap": 0.15, "height": height,
              "title": {"text": "Timeline (simulated seconds)" if run_end > 0 else
                        "Timeline: the run ended at 0 s (every task was instantaneous)"},
              "xaxis": {"title": {"text": "simulated time [s]"}, "range": [0, run_end * 1.01 if run_end > 0 else 1.0]},
              "yaxis": {"type": "category", "categoryorder": "array", "categoryarray": lanes,
                        "autorange": "reversed", "automargin": True},
              "uniformtext": {"mode": "hide", "minsize": 9},
              "margin": {"l": 160, "r": 20, "t": 40, "b": 50},
              "legend": {"orientation": "h", "y": -0.2}}
    return {"data": data_, "layout": layout}


def navigation_ends(results: Sequence[tuple[int, Any]]) -> list[tuple[float, float]]:
    """The (x, y) each ``navigate`` task ended at, from their (task id, result) (what is
    known of a run's way without a trace; not the path driven)."""
    from roll_cli.expr.stdlib import as_pose

    out: list[tuple[float, float]] = []
    for _tid, result in results:
        if result is not None:
            try:
                p = as_pose(result)
            except Exception:  # a result that is no pose (a failed navigation)
                continue
            out.append((p.x, p.y))
    return out


def path_chart(data: RunData, ends: list[tuple[float, float]], background: MapImage | None = None,
               root: str = "") -> dict[str, Any]:
    """The driven path (a line through the trace's samples) or, without a trace, the
    navigation end poses (markers only), in metres with equal axes, over the world's map
    (``background``, a layout image at the world's extents) when it can be drawn."""
    traces: list[dict[str, Any]] = []
    if data.path:
        xs, ys = zip(*data.path, strict=True)
        traces.append({"type": "scatter", "mode": "lines", "name": DRIVEN_LABEL, "x": list(xs), "y": list(ys),
                       "line": {"color": "#d62728", "width": 2}})
        traces.append({"type": "scatter", "mode": "markers", "name": "start", "x": [xs[0]], "y": [ys[0]],
                       "marker": {"symbol": "diamond", "size": 9, "color": "#d62728"}})
        traces.append({"type": "scatter", "mode": "markers", "name": "end", "x": [xs[-1]], "y": [ys[-1]],
                       "marker": {"symbol": "square", "size": 8, "color": "#222222"}})
    elif ends:
        xs, ys = zip(*ends, strict=True)
        traces.append({"type": "scatter", "mode": "markers+text", "name": ENDS_LABEL, "x": list(xs), "y": list(ys),
                       "text": [str(i) for i in range(1, len(ends) + 1)], "textposition": "top right",
                       "marker": {"symbol": "x", "size": 9, "color": "darkorange"}})
    layout: dict[str, Any] = {
        "title": {"text": "Where the robot drove" if data.path else "Navigation end poses"},
        "xaxis": {"title": {"text": "x [m]"}, "zeroline": False},
        "yaxis": {"title": {"text": "y [m]"}, "scaleanchor": "x", "scaleratio": 1, "zeroline": False},
        "legend": {"orientation": "h", "y": -0.2}}
    if background is not None:
        # plotly's autorange ignores layout images: span the map and every point drawn
        pts = data.path or ends
        xs_all = [background.x0, background.x1, *(x for x, _y in pts)]
        ys_all = [background.y0, background.y1, *(y for _x, y in pts)]
        layout["images"] = [background.layout_image(root)]
        layout["xaxis"].update(range=[min(xs_all), max(xs_all)], showgrid=False, constrain="domain")
        layout["yaxis"].update(range=[min(ys_all), max(ys_all)], showgrid=False, constrain="domain")
        layout["plot_bgcolor"] = "#ffffff"
    return {"data": traces, "layout": layout}


@dataclass(frozen=True, slots=True)
class MapImage:
    """A world's plain map (no run on it) as a report asset, and the metric extents its
    pixels span exactly: pixel (0, 0) is the corner (``x0``, ``y1``), the last pixel the
    corner (``x1``, ``y0``), so it can lie under a run's path chart in metres."""

    rel: str
    x0: float
    x1: float
    y0: float
    y1: float

    def layout_image(self, root: str) -> dict[str, Any]:
        """The plotly layout image (``layout.images``) that puts the map at its extents
        under the chart's traces; ``root`` is the page's prefix back to the report root."""
        return {"source": f"{root}{self.rel}", "xref": "x", "yref": "y", "x": self.x0, "y": self.y1,
                "sizex": self.x1 - self.x0, "sizey": self.y1 - self.y0, "sizing": "stretch",
                "xanchor": "left", "yanchor": "top", "layer": "below", "opacity": 1.0}


#: Pixels a metre of the background map (at 100 dpi: the scale of ``roll world show``).
MAP_PX_PER_M = 130


def plain_map_png(fig: Any) -> tuple[bytes, tuple[float, float, float, float]]:
    """A world's map figure (the world's own drawer, no run on it) as a PNG whose pixels
    span its axes limits exactly (axis, title and legend off, no margins, square pixels),
    and those limits ``(x0, x1, y0, y1)`` in metres."""
    import io

    ax = fig.axes[0]
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    legend = ax.get_legend()
    if legend is not None:
        legend.remove()
    ax.set_title("")
    ax.set_axis_off()
    ax.set_aspect("auto")
    ax.set_position((0.0, 0.0, 1.0, 1.0))
    dpi = 100
    fig.set_size_inches((x1 - x0) * MAP_PX_PER_M / dpi, (y1 - y0) * MAP_PX_PER_M / dpi)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white")
    return buf.getvalue(), (float(x0), float(x1), float(y0), float(y1))


class Maps:
    """The worlds' plain maps, drawn once per world (found through the registry, as
    ``roll world show --run`` finds a stored run's world, and drawn by the world's own
    drawer), to lie under every run's path chart."""

    def __init__(self) -> None:
        self._images: dict[str, MapImage | None] = {}
        self.notes: dict[str, str] = {}

    def _figure(self, world: str) -> Any:
        """The matplotlib figure of ``world``'s plain map, ``None`` when it cannot be drawn
        (with a note why)."""
        from roll_cli.core.errors import RollError
        from roll_cli.world.builtin import KitchenFactory, ToyFactory
        from roll_cli.world.registry import WorldRegistry

        try:
            registry = WorldRegistry()
            if world in registry.names() and not registry.has_layouts(world):
                name = world
            else:
                found = registry.layouts_named(world)
                if len(found) != 1:
                    self.notes[world] = (f"world {world!r} is not one of the layouts shipped with roll"
                                         if not found else f"world {world!r} is defined by several layout files")
                    return None
                name = str(found[0])
            key, _layout = registry.resolve(name)
            factory = registry.factory(key)
            source = registry.map_of(name)
            if isinstance(factory, KitchenFactory):
                from roll_cli.world.kitchen.layout import load_layout
                from roll_cli.world.kitchen.render import draw_map

                return draw_map(load_layout(source.file))
            if isinstance(factory, ToyFactory):
                from roll_cli.world.kitchen.render import draw_toy_map
                from roll_cli.world.toy import ToyWorld

                return draw_toy_map(ToyWorld())
            self.notes[world] = (f"world {world!r} is drawn by its own package, whose map has no known extents "
                                 f"(roll world show --run draws it)")
            return None
        except RollError as exc:
            self.notes[world] = str(exc)
            return None

    def image(self, ctx: ReportContext, world: str) -> MapImage | None:
        """The world's plain map (``assets/map-<world>.png``, drawn once per report) and
        its extents; ``None`` when it cannot be drawn."""
        from roll_cli.report.context import slug

        if world not in self._images:
            fig = self._figure(world)
            if fig is None:
                self._images[world] = None
            else:
                png, (x0, x1, y0, y1) = plain_map_png(fig)
                rel = f"assets/map-{slug(world, 'w')}.png"
                ctx.asset(rel, png)
                self._images[world] = MapImage(rel, x0, x1, y0, y1)
        return self._images[world]


def _json_text(value: Any) -> str:
    from roll_cli.core.values import strict_json

    return strict_json(value, indent=2)


class RunsPage:
    """``runs.html`` (the list, paginated) and ``runs/<id>.html``."""

    name = "runs"
    title = "Runs"

    def available(self, ctx: ReportContext) -> bool:
        """Always (an empty store lists no runs)."""
        return True

    def write(self, ctx: ReportContext) -> list[Path]:
        """Write the run list and a page per run."""
        from roll_cli.report.data import iter_run_data

        runs = runs_of(ctx)
        pages = run_page_ids(ctx)
        written = self._lists(ctx, runs, pages)
        maps = Maps()
        chosen = [r for r in runs if r.id in pages]
        n_tasks = n_acts = 0
        for data in iter_run_data(ctx.store, chosen):
            written.append(self._run_page(ctx, data, maps))
            n_tasks += len(data.tasks)
            n_acts += len(data.activations)
        ctx.cache.setdefault("counts", {}).update({"run_pages": len(chosen), "tasks_shown": n_tasks})
        return written

    def _lists(self, ctx: ReportContext, runs: list[RunRow], pages: set[int]) -> list[Path]:
        n_pages = max(1, math.ceil(len(runs) / LIST_PAGE))
        out = []
        for k in range(n_pages):
            rel = "runs.html" if k == 0 else f"runs-{k + 1}.html"
            pager = [("runs.html" if j == 0 else f"runs-{j + 1}.html", j + 1) for j in range(n_pages)]
            out.append(ctx.render("runs.html.j2", rel, rows=runs[k * LIST_PAGE:(k + 1) * LIST_PAGE], pages=pages,
                                  run_status=run_status, total=len(runs), page_no=k + 1, pager=pager,
                                  first=k * LIST_PAGE + 1, table_name="runs", limited=len(pages) < len(runs)))
        return out

    def _run_page(self, ctx: ReportContext, data: RunData, maps: Maps) -> Path:
        run = data.run
        roots, cut = task_tree(data.tasks)
        ends = [] if data.path else navigation_ends(data.nav_results)
        background = maps.image(ctx, run.world) if (data.path or ends) else None
        timeline_chart = ctx.chart(timeline(data), f"timeline-{run.id}") if data.tasks or data.activations else None
        path = ctx.chart(path_chart(data, ends, background, "../"), f"path-{run.id}", height=560) \
            if (data.path or ends) else None
        counts: dict[str, int] = {}
        for a in data.activations:
            counts[a.automaton] = counts.get(a.automaton, 0) + 1
        failed = [t for t in data.tasks if t.status == "failed"]
        return ctx.render("run.html.j2", f"runs/{run.id}.html", run=run, status=run_status(run), roots=roots,
                          tree=tree_html(tree_events(roots, open_all=len(data.tasks) <= OPEN_ALL)),
                          open_all=len(data.tasks) <= OPEN_ALL,
                          cut=cut, n_tasks=len(data.tasks), timeline=timeline_chart, path_chart=path,
                          on_map=background is not None, map_note=maps.notes.get(run.world),
                          path_points=len(data.path), ends=len(ends), counts=sorted(counts.items()), failed=failed,
                          models=data.models, result_text=None if run.result is None else _json_text(run.result),
                          args_text=_json_text(run.args) if run.args else None)


PAGE = RunsPage()
