"""One RunInfo per run: ``Interpreter.run_info`` builds it, ``run(..., info=)`` publishes it."""

from __future__ import annotations

from pathlib import Path

import pytest

from roll_cli.core.errors import SpecError
from roll_cli.plan import Interpreter
from roll_cli.world.toy import ToyWorld
from tests.plan.recording import Recorder, load, write

PLANS = """
    plans:
      main:
        params: {n: 1}
        body:
          - count: {n: "n"}
    """


class InfoRecorder(Recorder):
    """Keeps the RunInfo object it was given."""

    def on_run_begin(self, run):  # type: ignore[no-untyped-def]
        self.info = run
        super().on_run_begin(run)


def _interp(tmp_path: Path) -> tuple[Interpreter, InfoRecorder]:
    w = ToyWorld()
    rec = InfoRecorder()
    return Interpreter(load(write(tmp_path, PLANS), w), w, listeners=[rec]), rec


def test_the_given_info_is_published_and_kept_in_the_summary(tmp_path: Path) -> None:
    interp, rec = _interp(tmp_path)
    info = interp.run_info("main", {"n": 2}, 7, plan_file="plans/named-by-the-user.yaml", command="run")
    assert (info.plan, info.plan_file, info.world, info.seed, dict(info.args), info.command) == (
        "main", "plans/named-by-the-user.yaml", "toy", 7, {"n": 2}, "run")
    summary = interp.run("main", {"n": 2}, seed=7, info=info)
    assert rec.info is info
    assert summary.info is info


def test_without_info_it_is_built_as_before(tmp_path: Path) -> None:
    interp, rec = _interp(tmp_path)
    summary = interp.run("main", {"n": 2}, seed=3)
    lib = interp.library
    assert summary.info == rec.info
    assert (rec.info.plan, rec.info.plan_file, rec.info.world, rec.info.seed, dict(rec.info.args),
            rec.info.command) == ("main", lib.get("main").file, "toy", 3, {"n": 2}, None)
    assert interp.run_info("main", {"n": 2}, 3) == rec.info


@pytest.mark.parametrize(("plan", "seed"), [("main", 8), ("other", 7)])
def test_info_of_another_plan_or_seed_is_refused_before_anything_runs(tmp_path: Path, plan: str,
                                                                      seed: int) -> None:
    from roll_cli.core.records import RunInfo

    interp, rec = _interp(tmp_path)
    with pytest.raises(ValueError, match="the run info is for plan"):
        interp.run("main", {}, seed=7, info=RunInfo(plan, None, "toy", seed))
    assert rec.events == []


def test_run_info_of_an_unknown_plan_is_a_spec_error(tmp_path: Path) -> None:
    interp, _ = _interp(tmp_path)
    with pytest.raises(SpecError, match="unknown plan 'nope'"):
        interp.run_info("nope", {}, 0)
