"""Runs, their task trees and the spec versions they were collected under: the write
path of a run (:meth:`RunsPart.finish_run`, the store's hot path) and the reads of runs
and tasks."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from datetime import datetime
from typing import Any

import sqlalchemy as sa

import roll_cli
from roll_cli.core.enums import DataEvent, RunStatus, TaskKind, TaskStatus
from roll_cli.core.errors import StoreError
from roll_cli.core.records import Experience, RunInfo, RunSummary, TaskRecord
from roll_cli.core.values import ValueKind, encode_value
from roll_cli.store.base import EXP_WITH_SPEC, StoreBase, chunks, now
from roll_cli.store.rows import RunRow
from roll_cli.store.schema import data_values, experiences, runs, specs, tasks
from roll_cli.store.types import UTCDateTime

_NUM = ValueKind.NUM.value


class RunsPart(StoreBase):
    """Runs, task trees and specs (part of ``ExperienceStore``)."""

    def begin_run(self, info: RunInfo, wall_start: datetime | None = None, *, tick: float | None = None,
                  sample_rates: Mapping[str, float] | None = None) -> int:
        """Record that a run begins; the RUNNING row is committed at once.

        Args:
            info: The run's metadata.
            wall_start: Wall time it began (default: now).
            tick: The world's seconds per control tick.
            sample_rates: The interval rate (Hz) each automaton is sampled at in the run,
                by ``SPEC/AUTOMATON`` (:func:`roll_cli.stages.run.effective_rates`).

        Returns:
            The run id.
        """
        rates = None if sample_rates is None else {str(k): float(v) for k, v in sample_rates.items()}
        with self._write() as conn:
            res = conn.execute(runs.insert().values(
                plan=info.plan, plan_file=info.plan_file, world=info.world, seed=int(info.seed),
                args=dict(info.args), roll_version=roll_cli.__version__, wall_start=wall_start or now(),
                status=RunStatus.RUNNING.value, host=self._host, command=info.command,
                tick=None if tick is None else float(tick), sample_rates=rates,
            ))
            return int(res.inserted_primary_key[0])

    def finish_run(self, run_id: int, summary: RunSummary, experiences_: Sequence[Experience],
                   spec_ids: Mapping[str, int] | None = None, wall_end: datetime | None = None) -> list[int]:
        """Write a run's task tree, experiences and data, and its final status, atomically.

        Args:
            run_id: From :meth:`begin_run`; the run must still be RUNNING.
            summary: The interpreter's summary (its ``tasks`` become the task tree; its
                ``models``, the learned models the run called, ``runs.models``: revision
                0008, ``NULL`` when none).
            experiences_: All activations of the run; ``parent_key`` refers to ``key``.
            spec_ids: Spec content hash to spec id (from :meth:`register_spec`); hashes
                not in it are looked up in the store.
            wall_end: Wall time the run ended (also the experiences' ``collected_at``).

        Returns:
            The store ids of ``experiences_``, in the order given.

        Raises:
            StoreError: Unknown or already finished run, unknown spec hash, duplicate
                keys or a parent key outside the batch. Nothing is written then.
        """
        exps = list(experiences_)
        order, parent_pos = _topological(exps)
        wall_end = wall_end or now()
        status = RunStatus(summary.status)
        if status is RunStatus.RUNNING:
            raise StoreError(f"store {self.url}: run {run_id} cannot be finished with status running")
        with self._write() as conn:
            collected_at: Any = UTCDateTime().process_bind_param(wall_end, conn.dialect)
            to_db = sa.DateTime().dialect_impl(conn.dialect).bind_processor(conn.dialect)
            if to_db is not None:  # SQLite: the same text form SQLAlchemy writes
                collected_at = to_db(collected_at)
            row = conn.execute(sa.select(runs.c.status, runs.c.wall_end).where(runs.c.id == run_id)
                               .with_for_update()).first()
            if row is None:
                raise StoreError(f"store {self.url}: no run {run_id}")
            if row.status != RunStatus.RUNNING.value or row.wall_end is not None:
                raise StoreError(f"store {self.url}: run {run_id} is already finished ({row.status})")
            hash_to_spec = self._resolve_specs(conn, {e.spec_hash for e in exps}, spec_ids or {})
            ids = self._allocate_ids(conn, len(exps))
            exp_id = [0] * len(exps)
            for new_id, pos in zip(ids, order, strict=True):
                exp_id[pos] = new_id
            if summary.tasks:
                conn.execute(tasks.insert(), [_task_params(run_id, t) for t in summary.tasks])
            if exps:
                exp_rows = []
                for pos in order:
                    e = exps[pos]
                    pp = parent_pos[pos]
                    t_end = None if e.t_end is None else float(e.t_end)
                    exp_rows.append((
                        exp_id[pos], run_id, hash_to_spec[e.spec_hash], e.automaton,
                        exp_id[pp] if pp is not None else None, int(e.occurrence), e.task_id, float(e.t_begin),
                        t_end, None if t_end is None else t_end - float(e.t_begin), TaskStatus(e.outcome).value,
                        e.failure_class, collected_at,
                    ))
                self._dialect.bulk_insert(conn, experiences, _EXP_COLS, exp_rows)
                data_rows = _data_rows(exps, exp_id)
                if data_rows:
                    self._dialect.bulk_insert(conn, data_values, _DATA_COLS, data_rows)
            conn.execute(runs.update().where(runs.c.id == run_id).values(
                status=status.value, wall_end=wall_end, sim_time=float(summary.sim_time), ticks=int(summary.ticks),
                failure_class=summary.failure_class, failure_message=summary.failure_message,
                result=summary.result, listener_errors=list(summary.listener_errors),
                models=[dict(m) for m in summary.models] if summary.models else None,
            ))
        return exp_id

    def _resolve_specs(self, conn: sa.Connection, hashes: set[str], given: Mapping[str, int]) -> dict[str, int]:
        out = {h: int(given[h]) for h in hashes if h in given}
        missing = sorted(hashes - out.keys())
        if missing:
            rows = conn.execute(sa.select(specs.c.content_hash, sa.func.min(specs.c.id))
                                .where(specs.c.content_hash.in_(missing)).group_by(specs.c.content_hash)).all()
            out.update({h: int(i) for h, i in rows})
        unknown = sorted(hashes - out.keys())
        if unknown:
            raise StoreError(f"store {self.url}: experiences of unregistered spec hash(es) {', '.join(unknown)}; "
                             "register_spec them first")
        if given:
            actual = {int(i): h for i, h in conn.execute(
                sa.select(specs.c.id, specs.c.content_hash).where(specs.c.id.in_(set(out.values()))))}
            bad = sorted(f"{h} -> {i}" for h, i in out.items() if actual.get(i) != h)
            if bad:
                raise StoreError(f"store {self.url}: spec_ids maps hashes to specs of other content: {', '.join(bad)}")
        return out

    def _allocate_ids(self, conn: sa.Connection, n: int) -> list[int]:
        """Reserve ``n`` experience ids no other writer can get (the dialect's way:
        :meth:`~roll_cli.store.dialect.StoreDialect.allocate_ids`)."""
        if n == 0:
            return []
        return self._dialect.allocate_ids(conn, n)

    def runs(self, limit: int | None = None) -> list[RunRow]:
        """Runs, newest first, with their number of experiences."""
        with self._read() as conn:
            q = sa.select(runs).order_by(runs.c.id.desc())
            if limit is not None:
                q = q.limit(int(limit))
            rows = conn.execute(q).all()
            counts = self._exp_counts(conn, [r.id for r in rows])
        return [_run_row(r, counts.get(r.id, 0)) for r in rows]

    def run_count(self) -> int:
        """The number of runs in the store (``COUNT(*)``)."""
        with self._read() as conn:
            return int(conn.execute(sa.select(sa.func.count()).select_from(runs)).scalar_one())

    def run(self, run_id: int) -> RunRow:
        """One run; :class:`StoreError` if there is none."""
        with self._read() as conn:
            r = conn.execute(sa.select(runs).where(runs.c.id == int(run_id))).first()
            if r is None:
                raise StoreError(f"store {self.url}: no run {run_id}")
            counts = self._exp_counts(conn, [r.id])
        return _run_row(r, counts.get(r.id, 0))

    def run_models(self, run_id: int) -> list[dict[str, Any]] | None:
        """The learned models run ``run_id``'s plans called (``runs.models``): function,
        model, version, how it was chosen (``pinned``, ``newest``, ``explicit``) and
        calls; ``None`` if it called none or was stored before revision 0008.

        Raises:
            StoreError: there is no such run.
        """
        with self._read() as conn:
            r = conn.execute(sa.select(runs.c.models).where(runs.c.id == int(run_id))).first()
        if r is None:
            raise StoreError(f"store {self.url}: no run {run_id}")
        return None if r.models is None else [dict(m) for m in r.models]

    def experience_counts(self, run_id: int) -> dict[str, int]:
        """Number of activations per automaton in one run."""
        with self._read() as conn:
            q = (sa.select(experiences.c.automaton, sa.func.count()).where(experiences.c.run_id == int(run_id))
                 .group_by(experiences.c.automaton).order_by(experiences.c.automaton))
            return {a: int(n) for a, n in conn.execute(q)}

    def runs_of_experiences(self, experience_ids: Sequence[int]) -> tuple[list[RunRow], int]:
        """The runs these experiences were recorded in (by run id), and how many of the
        ids are not in the store (pruned): a model's training runs, from its
        ``trained_on``. Chunked ``IN`` queries, linear in the number of ids."""
        wanted = sorted({int(i) for i in experience_ids})
        found: set[int] = set()
        run_ids: set[int] = set()
        out: list[RunRow] = []
        with self._read() as conn:
            for chunk in chunks(wanted):
                for eid, rid in conn.execute(sa.select(experiences.c.id, experiences.c.run_id)
                                             .where(experiences.c.id.in_(chunk))):
                    found.add(int(eid))
                    run_ids.add(int(rid))
            ordered = sorted(run_ids)
            counts = self._exp_counts(conn, ordered)
            for chunk in chunks(ordered):
                out.extend(_run_row(r, counts.get(int(r.id), 0))
                           for r in conn.execute(sa.select(runs).where(runs.c.id.in_(chunk))))
        return sorted(out, key=lambda r: r.id), len(wanted) - len(found)

    @staticmethod
    def _exp_counts(conn: sa.Connection, run_ids: list[int]) -> dict[int, int]:
        out: dict[int, int] = {}
        for chunk in chunks(run_ids):
            q = (sa.select(experiences.c.run_id, sa.func.count()).where(experiences.c.run_id.in_(chunk))
                 .group_by(experiences.c.run_id))
            out.update({int(a): int(b) for a, b in conn.execute(q)})
        return out

    def task_count(self, run_id: int) -> int:
        """The number of tasks a run stored."""
        with self._read() as conn:
            return int(conn.execute(sa.select(sa.func.count()).select_from(tasks)
                                    .where(tasks.c.run_id == int(run_id))).scalar_one())

    def tasks(self, run_id: int, limit: int | None = None) -> list[TaskRecord]:
        """The task tree of a run, by task id (the first ``limit`` tasks, when given)."""
        with self._read() as conn:
            q = sa.select(tasks).where(tasks.c.run_id == int(run_id)).order_by(tasks.c.task_id)
            if limit is not None:
                q = q.limit(int(limit))
            rows = conn.execute(q).all()
        return [TaskRecord(id=int(r.task_id), parent_id=r.parent_id, path=r.path, kind=TaskKind(r.kind), name=r.name,
                           label=r.label, args=r.args or {}, status=TaskStatus(r.status),
                           failure_class=r.failure_class, failure_message=r.failure_message,
                           t_begin=r.t_begin, t_end=r.t_end, result=r.result, locals=r.locals or {}) for r in rows]

    # -- specs ------------------------------------------------------------------------

    def register_spec(self, kind: str, name: str, content_hash: str, text: str) -> int:
        """The id of a spec version, recording it the first time (idempotent, race-safe)."""
        key = (specs.c.kind == kind) & (specs.c.name == name) & (specs.c.content_hash == content_hash)
        for _ in range(3):
            with self._read() as conn:
                got = conn.execute(sa.select(specs.c.id).where(key)).scalar()
            if got is not None:
                return int(got)
            try:
                with self._write(raise_integrity=True) as conn:
                    got = conn.execute(sa.select(specs.c.id).where(key)).scalar()
                    if got is not None:
                        return int(got)
                    res = conn.execute(specs.insert().values(kind=kind, name=name, content_hash=content_hash,
                                                             text=text, created_at=now()))
                    return int(res.inserted_primary_key[0])
            except sa.exc.IntegrityError:
                continue  # a concurrent writer registered it first: read it back
        raise StoreError(f"store {self.url}: could not register spec {name!r} ({content_hash})")

    def spec_hashes(self, automaton: str) -> list[tuple[str, int]]:
        """The spec versions an automaton has experiences of: (hash, count), newest first."""
        with self._read() as conn:
            q = (sa.select(specs.c.content_hash, sa.func.count(), sa.func.max(experiences.c.id).label("last"))
                 .select_from(EXP_WITH_SPEC)
                 .where(experiences.c.automaton == automaton).group_by(specs.c.content_hash)
                 .order_by(sa.desc("last")))
            return [(h, int(n)) for h, n, _ in conn.execute(q)]


def _topological(exps: Sequence[Experience]) -> tuple[list[int], list[int | None]]:
    """Positions ordered parents first, and each position's parent position."""
    pos: dict[int, int] = {}
    for i, e in enumerate(exps):
        if e.key in pos:
            raise StoreError(f"experience key {e.key} occurs twice in one run")
        pos[e.key] = i
    parent_pos: list[int | None] = []
    for e in exps:
        if e.parent_key is None:
            parent_pos.append(None)
        elif e.parent_key in pos:
            parent_pos.append(pos[e.parent_key])
        else:
            raise StoreError(f"experience {e.key} ({e.automaton}) names parent {e.parent_key}, "
                             "which is not among the run's experiences")
    depth: list[int] = [-1] * len(exps)
    for i in range(len(exps)):
        chain = []
        j: int | None = i
        while j is not None and depth[j] < 0:
            if j in chain:
                raise StoreError(f"experience {exps[j].key} is its own ancestor")
            chain.append(j)
            j = parent_pos[j]
        d = depth[j] if j is not None else -1
        for k in reversed(chain):
            d += 1
            depth[k] = d
    order = sorted(range(len(exps)), key=lambda k: (depth[k], k))
    return order, parent_pos


_EVENTS = {e: e.value for e in DataEvent}
_KINDS = {k: k.value for k in ValueKind}


_EXP_COLS = ("id", "run_id", "spec_id", "automaton", "parent_id", "occurrence", "task_id", "t_begin", "t_end",
             "duration", "outcome", "failure_class", "collected_at")
_DATA_COLS = ("experience_id", "name", "event", "seq", "t", "kind", "num", "text")


def _data_rows(exps: Sequence[Experience], exp_id: list[int]) -> list[tuple[Any, ...]]:
    """The data values of ``exps`` as parameter tuples in :data:`_DATA_COLS` order."""
    out: list[tuple[Any, ...]] = []
    append = out.append
    events = _EVENTS
    num_kind = _NUM
    for i, e in enumerate(exps):
        eid = exp_id[i]
        for d in e.data:
            v = d.value
            try:
                ev = events[d.event]
            except KeyError:
                ev = DataEvent(d.event).value
            if type(v) is float and v - v == 0.0:  # finite float: the common case
                append((eid, d.name, ev, d.seq, d.t, num_kind, v, None))
            else:
                k, num, text = encode_value(v)
                append((eid, d.name, ev, d.seq, d.t, _KINDS[k], num, text))
    return out


def _task_params(run_id: int, t: TaskRecord) -> dict[str, Any]:
    return {"run_id": run_id, "task_id": int(t.id), "parent_id": t.parent_id, "path": t.path,
            "kind": TaskKind(t.kind).value, "name": t.name, "label": t.label, "args": dict(t.args),
            "status": TaskStatus(t.status).value, "failure_class": t.failure_class,
            "failure_message": t.failure_message, "t_begin": float(t.t_begin),
            "t_end": None if t.t_end is None else float(t.t_end), "result": t.result,
            "locals": dict(t.locals) if t.locals else None}


def _run_row(r: sa.Row[Any], n: int) -> RunRow:
    return RunRow(id=int(r.id), plan=r.plan, plan_file=r.plan_file, world=r.world, seed=int(r.seed),
                  args=r.args or {}, roll_version=r.roll_version, wall_start=r.wall_start, wall_end=r.wall_end,
                  sim_time=r.sim_time, ticks=r.ticks, status=RunStatus(r.status), failure_class=r.failure_class,
                  failure_message=r.failure_message, result=r.result,
                  listener_errors=tuple(r.listener_errors or ()), host=r.host, n_experiences=n,
                  command=r.command, tasks_dropped=r.tasks_dropped, tick=r.tick, sample_rates=r.sample_rates)
