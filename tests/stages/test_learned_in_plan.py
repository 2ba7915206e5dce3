"""A shipped plan calls a learned function: the programmed fallback answers before any
model exists, and the newest model answers once `roll learn` has stored one, without
changing the plan (real kitchen, real SQLite store)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from roll_cli.stages.learn import learn
from roll_cli.stages.run import collect, run

ROOT = Path(__file__).resolve().parents[2]
SPEC = ROOT / "specs/learn/navigation_time.yaml"


@pytest.fixture(autouse=True)
def _cwd() -> None:  # type: ignore[misc]
    cwd = os.getcwd()
    os.chdir(ROOT)
    yield
    os.chdir(cwd)


def test_timed_tour_uses_fallback_then_the_learned_model(tmp_path: Path) -> None:
    store = str(tmp_path / "roll.db")
    before = run("plans/timed_tour.yaml", store, seed=4, learned_specs=[SPEC])
    assert str(before.summary.status) == "succeeded"
    collect(["specs/navigation_time.yaml"], "plans/random_navigation.yaml", store, runs=1, seed=7, args={"n": 12})
    assert learn(SPEC, store).n_rows >= 10
    after = run("plans/timed_tour.yaml", store, seed=4, learned_specs=[SPEC])
    assert str(after.summary.status) == "succeeded"
    # same seed, same world: the robot drove the same tour; only the predictions changed
    assert after.summary.sim_time == pytest.approx(before.summary.sim_time)
    assert before.summary.result != pytest.approx(after.summary.result, abs=1e-6)
    assert 0 < after.summary.result < 10 * after.summary.sim_time
