"""The report's reads of the store, in bulk.

A report of 100 runs must not ask the store 100 times for each thing it shows, so the
per-run data (task trees, activations, driven paths) is read for a *chunk* of runs at a
time with one query per kind of row (``run_id IN (...)``, :data:`RUN_CHUNK` runs a chunk):
a few queries per chunk, and memory bounded by a chunk, whatever the store's size.

These are read-only SQLAlchemy Core selects over the store's tables, inside the store's
own read transaction (so a driver error is the store's one-line ``StoreError``).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from roll_cli.core.values import decode_value

if TYPE_CHECKING:
    from roll_cli.store import ExperienceStore, RunRow

#: Runs whose per-run rows are read together.
RUN_CHUNK = 200
#: The datum the built-in path automaton records (``roll run``/``collect`` unless ``--no-trace``).
PATH_DATUM = "robot-path"


@dataclass(frozen=True, slots=True)
class TaskRow:
    """One task of a run's tree, as the report shows it."""

    task_id: int
    parent_id: int | None
    path: str
    kind: str
    name: str
    label: str | None
    status: str
    failure_class: str | None
    failure_message: str | None
    t_begin: float
    t_end: float | None

    @property
    def duration(self) -> float | None:
        """Simulated seconds, ``None`` if it never ended."""
        return None if self.t_end is None else self.t_end - self.t_begin


@dataclass(frozen=True, slots=True)
class Activation:
    """One activation of an automaton in a run (for the timeline)."""

    id: int
    automaton: str
    parent_id: int | None
    task_id: int | None
    t_begin: float
    t_end: float | None
    outcome: str
    failure_class: str | None


@dataclass(slots=True)
class RunData:
    """A run with its rows."""

    run: RunRow
    tasks: list[TaskRow] = field(default_factory=list)
    activations: list[Activation] = field(default_factory=list)
    path: list[tuple[float, float]] = field(default_factory=list)
    #: Without a path: the results of its ``navigate`` tasks, (task id, result).
    nav_results: list[tuple[int, Any]] = field(default_factory=list)
    #: The learned models its plans called (``runs.models``): function, model, version,
    #: how it was chosen, calls; empty when none (or stored before revision 0008).
    models: list[dict[str, Any]] = field(default_factory=list)


def _raw(conn: Any, q: Any) -> list[tuple[Any, ...]]:
    """The rows of a select as the driver's tuples (no per-row SQLAlchemy processing: the
    columns read this way are plain numbers and text), as the store's flat reads do."""
    res = conn.execute(q)
    try:
        return list(res.cursor.fetchall()) if res.cursor is not None else []
    finally:
        res.close()


def _poses_xy(texts: Sequence[str]) -> list[tuple[float, float]]:
    """The (x, y) of stored pose values (``[x, y, z, yaw]`` JSON text), parsed in one
    ``json.loads`` of their concatenation; another encoding falls back to
    :func:`decode_value` one by one."""
    import json

    try:
        return [(float(p[0]), float(p[1])) for p in json.loads("[" + ",".join(texts) + "]")]
    except (ValueError, TypeError, IndexError, KeyError):
        pass
    out = []
    for text in texts:
        p = decode_value("pose", None, text)
        out.append((float(p.x), float(p.y)))
    return out


def all_runs(store: ExperienceStore) -> list[RunRow]:
    """Every run, newest first, with its number of activations (two queries)."""
    return store.runs()


def iter_run_data(store: ExperienceStore, runs: Sequence[RunRow], chunk: int = RUN_CHUNK) -> Iterator[RunData]:
    """Each run of ``runs`` with its task tree, activations and driven path, in the order
    given; three queries per :data:`RUN_CHUNK` runs."""
    for i in range(0, len(runs), chunk):
        part = runs[i:i + chunk]
        yield from _chunk(store, part)


def _chunk(store: ExperienceStore, part: Sequence[RunRow]) -> list[RunData]:
    import sqlalchemy as sa

    from roll_cli.store.schema import data_values, experiences, tasks
    from roll_cli.store.schema import runs as runs_t

    ids = [r.id for r in part]
    out = {r.id: RunData(r) for r in part}
    t = tasks.c
    e = experiences.c
    d = data_values.c
    with store.reading() as conn:  # the store's read transaction (one snapshot, its error messages)
        q = (sa.select(t.run_id, t.task_id, t.parent_id, t.path, t.kind, t.name, t.label, t.status,
                       t.failure_class, t.failure_message, t.t_begin, t.t_end)
             .where(t.run_id.in_(ids)).order_by(t.run_id, t.task_id))
        for rid, tid, pid, path_, kind, name, label, status, fc, fm, tb, te in _raw(conn, q):
            out[int(rid)].tasks.append(TaskRow(int(tid), None if pid is None else int(pid), path_, kind, name, label,
                                               status, fc, fm, float(tb), None if te is None else float(te)))
        q2 = (sa.select(e.run_id, e.id, e.automaton, e.parent_id, e.task_id, e.t_begin, e.t_end, e.outcome,
                        e.failure_class)
              .where(e.run_id.in_(ids)).order_by(e.run_id, e.id))
        for rid, eid, automaton, pid, tid, tb, te, outcome, fc in _raw(conn, q2):
            out[int(rid)].activations.append(Activation(
                int(eid), automaton, None if pid is None else int(pid), None if tid is None else int(tid), float(tb),
                None if te is None else float(te), outcome, fc))
        q3 = (sa.select(e.run_id, d.text)
              .select_from(data_values.join(experiences, d.experience_id == e.id))
              .where(e.run_id.in_(ids), d.kind == "pose", d.name == PATH_DATUM)
              .order_by(e.run_id, d.t, d.id))
        rows = _raw(conn, q3)
        for rid, (x, y) in zip((r[0] for r in rows), _poses_xy([r[1] for r in rows]), strict=True):
            path = out[int(rid)].path
            xy = (x, y)
            if not path or path[-1] != xy:
                path.append(xy)
        if "models" in runs_t.c:  # revision 0008: the models each run called
            for rid, models in conn.execute(sa.select(runs_t.c.id, runs_t.c.models)
                                            .where(runs_t.c.id.in_(ids), runs_t.c.models.is_not(None))):
                out[int(rid)].models = [dict(m) for m in models or ()]
        no_path = [i for i in ids if not out[i].path]
        if no_path:  # what is known of their way: where their navigations ended
            q4 = (sa.select(t.run_id, t.task_id, t.result)
                  .where(t.run_id.in_(no_path), t.kind == "primitive", t.name == "navigate")
                  .order_by(t.run_id, t.task_id))
            for rid, tid, result in conn.execute(q4):
                out[int(rid)].nav_results.append((int(tid), result))
    return [out[i] for i in ids]


@dataclass(frozen=True, slots=True)
class AutomatonSummary:
    """One automaton over the whole store."""

    automaton: str
    activations: int
    runs: int
    succeeded: int
    failed: int
    other: int
    mean_duration: float | None
    first_id: int
    last_id: int


def automaton_summaries(store: ExperienceStore) -> list[AutomatonSummary]:
    """Every automaton with its activation counts (one grouped query), by name."""
    import sqlalchemy as sa

    from roll_cli.store.schema import experiences

    e = experiences.c
    ok = sa.func.sum(sa.case((e.outcome == "succeeded", 1), else_=0))
    bad = sa.func.sum(sa.case((e.outcome == "failed", 1), else_=0))
    q = (sa.select(e.automaton, sa.func.count(), sa.func.count(sa.distinct(e.run_id)), ok, bad,
                   sa.func.avg(e.duration), sa.func.min(e.id), sa.func.max(e.id))
         .group_by(e.automaton).order_by(e.automaton))
    with store.reading() as conn:
        rows = conn.execute(q).all()
    return [AutomatonSummary(a, int(n), int(nr), int(s or 0), int(f or 0), int(n) - int(s or 0) - int(f or 0),
                             None if m is None else float(m), int(lo), int(hi))
            for a, n, nr, s, f, m, lo, hi in rows]


def durations(store: ExperienceStore, automaton: str, limit: int) -> tuple[list[float], list[str]]:
    """The durations and outcomes of the newest ``limit`` ended activations of ``automaton``."""
    import sqlalchemy as sa

    from roll_cli.store.schema import experiences

    e = experiences.c
    q = (sa.select(e.duration, e.outcome).where(e.automaton == automaton, e.duration.is_not(None))
         .order_by(e.id.desc()).limit(int(limit)))
    with store.reading() as conn:
        rows = conn.execute(q).all()
    return [float(r[0]) for r in rows], [str(r[1]) for r in rows]


def activations_per_run(store: ExperienceStore) -> dict[int, dict[str, int]]:
    """Activations per run and automaton (one grouped query)."""
    import sqlalchemy as sa

    from roll_cli.store.schema import experiences

    e = experiences.c
    out: dict[int, dict[str, int]] = {}
    with store.reading() as conn:
        for rid, a, n in conn.execute(sa.select(e.run_id, e.automaton, sa.func.count())
                                      .group_by(e.run_id, e.automaton)):
            out.setdefault(int(rid), {})[a] = int(n)
    return out


#: The metadata columns of :func:`flat_table` (those of ``roll store export``).
FLAT_META = ("id", "run_id", "parent_id", "occurrence", "task_id", "t_begin", "t_end", "duration",
             "outcome", "failure_class", "collected_at", "spec_hash")


def flat_table(store: ExperienceStore, automaton: str, spec_hash: str, limit: int) -> tuple[list[str], list[list[Any]]]:
    """The newest ``limit`` activations of one spec version of ``automaton`` as the flat
    table of ``roll store export`` (metadata, then ``datum@event`` columns in order of
    first appearance), except that an interval datum is its number of samples
    (``datum@interval samples``), not the samples: three queries, and a report that stays
    small however long the traces are. Rows by id."""
    import sqlalchemy as sa

    from roll_cli.store.schema import data_values, experiences, specs

    e, d = experiences.c, data_values.c
    with store.reading() as conn:
        spec_ids = [int(i) for i in conn.execute(sa.select(specs.c.id).where(specs.c.content_hash == spec_hash))
                    .scalars()]
        where = [e.automaton == automaton, e.spec_id.in_(spec_ids)]
        metas = conn.execute(sa.select(e.id, e.run_id, e.parent_id, e.occurrence, e.task_id, e.t_begin, e.t_end,
                                       e.duration, e.outcome, e.failure_class, e.collected_at)
                             .where(*where).order_by(e.id.desc()).limit(int(limit))).all()
        if not metas:
            return list(FLAT_META), []
        lo, hi = int(metas[-1][0]), int(metas[0][0])
        span = [*where, e.id >= lo, e.id <= hi]
        joined = data_values.join(experiences, d.experience_id == e.id)
        values: dict[int, dict[str, Any]] = {}
        order: dict[str, None] = {}
        q = (sa.select(d.experience_id, d.name, d.event, d.kind, d.num, d.text).select_from(joined)
             .where(*span, d.event != "interval").order_by(d.experience_id, d.id))
        for eid, name, event, kind, num, text in conn.execute(q):
            col = f"{name}@{event}"
            order.setdefault(col, None)
            values.setdefault(int(eid), {})[col] = num if kind == "num" else decode_value(kind, num, text)
        q2 = (sa.select(d.experience_id, d.name, sa.func.count(), sa.func.min(d.id).label("first"))
              .select_from(joined).where(*span, d.event == "interval")
              .group_by(d.experience_id, d.name).order_by(d.experience_id, "first"))
        for eid, name, n, _first in conn.execute(q2):
            col = f"{name}@interval samples"
            order.setdefault(col, None)
            values.setdefault(int(eid), {})[col] = int(n)
    cols = list(order)
    empty: dict[str, Any] = {}
    rows = []
    for m in reversed(metas):
        vals = values.get(int(m[0]), empty)
        rows.append([*m, spec_hash, *(vals.get(c) for c in cols)])
    return [*FLAT_META, *cols], rows
