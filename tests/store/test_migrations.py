"""Schema migrations: a store made at 0001 with data is upgraded to head without loss;
older stores are refused without ``upgrade``; newer ones always; the head schema matches
the code's tables."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest
import sqlalchemy as sa

from roll_cli.core.enums import DataEvent, RunStatus, TaskStatus
from roll_cli.core.errors import StoreError
from roll_cli.core.geometry import Pose
from roll_cli.store import migrate, open_store
from roll_cli.store.engine import make_engine, parse_target
from roll_cli.store.schema import metadata


def _engine_at(url: str, revision: str) -> sa.Engine:
    eng = make_engine(parse_target(url))
    migrate.upgrade(eng, revision)
    return eng


def _fill_0001(eng: sa.Engine) -> None:
    """Rows as a roll of schema 0001 wrote them (raw SQL against the 0001 tables)."""
    ts = datetime(2026, 3, 4, 5, 6, 7)
    with eng.begin() as c:
        c.execute(sa.text("INSERT INTO runs (id, plan, plan_file, world, seed, args, roll_version, wall_start, "
                          "wall_end, sim_time, ticks, status) VALUES (1, 'p', 'plans/p.yaml', 'kitchen', 3, "
                          "'{\"k\": 1}', '0.0.9', :ts, :ts, 9.5, 95, 'succeeded')"), {"ts": ts})
        c.execute(sa.text("INSERT INTO runs (id, plan, world, seed, roll_version, wall_start, status) "
                          "VALUES (2, 'p', 'kitchen', 4, '0.0.9', :ts, 'running')"), {"ts": ts})
        c.execute(sa.text("INSERT INTO tasks (run_id, task_id, path, kind, name, status, t_begin, t_end) "
                          "VALUES (1, 1, '/p', 'plan', 'p', 'succeeded', 0.0, 9.5)"))
        c.execute(sa.text("INSERT INTO specs (id, kind, name, content_hash, text, created_at) "
                          "VALUES (1, 'experience', 'k', 'h0', 'text', :ts)"), {"ts": ts})
        c.execute(sa.text("INSERT INTO experiences (id, run_id, spec_id, automaton, parent_id, occurrence, task_id, "
                          "t_begin, t_end, outcome, failure_class, collected_at) VALUES "
                          "(1, 1, 1, 'place', NULL, 0, 1, 1.0, 4.5, 'succeeded', NULL, :ts), "
                          "(2, 1, 1, 'place/grip', 1, 0, 1, 2.0, NULL, 'cancelled', NULL, :ts)"), {"ts": ts})
        c.execute(sa.text("INSERT INTO data_values (experience_id, name, event, seq, t, kind, num, text) VALUES "
                          "(1, 'x', 'begin', 0, 1.0, 'num', 2.5, NULL), "
                          "(1, 'at', 'end', 0, 4.5, 'pose', NULL, '[1.0, 2.0, 0.0, 0.5]'), "
                          "(2, 'f', 'interval', 0, 2.1, 'num', 1.0, NULL), "
                          "(2, 'f', 'interval', 1, 2.2, 'num', 2.0, NULL)"))
        c.execute(sa.text("INSERT INTO models (name, version, spec_hash, blob, metrics, trained_on, meta, created_at) "
                          "VALUES ('m', 1, 'h0', :b, '{}', '[1]', '{}', :ts)"), {"b": b"PK\x03\x04zz", "ts": ts})
        if c.dialect.name == "postgresql":  # explicit ids above: move the sequences on, as 0001's roll did
            for t in ("runs", "specs", "experiences"):
                c.execute(sa.text(f"SELECT setval(pg_get_serial_sequence('{t}', 'id'), (SELECT max(id) FROM {t}))"))


def test_upgrade_from_0001_keeps_everything(store_url: str) -> None:
    assert migrate.known_revisions()[0] == "0001" and migrate.head_revision() != "0001"
    eng = _engine_at(store_url, "0001")
    _fill_0001(eng)
    eng.dispose()
    with pytest.raises(StoreError, match="revision 0001.*roll store upgrade"):
        open_store(store_url)
    with open_store(store_url, upgrade=True) as s:
        assert s.revision() == migrate.head_revision()
        r1, r2 = s.run(1), s.run(2)
        assert (r1.plan, r1.seed, r1.args, r1.sim_time, r1.status, r1.host) == ("p", 3, {"k": 1}, 9.5,
                                                                               RunStatus.SUCCEEDED, None)
        assert r1.wall_end == datetime(2026, 3, 4, 5, 6, 7, tzinfo=UTC) and r2.incomplete
        assert len(s.tasks(1)) == 1 and s.tasks(1)[0].locals == {}  # 0003: no locals recorded before
        [place] = s.experiences("place", "h0")
        assert place.value("x", DataEvent.BEGIN) == 2.5 and place.value("at") == Pose(1.0, 2.0, 0.0, 0.5)
        [grip] = place.children
        assert grip.outcome is TaskStatus.CANCELLED and [d.value for d in grip.samples("f")] == [1.0, 2.0]
        cols, rows = s.flatten("place", "h0")
        assert dict(zip(cols, rows[0], strict=True))["duration"] == pytest.approx(3.5)  # backfilled by 0002
        assert s.latest_model("m") is not None and s.latest_model("m").trained_on == (1,)  # type: ignore[union-attr]
        # and the upgraded store takes new writes
        from tests.store import factory

        sid = s.register_spec("experience", "k", "h0", "text")
        run = s.begin_run(factory.info(), datetime.now(UTC))
        s.finish_run(run, factory.summary(), factory.tree("h0"), {"h0": sid})
        assert len(s.experiences("place", "h0")) == 3
        assert min(e.id for e in s.experiences("place", "h0")[1:]) > 2  # ids continue after the old ones


def test_head_schema_matches_the_code(store_url: str) -> None:
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    with open_store(store_url) as s, s.engine.connect() as c:
        diff = compare_metadata(MigrationContext.configure(c), metadata)
    # types of the JSON/UTC decorators compare equal to their TEXT/DATETIME impls
    assert diff == [], diff


def test_newer_store_is_refused(store_url: str) -> None:
    open_store(store_url).close()
    eng = make_engine(parse_target(store_url))
    with eng.begin() as c:
        c.execute(sa.text("UPDATE alembic_version SET version_num = '9999'"))
    eng.dispose()
    for upgrade in (False, True):
        with pytest.raises(StoreError, match="revision 9999, newer than this roll"):
            open_store(store_url, upgrade=upgrade)


def test_upgrade_from_0003_keeps_runs_and_adds_their_command(store_url: str) -> None:
    """0004 adds ``runs.command``: runs stored before keep every field and have no
    command (``roll store runs`` shows "—"); runs stored after carry theirs."""
    eng = _engine_at(store_url, "0001")
    _fill_0001(eng)
    migrate.upgrade(eng, "0003")
    eng.dispose()
    with open_store(store_url, upgrade=True) as s:
        assert s.revision() == migrate.head_revision()
        r1, r2 = s.run(1), s.run(2)
        assert (r1.plan, r1.seed, r1.args, r1.sim_time, r1.command) == ("p", 3, {"k": 1}, 9.5, None)
        assert r2.incomplete and r2.command is None and r1.to_json()["command"] is None
        from dataclasses import replace

        from tests.store import factory

        run = s.begin_run(replace(factory.info(), command="evaluate"), datetime.now(UTC))
        s.finish_run(run, factory.summary(), [], {})
        assert s.run(run).command == "evaluate" and s.runs()[0].command == "evaluate"
