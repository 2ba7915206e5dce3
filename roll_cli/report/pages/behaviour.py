"""The Behaviour page (``behaviour.html``): the behaviour models (PHHA) of the store's
automata, predicted against observed distributions, and the learning agenda's findings
with their evidence and generated experience specs.

Neither is stored: ``roll model`` writes a model to a file the user names and ``roll
agenda`` prints (or writes spec files). Both are pure functions of the store, so the
page computes them from it, as those commands would with their defaults: one model per
root automaton, learnt from the activations of its newest spec version (``roll model
--automaton A``), and the agenda of every finished run (``roll agenda``, min count 5,
alpha 0.05, Benjamini-Hochberg). The activations are read without their data values
(a model without conditions needs only the tree, the times and the outcomes).

The picture of a PHHA is a state diagram per node with child modes, drawn with
matplotlib as SVG (START, the modes, END; edges labelled with transition probabilities
and counts); Graphviz (what ``roll model`` uses for its PNG) is not a Python package and
is not installed everywhere.
"""

from __future__ import annotations

import io
import math
import re
from collections import defaultdict
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

if TYPE_CHECKING:
    from roll_cli.behaviour import Activation, Agenda, Finding
    from roll_cli.report.context import ReportContext
    from roll_cli.store import ExperienceStore
    from roll_cli.store.rows import RunRow

#: Simulated activations per predicted distribution, and how durations are drawn
#: (``fitted``: from each node's fitted family, so a leaf's prediction is not merely its
#: observations resampled).
SIMULATIONS = 2000
SAMPLER = "fitted"
#: The agenda's settings (``roll agenda``'s defaults).
MIN_COUNT = 5
ALPHA = 0.05
CORRECTION = "bh"
#: Most modes one diagram draws (more are listed in the node's table only).
MAX_DIAGRAM_MODES = 24
_ID = re.compile(r"[^A-Za-z0-9_-]+")


def file_id(name: str, taken: set[str]) -> str:
    """A file and HTML id stem for ``name`` (letters, digits, ``-``, ``_``; starting with a
    letter), unique among ``taken`` (which it joins)."""
    base = "b-" + (_ID.sub("-", name).strip("-")[:60] or "x")
    s, i = base, 2
    while s in taken:
        s, i = f"{base}-{i}", i + 1
    taken.add(s)
    return s


# ------------------------------------------------------------------------ reading

def root_automata(store: ExperienceStore) -> list[str]:
    """The automata with root activations (no parent), by name (one query)."""
    import sqlalchemy as sa

    from roll_cli.store.schema import experiences

    e = experiences.c
    with store.reading() as conn:  # the store's read transaction, as roll_cli.report.data reads
        names = conn.execute(sa.select(e.automaton).where(e.parent_id.is_(None)).distinct()).scalars().all()
    return sorted(str(n) for n in names)


def activation_trees(store: ExperienceStore, automaton: str) -> tuple[str | None, list[Activation]]:
    """The root activations of ``automaton`` of its newest spec version (the spec of its
    newest activation, as ``roll model`` picks it), each with its descendants, without
    data values; and that spec version. Three queries."""
    import sqlalchemy as sa

    from roll_cli.behaviour import Activation
    from roll_cli.store.schema import experiences, specs

    e = experiences.c
    join = experiences.join(specs, e.spec_id == specs.c.id)
    with store.reading() as conn:
        spec_hash = conn.execute(sa.select(specs.c.content_hash).select_from(join)
                                 .where(e.automaton == automaton, e.parent_id.is_(None))
                                 .order_by(e.id.desc()).limit(1)).scalar()
        if spec_hash is None:
            return None, []
        spec_ids = [int(i) for i in conn.execute(sa.select(specs.c.id).where(specs.c.content_hash == spec_hash))
                    .scalars()]
        rows = conn.execute(sa.select(e.id, e.parent_id, e.automaton, e.run_id, e.t_begin, e.t_end, e.outcome,
                                      e.failure_class).where(e.spec_id.in_(spec_ids)).order_by(e.id)).all()
    prefix = automaton + "/"
    kids: dict[int, list[Any]] = defaultdict(list)
    mine = [r for r in rows if r.automaton == automaton or str(r.automaton).startswith(prefix)]
    for r in mine:
        if r.parent_id is not None:
            kids[int(r.parent_id)].append(r)
    built: dict[int, Activation] = {}
    for r in reversed(mine):  # children have larger ids than their parents: leaves first, no deep recursion
        built[int(r.id)] = Activation(
            automaton=str(r.automaton), t_begin=float(r.t_begin), t_end=None if r.t_end is None else float(r.t_end),
            outcome=str(r.outcome), failure_class=r.failure_class,
            children=tuple(built[int(c.id)] for c in kids.get(int(r.id), ()) if int(c.id) in built),
            id=int(r.id), run_id=int(r.run_id))
    roots = [built[int(r.id)] for r in mine if r.parent_id is None and r.automaton == automaton]
    return str(spec_hash), roots


# ------------------------------------------------------------------------ models

@dataclass
class NodeView:
    """One node of a PHHA, as the page shows it."""

    path: str
    name: str
    depth: int
    n: int
    cut_off: int
    failure_rate: float
    outcomes: list[tuple[str, int, float]]
    duration: dict[str, Any]
    fit: str
    transitions: list[tuple[str, str, int, float]]
    children: list[NodeView] = field(default_factory=list)
    diagram: str | None = None  # the SVG's path relative to the report root

    @property
    def composite(self) -> bool:
        """Whether it has child modes."""
        return bool(self.transitions)


@dataclass
class Comparison:
    """A node's predicted (simulated) against its observed durations and outcomes."""

    path: str
    predicted: dict[str, Any]
    observed: dict[str, Any]
    calibration: dict[str, Any]
    predicted_durations: list[float]
    observed_durations: list[float]
    chain: str = ""
    chain_reason: str = ""
    #: ``node (outcome)`` whose rejected fit was replaced by the observed durations.
    fallbacks: list[str] = field(default_factory=list)


@dataclass
class ModelView:
    """One automaton's behaviour model."""

    automaton: str
    anchor: str
    spec_hash: str | None
    model: dict[str, Any]
    root: NodeView
    comparisons: list[Comparison]
    chain: str
    chain_reason: str
    json_file: str = ""
    mermaid_file: str = ""
    error: str = ""


def _node_views(model: Mapping[str, Any]) -> NodeView:
    from roll_cli.behaviour.model import fit_label

    nodes = model["nodes"]

    def view(path: str, depth: int) -> NodeView:
        nd = nodes[path]
        trans = [(src, dst, int(v["n"]), float(v["p"])) for src, dsts in (nd.get("transitions") or {}).items()
                 for dst, v in dsts.items()]
        return NodeView(path=path, name=path.rsplit("/", 1)[-1], depth=depth, n=int(nd["n"]),
                        cut_off=int(nd.get("cut_off", 0)), failure_rate=float(nd["failure_rate"]),
                        outcomes=[(k, int(v["n"]), float(v["p"])) for k, v in nd["outcomes"].items()],
                        duration={k: v for k, v in nd["duration"].items() if k != "samples"},
                        fit=fit_label(nd["duration"].get("fit")), transitions=trans,
                        children=[view(c, depth + 1) for c in nd.get("children") or []])

    return view(model["automaton"], 0)


def _walk(n: NodeView) -> list[NodeView]:
    out = [n]
    for c in n.children:
        out.extend(_walk(c))
    return out


def _comparison(model: Mapping[str, Any], path: str, seed: int) -> Comparison | None:
    """Simulate node ``path`` with the fitted sampler (each duration drawn from its
    fitted family; the observed durations where a fit is rejected) and the model's chain,
    and compare with what was observed there (in-sample: the model was learnt from these
    very activations)."""
    from roll_cli.behaviour import calibration, simulate
    from roll_cli.core.errors import RollError

    nd = model["nodes"][path]
    observed = [float(x) for x in nd["duration"].get("samples") or []]
    if not observed:
        return None
    try:
        pred = simulate(model, SIMULATIONS, seed=seed, node=path, sampler=SAMPLER)
    except RollError:
        return None
    cats = [k for k, v in nd["outcomes"].items() for _ in range(int(v["n"]))]
    cal = calibration(pred, observed, cats)
    return Comparison(path=path, predicted=cal["predicted"], observed=cal["observed"], calibration=cal,
                      predicted_durations=[float(x) for x in pred["durations"]], observed_durations=observed,
                      chain=str(pred["chain"]), chain_reason=str(pred["chain_reason"]),
                      fallbacks=[str(f) for f in pred.get("fit_fallbacks") or []])


def model_view(automaton: str, spec_hash: str | None, roots: Sequence[Activation], anchor: str) -> ModelView:
    """Learn the PHHA of ``automaton`` from its activations (``roll model``'s defaults)
    and compare each node's simulation with its observations."""
    from roll_cli.behaviour import learn_phha

    model = learn_phha(roots, automaton, spec_hash=spec_hash)
    root = _node_views(model)
    comparisons = [c for n in _walk(root) if (c := _comparison(model, n.path, seed=0)) is not None]
    top = next((c for c in comparisons if c.path == automaton), None)
    chain, reason = (top.chain, top.chain_reason) if top is not None else ("", "")
    return ModelView(automaton=automaton, anchor=anchor, spec_hash=spec_hash, model=model, root=root,
                     comparisons=comparisons, chain=chain, chain_reason=reason)


# ------------------------------------------------------------------------ the picture

def _mode_order(node: Mapping[str, Any]) -> list[str]:
    """A node's modes left to right: by their mean position in the observed sequences
    (else by the order the first-order chain reaches them from START)."""
    pos: dict[str, list[float]] = defaultdict(list)
    for seq in node.get("sequences") or []:
        k = len(seq["modes"])
        for i, m in enumerate(seq["modes"]):
            pos[m].extend([i / max(k, 1)] * int(seq["n"]))
    children = list(node.get("children") or [])
    if pos:
        return sorted(children, key=lambda c: (sum(pos[c]) / len(pos[c]) if pos.get(c) else 2.0, c))
    order: list[str] = []
    frontier = ["START"]
    trans = node.get("transitions") or {}
    while frontier:
        nxt: list[str] = []
        for s in frontier:
            for d in trans.get(s, {}):
                if d not in order and d != "END":
                    order.append(d)
                    nxt.append(d)
        frontier = nxt
    return order + [c for c in children if c not in order]


def phha_svg(model: Mapping[str, Any], path: str) -> str:
    """The state diagram of one node with child modes, as SVG: START, its modes left to
    right (each with its activations, failure rate and mean duration; a thick border for
    a mode with modes of its own), END; an edge per observed transition, labelled with its
    probability and count: forward edges between neighbours straight, other forward
    edges arcs above, backward edges arcs below, a mode's repeat a loop on top."""
    from matplotlib import rc_context
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    nodes = model["nodes"]
    node = nodes[path]
    modes = _mode_order(node)[:MAX_DIAGRAM_MODES]
    states = ["START", *modes, "END"]
    dx, bw, bh, tw = 3.0, 1.9, 1.1, 0.45  # spacing, box width and height, START/END half width
    x = {s: i * dx for i, s in enumerate(states)}
    idx = {s: i for i, s in enumerate(states)}
    fwd, back = "#2456a6", "#8a5a00"
    edges: list[tuple[tuple[float, float], tuple[float, float], float, str, tuple[float, float], str]] = []
    top, bottom = bh / 2 + 0.3, -bh / 2 - 0.3
    for src, dsts in (node.get("transitions") or {}).items():
        for dst, v in dsts.items():
            if src not in x or dst not in x:
                continue
            label = f"{float(v['p']):.2f} ({int(v['n'])})"
            if src == dst:  # a repeat: a loop over the box, its label to the right
                a, b = (x[src] - 0.3, bh / 2), (x[src] + 0.3, bh / 2)
                h = 0.5
                edges.append((a, b, -2 * h / 0.6, fwd, (x[src] + 0.6, bh / 2 + 0.25), label))
                top = max(top, bh / 2 + h + 0.4)
                continue
            span = idx[dst] - idx[src]
            if span == 1:
                a = (x[src] + (tw if src in ("START", "END") else bw / 2), 0.0)
                b = (x[dst] - (tw if dst in ("START", "END") else bw / 2), 0.0)
                edges.append((a, b, 0.0, fwd, ((a[0] + b[0]) / 2, 0.07), label))
                continue
            up = span > 0
            y0 = bh / 2 if up else -bh / 2
            if src in ("START", "END"):
                y0 = 0.25 if up else -0.25
            a = (x[src] + (0.65 if up else -0.65) * (0.5 if src in ("START", "END") else 1), y0)
            b = (x[dst] - (0.65 if up else -0.65) * (0.5 if dst in ("START", "END") else 1),
                 y0 if dst not in ("START", "END") else (0.25 if up else -0.25))
            h = min(0.9 + 0.35 * abs(span), 3.5)
            rad = -2 * h / abs(b[0] - a[0])
            apex = (a[1] + b[1]) / 2 + (h if up else -h)
            edges.append((a, b, rad, fwd if up else back, ((a[0] + b[0]) / 2, apex + (0.05 if up else -0.05)), label))
            top, bottom = max(top, apex + 0.45), min(bottom, apex - 0.45)
    left, right = -1.0, x["END"] + 1.0
    scale = 0.62  # inches per unit
    with rc_context({"svg.hashsalt": "roll-report", "font.size": 8}):
        fig = Figure(figsize=((right - left) * scale, (top - bottom) * scale))
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_xlim(left, right)
        ax.set_ylim(bottom, top)
        ax.axis("off")
        for s in states:
            if s in ("START", "END"):
                ax.add_patch(FancyBboxPatch((x[s] - tw, -0.25), 2 * tw, 0.5,
                                            boxstyle="round,pad=0.02,rounding_size=0.25",
                                            fc="#1d2330" if s == "START" else "white", ec="#1d2330", lw=1.4))
                ax.text(x[s], 0, s, ha="center", va="center", color="white" if s == "START" else "#1d2330",
                        fontsize=7)
                continue
            nd = nodes[s]
            d = nd["duration"]
            mean = f"{d['mean']:.2f} s" if d.get("n") else "-"
            fail = float(nd["failure_rate"])
            ax.add_patch(FancyBboxPatch((x[s] - bw / 2, -bh / 2), bw, bh, boxstyle="round,pad=0.02,rounding_size=0.12",
                                        fc="#fdecea" if fail > 0 else "#eef3fb", ec="#2456a6",
                                        lw=2.6 if nd.get("transitions") else 1.2))
            ax.text(x[s], 0.22, s.rsplit("/", 1)[-1][:22], ha="center", va="center", fontsize=8.5, weight="bold")
            ax.text(x[s], -0.2, f"n={nd['n']}  fail={fail:.2f}\nmean {mean}", ha="center", va="center",
                    fontsize=7, color="#5f6b7a")
        for a, b, rad, colour, (lx, ly), label in edges:
            ax.add_patch(FancyArrowPatch(a, b, connectionstyle=f"arc3,rad={rad:.4f}", arrowstyle="-|>",
                                         mutation_scale=10, color=colour, lw=1, shrinkA=0, shrinkB=0))
            loop = a[1] == b[1] and abs(b[0] - a[0]) < 1.0
            ax.text(lx, ly, label, ha="left" if loop else "center", va="bottom" if ly >= 0 else "top", fontsize=7,
                    color=colour)
        buf = io.StringIO()
        fig.savefig(buf, format="svg", metadata={"Date": None})
    return buf.getvalue()


# ------------------------------------------------------------------------ agenda

@dataclass
class FindingView:
    """One agenda finding, with its spec file."""

    finding: Finding
    label: str
    spec_file: str = ""

    @property
    def here(self) -> dict[str, Any]:
        """The tasks in the finding's context."""
        return dict(self.finding.evidence.get("context") or {})

    @property
    def elsewhere(self) -> dict[str, Any]:
        """The same task in the other contexts."""
        return dict(self.finding.evidence.get("other_contexts") or {})


class TaskLite(NamedTuple):
    """The fields of a task the agenda reads (:func:`roll_cli.behaviour.observations`)."""

    id: int
    parent_id: int | None
    path: str
    kind: str
    name: str
    args: Mapping[str, Any]
    status: str
    failure_class: str | None
    t_begin: float
    t_end: float | None


def task_trees(store: ExperienceStore, run_ids: Sequence[int], chunk: int = 200) -> Iterator[tuple[int, list[TaskLite]]]:
    """``(run id, its tasks by task id)`` of each run, read ``chunk`` runs a query, in
    the order given. Only the columns the agenda reads; a task's arguments (JSON text,
    the same few texts over and over in a store of repeated plans) are decoded once per
    distinct text."""
    import json

    import sqlalchemy as sa

    from roll_cli.store.schema import tasks

    c = tasks.c
    decoded: dict[str | None, Mapping[str, Any]] = {None: {}}
    for i in range(0, len(run_ids), chunk):
        part = [int(r) for r in run_ids[i:i + chunk]]
        by_run: dict[int, list[TaskLite]] = {r: [] for r in part}
        q = (sa.select(c.run_id, c.task_id, c.parent_id, c.path, c.kind, c.name, sa.type_coerce(c.args, sa.Text),
                       c.status, c.failure_class, c.t_begin, c.t_end)
             .where(c.run_id.in_(part)).order_by(c.run_id, c.task_id))
        with store.reading() as conn:  # the store's read transaction, as roll_cli.report.data reads
            for rid, tid, pid, path, kind, name, args, status, fc, tb, te in conn.execute(q):
                got = decoded.get(args)
                if got is None:
                    value = json.loads(args)
                    got = decoded[args] = value if isinstance(value, dict) else {}
                by_run[int(rid)].append(TaskLite(int(tid), None if pid is None else int(pid), path, kind, name, got,
                                                 status, fc, float(tb), None if te is None else float(te)))
        for r in part:
            yield r, by_run[r]


@dataclass
class AgendaView:
    """The learning agenda of the store's runs."""

    agenda: Agenda | None
    findings: list[FindingView]
    runs_considered: int
    copies: int
    reason: str = ""


def agenda_view(store: ExperienceStore, runs: Sequence[RunRow]) -> AgendaView:
    """The agenda of the store's finished runs that still have their task trees, one run
    of each group of identical runs (``roll agenda``'s rule and defaults)."""
    from roll_cli.behaviour import analyse, observations
    from roll_cli.behaviour.agenda import distinct_runs

    done = [r for r in runs if r.complete and r.tasks_dropped is None]
    if not done:
        return AgendaView(None, [], 0, 0, "the store holds no finished run with its task tree")
    kept, copies = distinct_runs(done)
    obs = observations(task_trees(store, [r.id for r in kept]))
    agenda = analyse(obs, min_count=MIN_COUNT, alpha=ALPHA, correction=CORRECTION)
    agenda.identical_runs = copies
    found = [FindingView(f, f"{f.rank}. {f.task} in {f.context}") for f in agenda.findings]
    return AgendaView(agenda, found, len(kept), sum(len(v) for v in copies.values()))


def _evidence_figure(findings: Sequence[FindingView], measure: str) -> dict[str, Any]:
    """Failure rate (``failure_rate``) or median duration of the succeeded tasks
    (``median_duration``) in each finding's context against the other contexts (short
    labels ``#rank task``; the context and the counts in the hover)."""
    labels = [f"#{f.finding.rank} {f.finding.task}" for f in findings]
    here = [f.here.get(measure) for f in findings]
    other = [f.elsewhere.get(measure) for f in findings]
    ctx_here = [f"{f.finding.context}: {f.here.get('n', 0)} tasks" for f in findings]
    ctx_other = [f"other contexts: {f.elsewhere.get('n', 0)} tasks" for f in findings]
    what = "failure rate" if measure == "failure_rate" else "median duration of the succeeded tasks [s]"
    return {"data": [
        {"type": "bar", "name": "in the context", "x": labels, "y": here, "customdata": ctx_here,
         "marker": {"color": "#b3261e"}, "hovertemplate": "%{x} in %{customdata}: %{y:.3g}<extra></extra>"},
        {"type": "bar", "name": "in the other contexts", "x": labels, "y": other, "customdata": ctx_other,
         "marker": {"color": "#7f8fa6"}, "hovertemplate": "%{x}, %{customdata}: %{y:.3g}<extra></extra>"}],
        "layout": {"barmode": "group", "title": {"text": what, "font": {"size": 14}},
                   "yaxis": {"rangemode": "tozero"}, "xaxis": {"automargin": True, "tickangle": -30},
                   "legend": {"orientation": "h", "y": -0.3}}}


#: Most points of one empirical distribution function drawn (quantiles beyond that).
ECDF_POINTS = 400


def ecdf(xs: Sequence[float], most: int = ECDF_POINTS) -> tuple[list[float], list[float]]:
    """The empirical distribution function of ``xs`` as step points ``(x, share <= x)``;
    with more than ``most`` values, at ``most`` evenly spaced ranks (the last kept)."""
    v = sorted(xs)
    n = len(v)
    if n == 0:
        return [], []
    ranks = range(n) if n <= most else sorted({round(k * (n - 1) / (most - 1)) for k in range(most)})
    return [v[r] for r in ranks], [(r + 1) / n for r in ranks]


def _comparison_figure(m: ModelView, c: Comparison) -> dict[str, Any]:
    """Observed against predicted durations of one node, as empirical distribution
    functions (readable with a handful of observations as with thousands)."""
    ox, oy = ecdf(c.observed_durations)
    px, py = ecdf(c.predicted_durations)
    return {"data": [
        {"type": "scatter", "mode": "lines", "line": {"shape": "hv", "color": "#e07b00", "width": 2},
         "name": f"predicted ({len(c.predicted_durations)} simulated)", "x": px, "y": py,
         "hovertemplate": "predicted: %{y:.0%} ≤ %{x:.3g} s<extra></extra>"},
        {"type": "scatter", "mode": "lines+markers" if len(ox) <= 60 else "lines",
         "line": {"shape": "hv", "color": "#2456a6", "width": 2}, "marker": {"size": 5},
         "name": f"observed ({len(c.observed_durations)})", "x": ox, "y": oy,
         "hovertemplate": "observed: %{y:.0%} ≤ %{x:.3g} s<extra></extra>"}],
        "layout": {"title": {"text": f"{c.path}: duration", "font": {"size": 13}},
                   "xaxis": {"title": {"text": "duration [s]"}},
                   "yaxis": {"title": {"text": "share of activations ≤ duration"}, "range": [0, 1.02],
                             "tickformat": ".0%"},
                   "legend": {"orientation": "h", "y": -0.3}}}


# ------------------------------------------------------------------------ page

@dataclass
class BehaviourData:
    """Everything the page shows."""

    models: list[ModelView]
    agenda: AgendaView


def behaviour_data(store: ExperienceStore, runs: Sequence[RunRow]) -> BehaviourData:
    """Learn a model per root automaton and the agenda (see the module doc)."""
    from roll_cli.core.errors import RollError

    taken: set[str] = set()
    models: list[ModelView] = []
    for a in root_automata(store):
        spec_hash, roots = activation_trees(store, a)
        if not roots:
            continue
        try:
            models.append(model_view(a, spec_hash, roots, file_id(a, taken)))
        except RollError as exc:  # e.g. every activation cut off: said on the page, not a failed report
            models.append(ModelView(automaton=a, anchor=file_id(a, taken), spec_hash=spec_hash, model={},
                                    root=NodeView(a, a, 0, len(roots), 0, math.nan, [], {}, "", []),
                                    comparisons=[], chain="", chain_reason="", error=exc.message))
    return BehaviourData(models=models, agenda=agenda_view(store, runs))


class BehaviourPage:
    """``behaviour.html``."""

    name = "behaviour"
    title = "Behaviour"

    def available(self, ctx: ReportContext) -> bool:
        """Whether the store holds a run (the agenda) or an activation (the models)."""
        from roll_cli.report.shared import runs_of

        return bool(runs_of(ctx))

    def write(self, ctx: ReportContext) -> list[Path]:
        """Write ``behaviour.html`` and its files under ``behaviour/``."""
        from roll_cli.behaviour import to_mermaid
        from roll_cli.core.values import strict_json
        from roll_cli.report.shared import runs_of

        data = behaviour_data(ctx.store, runs_of(ctx))
        written: list[Path] = []
        charts: dict[str, Any] = {}
        for m in data.models:
            if m.error:
                continue
            m.json_file = ctx.rel(ctx.asset(f"behaviour/{m.anchor}.phha.json", strict_json(m.model, indent=1) + "\n"))
            m.mermaid_file = ctx.rel(ctx.asset(f"behaviour/{m.anchor}.mmd", to_mermaid(m.model)))
            written += [ctx.out / m.json_file, ctx.out / m.mermaid_file]
            for i, n in enumerate(x for x in _walk(m.root) if x.composite):
                svg = ctx.asset(f"behaviour/{m.anchor}-{i}.svg", phha_svg(m.model, n.path))
                n.diagram = ctx.rel(svg)
                written.append(svg)
            for j, c in enumerate(m.comparisons):
                charts[f"{m.anchor}:{c.path}"] = ctx.chart(_comparison_figure(m, c), f"{m.anchor}-cmp-{j}",
                                                           height=300)
        for f in data.agenda.findings:
            stem = _ID.sub("-", f.finding.spec_name).strip("-")[:80] or "spec"
            p = ctx.asset(f"behaviour/agenda/{f.finding.rank:02d}-{stem}.yaml", f.finding.spec_text)
            f.spec_file = ctx.rel(p)
            written.append(p)
        evidence = {}
        if data.agenda.findings:
            evidence = {"failure": ctx.chart(_evidence_figure(data.agenda.findings, "failure_rate"), "agenda-failure",
                                             height=340),
                        "duration": ctx.chart(_evidence_figure(data.agenda.findings, "median_duration"),
                                              "agenda-duration", height=340)}
        written.append(ctx.render("behaviour.html.j2", "behaviour.html", data=data, charts=charts, evidence=evidence,
                                  walk=_walk, simulations=SIMULATIONS, sampler=SAMPLER, min_count=MIN_COUNT, alpha=ALPHA,
                                  correction=CORRECTION))
        return written


PAGE = BehaviourPage()
