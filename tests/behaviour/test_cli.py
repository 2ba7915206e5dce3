"""``roll model`` and ``roll agenda`` through typer's runner on real stores."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from roll_cli.cli.app import app
from roll_cli.store import open_store
from tests.behaviour.conftest import ROOT

runner = CliRunner()


def _json(res) -> dict:  # type: ignore[no-untyped-def]
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_model_learns_writes_and_prints(place_store: str, tmp_path: Path) -> None:
    out = tmp_path / "place.json"
    js = _json(runner.invoke(app, ["model", "--automaton", "place", "--store", place_store, "--out", str(out),
                                   "--json"]))
    assert {"format", "automaton", "nodes", "activations", "conditions", "mermaid", "written"} <= set(js)
    assert js["automaton"] == "place" and js["activations"] == 200
    assert set(js["nodes"]) == {"place", "place/grip", "place/release"}
    assert {"transitions", "outcomes", "duration", "failure_rate"} <= set(js["nodes"]["place"])
    assert js["written"]["json"] == str(out) and json.loads(out.read_text())["nodes"] == js["nodes"]
    assert js["written"]["png"] is None or Path(js["written"]["png"]).exists()
    table = runner.invoke(app, ["model", "--automaton", "place", "--store", place_store])
    assert table.exit_code == 0, table.output
    assert "PHHA of place" in table.stdout and "transitions" in table.stdout and "stateDiagram-v2" in table.stdout

    sim = _json(runner.invoke(app, ["model", "simulate", str(out), "--runs", "2000", "--seed", "4", "--json"]))
    assert {"node", "runs", "duration", "failure_rate", "outcomes", "sampler"} <= set(sim)
    assert sim["runs"] == 2000 and "durations" not in sim
    assert abs(sim["duration"]["mean"] - js["nodes"]["place"]["duration"]["mean"]) < 0.1 * js["nodes"]["place"][
        "duration"]["mean"]
    text = runner.invoke(app, ["model", "simulate", str(out), "--runs", "200", "--sampler", "fitted"])
    assert text.exit_code == 0 and "failure rate" in text.stdout


def test_model_bad_input_exits_2(place_store: str, tmp_path: Path) -> None:
    res = runner.invoke(app, ["model", "--automaton", "nope", "--store", place_store])
    assert res.exit_code == 2 and "no experiences of automaton 'nope'" in res.output and "known: place" in res.output
    empty = tmp_path / "empty.db"
    open_store(str(empty)).close()
    res = runner.invoke(app, ["model", "--automaton", "place", "--store", str(empty)])
    assert res.exit_code == 2 and "holds no experiences" in res.output
    res = runner.invoke(app, ["model", "--store", place_store])
    assert res.exit_code == 2 and "give --automaton" in res.output
    res = runner.invoke(app, ["model", "simulate", str(tmp_path / "none.json")])
    assert res.exit_code == 2 and "no such model file" in res.output
    res = runner.invoke(app, ["model", "simulate", str(tmp_path / "none.json"), "--sampler", "x"])
    assert res.exit_code == 2


def test_model_simulate_compare(nav_store: str, tmp_path: Path) -> None:
    out = tmp_path / "nav.json"
    _json(runner.invoke(app, ["model", "--automaton", "navigation", "--store", nav_store, "--out", str(out),
                              "--json"]))
    js = _json(runner.invoke(app, ["model", "simulate", str(out), "--runs", "1", "--seed", "50", "--compare",
                                   str(ROOT / "plans" / "random_navigation.yaml"), "--args", "{n: 5}",
                                   "--spec", str(ROOT / "specs" / "navigation_time.yaml"),
                                   "--store", str(tmp_path / "compare.db"), "--json"]))
    assert {"predicted", "observed", "mean_error", "mean_relative_error", "coverage_90", "ks_pvalue",
            "failure_rate_error"} <= set(js)
    assert js["observed"]["n"] == 5 and js["spec_hash_matches"] is True


def test_agenda_cli(grip_store: str, tmp_path: Path) -> None:
    js = _json(runner.invoke(app, ["agenda", "--store", grip_store, "--min-count", "3", "--json",
                                   "--out", str(tmp_path / "specs")]))
    assert {"runs", "tasks", "tests", "findings", "correction", "written"} <= set(js)
    top = js["findings"][0]
    assert (top["task"], top["context"], top["direction"]) == ("grip", "/grip-practice/stretch-grip", "worse")
    assert {"evidence", "tests", "adjusted_p", "effect", "spec", "anchor"} <= set(top)
    assert Path(js["written"][0]).read_text() == top["spec"]
    # issue 12: a second agenda into the same directory keeps the user's (edited) specs
    Path(js["written"][-1]).write_text("edited by hand\n")
    res = runner.invoke(app, ["agenda", "--store", grip_store, "--min-count", "3", "--out", str(tmp_path / "specs")])
    assert res.exit_code == 2 and "--force" in res.output and js["written"][0] in res.output, res.output
    assert Path(js["written"][-1]).read_text() == "edited by hand\n"
    assert Path(js["written"][0]).read_text() == top["spec"]
    res = runner.invoke(app, ["agenda", "--store", grip_store, "--min-count", "3", "--out", str(tmp_path / "specs"),
                              "--force"])
    assert res.exit_code == 0 and Path(js["written"][-1]).read_text() == js["findings"][-1]["spec"]
    res = runner.invoke(app, ["agenda", "--store", grip_store, "--min-count", "3"])
    assert res.exit_code == 0 and "learning agenda" in res.stdout and "stretch-grip" in res.stdout
    empty = tmp_path / "empty.db"
    open_store(str(empty)).close()
    res = runner.invoke(app, ["agenda", "--store", str(empty)])
    assert res.exit_code == 2 and "no finished runs" in res.output
    res = runner.invoke(app, ["agenda", "--store", str(tmp_path / "missing.db")])
    assert res.exit_code == 2 and "no store here" in res.output
