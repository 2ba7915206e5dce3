"""A real plan run (the shipped ``plans/timed_tour.yaml`` in the pybullet kitchen, a real
SQLite store) calls its learned ``navigation_time``: with a pin it answers from the
pinned version, and the run records which version answered and why (pinned / newest /
explicit), shown by ``roll store show`` (``--json`` too)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from roll_cli.stages.learn import learn
from roll_cli.stages.run import collect, run
from roll_cli.store import open_store
from tests.models.common import roll

ROOT = Path(__file__).resolve().parents[2]
SPEC = ROOT / "specs/learn/navigation_time.yaml"


@pytest.fixture(autouse=True)
def _cwd() -> None:  # type: ignore[misc]
    cwd = os.getcwd()
    os.chdir(ROOT)
    yield
    os.chdir(cwd)


def test_timed_tour_uses_the_pinned_version_and_records_it(tmp_path: Path) -> None:
    store = str(tmp_path / "roll.db")
    for seed in (7, 8):  # two versions, each after a short collect
        collect(["specs/navigation_time.yaml"], "plans/random_navigation.yaml", store, runs=1, seed=seed,
                args={"n": 12}, trace=False)
        learn(SPEC, store)
    with open_store(store) as s:
        assert [m.version for m in s.model_infos("navigation_time")] == [2, 1]
        s.pin_model("navigation_time", 1)
    pinned = run("plans/timed_tour.yaml", store, seed=4)  # the plan's `learned:` names the spec plainly
    assert str(pinned.summary.status) == "succeeded"
    assert [(c.version, c.calls) for c in pinned.learned_calls] == [(1, 6)]
    explicit = run("plans/timed_tour.yaml", store, seed=4, learned_specs=[f"{SPEC}@2"])
    assert [c.version for c in explicit.learned_calls] == [2]
    assert explicit.summary.result != pytest.approx(pinned.summary.result, abs=1e-9)  # another model answered
    with open_store(store) as s:
        s.unpin_model("navigation_time")
    newest = run("plans/timed_tour.yaml", store, seed=4)
    assert newest.summary.result == pytest.approx(explicit.summary.result)  # v2 is the newest
    with open_store(store) as s:
        used = {r: s.run_models(r) for r in (pinned.run_id, explicit.run_id, newest.run_id)}
        assert s.run_models(1) is None  # the collect called no learned function
    one = {"function": "navigation_time", "model": "navigation_time", "calls": 6}
    assert used == {pinned.run_id: [{**one, "version": 1, "chosen": "pinned"}],
                    explicit.run_id: [{**one, "version": 2, "chosen": "explicit"}],
                    newest.run_id: [{**one, "version": 2, "chosen": "newest"}]}
    code, out, err = roll("store", "show", str(pinned.run_id), "--store", store, "--json")
    assert code == 0, err
    assert json.loads(out)["models"] == used[pinned.run_id]
    code, out, _ = roll("store", "show", str(pinned.run_id), "--store", store, columns=80)
    assert code == 0 and "navigation_time v1 (pinned), 6 call(s)" in out
    assert max(len(line) for line in out.splitlines()) <= 80


def test_evaluate_scores_the_aliased_version_and_the_registry_shows_it(tmp_path: Path) -> None:
    from roll_cli.stages.evaluate import evaluate

    store = str(tmp_path / "roll.db")
    for seed in (7, 8):
        collect(["specs/navigation_time.yaml"], "plans/random_navigation.yaml", store, runs=1, seed=seed,
                args={"n": 12}, trace=False)
        learn(SPEC, store)
    evaluate([f"{SPEC}@1"], "plans/timed_tour.yaml", store, runs=1, seed=50)
    with open_store(store) as s:
        [ev] = s.evaluations()
        assert [m["version"] for m in ev.meta["models"].values()] == [1]
    d = json.loads(roll("models", "show", "navigation_time@1", "--store", store, "--json")[1])
    [shown] = d["evaluations"]
    assert shown["id"] == ev.id and shown["n"] == len(ev.rows) > 0 and shown["held_out"] is True
    assert json.loads(roll("models", "show", "navigation_time", "--store", store, "--json")[1])["evaluations"] == []
    # two versions of one problem scored together: each its own predictor, named by its version (they
    # overwrote each other under one label before), and both shown by the registry
    evaluate([f"{SPEC}@1", f"{SPEC}@2"], "plans/timed_tour.yaml", store, runs=1, seed=60)
    with open_store(store) as s:
        ev2 = max(s.evaluations(), key=lambda e: e.id)
        assert ev2.meta["models"] == {"navigation_time@1": {"problem": "navigation_time", "version": 1},
                                      "navigation_time@2": {"problem": "navigation_time", "version": 2}}
        assert all({"navigation_time@1", "navigation_time@2"} <= set(r) for r in ev2.rows) and ev2.rows
    for v in (1, 2):
        d = json.loads(roll("models", "show", f"navigation_time@{v}", "--store", store, "--json")[1])
        assert ev2.id in [e["id"] for e in d["evaluations"]]
    # the same version twice is refused, one line, nothing stored
    code, out, err = roll("evaluate", "--model", f"{SPEC}@1", "--model", f"{SPEC}@1", "--plan", "plans/timed_tour.yaml",
                          "--store", store, "--seed", "70")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "give each version once" in err, err
    with open_store(store) as s:
        assert len(s.evaluations()) == 2


def test_a_pinned_alias_without_a_pin_runs_nothing(tmp_path: Path) -> None:
    store = str(tmp_path / "roll.db")
    collect(["specs/navigation_time.yaml"], "plans/random_navigation.yaml", store, runs=1, seed=7,
            args={"n": 12}, trace=False)
    learn(SPEC, store)
    with open_store(store) as s:
        runs_before = s.run_count()
    code, out, err = roll("run", "plans/timed_tour.yaml", "--store", store, "--learned", f"{SPEC}@pinned",
                          "--world", "kitchen")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "learning problem 'navigation_time' has no pinned version" in err
    with open_store(store) as s:
        assert s.run_count() == runs_before
