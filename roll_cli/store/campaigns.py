"""Collection campaigns: a ``roll collect --runs N`` with an id, its parameters, and
exactly-once runs over at-least-once execution (part of ``ExperienceStore``).

Run ``i`` of a campaign is the row with ``(campaign_id, campaign_index) = (id, i)``;
the schema's unique key (revision 0007) admits one row per index. A worker begins a
run with :meth:`CampaignPart.begin_campaign_run`:

- no row yet: a RUNNING row is inserted (committed at once, as :meth:`begin_run`);
- a complete row (any final status): ``None``, the run is already stored and this
  attempt (a retried task) must write nothing;
- a RUNNING row: left by a killed worker, or by an attempt still running elsewhere.
  It is replaced (deleted with anything of it, then inserted anew). Should that other
  attempt still be alive, its :meth:`finish_run` finds no run and writes nothing.

Either way at most one finished row per index exists, and a RUNNING row is never
counted as done (:meth:`CampaignPart.campaign_counts`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import sqlalchemy as sa

import roll_cli
from roll_cli.core.enums import RunStatus
from roll_cli.core.errors import StoreError
from roll_cli.core.records import RunInfo
from roll_cli.store.base import StoreBase, now
from roll_cli.store.rows import RunRow
from roll_cli.store.schema import campaigns, data_values, experiences, runs, tasks


@dataclass(frozen=True, slots=True)
class CampaignRow:
    """One campaign with its progress.

    Attributes:
        id: The campaign id (``roll collect --resume ID``).
        seed: Run ``i``'s seed is ``seed + i``.
        runs: How many runs the campaign asks for.
        parameters: plan, plan_file, specs, world, args, lock and trace settings.
        created_at: When it was created.
        done: Indices with a complete run (any final status).
        failed: Of those, runs that ended ``failed`` or ``error``.
        running: Indices with a RUNNING row (executing, or left by a killed worker).
    """

    id: int
    seed: int
    runs: int
    parameters: dict[str, Any]
    created_at: datetime
    done: int = 0
    failed: int = 0
    running: int = 0

    @property
    def missing(self) -> int:
        """Indices not complete: never begun or left RUNNING (what ``--resume`` runs)."""
        return self.runs - self.done

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"id": self.id, "seed": self.seed, "runs": self.runs, "parameters": self.parameters,
                "created_at": self.created_at.isoformat(), "done": self.done, "failed": self.failed,
                "running": self.running, "missing": self.missing}


@dataclass(frozen=True, slots=True)
class CampaignRunRead:
    """A campaign's complete run read back from the store (:meth:`CampaignPart.campaign_run_lines`).

    Attributes:
        index: Its campaign index.
        run: The run row.
        counts: Per automaton: activations, data values, failed activations.
        task_count: Its task rows.
        primitives: Its primitive tasks by name.
        models: The learned models its plans called (``runs.models``).
    """

    index: int
    run: RunRow
    counts: dict[str, dict[str, int]]
    task_count: int
    primitives: dict[str, int]
    models: list[dict[str, Any]]


_FAILED = (RunStatus.FAILED.value, RunStatus.ERROR.value)
_RUNNING = RunStatus.RUNNING.value


class CampaignPart(StoreBase):
    """Campaigns and their exactly-once runs (part of ``ExperienceStore``)."""

    def create_campaign(self, seed: int, runs_: int, parameters: Mapping[str, Any]) -> int:
        """Record a new campaign; returns its id."""
        with self._write() as conn:
            res = conn.execute(campaigns.insert().values(seed=int(seed), runs=int(runs_),
                                                         parameters=dict(parameters), created_at=now()))
            return int(res.inserted_primary_key[0])

    def campaign(self, campaign_id: int) -> CampaignRow:
        """One campaign with its counts; :class:`StoreError` if there is none."""
        rows = self._campaigns(campaigns.c.id == int(campaign_id))
        if not rows:
            raise StoreError(f"store {self.url}: no campaign {campaign_id}")
        return rows[0]

    def campaigns(self) -> list[CampaignRow]:
        """Every campaign with its counts, newest first."""
        return self._campaigns(None)

    def _campaigns(self, where: sa.ColumnElement[bool] | None) -> list[CampaignRow]:
        q = sa.select(campaigns).order_by(campaigns.c.id.desc())
        if where is not None:
            q = q.where(where)
        with self._read() as conn:
            rows = conn.execute(q).all()
            ids = [int(r.id) for r in rows]
            counts: dict[int, tuple[int, int, int]] = {}
            if ids:
                done = sa.func.sum(sa.case((runs.c.status != _RUNNING, 1), else_=0))
                failed = sa.func.sum(sa.case((runs.c.status.in_(_FAILED), 1), else_=0))
                running = sa.func.sum(sa.case((runs.c.status == _RUNNING, 1), else_=0))
                for cid, d, f, r in conn.execute(
                        sa.select(runs.c.campaign_id, done, failed, running)
                        .where(runs.c.campaign_id.in_(ids)).group_by(runs.c.campaign_id)):
                    counts[int(cid)] = (int(d or 0), int(f or 0), int(r or 0))
        out = []
        for r in rows:
            d, f, n = counts.get(int(r.id), (0, 0, 0))
            out.append(CampaignRow(id=int(r.id), seed=int(r.seed), runs=int(r.runs), parameters=r.parameters or {},
                                   created_at=r.created_at, done=d, failed=f, running=n))
        return out

    def campaign_missing(self, campaign_id: int) -> list[range]:
        """The indices of a campaign without a complete run, ascending, as ranges: never
        begun, or left RUNNING (a killed worker's); what ``roll collect --resume`` runs.

        Ranges, not one int per index: a fresh campaign of ``N`` runs is
        ``[range(0, N)]``. The complete indices are read in index order, streamed, so the
        memory is that of the gaps, not of the campaign's size."""
        c = self.campaign(campaign_id)
        out: list[range] = []
        start = 0
        with self._read() as conn:
            q = (sa.select(runs.c.campaign_index).where(runs.c.campaign_id == c.id, runs.c.status != _RUNNING)
                 .order_by(runs.c.campaign_index).execution_options(yield_per=10_000))
            for (i,) in conn.execute(q):
                i = int(i)
                if i > start:
                    out.append(range(start, min(i, c.runs)))
                start = max(start, i + 1)
        if start < c.runs:
            out.append(range(start, c.runs))
        return [r for r in out if r]

    def campaign_complete(self, campaign_id: int, indices: Sequence[int]) -> set[int]:
        """Which of ``indices`` (a chunk's, at most a few hundred) have a complete run."""
        found: set[int] = set()
        wanted = sorted({int(i) for i in indices})
        with self._read() as conn:
            for k in range(0, len(wanted), 500):  # chunked IN: SQLite's parameter limit
                found.update(int(i) for (i,) in conn.execute(
                    sa.select(runs.c.campaign_index).where(runs.c.campaign_id == int(campaign_id),
                                                           runs.c.status != _RUNNING,
                                                           runs.c.campaign_index.in_(wanted[k:k + 500]))))
        return found

    def begin_campaign_run(self, campaign_id: int, index: int, info: RunInfo, wall_start: datetime | None = None,
                           *, tick: float | None = None,
                           sample_rates: Mapping[str, float] | None = None) -> int | None:
        """Begin run ``index`` of a campaign (see the module docstring): the new RUNNING
        row's id, or ``None`` if the index already has a complete run (write nothing)."""
        rates = None if sample_rates is None else {str(k): float(v) for k, v in sample_rates.items()}
        key = (runs.c.campaign_id == int(campaign_id)) & (runs.c.campaign_index == int(index))
        for _ in range(5):
            try:
                with self._write(raise_integrity=True) as conn:
                    row = conn.execute(sa.select(runs.c.id, runs.c.status).where(key).with_for_update()).first()
                    if row is not None:
                        if row.status != _RUNNING:
                            return None
                        _delete_run(conn, int(row.id))
                    res = conn.execute(runs.insert().values(
                        plan=info.plan, plan_file=info.plan_file, world=info.world, seed=int(info.seed),
                        args=dict(info.args), roll_version=roll_cli.__version__, wall_start=wall_start or now(),
                        status=_RUNNING, host=self._host, command=info.command,
                        tick=None if tick is None else float(tick), sample_rates=rates,
                        campaign_id=int(campaign_id), campaign_index=int(index)))
                    return int(res.inserted_primary_key[0])
            except sa.exc.IntegrityError:
                continue  # a concurrent attempt inserted the index first: look again
        raise StoreError(f"store {self.url}: could not begin run {index} of campaign {campaign_id}")

    def campaign_run_lines(self, campaign_id: int, indices: Sequence[int]) -> list[CampaignRunRead]:
        """The complete runs of these indices (at most a few hundred), read back for a
        summary: the run row, the activations, data values and failed activations per
        automaton, the tasks per primitive (a Ray attempt that died after storing runs
        returned no summary of them)."""
        from roll_cli.store.runs import _run_row

        wanted = sorted({int(i) for i in indices})
        out: list[CampaignRunRead] = []
        with self._read() as conn:
            for k in range(0, len(wanted), 500):
                part = wanted[k:k + 500]
                rows = conn.execute(sa.select(runs).where(runs.c.campaign_id == int(campaign_id),
                                                          runs.c.status != _RUNNING,
                                                          runs.c.campaign_index.in_(part))
                                    .order_by(runs.c.campaign_index)).all()
                ids = [int(r.id) for r in rows]
                counts: dict[int, dict[str, dict[str, int]]] = {i: {} for i in ids}
                n_data = (sa.select(sa.func.count()).select_from(data_values)
                          .where(data_values.c.experience_id == experiences.c.id).scalar_subquery())
                for rid, automaton, outcome, n, d in conn.execute(
                        sa.select(experiences.c.run_id, experiences.c.automaton, experiences.c.outcome,
                                  sa.func.count(), sa.func.sum(n_data))
                        .where(experiences.c.run_id.in_(ids))
                        .group_by(experiences.c.run_id, experiences.c.automaton, experiences.c.outcome)):
                    c = counts[int(rid)].setdefault(str(automaton), {"activations": 0, "data": 0, "failures": 0})
                    c["activations"] += int(n)
                    c["data"] += int(d or 0)
                    c["failures"] += int(n) if outcome == "failed" else 0
                prims: dict[int, dict[str, int]] = {i: {} for i in ids}
                n_tasks: dict[int, int] = dict.fromkeys(ids, 0)
                for rid, kind, name, n in conn.execute(
                        sa.select(tasks.c.run_id, tasks.c.kind, tasks.c.name, sa.func.count())
                        .where(tasks.c.run_id.in_(ids)).group_by(tasks.c.run_id, tasks.c.kind, tasks.c.name)):
                    n_tasks[int(rid)] += int(n)
                    if kind == "primitive":
                        prims[int(rid)][str(name)] = int(n)
                for r in rows:
                    i = int(r.id)
                    n_exp = sum(c["activations"] for c in counts[i].values())
                    out.append(CampaignRunRead(index=int(r.campaign_index), run=_run_row(r, n_exp), counts=counts[i],
                                               task_count=n_tasks[i], primitives=prims[i],
                                               models=[dict(m) for m in r.models or ()]))
        return out

    def run_exists(self, run_id: int) -> bool:
        """Whether a run row with this id exists (an attempt's row may have been replaced)."""
        with self._read() as conn:
            return conn.execute(sa.select(runs.c.id).where(runs.c.id == int(run_id))).first() is not None


def _delete_run(conn: sa.Connection, run_id: int) -> None:
    """Remove a RUNNING row and anything of it (a RUNNING run has no experiences, since
    :meth:`finish_run` writes them atomically with its final status; deleted anyway)."""
    exp_ids = sa.select(experiences.c.id).where(experiences.c.run_id == run_id).scalar_subquery()
    conn.execute(data_values.delete().where(data_values.c.experience_id.in_(exp_ids)))
    conn.execute(experiences.update().where(experiences.c.run_id == run_id).values(parent_id=None))
    conn.execute(experiences.delete().where(experiences.c.run_id == run_id))
    conn.execute(tasks.delete().where(tasks.c.run_id == run_id))
    conn.execute(runs.delete().where(runs.c.id == run_id))
