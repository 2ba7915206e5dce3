"""Revision 0008 on a store that has data (SQLite file and PostgreSQL): ``roll store
upgrade`` from 0007 keeps every run, task, experience, value and model, adds
``model_pins`` and ``runs.models`` (NULL for the runs stored before), and the upgraded
store pins; a store made fresh has the same schema (tests/store/test_migrations.py
compares the head with the code's tables)."""

from __future__ import annotations

import json

import sqlalchemy as sa

from roll_cli.store import migrate, open_store
from roll_cli.store.engine import make_engine, parse_target
from tests.models.common import roll
from tests.store.test_migrations import _fill_0001


def _dump(eng: sa.Engine) -> dict[str, list[tuple[object, ...]]]:
    out = {}
    with eng.connect() as c:
        for t in ("runs", "tasks", "specs", "experiences", "data_values", "models", "campaigns"):
            cols = [r for r in sa.inspect(c).get_columns(t) if r["name"] != "models"]
            names = ", ".join(f'"{r["name"]}"' for r in cols)
            out[t] = [tuple(r) for r in c.execute(sa.text(f"SELECT {names} FROM {t} ORDER BY 1, 2"))]
    return out


def test_upgrade_from_0007_keeps_data_and_pins(store_url: str) -> None:
    eng = make_engine(parse_target(store_url))
    migrate.upgrade(eng, "0001")
    _fill_0001(eng)
    migrate.upgrade(eng, "0007")
    before = _dump(eng)
    assert before["runs"] and before["models"] and before["data_values"]
    eng.dispose()
    code, out, err = roll("store", "upgrade", "--store", store_url, "--json")
    assert code == 0, err
    assert json.loads(out)["before"] == "0007" and json.loads(out)["after"] == migrate.head_revision() == "0008"
    eng = make_engine(parse_target(store_url))
    assert _dump(eng) == before
    with eng.connect() as c:
        assert c.execute(sa.text("SELECT count(*) FROM runs WHERE models IS NOT NULL")).scalar_one() == 0
        assert c.execute(sa.text("SELECT count(*) FROM model_pins")).scalar_one() == 0
    eng.dispose()
    with open_store(store_url) as s:
        assert s.run_models(1) is None
        s.pin_model("m", 1)
        assert s.pinned_versions() == {"m": 1}
        assert s.prune_models(1) == []
