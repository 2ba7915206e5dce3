"""`roll evaluate` never scores a model on its own training runs (issue 13, part 2).

The simulation is deterministic, so an evaluation run with the plan, world, seed and
arguments of a run the scored model version trained on replays that run. Evaluate
refuses such runs before any run starts (exit 2, naming them), unless
`--allow-training-runs` is given, and then stores the evaluation with that flag; its
default seeds start at 1000000, where `roll collect`'s defaults (0, 1, ...) never go.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from roll_cli.store import open_store
from tests.hardening.helpers import Project, assert_user_error, counts, invoke, make_project

pytestmark = pytest.mark.timeout(300)

#: A second plan in the same library: its runs are never the `tour` plan's runs.
OTHER_PLAN = "\n".join([
    "  there-and-back:",
    "    body:",
    "      - navigate: {goal: \"'counter'\"}",
    "      - navigate: {goal: \"'start'\"}",
    "",
])


def _ok(args: list[str]) -> str:
    out = invoke(args)
    assert out.exit_code == 0, out.output
    return out.output


def _json(args: list[str]) -> dict:
    text = _ok([*args, "--json"])
    return json.loads(text[text.index("{"):])


@pytest.fixture
def project(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Project:
    """A toy project in its own cwd, with a second plan in the plan file."""
    monkeypatch.chdir(tmp_path)
    p = make_project(tmp_path)
    p.plan.write_text(p.plan.read_text() + OTHER_PLAN)
    return p


def _collect(p: Project, *extra: str) -> dict:
    return _json(["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--store", str(p.db),
                  *extra])


def _learn(p: Project) -> None:
    _ok(["learn", "--spec", str(p.learning), "--store", str(p.db)])


def _evaluate(p: Project, *extra: str) -> list[str]:
    return ["evaluate", "--model", str(p.learning), "--plan", str(p.plan), "--world", "toy",
            "--baseline", "programmed_navigation_time", "--store", str(p.db), *extra]


def _seeds_of(db: Path, run_ids: list[int]) -> list[int]:
    with open_store(str(db), create=False) as store:
        return [store.run(r).seed for r in run_ids]


def test_collect_then_evaluate_with_default_seeds_does_not_replay_a_training_run(project: Project) -> None:
    """`roll collect` and `roll evaluate`, both with their default seeds: no evaluation
    run has the seed (plan, world, arguments) of a training run."""
    collected = _collect(project, "--runs", "3")
    train_seeds = _seeds_of(project.db, [r["run_id"] for r in collected["runs"]])
    assert train_seeds == [0, 1, 2]
    _learn(project)
    ev = _json(_evaluate(project, "--runs", "2"))
    eval_seeds = _seeds_of(project.db, ev["runs"])
    assert len(eval_seeds) == 2
    assert not set(eval_seeds) & set(train_seeds), (eval_seeds, train_seeds)
    assert eval_seeds == [1_000_000, 1_000_001]
    assert ev["held_out"] is True and ev["repeated_training_runs"] == []


def test_evaluate_refuses_a_seed_the_model_trained_on_and_writes_nothing(project: Project) -> None:
    """`--seed 1` with training runs at seeds 0..2: exit 2, one line naming the
    colliding runs (id, plan, seed), and no run or evaluation is written."""
    collected = _collect(project, "--runs", "3")
    run_ids = [r["run_id"] for r in collected["runs"]]
    _learn(project)
    before = counts(project.db)
    msg = assert_user_error(invoke(_evaluate(project, "--seed", "1", "--runs", "3")))
    assert counts(project.db) == before
    # seeds 1 and 2 repeat training runs 2 and 3; seed 3 does not
    assert f"run {run_ids[1]} (plan 'tour', seed 1)" in msg, msg
    assert f"run {run_ids[2]} (plan 'tour', seed 2)" in msg, msg
    assert f"run {run_ids[0]} " not in msg, msg
    assert "'nav_time' v1" in msg and "--allow-training-runs" in msg, msg


def test_allow_training_runs_scores_them_and_stores_the_flag(project: Project) -> None:
    """With `--allow-training-runs` the evaluation runs, says that it is not held out,
    and is stored with the flag and the repeated runs."""
    collected = _collect(project, "--runs", "2")
    train_run = collected["runs"][0]["run_id"]
    _learn(project)
    out = invoke(_evaluate(project, "--seed", "0", "--allow-training-runs"))
    assert out.exit_code == 0, out.output
    assert "NOT held out" in out.output and "repeat training runs" in out.output, out.output
    ev = _json(_evaluate(project, "--seed", "0", "--allow-training-runs"))
    assert ev["held_out"] is False and ev["allow_training_runs"] is True
    assert [(r["training_run"], r["seed"]) for r in ev["repeated_training_runs"]] == [(train_run, 0)]
    with open_store(str(project.db), create=False) as store:
        stored = store.evaluations()[0]
    assert stored.id == ev["evaluation_ids"][0]
    assert stored.meta["allow_training_runs"] is True and stored.meta["held_out"] is False
    assert [r["training_run"] for r in stored.meta["repeated_training_runs"]] == [train_run]
    # a held-out evaluation is stored as one
    _ok(_evaluate(project))
    with open_store(str(project.db), create=False) as store:
        latest = store.evaluations()[0]
    assert latest.meta["allow_training_runs"] is False and latest.meta["held_out"] is True


def test_other_arguments_or_another_plan_at_a_training_seed_are_not_repeats(project: Project) -> None:
    """Only the same plan, world, seed *and* arguments replay a run: training runs of
    `tour` with `{n: 2}` at seed 0 are not repeated by evaluating `tour` (no arguments)
    or `there-and-back` at seed 0."""
    _collect(project, "--runs", "2", "--args", "{n: 2}")
    _learn(project)
    ev = _json(_evaluate(project, "--seed", "0"))
    assert ev["held_out"] is True
    ev = _json(_evaluate(project, "--seed", "0", "--plan-name", "there-and-back"))
    assert ev["plan"] == "there-and-back" and ev["held_out"] is True


def test_only_the_scored_model_version_counts(project: Project) -> None:
    """The check is against the version evaluate scores (the newest): a run collected
    after v1 was trained is held out for v1, and a training run once v2 trained on it."""
    _collect(project, "--runs", "2")
    _learn(project)
    later = _collect(project, "--runs", "1", "--seed", "5")["runs"][0]["run_id"]
    ev = _json(_evaluate(project, "--seed", "5"))  # run `later` is no training run of v1
    assert ev["held_out"] is True
    _learn(project)  # v2 trains on run `later` too
    msg = assert_user_error(invoke(_evaluate(project, "--seed", "5")))
    assert f"'nav_time' v2 trained on run {later} (plan 'tour', seed 5)" in msg, msg


def test_a_model_without_training_ids_is_not_vouched_for(project: Project) -> None:
    """A model version that stores no training experience ids (lineage missing): evaluate
    cannot check that its runs are held out, refuses, and says so; the override runs it
    and stores what was not checked."""
    _collect(project, "--runs", "2")
    _learn(project)
    with open_store(str(project.db)) as store:
        m = store.latest_model("nav_time")
        assert m is not None
        store.save_model(m.name, m.spec_hash, m.blob, m.metrics, [], m.meta)  # v2, no lineage
    before = counts(project.db)
    msg = assert_user_error(invoke(_evaluate(project)))
    assert counts(project.db) == before
    assert "cannot check that the evaluation runs are held out" in msg, msg
    assert "'nav_time' v2 stores no training experience ids" in msg, msg
    ev = _json(_evaluate(project, "--allow-training-runs"))
    assert ev["held_out"] is False and ev["repeated_training_runs"] == []
    assert ev["unchecked"] == ["model 'nav_time' v2 stores no training experience ids"]


def test_pruned_training_experiences_are_not_vouched_for(project: Project) -> None:
    """Training experiences pruned after training: their runs cannot be known, so the
    evaluation is refused (with how many are gone), not silently trusted."""
    _collect(project, "--runs", "2")
    _learn(project)
    with open_store(str(project.db)) as store:
        assert store.prune(keep_last=1, automaton="navigation") > 0
    msg = assert_user_error(invoke(_evaluate(project)))
    assert "are no longer in the store" in msg and "'nav_time' v1" in msg, msg


def test_a_refusal_is_one_bounded_line(project: Project) -> None:
    """Seven colliding runs: the line names the first five and counts the rest."""
    runs = [r["run_id"] for r in _collect(project, "--runs", "7")["runs"]]
    _learn(project)
    msg = assert_user_error(invoke(_evaluate(project, "--seed", "0", "--runs", "7")))
    assert all(f"run {r} (plan 'tour', seed {i})" in msg for i, r in enumerate(runs[:5])), msg
    assert f"run {runs[5]} " not in msg and "and 2 more" in msg, msg
