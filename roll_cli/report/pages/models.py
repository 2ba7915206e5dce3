"""The Models page (``models.html``): each learning problem's version history (training
rows, cross-validated error, lineage, the pinned version), how its error moved over
the versions, and the stored evaluations over time per predictor (Figure 7 for any
learning problem), with a visible warning where an evaluation ran on training runs.

Which evaluations ran on training runs. ``roll evaluate`` refuses to score a model on
a run that repeats one of its training runs (same plan, world, seed and arguments: the
simulation is deterministic) unless ``--allow-training-runs`` is given, and stores what
it found in the evaluation's ``meta`` (``held_out``, ``repeated_training_runs``,
``unchecked``). The page shows that, and checks again from the store itself: the
training runs of a scored version are the runs of its ``trained_on`` experiences
(:meth:`~roll_cli.store.ExperienceStore.runs_of_experiences`), compared with the
evaluation's run. So an evaluation stored before the flag existed, or by other code, is
caught as well; one whose training runs cannot be known (experiences pruned, a version
deleted, no ``meta``) says so.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from roll_cli.evaluation import PredictorScore
    from roll_cli.report.context import ReportContext
    from roll_cli.store import ExperienceStore
    from roll_cli.store.rows import EvaluationRow, ModelRow, RunRow

#: Training runs named on a version's row before the rest are counted.
_RUNS_SHOWN = 12
#: Colliding runs named in one warning before the rest are counted.
_REPEATS_SHOWN = 5
_SLUG = re.compile(r"[^A-Za-z0-9_-]+")


def slug(name: str, taken: set[str]) -> str:
    """An HTML id (letters, digits, ``-``, ``_``; starting with a letter) for ``name``,
    unique among ``taken`` (which it joins)."""
    base = "m-" + (_SLUG.sub("-", name).strip("-")[:60] or "x")
    s, i = base, 2
    while s in taken:
        s, i = f"{base}-{i}", i + 1
    taken.add(s)
    return s


def ranges(ids: Sequence[int]) -> str:
    """Ids as ranges: ``1-3, 7``."""
    out: list[str] = []
    xs = sorted(set(ids))
    i = 0
    while i < len(xs):
        j = i
        while j + 1 < len(xs) and xs[j + 1] == xs[j] + 1:
            j += 1
        out.append(str(xs[i]) if j == i else f"{xs[i]}-{xs[j]}")
        i = j + 1
    return ", ".join(out)


@dataclass
class VersionView:
    """One stored model version.

    Attributes:
        version: Its number.
        created_at: When it was trained.
        kind: ``regression`` or ``classification``.
        n_train: Training rows (``metrics["n_train"]``, else the training ids).
        dropped: Rows dropped for a missing feature or target.
        mae, rmse, accuracy, folds: The cross-validated metrics it has.
        learner: The estimator class.
        spec_hash: The learning problem's version.
        code_hash: What its inputs mean.
        experience: The abstraction it learned from, and its version.
        lineage: The abstraction chain's versions, raw spec first.
        training_runs: The runs its training experiences come from.
        training_missing: Training experiences no longer in the store.
        n_experiences: Training experience ids stored.
        plans: Training runs per plan.
        pinned: Whether it is the pinned version.
        newest: Whether it is the newest.
    """

    version: int
    created_at: datetime
    kind: str
    n_train: int | None
    dropped: int | None
    mae: float | None
    rmse: float | None
    accuracy: float | None
    folds: int | None
    learner: str
    spec_hash: str
    code_hash: str
    experience: str
    experience_hash: str
    lineage: list[str]
    training_runs: list[int]
    training_missing: int
    n_experiences: int
    plans: dict[str, int]
    pinned: bool = False
    newest: bool = False
    #: The learning spec file it was trained from.
    spec_file: str = ""
    #: Runs whose plans called it, by how it was chosen (``pinned``, ``newest``, ``explicit``).
    used_by: dict[str, list[int]] = field(default_factory=dict)

    @property
    def used_text(self) -> str:
        """``3 runs (2 pinned, 1 newest): 4-6``."""
        ids = sorted({r for rs in self.used_by.values() for r in rs})
        if not ids:
            return ""
        how = ", ".join(f"{len(rs)} {k}" for k, rs in sorted(self.used_by.items()))
        shown = ranges(ids[:_RUNS_SHOWN]) + (f" and {len(ids) - _RUNS_SHOWN} more" if len(ids) > _RUNS_SHOWN else "")
        return f"{len(ids)} run{'s' if len(ids) != 1 else ''} ({how}): {shown}"

    @property
    def runs_text(self) -> str:
        """The training runs, the first few by id."""
        if not self.training_runs:
            return "—"
        shown = ranges(self.training_runs[:_RUNS_SHOWN])
        more = len(self.training_runs) - _RUNS_SHOWN
        return shown + (f" and {more} more" if more > 0 else "")


@dataclass
class EvaluationView:
    """One ``roll evaluate`` call: the evaluations it stored (one per run), together.

    Attributes:
        ids: The evaluation ids.
        name: The evaluation's name.
        created_at: When its first run was stored.
        plan: The plan it ran.
        seeds: Its seeds.
        runs: Its runs.
        models: Per predictor label, the (problem, version) it scored.
        baselines: Per label, the programmed function.
        n: Tasks compared.
        scores: Per predictor label, its error over all the call's tasks.
        repeats: Lines naming the runs that repeat a scored version's training runs.
        unknown: Why it cannot be known for a scored version.
        allowed: It was stored with ``--allow-training-runs``.
    """

    ids: list[int]
    name: str
    created_at: datetime
    plan: str
    seeds: list[int]
    runs: list[int]
    models: dict[str, tuple[str, int]]
    baselines: dict[str, str]
    n: int
    scores: dict[str, PredictorScore]
    repeats: list[str] = field(default_factory=list)
    unknown: list[str] = field(default_factory=list)
    allowed: bool = False

    @property
    def on_training_runs(self) -> bool:
        """It ran on (at least) one training run of a version it scored."""
        return bool(self.repeats)

    @property
    def key(self) -> str:
        """A stable DOM key (its first id)."""
        return str(self.ids[0])

    def version_of(self, problem: str) -> tuple[str, int] | None:
        """(label, version) of ``problem`` in this evaluation."""
        for label, (p, v) in self.models.items():
            if p == problem:
                return label, v
        return None


@dataclass
class ProblemView:
    """One learning problem: its versions, newest first, and its evaluations."""

    name: str
    anchor: str
    versions: list[VersionView]
    pinned: int | None
    pinned_at: datetime | None
    evaluations: list[EvaluationView]

    @property
    def newest(self) -> VersionView:
        """The newest version."""
        return self.versions[0]

    @property
    def kind(self) -> str:
        """Regression or classification (the newest version's)."""
        return self.newest.kind

    @property
    def flagged(self) -> int:
        """Evaluations of it that ran on training runs."""
        return sum(1 for e in self.evaluations if e.on_training_runs)


@dataclass
class ModelsData:
    """Everything the Models page shows."""

    problems: list[ProblemView]
    #: All evaluations, grouped by name, each oldest first.
    by_name: dict[str, list[EvaluationView]]
    anchors: dict[str, str]

    @property
    def n_versions(self) -> int:
        """Model versions stored."""
        return sum(len(p.versions) for p in self.problems)

    @property
    def n_calls(self) -> int:
        """Evaluation calls stored."""
        return sum(len(v) for v in self.by_name.values())

    def labels(self, name: str) -> list[str]:
        """The predictor labels of evaluation ``name``, in first-seen order."""
        return list(dict.fromkeys(label for e in self.by_name.get(name, ()) for label in e.scores))


def _num(x: object) -> float | None:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else None


def _int(x: object) -> int | None:
    v = _num(x)
    return None if v is None else int(v)


class _Training:
    """The training runs of model versions, read once per version."""

    def __init__(self, store: ExperienceStore) -> None:
        self.store = store
        self._cache: dict[tuple[str, int], tuple[list[RunRow], int] | None] = {}
        self._rows: dict[tuple[str, int], ModelRow] = {}

    def add(self, row: ModelRow) -> None:
        self._rows[(row.name, row.version)] = row

    def runs(self, name: str, version: int) -> tuple[list[RunRow], int] | None:
        """(training runs, training experiences missing) of one version; ``None`` if the
        version is not in the store or stores no training ids."""
        key = (name, int(version))
        if key not in self._cache:
            row = self._rows.get(key)
            if row is None or not row.trained_on:
                self._cache[key] = None
            else:
                self._cache[key] = self.store.runs_of_experiences(row.trained_on)
        return self._cache[key]


def _version_view(row: ModelRow, training: _Training) -> VersionView:
    meta, metrics = row.meta, row.metrics
    got = training.runs(row.name, row.version)
    runs, missing = got if got is not None else ([], 0)
    plans: dict[str, int] = {}
    for r in runs:
        plans[r.plan] = plans.get(r.plan, 0) + 1
    n_train = _int(metrics.get("n_train"))
    return VersionView(
        version=row.version, created_at=row.created_at, kind=str(meta.get("kind") or
                                                                  ("classification" if "accuracy" in metrics
                                                                   else "regression")),
        n_train=n_train if n_train is not None else len(row.trained_on), dropped=_int(meta.get("dropped_rows")),
        mae=_num(metrics.get("mae")), rmse=_num(metrics.get("rmse")), accuracy=_num(metrics.get("accuracy")),
        folds=_int(metrics.get("folds")), learner=str(meta.get("learner") or ""), spec_hash=row.spec_hash,
        code_hash=str(meta.get("code_hash") or ""), experience=str(meta.get("experience") or ""),
        experience_hash=str(meta.get("experience_hash") or ""),
        lineage=[str(x) for x in meta.get("lineage") or []], training_runs=[r.id for r in runs],
        training_missing=missing, n_experiences=len(row.trained_on), plans=plans,
        spec_file=str(meta.get("spec_file") or ""))


def model_uses(store: ExperienceStore) -> dict[tuple[str, int], dict[str, list[int]]]:
    """Which runs called which model version, and how it was chosen (``runs.models``,
    schema revision 0008; one query over the runs that called a learned function)."""
    import sqlalchemy as sa

    from roll_cli.store.schema import runs

    col = runs.c.get("models")
    if col is None:
        return {}
    out: dict[tuple[str, int], dict[str, list[int]]] = {}
    with store.reading() as conn:  # the store's read transaction, as roll_cli.report.data reads
        for rid, used in conn.execute(sa.select(runs.c.id, col).where(col.is_not(None)).order_by(runs.c.id)):
            for m in used if isinstance(used, list) else []:
                if not isinstance(m, Mapping) or _int(m.get("version")) is None:
                    continue
                key = (str(m.get("model")), int(m["version"]))
                out.setdefault(key, {}).setdefault(str(m.get("chosen") or "unknown"), []).append(int(rid))
    return out


def _meta_key(e: EvaluationRow) -> str:
    return e.name + "\0" + json.dumps(e.meta, sort_keys=True, default=str)


def _groups(evals: Sequence[EvaluationRow], runs: Mapping[int, RunRow]) -> list[list[EvaluationRow]]:
    """Evaluations in id order, grouped into the ``roll evaluate`` calls that stored
    them: consecutive ids with the same name and meta, at most one per seed of the
    call, each seed once (two identical calls in a row stay two)."""
    out: list[list[EvaluationRow]] = []
    key: str | None = None
    seen: set[int] = set()
    for e in sorted(evals, key=lambda e: e.id):
        k = _meta_key(e)
        seeds = e.meta.get("seeds") if isinstance(e.meta.get("seeds"), list) else None
        run = runs.get(e.run_id) if e.run_id is not None else None
        s = run.seed if run is not None else None
        join = False
        if out and k == key and e.meta:
            cap = len(seeds) if seeds is not None else 1
            join = len(out[-1]) < cap and (s is None or s not in seen)
        if join:
            out[-1].append(e)
        else:
            out.append([e])
            seen = set()
        key = k
        if s is not None:
            seen.add(s)
    return out


def _evaluation_view(group: list[EvaluationRow], runs: Mapping[int, RunRow], training: _Training) -> EvaluationView:
    from roll_cli.evaluation import score

    first = group[0]
    meta = first.meta
    models: dict[str, tuple[str, int]] = {}
    for label, m in (meta.get("models") or {}).items():
        if isinstance(m, Mapping) and isinstance(m.get("problem"), str) and _int(m.get("version")) is not None:
            models[str(label)] = (str(m["problem"]), int(m["version"]))
    baselines = {str(k): str(v) for k, v in (meta.get("baselines") or {}).items()}
    rows = [r for e in group for r in e.rows if isinstance(r, Mapping)]
    labels = list(dict.fromkeys(k for r in rows for k in r if k not in ("experience", "actual")))
    scores: dict[str, PredictorScore] = {}
    for label in labels:
        pairs = [(float(r[label]), float(r["actual"])) for r in rows
                 if _num(r.get(label)) is not None and _num(r.get("actual")) is not None]
        if pairs:
            scores[label] = score(label, [p for p, _ in pairs], [a for _, a in pairs])
    ev_runs = [e.run_id for e in group if e.run_id is not None]
    seeds = [int(s) for s in meta.get("seeds") or [] if _int(s) is not None]
    view = EvaluationView(ids=[e.id for e in group], name=first.name, created_at=first.created_at,
                          plan=str(meta.get("plan") or ""), seeds=seeds, runs=ev_runs, models=models,
                          baselines=baselines, n=len(rows), scores=scores,
                          allowed=bool(meta.get("allow_training_runs")))
    _check_training_runs(view, group, runs, training)
    return view


def _check_training_runs(view: EvaluationView, group: list[EvaluationRow], runs: Mapping[int, RunRow],
                         training: _Training) -> None:
    """Fill ``view.repeats`` and ``view.unknown``: what the evaluation stored, and the
    page's own check of its runs against each scored version's training runs."""
    found: dict[tuple[str, int, int, int], str] = {}  # (problem, version, eval run, training run) -> line
    for e in group:
        for rep in e.meta.get("repeated_training_runs") or []:
            if not isinstance(rep, Mapping):
                continue
            key = (str(rep.get("model")), _int(rep.get("version")) or 0, e.run_id or 0,
                   _int(rep.get("training_run")) or 0)
            found[key] = (f"{rep.get('model')} v{rep.get('version')}: evaluation run {e.run_id} (seed "
                          f"{rep.get('seed')}) repeats its training run {rep.get('training_run')}")
    unknown: list[str] = [str(u) for u in group[0].meta.get("unchecked") or []]
    if not group[0].meta:
        unknown.append("stored without the record of which model versions it scored (before schema revision "
                       "0003): its runs cannot be checked against training runs")
    eval_runs = [runs[e.run_id] for e in group if e.run_id is not None and e.run_id in runs]
    if len(eval_runs) < len(group):
        unknown.append(f"{len(group) - len(eval_runs)} of its runs are no longer in the store")
    for problem, version in dict.fromkeys(view.models.values()):
        got = training.runs(problem, version)
        if got is None:
            unknown.append(f"{problem} v{version} is no longer in the store or stores no training ids")
            continue
        train_runs, missing = got
        if missing:
            unknown.append(f"{missing} training experiences of {problem} v{version} are no longer in the store")
        index: dict[tuple[str, str, int, str], list[RunRow]] = {}
        for t in train_runs:
            index.setdefault(_identity(t), []).append(t)
        for r in eval_runs:
            for t in index.get(_identity(r), []):
                key = (problem, version, r.id, t.id)
                found.setdefault(key, f"{problem} v{version}: evaluation run {r.id} (seed {r.seed}) repeats its "
                                      f"training run {t.id}")
            if r.id in {t.id for t in train_runs}:
                found.setdefault((problem, version, r.id, r.id),
                                 f"{problem} v{version}: evaluation run {r.id} is one of its training runs")
    lines = [found[k] for k in sorted(found)]
    if len(lines) > _REPEATS_SHOWN:
        lines = [*lines[:_REPEATS_SHOWN], f"and {len(lines) - _REPEATS_SHOWN} more"]
    view.repeats = lines
    view.unknown = list(dict.fromkeys(unknown))


def _identity(r: RunRow) -> tuple[str, str, int, str]:
    """What makes two runs the same run (the simulation is deterministic): plan, world,
    seed, arguments (as ``roll evaluate``'s check compares them)."""
    return (r.plan, r.world, int(r.seed), json.dumps(r.args or {}, sort_keys=True, default=str))


def models_data(store: ExperienceStore, runs_: Sequence[RunRow] | None = None) -> ModelsData:
    """Read the page's data: every model version (newest first per problem), every
    evaluation grouped into calls, and their training-run checks. A few queries plus
    one per scored or listed version's training runs (chunked ``IN``). ``runs_``: the
    store's runs when the caller has read them already."""
    rows = store.models()
    evals = store.evaluations()
    pins = store.pins()
    runs = {r.id: r for r in (runs_ if runs_ is not None else store.runs())} if evals else {}
    training = _Training(store)
    by_problem: dict[str, list[ModelRow]] = {}
    for row in rows:
        training.add(row)
        by_problem.setdefault(row.name, []).append(row)
    views = [_evaluation_view(g, runs, training) for g in _groups(evals, runs)]
    uses = model_uses(store)
    taken: set[str] = set()
    anchors: dict[str, str] = {}
    problems: list[ProblemView] = []
    for name in sorted(by_problem):
        versions = [_version_view(r, training) for r in sorted(by_problem[name], key=lambda r: -r.version)]
        pin = pins.get(name)
        for v in versions:
            v.pinned = pin is not None and v.version == pin[0]
            v.used_by = uses.get((name, v.version), {})
        versions[0].newest = True
        anchors[name] = slug(name, taken)
        problems.append(ProblemView(name=name, anchor=anchors[name], versions=versions,
                                    pinned=pin[0] if pin else None, pinned_at=pin[1] if pin else None,
                                    evaluations=[e for e in views if e.version_of(name) is not None]))
    by_name: dict[str, list[EvaluationView]] = {}
    for e in views:
        by_name.setdefault(e.name, []).append(e)
    for name in by_name:
        anchors.setdefault("eval:" + name, slug("eval-" + name, taken))
    return ModelsData(problems=problems, by_name=dict(sorted(by_name.items())), anchors=anchors)


# ------------------------------------------------------------------------ charts

#: Evaluation markers: no red (a red cross marks an evaluation on training runs).
_EVAL_COLOURS = ("#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")
_WARN_MARKER = {"symbol": "x-thin-open", "size": 14, "color": "#b3261e", "line": {"width": 3}}


def versions_figure(p: ProblemView) -> dict[str, Any]:
    """How a problem's error moved over its versions: the cross-validated error per
    version, and what each evaluation measured for the version it scored (an evaluation
    on training runs marked with a red cross)."""
    vs = sorted(p.versions, key=lambda v: v.version)
    data: list[dict[str, Any]] = []
    metrics = ("accuracy",) if p.kind == "classification" else ("mae", "rmse")
    for m in metrics:
        pts = [(v.version, getattr(v, m)) for v in vs if getattr(v, m) is not None]
        if pts:
            data.append({"type": "scatter", "mode": "lines+markers", "name": f"cross-validated {m.upper()}",
                         "x": [x for x, _ in pts], "y": [y for _, y in pts],
                         "hovertemplate": f"v%{{x}}: CV {m.upper()} %{{y:.4g}}<extra></extra>"})
    if p.kind != "classification":
        by_eval: dict[str, list[tuple[int, float, str, bool]]] = {}
        for e in p.evaluations:
            got = e.version_of(p.name)
            if got is None or got[0] not in e.scores:
                continue
            label, version = got
            by_eval.setdefault(e.name, []).append((version, e.scores[label].mae,
                                                   f"evaluation {e.key} ({e.plan}, seeds {ranges(e.seeds)})",
                                                   e.on_training_runs))
        for i, (name, pts) in enumerate(by_eval.items()):
            data.append({"type": "scatter", "mode": "markers", "name": f"evaluation {name!r} MAE",
                         "marker": {"symbol": "diamond", "size": 10, "color": _EVAL_COLOURS[i % len(_EVAL_COLOURS)]},
                         "x": [x for x, *_ in pts], "y": [y for _, y, *_ in pts], "text": [t for *_, t, _ in pts],
                         "hovertemplate": "v%{x}: %{text}: MAE %{y:.4g}<extra></extra>"})
            bad = [q for q in pts if q[3]]
            if bad:
                data.append({"type": "scatter", "mode": "markers", "name": "ran on training runs",
                             "x": [x for x, *_ in bad], "y": [y for _, y, *_ in bad], "marker": _WARN_MARKER,
                             "text": [t for *_, t, _ in bad],
                             "hovertemplate": "v%{x}: %{text}: ON TRAINING RUNS<extra></extra>"})
    unit = "" if p.kind == "classification" else " [target's unit]"
    return {"data": data, "layout": {
        "title": {"text": f"{p.name}: error over its versions", "font": {"size": 14}},
        "xaxis": {"title": {"text": "version"}, "dtick": 1 if len(vs) <= 30 else None},
        "yaxis": {"title": {"text": ("accuracy" if p.kind == "classification" else "error") + unit},
                  "rangemode": "tozero"},
        "legend": {"orientation": "h", "y": -0.3}}}


def evaluations_figure(name: str, evals: Sequence[EvaluationView]) -> dict[str, Any]:
    """One evaluation name's calls over time (oldest first): each predictor's MAE per
    call; the models' errors of a call on training runs marked with a red cross (a
    programmed baseline trained on nothing)."""
    labels = list(dict.fromkeys(label for e in evals for label in e.scores))
    xs = list(range(1, len(evals) + 1))
    data: list[dict[str, Any]] = []
    for label in labels:
        pts = [(x, e) for x, e in zip(xs, evals, strict=True) if label in e.scores]
        text = []
        for _, e in pts:
            scored = e.models.get(label)
            what = f"{scored[0]} v{scored[1]}" if scored else e.baselines.get(label, label)
            text.append(f"{what}, {e.created_at:%Y-%m-%d %H:%M:%S}, {e.plan}")
        data.append({"type": "scatter", "mode": "lines+markers", "name": label, "x": [x for x, _ in pts],
                     "y": [e.scores[label].mae for _, e in pts], "text": text,
                     "hovertemplate": f"{label} #%{{x}}: MAE %{{y:.4g}} (%{{text}})<extra></extra>"})
    bad = [(x, e) for x, e in zip(xs, evals, strict=True) if e.on_training_runs]
    if bad:
        data.append({"type": "scatter", "mode": "markers", "name": "ran on training runs",
                     "x": [x for x, e in bad for label in e.scores if label in e.models],
                     "y": [s.mae for _, e in bad for label, s in e.scores.items() if label in e.models],
                     "marker": _WARN_MARKER, "hovertemplate": "#%{x}: ON TRAINING RUNS<extra></extra>"})
    return {"data": data, "layout": {
        "title": {"text": f"evaluation {name!r}: mean absolute error per call", "font": {"size": 14}},
        "xaxis": {"title": {"text": "evaluation call, in time order"}, "dtick": 1 if len(xs) <= 30 else None},
        "yaxis": {"title": {"text": "MAE [target's unit]"}, "rangemode": "tozero"},
        "legend": {"orientation": "h", "y": -0.3}}}


# ------------------------------------------------------------------------ page

class ModelsPage:
    """``models.html``."""

    name = "models"
    title = "Models"

    def available(self, ctx: ReportContext) -> bool:
        """Whether the store holds a model or an evaluation."""
        import sqlalchemy as sa

        from roll_cli.store.schema import evaluations, models

        with ctx.store.reading() as conn:  # two indexed existence checks (stats() counts every table)
            return any(conn.execute(sa.select(t.c.id).limit(1)).first() is not None for t in (models, evaluations))

    def write(self, ctx: ReportContext) -> list[Path]:
        """Write ``models.html``."""
        from roll_cli.report.shared import runs_of

        data = models_data(ctx.store, runs_of(ctx))
        charts = {p.name: ctx.chart(versions_figure(p), f"{p.anchor}-versions", height=340) for p in data.problems}
        eval_charts = {name: ctx.chart(evaluations_figure(name, evals), f"{data.anchors['eval:' + name]}-chart",
                                       height=340)
                       for name, evals in data.by_name.items()}
        flagged = sum(1 for evals in data.by_name.values() for e in evals if e.on_training_runs)
        return [ctx.render("models.html.j2", "models.html", data=data, charts=charts, eval_charts=eval_charts,
                           flagged=flagged, ranges=ranges)]


PAGE = ModelsPage()
