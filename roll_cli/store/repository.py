"""The experience store: a typed repository over the SQL schema.

All writes are batched (SQLAlchemy Core ``insert`` with a list of parameter sets, i.e.
``executemany``), every statement is parameterized, and every write runs in one
transaction. See ``docs/store-api.md`` for the contract and ``docs/store.md`` for the
decisions behind it.
"""

from __future__ import annotations

import json
import os
import socket
import sqlite3
import sys
from collections import defaultdict
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import sqlalchemy as sa

import roll_cli
from roll_cli.core.enums import DataEvent, RunStatus, TaskKind, TaskStatus
from roll_cli.core.errors import StoreError
from roll_cli.core.geometry import Pose
from roll_cli.core.records import Datum, Experience, RunInfo, RunSummary, TaskRecord
from roll_cli.core.values import ValueKind, decode_value, encode_value, strict_json
from roll_cli.store import migrate
from roll_cli.store.engine import (
    WRITE_OPTION,
    FileState,
    Target,
    check_sqlite_integrity,
    inspect_sqlite_file,
    inspect_sqlite_store,
    is_lock_error,
    lock_timeout_s,
    locked_message,
    make_engine,
    parse_target,
    writable_here,
)
from roll_cli.store.rows import AbstractRow, EvaluationRow, ModelRow, RunRow, StoredExperience, StoreStats
from roll_cli.store.schema import (
    MARKER_TABLES,
    abstract_rows,
    abstract_state,
    data_values,
    evaluations,
    experiences,
    models,
    runs,
    specs,
    tasks,
)
from roll_cli.store.types import UTCDateTime

#: Ids per ``IN (...)`` list (well under SQLite's and PostgreSQL's parameter limits).
CHUNK = 500
#: Activations per read of :meth:`ExperienceStore.iter_flat`, and driver rows per fetch.
FLAT_BATCH = 500
_FETCH = 5000
#: Metadata columns of :meth:`ExperienceStore.flatten`, before the ``datum@event`` columns.
FLAT_META = ("id", "run_id", "parent_id", "occurrence", "task_id", "t_begin", "t_end", "duration",
             "outcome", "failure_class", "collected_at", "spec_hash")
_ZIP_MAGIC = b"PK\x03\x04"
_NUM = ValueKind.NUM.value
_INTERVAL = DataEvent.INTERVAL.value


def _now() -> datetime:
    return datetime.now(UTC)


def _chunks(ids: Sequence[int], n: int = CHUNK) -> Iterator[Sequence[int]]:
    for i in range(0, len(ids), n):
        yield ids[i:i + n]


def _first_line(exc: BaseException) -> str:
    orig = getattr(exc, "orig", None) or exc
    text = str(orig).strip()
    line = text.splitlines()[0] if text else type(exc).__name__
    if isinstance(orig, sqlite3.DatabaseError) and ("disk image is malformed" in line or "not a database" in line):
        line += " (the SQLite file is damaged; `roll store stats` runs an integrity check)"
    return line


def _driver_errors() -> tuple[type[BaseException], ...]:
    """The errors a store operation turns into :class:`StoreError`: SQLAlchemy's wrapped
    driver errors, and the drivers' own, raised where we use a driver cursor directly
    (``flatten``'s ``fetchall``, PostgreSQL's ``COPY``). psycopg is only named once it is
    imported (it is when a PostgreSQL store is open)."""
    errors: tuple[type[BaseException], ...] = (sa.exc.DBAPIError, sqlite3.Error)
    psycopg = sys.modules.get("psycopg")
    if psycopg is not None:
        errors += (psycopg.Error,)
    return errors


#: Advisory lock key (PostgreSQL) that orders experience writers: id order = commit order.
_PG_WRITE_LOCK = 0x726F6C6C  # "roll"

class ExperienceStore:
    """Runs, task trees, experiences, abstract rows, models and evaluations in SQL.

    Create it with :func:`open_store`. It holds a SQLAlchemy engine (a connection pool);
    use it as a context manager or call :meth:`close`.
    """

    def __init__(self, engine: sa.Engine, target: Target, opened_at: str | None = None, *,
                 readonly: bool = False, lock_timeout: float | None = None) -> None:
        self.engine = engine
        self._target = target
        self._host = socket.gethostname()
        #: The schema revision the store had when it was opened (``None``: it was new).
        self.opened_at_revision = opened_at
        #: Opened for reading only (no write transaction is possible; see :func:`open_store`).
        self.readonly = readonly
        self._lock_timeout = lock_timeout

    # -- plumbing ---------------------------------------------------------------------

    @property
    def url(self) -> str:
        """Where the store is (no password)."""
        return self._target.shown

    @property
    def backend(self) -> str:
        """``sqlite`` or ``postgresql``."""
        return self._target.backend

    def close(self) -> None:
        """Close all pooled connections."""
        self.engine.dispose()

    def __enter__(self) -> ExperienceStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ExperienceStore({self.url!r})"

    @contextmanager
    def _write(self, *, raise_integrity: bool = False) -> Iterator[sa.Connection]:
        """One write transaction (SQLite: ``BEGIN IMMEDIATE``).

        Args:
            raise_integrity: Let ``IntegrityError`` through (for callers that retry).
        """
        if self.readonly:
            raise StoreError(f"store {self.url} was opened for reading only; nothing was written")
        try:
            with self.engine.connect() as conn:
                conn.execution_options(**{WRITE_OPTION: True})
                with conn.begin():
                    yield conn
        except sa.exc.IntegrityError as exc:
            if raise_integrity:
                raise
            raise StoreError(f"store {self.url}: the write breaks a constraint ({_first_line(exc)}); "
                             "nothing was written") from None
        except _driver_errors() as exc:
            if is_lock_error(exc):
                raise StoreError(f"store {self.url}: {locked_message(self._lock_timeout)}") from None
            raise StoreError(f"store {self.url}: {_first_line(exc)}") from None

    @contextmanager
    def _read(self) -> Iterator[sa.Connection]:
        """One read transaction (a consistent snapshot).

        Raises:
            StoreError: Any database error of the reads inside it (e.g. "database disk
                image is malformed" from a damaged SQLite page), naming the store.
        """
        try:
            with self.engine.connect() as conn, conn.begin():
                yield conn
        except _driver_errors() as exc:
            if is_lock_error(exc):
                raise StoreError(f"store {self.url}: {locked_message(self._lock_timeout)}") from None
            raise StoreError(f"store {self.url}: {_first_line(exc)}") from None

    def revision(self) -> str:
        """The schema's migration revision."""
        with self._read() as conn:
            rev = migrate.current_revision(conn)
        if rev is None:
            raise StoreError(f"store {self.url} has no schema version")
        return rev

    # -- runs -------------------------------------------------------------------------

    def begin_run(self, info: RunInfo, wall_start: datetime | None = None) -> int:
        """Record that a run begins; the RUNNING row is committed at once.

        Returns:
            The run id.
        """
        with self._write() as conn:
            res = conn.execute(runs.insert().values(
                plan=info.plan, plan_file=info.plan_file, world=info.world, seed=int(info.seed),
                args=dict(info.args), roll_version=roll_cli.__version__, wall_start=wall_start or _now(),
                status=RunStatus.RUNNING.value, host=self._host, command=info.command,
            ))
            return int(res.inserted_primary_key[0])

    def finish_run(self, run_id: int, summary: RunSummary, experiences_: Sequence[Experience],
                   spec_ids: Mapping[str, int] | None = None, wall_end: datetime | None = None) -> list[int]:
        """Write a run's task tree, experiences and data, and its final status, atomically.

        Args:
            run_id: From :meth:`begin_run`; the run must still be RUNNING.
            summary: The interpreter's summary (its ``tasks`` become the task tree).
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
        wall_end = wall_end or _now()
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
                _bulk_insert(conn, experiences, _EXP_COLS, exp_rows)
                data_rows = _data_rows(exps, exp_id)
                if data_rows:
                    _bulk_insert(conn, data_values, _DATA_COLS, data_rows)
            conn.execute(runs.update().where(runs.c.id == run_id).values(
                status=status.value, wall_end=wall_end, sim_time=float(summary.sim_time), ticks=int(summary.ticks),
                failure_class=summary.failure_class, failure_message=summary.failure_message,
                result=summary.result, listener_errors=list(summary.listener_errors),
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
        """Reserve ``n`` experience ids no other writer can get.

        PostgreSQL: from the table's sequence (one round trip, never rolled back, so ids
        are unique across concurrent transactions). SQLite: the caller holds the write
        lock (``BEGIN IMMEDIATE``), so the next ids after the AUTOINCREMENT counter are ours.
        """
        if n == 0:
            return []
        if conn.dialect.name == "postgresql":
            # Writers take ids in turn and hold the lock to their commit, so ids become
            # visible in increasing order, as on SQLite: incremental readers (abstraction
            # watermarks, `after_id`) never skip an experience that commits late.
            conn.execute(sa.text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PG_WRITE_LOCK})
            got = conn.execute(sa.text("SELECT nextval(pg_get_serial_sequence('experiences', 'id')) "
                                       "FROM generate_series(1, :n)"), {"n": n}).scalars().all()
            return sorted(int(i) for i in got)
        top = conn.execute(sa.text(
            "SELECT max(coalesce((SELECT seq FROM sqlite_sequence WHERE name = 'experiences'), 0), "
            "coalesce((SELECT max(id) FROM experiences), 0))")).scalar_one()
        return list(range(int(top) + 1, int(top) + 1 + n))

    def runs(self, limit: int | None = None) -> list[RunRow]:
        """Runs, newest first, with their number of experiences."""
        with self._read() as conn:
            q = sa.select(runs).order_by(runs.c.id.desc())
            if limit is not None:
                q = q.limit(int(limit))
            rows = conn.execute(q).all()
            counts = self._exp_counts(conn, [r.id for r in rows])
        return [_run_row(r, counts.get(r.id, 0)) for r in rows]

    def run(self, run_id: int) -> RunRow:
        """One run; :class:`StoreError` if there is none."""
        with self._read() as conn:
            r = conn.execute(sa.select(runs).where(runs.c.id == int(run_id))).first()
            if r is None:
                raise StoreError(f"store {self.url}: no run {run_id}")
            counts = self._exp_counts(conn, [r.id])
        return _run_row(r, counts.get(r.id, 0))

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
            for chunk in _chunks(wanted):
                for eid, rid in conn.execute(sa.select(experiences.c.id, experiences.c.run_id)
                                             .where(experiences.c.id.in_(chunk))):
                    found.add(int(eid))
                    run_ids.add(int(rid))
            ordered = sorted(run_ids)
            counts = self._exp_counts(conn, ordered)
            for chunk in _chunks(ordered):
                out.extend(_run_row(r, counts.get(int(r.id), 0))
                           for r in conn.execute(sa.select(runs).where(runs.c.id.in_(chunk))))
        return sorted(out, key=lambda r: r.id), len(wanted) - len(found)

    @staticmethod
    def _exp_counts(conn: sa.Connection, run_ids: list[int]) -> dict[int, int]:
        out: dict[int, int] = {}
        for chunk in _chunks(run_ids):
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
                                                             text=text, created_at=_now()))
                    return int(res.inserted_primary_key[0])
            except sa.exc.IntegrityError:
                continue  # a concurrent writer registered it first: read it back
        raise StoreError(f"store {self.url}: could not register spec {name!r} ({content_hash})")

    def spec_hashes(self, automaton: str) -> list[tuple[str, int]]:
        """The spec versions an automaton has experiences of: (hash, count), newest first."""
        with self._read() as conn:
            q = (sa.select(specs.c.content_hash, sa.func.count(), sa.func.max(experiences.c.id).label("last"))
                 .select_from(experiences.join(specs, experiences.c.spec_id == specs.c.id))
                 .where(experiences.c.automaton == automaton).group_by(specs.c.content_hash)
                 .order_by(sa.desc("last")))
            return [(h, int(n)) for h, n, _ in conn.execute(q)]

    # -- experiences ------------------------------------------------------------------

    def _spec_filter(self, conn: sa.Connection, automaton: str, spec_hash: str | None) -> list[int] | None:
        """Spec ids to select, or ``None`` when the automaton has no experiences at all."""
        if spec_hash is None:
            spec_hash = conn.execute(
                sa.select(specs.c.content_hash).select_from(experiences.join(specs, experiences.c.spec_id == specs.c.id))
                .where(experiences.c.automaton == automaton).order_by(experiences.c.id.desc()).limit(1)).scalar()
            if spec_hash is None:
                return None
        return [int(i) for i in conn.execute(sa.select(specs.c.id).where(specs.c.content_hash == spec_hash)).scalars()]

    def _where(self, spec_ids: list[int], automaton: str, after_id: int | None,
               run_id: int | None) -> list[sa.ColumnElement[bool]]:
        cond = [experiences.c.automaton == automaton, experiences.c.spec_id.in_(spec_ids)]
        if after_id is not None:
            cond.append(experiences.c.id > int(after_id))
        if run_id is not None:
            cond.append(experiences.c.run_id == int(run_id))
        return cond

    def experiences(self, automaton: str, spec_hash: str | None = None, after_id: int | None = None,
                    with_children: bool = True, run_id: int | None = None,
                    limit: int | None = None) -> list[StoredExperience]:
        """Activations of ``automaton`` (by id), of one spec version, with their descendants.

        Args:
            automaton: The automaton's full path, e.g. ``place/grip``.
            spec_hash: The spec version; ``None`` means that of the newest activation.
            after_id: Only activations with a larger id.
            with_children: Attach all descendants (recursively).
            run_id: Only activations of this run.
            limit: At most this many (the oldest first).
        """
        with self._read() as conn:
            spec_ids = self._spec_filter(conn, automaton, spec_hash)
            if not spec_ids:
                return []
            q = (sa.select(experiences, specs.c.content_hash)
                 .select_from(experiences.join(specs, experiences.c.spec_id == specs.c.id))
                 .where(*self._where(spec_ids, automaton, after_id, run_id)).order_by(experiences.c.id))
            if limit is not None:
                q = q.limit(int(limit))
            roots = conn.execute(q).all()
            return self._build(conn, roots, with_children)

    def experience(self, exp_id: int, limit: int | None = None) -> StoredExperience:
        """One activation with its descendants; :class:`StoreError` if there is none.

        Args:
            limit: At most this many data values and children per activation (the
                first ones); the numbers left out are in ``data_omitted`` and
                ``children_omitted``. ``None`` reads everything.
        """
        with self._read() as conn:
            roots = conn.execute(sa.select(experiences, specs.c.content_hash)
                                 .select_from(experiences.join(specs, experiences.c.spec_id == specs.c.id))
                                 .where(experiences.c.id == int(exp_id))).all()
            if not roots:
                raise StoreError(f"store {self.url}: no experience {exp_id}")
            return self._build(conn, roots, True, limit=limit)[0]

    def iter_data(self, exp_id: int) -> Iterator[Datum]:
        """The data values of one activation, in order, streamed (flat memory)."""
        with self._read() as conn:
            q = (sa.select(data_values.c.name, data_values.c.event, data_values.c.seq, data_values.c.t,
                           data_values.c.kind, data_values.c.num, data_values.c.text)
                 .where(data_values.c.experience_id == int(exp_id)).order_by(data_values.c.id))
            res = conn.execution_options(stream_results=True, max_row_buffer=5000).execute(q)
            try:
                for name, event, seq, t, kind, num, text in res:
                    yield Datum(name=name, event=DataEvent(event), t=t, seq=seq,
                                value=num if kind == _NUM else _decode(kind, num, text))
            finally:
                res.close()

    def child_ids(self, exp_id: int) -> list[int]:
        """The ids of an activation's direct children, in order."""
        with self._read() as conn:
            return [int(i) for i in conn.execute(sa.select(experiences.c.id).where(
                experiences.c.parent_id == int(exp_id)).order_by(experiences.c.id)).scalars()]

    def _build(self, conn: sa.Connection, roots: list[sa.Row[Any]], with_children: bool,
               limit: int | None = None) -> list[StoredExperience]:
        rows: dict[int, sa.Row[Any]] = {int(r.id): r for r in roots}
        kids: dict[int, list[int]] = defaultdict(list)
        kids_omitted: dict[int, int] = defaultdict(int)
        if with_children:
            frontier = list(rows)
            while frontier:
                nxt: list[int] = []
                for chunk in _chunks(frontier):
                    q = (sa.select(experiences, specs.c.content_hash)
                         .select_from(experiences.join(specs, experiences.c.spec_id == specs.c.id))
                         .where(experiences.c.parent_id.in_(chunk)).order_by(experiences.c.id))
                    for r in conn.execute(q):
                        if int(r.id) not in rows:
                            parent = int(r.parent_id)
                            if limit is not None and len(kids[parent]) >= limit:
                                kids_omitted[parent] += 1
                                continue
                            rows[int(r.id)] = r
                            kids[parent].append(int(r.id))
                            nxt.append(int(r.id))
                frontier = nxt
        data: dict[int, list[Datum]] = defaultdict(list)
        data_omitted: dict[int, int] = {}
        all_ids = sorted(rows)
        for chunk in _chunks(all_ids):
            cols = (data_values.c.experience_id, data_values.c.name, data_values.c.event, data_values.c.seq,
                    data_values.c.t, data_values.c.kind, data_values.c.num, data_values.c.text)
            if limit is None:
                q = sa.select(*cols).where(data_values.c.experience_id.in_(chunk)).order_by(data_values.c.id)
                fetched = conn.execute(q).all()
            else:  # the first `limit` values of each activation, through the index: nothing more is read
                counts = sa.select(data_values.c.experience_id, sa.func.count()).where(
                    data_values.c.experience_id.in_(chunk)).group_by(data_values.c.experience_id)
                fetched = []
                for eid, n in conn.execute(counts):
                    if int(n) > limit:
                        data_omitted[int(eid)] = int(n) - int(limit)
                    if limit > 0:
                        fetched.extend(conn.execute(sa.select(*cols).where(data_values.c.experience_id == eid)
                                                    .order_by(data_values.c.id).limit(int(limit))).all())
            for eid, name, event, seq, t, kind, num, text in fetched:
                value = num if kind == _NUM else _decode(kind, num, text)
                data[int(eid)].append(Datum(name=name, event=DataEvent(event), t=t, value=value, seq=seq))
        built: dict[int, StoredExperience] = {}

        def build(i: int) -> StoredExperience:
            if i in built:
                return built[i]
            r = rows[i]
            se = StoredExperience(
                id=i, run_id=int(r.run_id), spec_hash=r.content_hash, automaton=r.automaton, parent_id=r.parent_id,
                occurrence=r.occurrence, task_id=r.task_id, t_begin=r.t_begin, t_end=r.t_end,
                outcome=TaskStatus(r.outcome), failure_class=r.failure_class, collected_at=r.collected_at,
                data=tuple(data.get(i, ())), children=tuple(build(c) for c in kids.get(i, ())),
                data_omitted=data_omitted.get(i, 0), children_omitted=kids_omitted.get(i, 0),
            )
            built[i] = se
            return se

        # build leaves first so deep trees never recurse far
        for i in sorted(rows, reverse=True):
            build(i)
        return [built[int(r.id)] for r in roots]

    def flatten(self, automaton: str, spec_hash: str | None = None, after_id: int | None = None,
                run_id: int | None = None) -> tuple[list[str], list[tuple[Any, ...]]]:
        """One row per activation of ``automaton``: metadata, then ``datum@event`` columns.

        Interval data (``datum@interval``) are lists of the samples in ``seq`` order;
        a datum an activation lacks is ``None``. Columns after :data:`FLAT_META` come in
        order of first appearance. This holds every row in memory; :meth:`iter_flat`
        gives the same rows with flat memory.
        """
        cols, rows = self.iter_flat(automaton, spec_hash=spec_hash, after_id=after_id, run_id=run_id)
        return cols, list(rows)

    def iter_flat(self, automaton: str, spec_hash: str | None = None, after_id: int | None = None,
                  run_id: int | None = None, batch: int = FLAT_BATCH) -> tuple[list[str], Iterator[tuple[Any, ...]]]:
        """:meth:`flatten` as its columns and an iterator over its rows, read ``batch``
        activations at a time (memory stays flat however many rows there are).

        The columns are found first, by one aggregate query; the rows are then read
        batch by batch, each in its own read transaction, so rows committed meanwhile
        by another process may or may not appear (as in any export of a live store).
        """
        with self._read() as conn:
            spec_ids = self._spec_filter(conn, automaton, spec_hash)
            if not spec_ids:
                return list(FLAT_META), iter(())
            where = self._where(spec_ids, automaton, after_id, run_id)
            keys = self._flat_columns(conn, where)
        names = [f"{n}@{e}" for n, e in keys]
        return [*FLAT_META, *names], self._flat_rows(where, keys, batch)

    def datum_kinds(self, automaton: str, spec_hash: str | None = None) -> dict[str, set[str]]:
        """The stored value kinds of each ``datum@event`` column of :meth:`flatten`; a
        non-finite number (stored as JSON text, ``"nan"``) counts as ``num``."""
        nonfinite = [strict_json(float(x)) for x in ("inf", "-inf", "nan")]
        with self._read() as conn:
            spec_ids = self._spec_filter(conn, automaton, spec_hash)
            if not spec_ids:
                return {}
            tagged = sa.and_(data_values.c.kind == ValueKind.JSON.value, data_values.c.text.in_(nonfinite))
            q = (sa.select(data_values.c.name, data_values.c.event, data_values.c.kind,
                           sa.case((tagged, 1), else_=0).label("nonfinite")).distinct()
                 .select_from(data_values.join(experiences, data_values.c.experience_id == experiences.c.id))
                 .where(*self._where(spec_ids, automaton, None, None)))
            out: dict[str, set[str]] = defaultdict(set)
            for name, event, kind, nf in conn.execute(q):
                out[f"{name}@{event}"].add(_NUM if nf else str(kind))
            return dict(out)

    @staticmethod
    def _flat_columns(conn: sa.Connection, where: list[sa.ColumnElement[bool]]) -> list[tuple[str, str]]:
        """The (name, event) pairs of the selected activations' data, in order of first
        appearance (by activation id, then value id), from two aggregate queries."""
        joined = data_values.join(experiences, data_values.c.experience_id == experiences.c.id)
        first = (sa.select(data_values.c.name, data_values.c.event,
                           sa.func.min(data_values.c.experience_id).label("eid"))
                 .select_from(joined).where(*where).group_by(data_values.c.name, data_values.c.event)
                 .subquery())
        q = (sa.select(first.c.name, first.c.event, first.c.eid, sa.func.min(data_values.c.id).label("vid"))
             .select_from(first.join(data_values, sa.and_(data_values.c.experience_id == first.c.eid,
                                                           data_values.c.name == first.c.name,
                                                           data_values.c.event == first.c.event)))
             .group_by(first.c.name, first.c.event, first.c.eid).order_by("eid", "vid"))
        return [(str(n), str(e)) for n, e, _eid, _vid in conn.execute(q)]

    def _flat_rows(self, where: list[sa.ColumnElement[bool]], keys: list[tuple[str, str]],
                   batch: int) -> Iterator[tuple[Any, ...]]:
        colname = {k: f"{k[0]}@{k[1]}" for k in keys}
        names = list(colname.values())
        utc: dict[Any, datetime] = {}
        empty: dict[str, Any] = {}
        last: int | None = None
        while True:
            with self._read() as conn:
                cond = list(where) if last is None else [*where, experiences.c.id > last]
                meta_q = (sa.select(experiences.c.id, experiences.c.run_id, experiences.c.parent_id,
                                    experiences.c.occurrence, experiences.c.task_id, experiences.c.t_begin,
                                    experiences.c.t_end, experiences.c.duration, experiences.c.outcome,
                                    experiences.c.failure_class, experiences.c.collected_at, specs.c.content_hash)
                          .select_from(experiences.join(specs, experiences.c.spec_id == specs.c.id))
                          .where(*cond).order_by(experiences.c.id).limit(int(batch)))
                res = conn.execute(meta_q)
                try:  # driver tuples; collected_at is converted below, once per distinct value
                    metas = res.cursor.fetchall() if res.cursor is not None else []
                finally:
                    res.close()
                if not metas:
                    return
                last = int(metas[-1][0])
                values: dict[int, dict[str, Any]] = {}
                data_q = (sa.select(data_values.c.experience_id, data_values.c.name, data_values.c.event,
                                    data_values.c.kind, data_values.c.num, data_values.c.text)
                          .where(data_values.c.experience_id.in_([int(m[0]) for m in metas]))
                          .order_by(data_values.c.experience_id, data_values.c.seq, data_values.c.id))
                res = conn.execution_options(stream_results=True).execute(data_q)
                try:  # a few thousand rows at a time (a server-side cursor on PostgreSQL); interval
                    cur_eid: int | None = None  # samples come in seq order, so no sort is needed here
                    cur: dict[str, Any] = {}
                    for part in res.partitions(_FETCH):
                        for eid, name, event, kind, num, text in part:
                            col = colname.get((name, event))
                            if col is None:  # committed after the columns were read: not in this export
                                continue
                            if eid != cur_eid:
                                cur_eid = eid
                                cur = values[eid] = {}
                            v = num if kind == _NUM else _decode(kind, num, text)
                            if event == _INTERVAL:
                                slot = cur.get(col)
                                if slot is None:
                                    cur[col] = [v]
                                else:
                                    slot.append(v)
                            else:
                                cur[col] = v
                finally:
                    res.close()
            for m in metas:
                vals = values.pop(m[0], empty)
                at = m[10]
                aware = utc.get(at)
                if aware is None and at is not None:
                    naive = datetime.fromisoformat(at) if isinstance(at, str) else at
                    aware = utc[at] = naive.replace(tzinfo=UTC)
                    if len(utc) > FLAT_BATCH:
                        utc.clear()
                yield (*m[:10], aware, m[11], *map(vals.get, names))
            if len(metas) < batch:
                return

    def dataframe(self, automaton: str, spec_hash: str | None = None, after_id: int | None = None,
                  run_id: int | None = None) -> Any:
        """:meth:`flatten` as a pandas DataFrame (pandas is optional; imported here)."""
        try:
            import pandas as pd
        except ImportError:
            raise StoreError("store.dataframe needs pandas, which is not installed (pip install pandas)") from None
        cols, rows = self.flatten(automaton, spec_hash=spec_hash, after_id=after_id, run_id=run_id)
        return pd.DataFrame.from_records(rows, columns=cols)

    def robot_path(self, run_id: int, datum: str | None = None) -> list[tuple[float, float]]:
        """The (x, y) of pose-valued data recorded during a run, in time order.

        Args:
            run_id: The run.
            datum: The datum's name; ``None`` takes every pose datum whose name contains
                ``robot``.
        """
        with self._read() as conn:
            q = (sa.select(data_values.c.t, data_values.c.text)
                 .select_from(data_values.join(experiences, data_values.c.experience_id == experiences.c.id))
                 .where(experiences.c.run_id == int(run_id), data_values.c.kind == ValueKind.POSE.value))
            q = q.where(data_values.c.name == datum) if datum is not None else q.where(
                data_values.c.name.like("%robot%"))
            rows = conn.execute(q.order_by(data_values.c.t, data_values.c.id)).all()
        out: list[tuple[float, float]] = []
        for _t, text in rows:
            p = decode_value(ValueKind.POSE.value, None, text)
            xy = (p.x, p.y)
            if not out or out[-1] != xy:
                out.append(xy)
        return out

    # -- abstractions -----------------------------------------------------------------

    def write_abstract_rows(self, abstraction: str, content_hash: str,
                            rows: Sequence[tuple[int, Mapping[str, Any]]], watermark: int | None = None) -> int:
        """Store rows of an abstraction; rows of already stored sources are skipped.

        Returns:
            The number of rows written.
        """
        rows = list(rows)
        now = _now()
        written = 0
        with self._write() as conn:
            sources = sorted({int(s) for s, _ in rows})
            existing: set[int] = set()
            for chunk in _chunks(sources):
                existing.update(int(s) for s in conn.execute(
                    sa.select(abstract_rows.c.source_id).distinct().where(
                        abstract_rows.c.abstraction == abstraction, abstract_rows.c.content_hash == content_hash,
                        abstract_rows.c.source_id.in_(chunk))).scalars())
            seqs: dict[int, int] = defaultdict(int)
            params = []
            for s, feats in rows:
                s = int(s)
                if s in existing:
                    continue
                params.append({"abstraction": abstraction, "content_hash": content_hash, "source_id": s,
                               "seq": seqs[s], "features": dict(feats), "collected_at": now})
                seqs[s] += 1
            if params:
                conn.execute(abstract_rows.insert(), params)
                written = len(params)
            mark = max([*sources, *([int(watermark)] if watermark is not None else [])], default=None)
            if mark is not None:
                ins = _dialect_insert(conn)(abstract_state).values(abstraction=abstraction,
                                                                   content_hash=content_hash, watermark=mark)
                conn.execute(ins.on_conflict_do_update(
                    index_elements=[abstract_state.c.abstraction, abstract_state.c.content_hash],
                    set_={"watermark": sa.case((abstract_state.c.watermark > ins.excluded.watermark,
                                                abstract_state.c.watermark), else_=ins.excluded.watermark)}))
        return written

    def abstract_rows(self, abstraction: str, content_hash: str, after_source: int | None = None) -> list[AbstractRow]:
        """Stored rows of an abstraction version, by source id."""
        with self._read() as conn:
            q = (sa.select(abstract_rows.c.source_id, abstract_rows.c.features, abstract_rows.c.collected_at)
                 .where(abstract_rows.c.abstraction == abstraction, abstract_rows.c.content_hash == content_hash))
            if after_source is not None:
                q = q.where(abstract_rows.c.source_id > int(after_source))
            rows = conn.execute(q.order_by(abstract_rows.c.source_id, abstract_rows.c.seq)).all()
        return [AbstractRow(int(s), f, c) for s, f, c in rows]

    def abstract_watermark(self, abstraction: str, content_hash: str) -> int | None:
        """The highest source id processed by an abstraction version, ``None`` if none."""
        with self._read() as conn:
            a = conn.execute(sa.select(abstract_state.c.watermark).where(
                abstract_state.c.abstraction == abstraction, abstract_state.c.content_hash == content_hash)).scalar()
            b = conn.execute(sa.select(sa.func.max(abstract_rows.c.source_id)).where(
                abstract_rows.c.abstraction == abstraction, abstract_rows.c.content_hash == content_hash)).scalar()
        got = [int(x) for x in (a, b) if x is not None]
        return max(got) if got else None

    def abstraction_hashes(self, abstraction: str) -> list[tuple[str, int]]:
        """The versions an abstraction has stored rows of: (content hash, rows), newest
        (last written) first."""
        with self._read() as conn:
            q = (sa.select(abstract_rows.c.content_hash, sa.func.count(), sa.func.max(abstract_rows.c.id).label("last"))
                 .where(abstract_rows.c.abstraction == abstraction).group_by(abstract_rows.c.content_hash)
                 .order_by(sa.desc("last")))
            return [(str(h), int(n)) for h, n, _ in conn.execute(q)]

    def abstraction_names(self) -> list[str]:
        """The abstractions that have stored rows, by name."""
        with self._read() as conn:
            q = sa.select(abstract_rows.c.abstraction).distinct().order_by(abstract_rows.c.abstraction)
            return [str(n) for n in conn.execute(q).scalars()]

    def iter_abstract_rows(self, abstraction: str, content_hash: str,
                           batch: int = FLAT_BATCH) -> Iterator[tuple[int, int, dict[str, Any], datetime]]:
        """The stored rows of an abstraction version as (source id, seq, features, time
        written), by source id and seq, read ``batch`` rows at a time (each batch in its
        own read transaction: memory stays flat however many rows there are)."""
        last: tuple[int, int] | None = None
        while True:
            with self._read() as conn:
                q = (sa.select(abstract_rows.c.source_id, abstract_rows.c.seq, abstract_rows.c.features,
                               abstract_rows.c.collected_at)
                     .where(abstract_rows.c.abstraction == abstraction, abstract_rows.c.content_hash == content_hash))
                if last is not None:
                    q = q.where(sa.tuple_(abstract_rows.c.source_id, abstract_rows.c.seq) > sa.tuple_(*last))
                got = conn.execute(q.order_by(abstract_rows.c.source_id, abstract_rows.c.seq).limit(int(batch))).all()
            if not got:
                return
            for s, q_seq, f, c in got:
                yield int(s), int(q_seq), f, c
            last = (int(got[-1][0]), int(got[-1][1]))

    # -- models -----------------------------------------------------------------------

    def save_model(self, name: str, spec_hash: str, blob: bytes, metrics: Mapping[str, Any],
                   trained_on: Sequence[int], meta: Mapping[str, Any]) -> int:
        """Store a new version of a model (skops bytes).

        Returns:
            The new version number (1 for the first).

        Raises:
            StoreError: ``blob`` is not skops bytes (a zip archive), e.g. a pickle.
        """
        if not isinstance(blob, bytes | bytearray | memoryview) or not bytes(blob[:4]) == _ZIP_MAGIC:
            raise StoreError(f"model {name!r}: refusing to store a blob that is not skops bytes "
                             "(models are stored with skops, never pickle)")
        for _ in range(5):
            try:
                with self._write(raise_integrity=True) as conn:
                    top = conn.execute(sa.select(sa.func.max(models.c.version)).where(models.c.name == name)).scalar()
                    version = int(top or 0) + 1
                    conn.execute(models.insert().values(
                        name=name, version=version, spec_hash=spec_hash, blob=bytes(blob), metrics=dict(metrics),
                        trained_on=[int(i) for i in trained_on], meta=dict(meta), created_at=_now()))
                return version
            except sa.exc.IntegrityError:
                continue  # a concurrent writer took this version number
        raise StoreError(f"store {self.url}: could not allocate a version for model {name!r}")

    def latest_model(self, name: str) -> ModelRow | None:
        """The newest version of a model, ``None`` if there is none."""
        with self._read() as conn:
            r = conn.execute(sa.select(models).where(models.c.name == name)
                             .order_by(models.c.version.desc()).limit(1)).first()
        return None if r is None else _model_row(r)

    def model_versions(self, name: str) -> list[tuple[int, dict[str, Any]]]:
        """(version, meta) of every version of a model, newest first, without the blobs:
        the cheap question a learned function asks before each call."""
        with self._read() as conn:
            rows = conn.execute(sa.select(models.c.version, models.c.meta).where(models.c.name == name)
                                .order_by(models.c.version.desc())).all()
        return [(int(v), dict(m or {})) for v, m in rows]

    def model(self, name: str, version: int) -> ModelRow:
        """One model version; :class:`StoreError` if there is none."""
        with self._read() as conn:
            r = conn.execute(sa.select(models).where(models.c.name == name, models.c.version == int(version))).first()
        if r is None:
            raise StoreError(f"store {self.url}: no model {name!r} version {version}")
        return _model_row(r)

    def models(self, name: str | None = None) -> list[ModelRow]:
        """Model versions, newest first."""
        q = sa.select(models).order_by(models.c.id.desc())
        if name is not None:
            q = q.where(models.c.name == name)
        with self._read() as conn:
            return [_model_row(r) for r in conn.execute(q)]

    # -- evaluations ------------------------------------------------------------------

    def save_evaluation(self, name: str, run_id: int | None, rows: Sequence[Mapping[str, Any]],
                        meta: Mapping[str, Any] | None = None) -> int:
        """Store an evaluation's rows (and what it scored, ``meta``); returns its id."""
        with self._write() as conn:
            res = conn.execute(evaluations.insert().values(name=name, run_id=run_id, rows=[dict(r) for r in rows],
                                                           created_at=_now(),
                                                           meta=dict(meta) if meta is not None else None))
            return int(res.inserted_primary_key[0])

    def evaluations(self, name: str | None = None) -> list[EvaluationRow]:
        """Stored evaluations, newest first."""
        q = sa.select(evaluations).order_by(evaluations.c.id.desc())
        if name is not None:
            q = q.where(evaluations.c.name == name)
        with self._read() as conn:
            return [EvaluationRow(int(r.id), r.name, r.run_id, r.rows, r.created_at, r.meta or {})
                    for r in conn.execute(q)]

    # -- retention and overview ----------------------------------------------------------

    def prune(self, older_than: timedelta | None = None, keep_last: int | None = None,
              automaton: str | None = None) -> int:
        """Remove activations with all their descendants and data, in one transaction.

        The candidates are the activations of ``automaton`` (any level of the hierarchy)
        or, without it, the root activations of every automaton. A candidate is removed
        if it was collected more than ``older_than`` ago (when given) and is not among
        the ``keep_last`` newest of its automaton (when given).

        Returns:
            The number of experience rows removed (descendants included).
        """
        if older_than is None and keep_last is None:
            raise StoreError("prune needs older_than and/or keep_last")
        if keep_last is not None and keep_last < 0:
            raise StoreError(f"keep_last must be >= 0, not {keep_last}")
        if older_than is not None and older_than < timedelta(0):
            raise StoreError(f"older_than must not be negative, not {older_than}")
        with self._write() as conn:
            base = experiences.c.automaton == automaton if automaton is not None else experiences.c.parent_id.is_(None)
            rn = sa.func.row_number().over(partition_by=experiences.c.automaton,
                                           order_by=experiences.c.id.desc()).label("rn")
            inner = sa.select(experiences.c.id, experiences.c.collected_at, rn).where(base).subquery()
            q = sa.select(inner.c.id)
            if keep_last is not None:
                q = q.where(inner.c.rn > int(keep_last))
            if older_than is not None:
                q = q.where(inner.c.collected_at < _now() - older_than)
            doomed = {int(i) for i in conn.execute(q).scalars()}
            frontier = sorted(doomed)
            while frontier:
                nxt: list[int] = []
                for chunk in _chunks(frontier):
                    nxt.extend(int(i) for i in conn.execute(
                        sa.select(experiences.c.id).where(experiences.c.parent_id.in_(chunk))).scalars())
                nxt = [i for i in nxt if i not in doomed]
                doomed.update(nxt)
                frontier = nxt
            ordered = sorted(doomed, reverse=True)  # children have larger ids than their parents
            for chunk in _chunks(ordered):
                conn.execute(data_values.delete().where(data_values.c.experience_id.in_(chunk)))
            for chunk in _chunks(ordered):
                conn.execute(experiences.delete().where(experiences.c.id.in_(chunk)))
        return len(doomed)

    def stats(self) -> StoreStats:
        """Counts over the whole store."""
        def count(conn: sa.Connection, t: sa.Table, *where: sa.ColumnElement[bool]) -> int:
            return int(conn.execute(sa.select(sa.func.count()).select_from(t).where(*where)).scalar_one())

        with self._read() as conn:
            by = {a: int(n) for a, n in conn.execute(sa.select(experiences.c.automaton, sa.func.count())
                                                     .group_by(experiences.c.automaton)
                                                     .order_by(experiences.c.automaton))}
            return StoreStats(
                url=self.url, backend=self.backend, revision=migrate.current_revision(conn) or "?",
                runs=count(conn, runs),
                runs_incomplete=count(conn, runs, (runs.c.status == RunStatus.RUNNING.value) | runs.c.wall_end.is_(None)),
                experiences=sum(by.values()), data_values=count(conn, data_values), specs=count(conn, specs),
                abstract_rows=count(conn, abstract_rows), models=count(conn, models),
                evaluations=count(conn, evaluations), by_automaton=by,
            )


# -- helpers ------------------------------------------------------------------------------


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


_BOOL = ValueKind.BOOL.value
_POSE = ValueKind.POSE.value
_STR = ValueKind.STR.value


def _decode(kind: str, num: float | None, text: str | None) -> Any:
    """:func:`decode_value` with fast paths for the common kinds."""
    if kind == _BOOL:
        return bool(num)
    if kind == _STR:
        return text
    if kind == _POSE and text is not None:
        x, y, z, yaw = json.loads(text)
        return Pose(float(x), float(y), float(z), float(yaw))  # float(): "nan" is a tagged coordinate
    return decode_value(kind, num, text)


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


#: From this many rows on, PostgreSQL bulk inserts use COPY.
_COPY_MIN_ROWS = 64
_INSERT_SQL: dict[tuple[str, str, tuple[str, ...]], str] = {}


def _insert_sql(dialect: sa.Dialect, table: sa.Table, cols: tuple[str, ...]) -> str:
    """The positional INSERT statement for ``cols`` of ``table``, compiled from Core."""
    key = (dialect.name, table.name, cols)
    sql = _INSERT_SQL.get(key)
    if sql is None:
        if dialect.name == "postgresql":
            from sqlalchemy.dialects.postgresql.psycopg import dialect as pg_dialect

            dialect = pg_dialect(paramstyle="format")
        stmt = table.insert().values({c: sa.bindparam(c) for c in cols})
        compiled = stmt.compile(dialect=dialect)
        if tuple(compiled.positiontup or ()) != cols:
            raise AssertionError(f"unexpected parameter order {compiled.positiontup} for {cols}")
        sql = _INSERT_SQL[key] = str(compiled)
    return sql


def _bulk_insert(conn: sa.Connection, table: sa.Table, cols: tuple[str, ...], rows: list[tuple[Any, ...]]) -> None:
    """``executemany`` of positional rows (the hot path: no per-row parameter processing).

    The statement is compiled from the Core table, values are bound parameters. On
    PostgreSQL the rows are streamed with ``COPY ... FROM STDIN`` (psycopg's row protocol:
    values never become SQL text), several times faster than ``executemany``.
    """
    if conn.dialect.name == "postgresql" and len(rows) >= _COPY_MIN_ROWS:
        from psycopg import sql

        raw = conn.connection.driver_connection
        stmt = sql.SQL("COPY {} ({}) FROM STDIN").format(sql.Identifier(table.name),
                                                         sql.SQL(", ").join(map(sql.Identifier, cols)))
        with raw.cursor() as cur, cur.copy(stmt) as copy:  # type: ignore[union-attr]
            for r in rows:
                copy.write_row(r)
        return
    conn.exec_driver_sql(_insert_sql(conn.dialect, table, cols), rows)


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
                  command=r.command)


def _model_row(r: sa.Row[Any]) -> ModelRow:
    return ModelRow(id=int(r.id), name=r.name, version=int(r.version), spec_hash=r.spec_hash, blob=bytes(r.blob),
                    metrics=r.metrics or {}, trained_on=tuple(r.trained_on or ()), meta=r.meta or {},
                    created_at=r.created_at)


def _dialect_insert(conn: sa.Connection) -> Any:
    if conn.dialect.name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    else:
        from sqlalchemy.dialects.sqlite import insert
    return insert


# -- opening ------------------------------------------------------------------------------


def open_store(url_or_path: str, *, create: bool = True, upgrade: bool = False,
               verify: bool = False, readonly: bool = False, lock_timeout: float | None = None) -> ExperienceStore:
    """Open (and with ``create``, initialize) an experience store.

    Nothing is written to a store before it is accepted: a SQLite file is first inspected
    strictly read-only (:func:`roll_cli.store.engine.inspect_sqlite_store`: header,
    tables, schema revision), and a foreign, damaged, locked or other-revision store is
    refused from there, left byte for byte as it was and without side files. Only then is
    an engine made.

    A *read* open (``readonly``: the commands that only look, ``roll store runs``,
    ``show``, ``export``, ``stats``, ``roll model``, ``agenda``, ``world show``) never
    writes: no journal-mode switch, ``query_only``, and on read-only media or in a
    read-only directory a ``mode=ro``/``immutable=1`` connection, so it works there and
    leaves no side file. A *write* open (the default) puts an accepted SQLite store in WAL
    mode, which a rollback-journal copy (``VACUUM INTO``) is then switched to.

    Args:
        url_or_path: A SQLite file path (parent directories are created) or a SQLAlchemy
            URL (``sqlite:///file.db``, ``postgresql+psycopg://user@host/db``).
        create: Give an empty or missing store the schema (all migrations).
        upgrade: Upgrade an older store's schema to this code's; without it an older
            store is refused (``roll store upgrade`` upgrades it).
        verify: Before anything else, check a SQLite file's integrity with ``PRAGMA
            quick_check`` (read-only; it reads the whole file, so only the ``roll store``
            administration commands ask for it). No effect on PostgreSQL.
        readonly: Open for reading only (implies neither ``create`` nor ``upgrade``).
        lock_timeout: Seconds to wait for another process's lock on a SQLite store
            (default 30); when it runs out the open or transaction fails with "locked by
            another process".

    Raises:
        StoreError: Missing (without ``create``), corrupt, foreign, unreachable, locked,
            older (without ``upgrade``) or newer than this code; damaged (with ``verify``);
            not writable (a write open on read-only media).
    """
    timeout = lock_timeout_s(lock_timeout)
    if readonly:
        create = upgrade = False
    target = parse_target(url_or_path)
    if target.path is None:
        return _open(target, create=create, upgrade=upgrade, readonly=readonly, lock_timeout=timeout)
    found = inspect_sqlite_store(target.path, lock_timeout=timeout)
    if found.state is FileState.OURS:
        assert found.revision is not None
        migrate.check_revision(found.revision, target.shown, upgrade=upgrade)
        if verify:
            check_sqlite_integrity(target.path, lock_timeout=timeout)
        if not readonly and not writable_here(target.path):
            raise StoreError("the store cannot be written here (the file or its directory is read-only); "
                             "commands that only read it (`roll store runs/show/export/stats`) work",
                             file=str(target.path))
        return _open(target, create=create, upgrade=upgrade, readonly=readonly, lock_timeout=timeout)
    if not create:
        what = "no store here" if found.state is FileState.MISSING else "an empty file, not an initialized store"
        raise StoreError(f"{what} (`roll store init` creates one)", file=str(target.path))
    created = False
    with _creation_lock(target.path):
        # again, under the lock: another process may have made it meanwhile
        if inspect_sqlite_file(target.path, lock_timeout=timeout) is not FileState.OURS:
            _create_atomically(target, lock_timeout=timeout)
            created = True
    store = _open(target, create=create, upgrade=upgrade, lock_timeout=timeout)
    if created:
        store.opened_at_revision = None  # it was new
    return store


def _create_atomically(target: Target, *, lock_timeout: float | None = None) -> None:
    """Initialize a new SQLite store under a temporary name in the same directory (schema,
    WAL mode), then move it into place: no process ever opens a half-made store file.
    Messages name the user's path, never the temporary one.

    It also keeps a POSIX rule from biting: closing *any* descriptor of a file drops all
    of the process's record locks on it, SQLite's included. The former creation lock
    (``flock`` on a descriptor of the store file, closed after the store was opened) did
    that, and a concurrent writer then lost its runs (found by the four-collector
    hardening test, about one run in six under load). Now no descriptor of the store
    file is opened or closed beside SQLite's own.
    """
    path = target.path
    assert path is not None
    tmp = path.with_name(f".{path.name}.{os.getpid()}.creating")
    for suffix in ("", "-wal", "-shm", "-journal"):
        Path(f"{tmp}{suffix}").unlink(missing_ok=True)
    try:
        _open(Target(target.url.set(database=str(tmp)), tmp, shown_as=path), create=True, upgrade=False,
              lock_timeout=lock_timeout).close()
        con = sqlite3.connect(tmp)
        try:  # fold the WAL into the file before it moves
            con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        finally:
            con.close()  # closed before the move: no descriptor of the file outlives this
        os.replace(tmp, path)  # atomic; only an empty file (or none) is replaced, under the lock
    except (OSError, sqlite3.Error) as exc:
        raise StoreError(f"cannot create the store: {getattr(exc, 'strerror', None) or exc}",
                         file=str(path)) from None
    finally:
        for suffix in ("", "-wal", "-shm", "-journal"):
            Path(f"{tmp}{suffix}").unlink(missing_ok=True)


@contextmanager
def _creation_lock(path: Path) -> Iterator[None]:
    """Serialize processes that create the same new SQLite store at once: an exclusive
    ``flock`` on the store's directory (the store file itself does not exist yet)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fh = os.open(path.parent, os.O_RDONLY)
    except OSError as exc:
        raise StoreError(f"cannot create the store: {exc.strerror or exc}", file=str(path)) from None
    try:
        if not writable_here(path):
            raise StoreError(f"cannot create the store: its directory {path.parent} is not writable "
                             "(read-only media or permissions)", file=str(path))
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            yield
            return
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
    finally:
        os.close(fh)


def _open(target: Target, *, create: bool, upgrade: bool, readonly: bool = False,
          lock_timeout: float | None = None) -> ExperienceStore:
    engine = make_engine(target, readonly=readonly, lock_timeout=lock_timeout)
    try:
        before = _prepare(engine, target, create=create, upgrade=upgrade, lock_timeout=lock_timeout)
    except BaseException:
        engine.dispose()
        raise
    return ExperienceStore(engine, target, before, readonly=readonly, lock_timeout=lock_timeout)


def _inspect(engine: sa.Engine, *, locked: bool = False) -> tuple[str | None, set[str]]:
    """The store's revision and table names.

    Two catalog reads: a concurrent creation can commit between them. With ``locked``
    (PostgreSQL), they run behind the migration lock, where no creation is in flight.
    """
    with engine.connect() as conn:
        if locked:
            with conn.begin():
                migrate.lock_for_migration(conn)
                names = set(migrate.table_names(conn))
                rev = migrate.current_revision(conn)
        else:
            names = set(migrate.table_names(conn))
            rev = migrate.current_revision(conn)
    return rev, names


def _prepare(engine: sa.Engine, target: Target, *, create: bool, upgrade: bool,
             lock_timeout: float | None = None) -> str | None:
    """Check (and create or upgrade) the schema; returns the revision found."""
    try:
        rev, names = _inspect(engine)
        if engine.dialect.name == "postgresql" and ((rev is None and names)
                                                    or (rev is not None and not MARKER_TABLES <= names)):
            # Another process may have committed a new schema between the two catalog
            # reads (found by the four-collector test, about one open in 30 under a
            # concurrent creation); look again behind the migration lock, which a creator
            # holds until it commits, so the two reads agree.
            rev, names = _inspect(engine, locked=True)
        if rev is None:
            if names:
                shown = ", ".join(sorted(names)[:6]) + (", ..." if len(names) > 6 else "")
                raise StoreError(f"store {target.shown}: not a roll store, the database holds other tables "
                                 f"({shown}); refusing to touch it")
            if not create:
                raise StoreError(f"store {target.shown} is not initialized (`roll store init` creates it)")
            migrate.upgrade(engine)
            return None
        if not MARKER_TABLES <= names:
            raise StoreError(f"store {target.shown}: not a roll store (an Alembic database of another application)")
        if migrate.check_revision(rev, target.shown, upgrade=upgrade):
            migrate.upgrade(engine)
        return rev
    except _driver_errors() as exc:
        if is_lock_error(exc):
            raise StoreError(f"cannot open store {target.shown}: {locked_message(lock_timeout)}") from None
        raise StoreError(f"cannot open store {target.shown}: {_first_line(exc)}") from None


