"""Consistency checks of a store after a fault, on SQLite and PostgreSQL (plain SQL)."""

from __future__ import annotations

from dataclasses import dataclass

import sqlalchemy as sa


@dataclass(frozen=True)
class StoreState:
    """What a store holds, as far as the fault tests care."""

    complete_runs: int
    incomplete_runs: int
    experiences: int
    abstract_rows: int
    models: int


def sa_url(url_or_path: str) -> str:
    """A SQLAlchemy URL for a bare SQLite path."""
    return url_or_path if "://" in url_or_path else f"sqlite:///{url_or_path}"


def check_consistent(url_or_path: str, *, per_run: int | None = None) -> StoreState:
    """Assert the invariants of the store contract and return its counts.

    * SQLite: ``PRAGMA integrity_check`` is ``ok``;
    * no experience without its run, no datum without its experience, no child without
      its parent, no task without its run;
    * no run marked complete without its end time, no RUNNING run with an end time;
    * a RUNNING (cut-off) run holds no experiences (its transaction never committed);
    * with ``per_run``: every complete run has exactly that many experiences.
    """
    eng = sa.create_engine(sa_url(url_or_path))
    try:
        with eng.connect() as c:
            q = lambda sql: c.execute(sa.text(sql)).scalar()  # noqa: E731
            if eng.dialect.name == "sqlite":
                assert c.execute(sa.text("PRAGMA integrity_check")).scalar() == "ok"
            assert q("select count(*) from experiences e left join runs r on r.id = e.run_id "
                     "where r.id is null") == 0, "experience without its run"
            assert q("select count(*) from data_values d left join experiences e on e.id = d.experience_id "
                     "where e.id is null") == 0, "datum without its experience"
            assert q("select count(*) from experiences e left join experiences p on p.id = e.parent_id "
                     "where e.parent_id is not null and p.id is null") == 0, "child without its parent"
            assert q("select count(*) from tasks t left join runs r on r.id = t.run_id where r.id is null") == 0
            assert q("select count(*) from runs where status <> 'running' and wall_end is null") == 0, \
                "run marked complete without its end"
            assert q("select count(*) from runs where status = 'running' and wall_end is not null") == 0
            assert q("select count(*) from experiences e join runs r on r.id = e.run_id "
                     "where r.status = 'running'") == 0, "a cut-off run holds experiences"
            if per_run is not None:
                bad = c.execute(sa.text(
                    "select r.id, count(e.id) from runs r left join experiences e on e.run_id = r.id "
                    "where r.status <> 'running' group by r.id having count(e.id) <> :n"), {"n": per_run}).all()
                assert not bad, f"complete runs with a wrong number of experiences: {bad}"
            return StoreState(
                complete_runs=q("select count(*) from runs where status <> 'running'"),
                incomplete_runs=q("select count(*) from runs where status = 'running'"),
                experiences=q("select count(*) from experiences"),
                abstract_rows=q("select count(*) from abstract_rows"),
                models=q("select count(*) from models"),
            )
    finally:
        eng.dispose()
