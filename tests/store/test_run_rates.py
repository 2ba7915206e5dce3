"""Runs store the world's tick and the effective interval rates (issue 17, part 3;
revision 0006): an upgraded store keeps its runs (rates not recorded), and ``roll
collect`` stores what it sampled at."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import sqlalchemy as sa

from roll_cli.store import migrate, open_store
from roll_cli.store.engine import make_engine, parse_target

ROOT = Path(__file__).resolve().parents[2]


def test_upgrade_from_0005_keeps_runs_without_rates(store_url: str) -> None:
    from tests.store import factory
    from tests.store.test_migrations import _fill_0001

    eng = make_engine(parse_target(store_url))
    migrate.upgrade(eng, "0001")
    _fill_0001(eng)
    migrate.upgrade(eng, "0005")
    eng.dispose()
    with open_store(store_url, upgrade=True) as s:
        assert s.revision() == migrate.head_revision() and s.revision() >= "0006"
        r1 = s.run(1)
        assert (r1.plan, r1.seed, r1.args, r1.sim_time, r1.tick, r1.sample_rates) == ("p", 3, {"k": 1}, 9.5, None,
                                                                                      None)
        assert r1.to_json()["sample_rates"] is None
        run = s.begin_run(factory.info(), datetime.now(UTC), tick=0.1, sample_rates={"k/nav": 10.0})
        s.finish_run(run, factory.summary(), [], {})
        assert (s.run(run).tick, s.run(run).sample_rates) == (0.1, {"k/nav": 10.0})
    eng = make_engine(parse_target(store_url))
    with eng.connect() as c:  # nothing lost: the two old runs and the new one
        assert c.execute(sa.text("SELECT count(*) FROM runs")).scalar() == 3
    eng.dispose()


def test_collect_stores_the_effective_rates(tmp_path: Path) -> None:
    from roll_cli.stages.run import collect

    spec = tmp_path / "fast.yaml"
    spec.write_text("automata:\n"
                    "  - automaton: nav\n    invariant: {plan-execution: navigate}\n"
                    "    interval: {rate: 20, data: {x: fluent(\"robot\")}}\n"
                    "  - automaton: slow\n    invariant: {plan-execution: navigate}\n"
                    "    interval: {rate: 4, data: {x: fluent(\"robot\")}}\n"
                    "  - automaton: once\n    invariant: {plan-execution: navigate}\n    begin: {t: fluent(\"robot\")}\n")
    url = f"sqlite:///{tmp_path / 's.db'}"
    out = collect([spec], ROOT / "tests" / "automata" / "plans" / "place.yaml", url, plan_name="set-table",
                  world_file="toy")
    assert any("capped at 10 Hz" in w for w in out.warnings)
    with open_store(url, readonly=True) as s:
        [run] = s.runs()
        assert run.tick == 0.1
        assert run.sample_rates == {"fast/nav": 10.0, "fast/slow": 4.0, "robot-path/robot-path": 2.0}
