"""``roll models`` in process (typer's CliRunner on the real app, a real SQLite store):
list and show with ``--json`` and as tables readable at 80 columns, pin and unpin, and
bad input as one line, exit 2, under ``--json`` too, with nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import sqlalchemy as sa

from roll_cli.store import open_store
from tests.models.common import roll, roll_json, train_versions, write_specs


@pytest.fixture
def store(tmp_path: Path) -> str:
    url = str(tmp_path / "roll.db")
    train_versions(url, write_specs(tmp_path), 3)
    return url


def _fits(text: str, width: int = 80) -> None:
    assert text.strip()
    assert max(len(line) for line in text.splitlines()) <= width, text


def test_list(store: str) -> None:
    roll_json("models", "pin", "nav_time", "2", "--store", store)
    rows = roll_json("models", "list", "--store", store)
    assert [r["name"] for r in rows] == ["nav_time"]
    r = rows[0]
    assert (r["newest"], r["pinned"], r["function"], r["versions_total"]) == (3, 2, "nav_time", 3)
    with open_store(store) as s:
        stored = {m.version: m.metrics for m in s.model_infos("nav_time")}
    assert [v["version"] for v in r["versions"]] == [3, 2, 1]
    for v in r["versions"]:
        assert v["metrics"]["n_train"] == int(stored[v["version"]]["n_train"])
        assert v["metrics"]["mae"] == pytest.approx(stored[v["version"]]["mae"])
        assert v["trained_at"] and v["code_hash"]
    code, out, _ = roll("models", "list", "--store", store, columns=80)
    assert code == 0
    _fits(out)
    assert "newest v3, pinned v2" in out and "cv MAE" in out
    lines = {ln.split()[0]: ln for ln in out.splitlines() if ln.strip().startswith("v")}
    assert "pinned" in lines["v2"] and "newest" in lines["v3"] and "pinned" not in lines["v1"]
    assert f"{stored[3]['mae']:.3f}" in lines["v3"]
    # --limit 1: the newest and the pinned one, the rest counted
    one = roll_json("models", "list", "--store", store, "--limit", "1")[0]
    assert [v["version"] for v in one["versions"]] == [3, 2] and one["versions_omitted"] == 1


def test_show_with_lineage_and_evaluations(store: str) -> None:
    with open_store(store) as s:  # an evaluation that scored v2 (as roll evaluate stores them)
        s.save_evaluation("eval", None, [{"experience": 1, "actual": 2.0, "learned": 2.5},
                                         {"experience": 2, "actual": 4.0, "learned": 3.0}],
                          {"models": {"learned": {"problem": "nav_time", "version": 2}}, "held_out": True})
        row = s.model("nav_time", 2)
    d = roll_json("models", "show", "nav_time@2", "--store", store)
    assert (d["version"], d["chosen"], d["newest"], d["pinned"]) == (2, "explicit", 3, None)
    assert d["parameters"]["learner"] == "sklearn.tree.DecisionTreeRegressor"
    assert d["parameters"]["features"] == ["distance", "turn", "carrying"]
    assert d["lineage"]["spec_hash"] == row.spec_hash and d["lineage"]["experience"] == "nav"
    assert d["lineage"]["trained_on_experiences"] == len(row.trained_on)
    assert d["lineage"]["training_runs"] == [1, 2]  # v2 learned from the first two runs
    assert d["metrics"]["n_train"] == int(row.metrics["n_train"])
    [e] = d["evaluations"]
    assert (e["n"], e["label"], e["held_out"]) == (2, "learned", True)
    assert e["mae"] == pytest.approx(0.75) and e["rmse"] == pytest.approx((0.5 ** 2 / 2 + 0.5) ** 0.5)
    assert roll_json("models", "show", "nav_time", "--store", store)["version"] == 3  # no pin: the newest
    roll_json("models", "pin", "nav_time", "1", "--store", store)
    assert roll_json("models", "show", "nav_time", "--store", store)["chosen"] == "pinned"
    assert roll_json("models", "show", "nav_time@newest", "--store", store)["version"] == 3
    code, out, _ = roll("models", "show", "nav_time@2", "--store", store, columns=80)
    assert code == 0
    _fits(out)
    assert "evaluations that scored it" in out and "0.750" in out and "training runs" in out


def test_pin_unpin(store: str) -> None:
    assert roll_json("models", "pin", "nav_time", "2", "--store", store) == {
        "name": "nav_time", "pinned": 2, "previous": None, "newest": 3}
    code, out, _ = roll("models", "pin", "nav_time", "1", "--store", store)
    assert code == 0 and out.strip() == "pinned nav_time v1 (was v2); newest is v3"
    assert roll_json("models", "unpin", "nav_time", "--store", store) == {"name": "nav_time", "unpinned": 1}
    with open_store(store) as s:
        assert s.pinned_versions() == {}


def _pins(store: str) -> list[tuple[object, ...]]:
    eng = sa.create_engine(f"sqlite:///{store}")
    with eng.connect() as c:
        rows = [tuple(r) for r in c.execute(sa.text("SELECT * FROM model_pins"))]
    eng.dispose()
    return rows


@pytest.mark.parametrize("args,message", [
    (("pin", "nav_time", "9"), "model 'nav_time' has no version 9 (stored: 1, 2, 3)"),
    (("pin", "nope", "1"), "no model 'nope' in store"),
    (("unpin", "nope"), "no model 'nope' in store"),
    (("unpin", "nav_time"), "model 'nav_time' is not pinned"),
    (("show", "nav_time@7"), "model 'nav_time' has no version 7 (stored: 1, 2, 3)"),
    (("show", "nav_time@pinned"), "model 'nav_time' has no pinned version"),
    (("show", "nav_time@best"), "expected @pinned, @newest or @N"),
    (("show", "nope"), "no model 'nope' in store"),
    (("list", "nope"), "no model 'nope' in store"),
    # beyond a 64-bit version: one line, not the store driver's OverflowError traceback
    (("show", "nav_time@99999999999999999999"), "a model version from 1 to 9223372036854775807"),
    (("pin", "nav_time", "99999999999999999999"), "less than or equal to 9223372036854775807"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(store: str, args: tuple[str, ...], message: str) -> None:
    before = _pins(store)
    code, out, err = roll("models", *args, "--store", store)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ") and message in err, err
    code, out, err = roll("models", *args, "--store", store, "--json")
    assert code == 2 and message in json.loads(out)["error"]["message"]
    assert _pins(store) == before


def test_a_missing_store_is_not_created(tmp_path: Path) -> None:
    db = tmp_path / "none.db"
    for args in (("list",), ("pin", "m", "1"), ("unpin", "m"), ("show", "m")):
        code, _out, err = roll("models", *args, "--store", str(db))
        assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert not db.exists() and list(tmp_path.iterdir()) == []
