"""The agenda and the PHHA calibration on real pybullet kitchen runs in real SQLite stores."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from roll_cli.automata import compile_task_path, load_experience_spec
from roll_cli.behaviour import anchor_pattern, glob_match
from roll_cli.core.errors import SpecError, StoreError
from roll_cli.stages.agenda import agenda
from roll_cli.stages.model import compare, learn_model, simulate_model
from roll_cli.stages.run import RunResult, collect
from roll_cli.store import open_store
from tests.behaviour.conftest import GRIP_PLAN, ROOT

#: Calibration tolerance of the navigation PHHA: predicted mean duration within 20 % of
#: the mean observed over 4 fresh runs of 12 random goals (48 navigations; measured:
#: -11.7 % for seed 100); the observed durations inside the predicted 5-95 % interval
#: for 70 % or more (0.90 measured); failure rates within 0.1.
MEAN_TOL = 0.20


def test_agenda_ranks_the_hard_grip_context_first(grip_store: str, tmp_path: Path) -> None:
    out = tmp_path / "agenda"
    result = agenda(grip_store, min_count=3, out=out)
    top = result.findings[0]
    assert (top.task, top.kind, top.context, top.direction) == ("grip", "primitive", "/grip-practice/stretch-grip",
                                                               "worse")
    here, there = top.evidence["context"], top.evidence["other_contexts"]
    assert (here["n"], here["failures"], here["failure_classes"]) == (8, 8, {"grip-out-of-reach": 8})
    assert (there["n"], there["failures"]) == (14, 0)  # 8 reachable grips + 6 of set-the-table
    assert there["runs"] == 3 and here["runs"] == 2
    fisher = next(t for t in top.tests if t["measure"] == "failure_rate")
    assert fisher["test"] == "fisher-exact" and fisher["p"] < 1e-5 and fisher["adjusted_p"] >= fisher["p"]
    assert fisher["risk_difference"] == 1.0
    assert top.strength == fisher["adjusted_p"] <= 0.05
    # every finding is ranked, significant, and no other finding is stronger than the top one
    assert [f.rank for f in result.findings] == list(range(1, len(result.findings) + 1))
    assert all(f.strength <= result.alpha for f in result.findings)
    assert all(f.strength >= top.strength for f in result.findings[1:] if f.direction == "worse")
    assert top.anchor == "/grip-practice/**/stretch-grip/**/grip"
    assert result.written[0].endswith("01-grip-in-stretch-grip.yaml") and len(result.written) == len(result.findings)
    js = result.to_json()
    assert js["findings"][0]["evidence"]["context"]["failure_rate"] == 1.0 and js["correction"] == "bh"

    # the generated spec validates against the plans and collects exactly that context's grips
    spec = Path(result.written[0])
    loaded = load_experience_spec(spec)
    assert [a.path for a in loaded.walk()] == ["grip-in-stretch-grip"]
    db = tmp_path / "second.db"
    whole: list[RunResult] = []
    collect([spec], GRIP_PLAN, str(db), runs=1, seed=7, args={"rounds": 3}, on_run=whole.append)
    (run,) = whole  # the run's experiences and task tree: the summary of collect keeps neither
    tasks = {t.id: t for t in run.summary.tasks}
    exps = run.experiences
    assert len(exps) == 3
    assert all(tasks[e.task_id].path == "/grip-practice/stretch-grip/grip" for e in exps)
    assert all(str(e.outcome) == "failed" and e.failure_class == "grip-out-of-reach" for e in exps)
    assert {e.value("object", "begin") for e in exps} == {"pasta"}
    assert all(e.value("robot", "begin") is not None and e.value("duration") > 0 for e in exps)
    n_grips = sum(1 for t in run.summary.tasks if t.name == "grip")
    assert n_grips == 6  # the reachable grips ran too, and were not recorded
    other: list[RunResult] = []
    collect([spec], ROOT / "plans" / "set_table.yaml", str(db), runs=1, on_run=other.append)
    assert other[0].experiences == ()  # grips of other contexts are not recorded


def test_agenda_options_and_errors(grip_store: str, tmp_path: Path) -> None:
    strict = agenda(grip_store, min_count=3, correction="holm")
    assert strict.findings[0].context == "/grip-practice/stretch-grip"
    assert strict.correction == "holm" and len(strict.findings) <= len(agenda(grip_store, min_count=3).findings)
    assert agenda(grip_store, min_count=100).findings == []  # nothing has that many tasks
    only = agenda(grip_store, min_count=3, plan="set-the-table")
    assert all(f.context.startswith("/set-the-table") for f in only.candidates)
    with pytest.raises(SpecError, match="correction"):
        agenda(grip_store, correction="bonferroni")
    empty = tmp_path / "empty.db"
    open_store(str(empty)).close()
    with pytest.raises(StoreError, match="no finished runs"):
        agenda(str(empty))


def test_anchor_patterns_are_exact_on_the_observed_paths() -> None:
    # the readable form when it separates the context from the others
    assert anchor_pattern("/clean-floor/go-to", "navigate", ["/clean-floor/for-each/go-to/with-retry/navigate"],
                          ["/set-the-table/go-to/with-retry/navigate"]) == ["/clean-floor/**/go-to/**/navigate"]
    # `/a/**/x` would also match the task in context /a/b: the literal path instead
    assert anchor_pattern("/a", "x", ["/a/x"], ["/a/b/x", "/c/x"]) == ["/a/x"]
    # per-position wildcards when the observed paths differ in one segment only
    assert anchor_pattern("/a", "x", ["/a/loop/x", "/a/seq/x"], ["/a/b/c/x"]) == ["/a/*/x"]
    # and each literal path when even that would match another context
    assert anchor_pattern("/a", "x", ["/a/loop/x", "/a/seq/x"], ["/a/b/x"]) == ["/a/loop/x", "/a/seq/x"]
    # our glob agrees with the automata's task-path compiler
    for pat, path in [("/a/**/x", "/a/x"), ("/a/**/x", "/a/b/c/x"), ("/a/*/x", "/a/b/x"), ("/a/*/x", "/a/b/c/x"),
                      ("a/x", "/q/a/x"), ("/a/x", "/q/a/x"), ("/a/?/x", "/a/b/x")]:
        assert glob_match(pat, path) == bool(compile_task_path(pat).fullmatch(path)), (pat, path)


def test_navigation_phha_is_calibrated_on_fresh_runs(nav_store: str, tmp_path: Path) -> None:
    model_file = tmp_path / "navigation.json"
    learnt = learn_model("navigation", nav_store, out=model_file).model
    nav = learnt["nodes"]["navigation"]
    assert nav["n"] == 48 and learnt["runs"] == 4 and nav["duration"]["fit"] is not None
    cwd = os.getcwd()
    os.chdir(ROOT)  # the spec is found by its content hash under specs/
    try:
        cal = compare(model_file, ROOT / "plans" / "random_navigation.yaml", 4, str(tmp_path / "fresh.db"), seed=100,
                      args={"n": 12})
    finally:
        os.chdir(cwd)
    assert cal["spec"].endswith("navigation_time.yaml") and cal["spec_hash_matches"]
    assert cal["observed"]["n"] == 48 and len(cal["runs"]) == 4
    assert abs(cal["mean_relative_error"]) <= MEAN_TOL, cal
    assert cal["coverage_90"] >= 0.7
    assert abs(cal["failure_rate_error"]) <= 0.1
    # the prediction is not the observation: they come from different runs
    assert cal["predicted"]["mean"] != cal["observed"]["mean"]


def test_compare_finds_the_shipped_spec_from_any_directory(nav_store: str, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """The model's spec is found by name among roll's shipped specs, whatever the working
    directory (issue 13: nothing depends on it but the paths a user types)."""
    model_file = tmp_path / "navigation.json"
    learn_model("navigation", nav_store, out=model_file)
    monkeypatch.chdir(tmp_path)  # no specs/ here
    res = compare(model_file, ROOT / "plans" / "random_navigation.yaml", 1, str(tmp_path / "cmp.db"), args={"n": 3})
    assert res["observed"]["n"] == 3 and res["spec_hash_matches"] is True


#: The hierarchical `place` PHHA (3 cook-pasta runs, 9 activations): predicted mean
#: within 5 % of 3 fresh runs (measured +0.5 %).
PLACE_TOL = 0.05


def test_hierarchical_place_phha_on_the_kitchen(place_kitchen_store: str, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    model_file = tmp_path / "place.json"
    spec = tmp_path / "grip_distance.yaml"
    spec.write_text("behaviour-model:\n  conditions:\n    - node: place/grip\n"
                    "      given: \"distance(begin('robot'), begin('object'))\"\n      bins: [0, 0.5, 0.7, 1.0]\n")
    m = learn_model("place", place_kitchen_store, model_spec=spec, out=model_file).model
    place = m["nodes"]["place"]
    assert set(m["nodes"]) == {"place", "place/grip", "place/release"}
    # every place-object grips, then releases: the chain is deterministic in this plan
    assert place["transitions"]["START"] == {"place/grip": {"n": 9, "p": 1.0}}
    assert place["transitions"]["place/grip"] == {"place/release": {"n": 9, "p": 1.0}}
    assert place["transitions"]["place/release"] == {"END": {"n": 9, "p": 1.0}}
    # the place automaton lasts longer than its modes: driving is in the residual
    kids = m["nodes"]["place/grip"]["duration"]["mean"] + m["nodes"]["place/release"]["duration"]["mean"]
    assert place["residual"]["mean"] == pytest.approx(place["duration"]["mean"] - kids, abs=1e-6)
    (cond,) = m["conditions"]
    assert sum(r["n"] for r in cond["rows"]) == 9 and cond["evaluation_errors"] == 0
    monkeypatch.chdir(ROOT)  # the spec is found by its content hash under specs/
    cal = compare(model_file, ROOT / "plans" / "cook_pasta.yaml", 3, str(tmp_path / "fresh.db"), seed=10)
    assert cal["spec"].endswith("place.yaml") and cal["observed"]["n"] == 9
    assert abs(cal["mean_relative_error"]) <= PLACE_TOL, cal
    assert cal["failure_rate_error"] == pytest.approx(0.0, abs=0.1)


#: The plan-level PHHA (specs/set_table_episode.yaml, 6 set-the-table runs): predicted
#: mean total duration within 10 % of 4 fresh runs (measured +3.0 %). Its spread is NOT
#: calibrated: a first-order chain over the modes lets the number of navigations vary
#: geometrically where the plan fixes it at 7 (predicted sd ~110 s against ~0.5 s
#: observed; docs/behaviour.md). The `sequences` chain (observed mode sequences) keeps
#: the plan's structure and gives a spread of the order of the training runs' own; the
#: model's held-out check makes it the default (issue 17).
PLAN_TOL = 0.10


def test_plan_level_phha_predicts_the_total_duration(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    store = str(tmp_path / "episodes.db")
    spec = ROOT / "specs" / "set_table_episode.yaml"
    res = collect([spec], ROOT / "plans" / "set_table.yaml", store, runs=6, seed=0)
    assert all(str(r.status) == "succeeded" for r in res.runs)
    model_file = tmp_path / "set_table.json"
    m = learn_model("set-table", store, out=model_file).model
    assert set(m["nodes"]) == {"set-table", "set-table/navigation", "set-table/grip", "set-table/release"}
    assert m["nodes"]["set-table/navigation"]["n"] == 6 * 7
    monkeypatch.chdir(ROOT)
    cal = compare(model_file, ROOT / "plans" / "set_table.yaml", 4, str(tmp_path / "fresh.db"), seed=100)
    assert cal["spec"].endswith("set_table_episode.yaml") and cal["observed"]["n"] == 4
    # the default chain is the model's held-out choice (issue 17); 4 runs are too few for KS
    assert cal["chain"] == "sequences" and cal["calibration_n"] == 4 and cal["ks_pvalue"] is None
    assert abs(cal["mean_relative_error"]) <= PLAN_TOL, cal
    assert cal["failure_rate_error"] == pytest.approx(0.0, abs=0.1)
    # drawing whole observed mode sequences keeps the plan's structure: the same mean,
    # and a spread of the order of the plan's own (sd 9.3 s over the 6 training runs,
    # where the person blocked some navigations), not the geometric chain's ~110 s
    seq = simulate_model(model_file, 5000, seed=1, chain="sequences")
    assert seq["duration"]["mean"] == pytest.approx(cal["predicted"]["mean"], rel=0.03)
    assert seq["duration"]["sd"] <= 2 * m["nodes"]["set-table"]["duration"]["sd"]
