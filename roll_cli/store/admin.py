"""Retention (pruning experiences, old model versions and old runs' task trees) and
the store's overview counts."""

from __future__ import annotations

from datetime import timedelta

import sqlalchemy as sa

from roll_cli.core.enums import RunStatus
from roll_cli.core.errors import StoreError
from roll_cli.store import migrate
from roll_cli.store.base import StoreBase, chunks, now
from roll_cli.store.rows import StoreStats
from roll_cli.store.schema import (
    abstract_rows,
    data_values,
    evaluations,
    experiences,
    model_pins,
    models,
    runs,
    specs,
    tasks,
)


class AdminPart(StoreBase):
    """Retention and counts (part of ``ExperienceStore``)."""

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
                q = q.where(inner.c.collected_at < now() - older_than)
            doomed = {int(i) for i in conn.execute(q).scalars()}
            frontier = sorted(doomed)
            while frontier:
                nxt: list[int] = []
                for chunk in chunks(frontier):
                    nxt.extend(int(i) for i in conn.execute(
                        sa.select(experiences.c.id).where(experiences.c.parent_id.in_(chunk))).scalars())
                nxt = [i for i in nxt if i not in doomed]
                doomed.update(nxt)
                frontier = nxt
            ordered = sorted(doomed, reverse=True)  # children have larger ids than their parents
            for chunk in chunks(ordered):
                conn.execute(data_values.delete().where(data_values.c.experience_id.in_(chunk)))
            for chunk in chunks(ordered):
                conn.execute(experiences.delete().where(experiences.c.id.in_(chunk)))
        return len(doomed)

    def prune_models(self, keep: int, name: str | None = None, *, dry_run: bool = False) -> list[tuple[str, int]]:
        """Remove old model versions, in one transaction.

        Of each model (or of model ``name`` only) these versions stay: the newest
        ``keep`` (``keep`` >= 1, so the newest version always stays and version numbers
        are never reused), the pinned ones (:meth:`_pinned_models`), and every version
        a stored evaluation scored (``meta["models"]``). The rest go.

        Returns:
            The (name, version) pairs removed (or, with ``dry_run``, that would be),
            by name and version.
        """
        if keep < 1:
            raise StoreError(f"--models-keep must be >= 1 (the newest version always stays), not {keep}")
        with self._write() as conn:
            rn = sa.func.row_number().over(partition_by=models.c.name, order_by=models.c.version.desc()).label("rn")
            inner = sa.select(models.c.id, models.c.name, models.c.version, rn)
            if name is not None:
                inner = inner.where(models.c.name == name)
            sub = inner.subquery()
            old = conn.execute(sa.select(sub.c.id, sub.c.name, sub.c.version).where(sub.c.rn > int(keep))).all()
            # Lock the candidates before the pins are read (PostgreSQL; SQLite's write transaction is
            # exclusive already): a concurrent pin of one of them holds it FOR SHARE until it commits,
            # so either this waits and then reads that pin, or the pin waits and finds the version gone.
            for chunk in chunks([int(i) for i, _n, _v in old]):
                conn.execute(sa.select(models.c.id).where(models.c.id.in_(chunk)).with_for_update()).all()
            kept = self._pinned_models(conn) | self._evaluated_models(conn)
            doomed = sorted((str(n), int(v), int(i)) for i, n, v in old if (str(n), int(v)) not in kept)
            if not dry_run:
                ids = [i for _n, _v, i in doomed]
                for chunk in chunks(ids):
                    conn.execute(models.delete().where(models.c.id.in_(chunk)))
        return [(n, v) for n, v, _i in doomed]

    @staticmethod
    def _pinned_models(conn: sa.Connection) -> set[tuple[str, int]]:
        """The (name, version) pairs a user pinned (``roll models pin``, table
        ``model_pins``; an unpinned row has no version)."""
        rows = conn.execute(sa.select(model_pins.c.name, model_pins.c.version)
                            .where(model_pins.c.version.is_not(None))).all()
        return {(str(n), int(v)) for n, v in rows}

    @staticmethod
    def _evaluated_models(conn: sa.Connection) -> set[tuple[str, int]]:
        """The (name, version) pairs any stored evaluation scored: its
        ``meta["models"]`` maps each label to ``{"problem": name, "version": v}``
        (evaluations stored before revision 0003 have no meta and name none)."""
        out: set[tuple[str, int]] = set()
        for meta in conn.execute(sa.select(evaluations.c.meta).where(evaluations.c.meta.is_not(None))).scalars():
            scored = meta.get("models") if isinstance(meta, dict) else None
            for m in (scored or {}).values():
                if isinstance(m, dict) and isinstance(m.get("problem"), str) and isinstance(m.get("version"), int):
                    out.add((m["problem"], int(m["version"])))
        return out

    def drop_task_trees(self, older_than: timedelta, *, dry_run: bool = False) -> tuple[int, int]:
        """Remove the task rows of finished runs that ended more than ``older_than`` ago,
        keeping the runs and their experiences; each such run is marked
        ``tasks_dropped`` (``roll store show`` then says so). Experiences keep their
        ``task_id`` (a plain number, no foreign key); nothing else reads task rows but
        ``store show``, ``world show --run`` and ``roll agenda``.

        Returns:
            The number of runs and of task rows removed (with ``dry_run``: that would be).
        """
        if older_than < timedelta(0):
            raise StoreError(f"older_than must not be negative, not {older_than}")
        at = now()
        with self._write() as conn:
            cond = [runs.c.wall_end.is_not(None), runs.c.wall_end < at - older_than, runs.c.tasks_dropped.is_(None),
                    runs.c.status != RunStatus.RUNNING.value]
            ids = [int(i) for i in conn.execute(sa.select(runs.c.id).where(*cond).order_by(runs.c.id)).scalars()]
            n_tasks = 0
            for chunk in chunks(ids):
                n_tasks += int(conn.execute(sa.select(sa.func.count()).select_from(tasks)
                                            .where(tasks.c.run_id.in_(chunk))).scalar_one())
                if not dry_run:
                    conn.execute(tasks.delete().where(tasks.c.run_id.in_(chunk)))
                    conn.execute(runs.update().where(runs.c.id.in_(chunk)).values(tasks_dropped=at))
        return len(ids), n_tasks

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
                evaluations=count(conn, evaluations), by_automaton=by, tasks=count(conn, tasks),
            )
