"""Reads of experiences: activations with their descendants and data, and the flat
table (:meth:`ExperienceReads.iter_flat`, streamed in batches) that export, abstraction
and learning read."""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Iterator, Sequence
from datetime import UTC, datetime
from typing import Any

import sqlalchemy as sa

from roll_cli.core.enums import DataEvent, TaskStatus
from roll_cli.core.errors import StoreError
from roll_cli.core.geometry import Pose
from roll_cli.core.records import Datum
from roll_cli.core.values import ValueKind, decode_value, strict_json
from roll_cli.store.base import DATA_WITH_EXP, EXP_WITH_SPEC, StoreBase, chunks
from roll_cli.store.rows import StoredExperience
from roll_cli.store.schema import data_values, experiences, specs

#: Activations per read of :meth:`ExperienceReads.iter_flat`, and driver rows per fetch.
FLAT_BATCH = 500
_FETCH = 5000
#: Metadata columns of :meth:`ExperienceReads.flatten`, before the ``datum@event`` columns.
FLAT_META = ("id", "run_id", "parent_id", "occurrence", "task_id", "t_begin", "t_end", "duration",
             "outcome", "failure_class", "collected_at", "spec_hash")
_NUM = ValueKind.NUM.value
_INTERVAL = DataEvent.INTERVAL.value


class ExperienceReads(StoreBase):
    """Activations, their data and the flat table (part of ``ExperienceStore``)."""

    def _spec_filter(self, conn: sa.Connection, automaton: str, spec_hash: str | None) -> list[int] | None:
        """Spec ids to select, or ``None`` when the automaton has no experiences at all."""
        if spec_hash is None:
            spec_hash = conn.execute(
                sa.select(specs.c.content_hash).select_from(EXP_WITH_SPEC)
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
                 .select_from(EXP_WITH_SPEC)
                 .where(*self._where(spec_ids, automaton, after_id, run_id)).order_by(experiences.c.id))
            if limit is not None:
                q = q.limit(int(limit))
            roots = conn.execute(q).all()
            return self._build(conn, roots, with_children)

    def run_experiences(self, run_id: int) -> list[StoredExperience]:
        """Every activation of one run (by id), whatever automaton and spec version recorded
        it, each with its own data; children are not attached (they are in the list, and
        ``parent_id`` links them). One indexed read of the run's rows, so the cost follows
        the run, not the store."""
        with self._read() as conn:
            roots = conn.execute(sa.select(experiences, specs.c.content_hash).select_from(EXP_WITH_SPEC)
                                 .where(experiences.c.run_id == int(run_id)).order_by(experiences.c.id)).all()
            return self._build(conn, roots, False)

    def experience(self, exp_id: int, limit: int | None = None) -> StoredExperience:
        """One activation with its descendants; :class:`StoreError` if there is none.

        Args:
            limit: At most this many data values and children per activation (the
                first ones); the numbers left out are in ``data_omitted`` and
                ``children_omitted``. ``None`` reads everything.
        """
        with self._read() as conn:
            roots = conn.execute(sa.select(experiences, specs.c.content_hash)
                                 .select_from(EXP_WITH_SPEC)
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
                for chunk in chunks(frontier):
                    q = (sa.select(experiences, specs.c.content_hash)
                         .select_from(EXP_WITH_SPEC)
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
        for chunk in chunks(all_ids):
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
                 .select_from(DATA_WITH_EXP)
                 .where(*self._where(spec_ids, automaton, None, None)))
            out: dict[str, set[str]] = defaultdict(set)
            for name, event, kind, nf in conn.execute(q):
                out[f"{name}@{event}"].add(_NUM if nf else str(kind))
            return dict(out)

    @staticmethod
    def _flat_columns(conn: sa.Connection, where: list[sa.ColumnElement[bool]]) -> list[tuple[str, str]]:
        """The (name, event) pairs of the selected activations' data, in order of first
        appearance (by activation id, then value id), from two aggregate queries."""
        joined = DATA_WITH_EXP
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
                          .select_from(EXP_WITH_SPEC)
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

    def pose_names(self, run_id: int, contains: str | None = None) -> list[str]:
        """The names of the pose-valued data recorded during a run, sorted (those whose
        name contains ``contains``, when given): what a caller picks a path from."""
        with self._read() as conn:
            q = (sa.select(data_values.c.name).distinct().select_from(DATA_WITH_EXP)
                 .where(experiences.c.run_id == int(run_id), data_values.c.kind == _POSE))
            if contains is not None:
                q = q.where(data_values.c.name.contains(contains, autoescape=True))
            return sorted(str(n) for n in conn.execute(q).scalars())

    def pose_track(self, run_id: int, names: Sequence[str]) -> list[tuple[float, float]]:
        """The (x, y) of the pose-valued data named ``names`` recorded during a run, in
        time order, without consecutive repeats."""
        if not names:
            return []
        with self._read() as conn:
            q = (sa.select(data_values.c.t, data_values.c.text).select_from(DATA_WITH_EXP)
                 .where(experiences.c.run_id == int(run_id), data_values.c.kind == _POSE,
                        data_values.c.name.in_(list(names))))
            rows = conn.execute(q.order_by(data_values.c.t, data_values.c.id)).all()
        out: list[tuple[float, float]] = []
        for _t, text in rows:
            p = decode_value(_POSE, None, text)
            xy = (p.x, p.y)
            if not out or out[-1] != xy:
                out.append(xy)
        return out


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
