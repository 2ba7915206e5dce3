"""Learner settings are unbounded (issue 12, item 13): `roll learn` trains in a child
process that is killed at a fit budget (`learner.fit-budget`, `--fit-budget`, default
600 s). It stops cleanly: exit 2, one line naming the spec's learner line, no model
stored, and no training process left behind."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from tests.hardening.helpers import (
    ROOT,
    Project,
    assert_user_error,
    invoke,
    make_project,
    roll_proc,
)

ABSURD = "  learner: {class: sklearn.ensemble.RandomForestRegressor, params: {n_estimators: 100000000}}\n"


@pytest.fixture(scope="module")
def collected(tmp_path_factory: pytest.TempPathFactory) -> Project:
    """A toy project with collected experience (no model yet)."""
    p = make_project(tmp_path_factory.mktemp("collected"))
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(p.root)  # a user works in their project
        out = invoke(["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--runs", "2",
                      "--store", str(p.db)])
    assert out.exit_code == 0, out.output
    return p


@pytest.fixture(autouse=True)
def _in_project(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # each test's project is made in tmp_path: the user works there


def _copy(collected: Project, tmp_path: Path, learner_line: str | None) -> Project:
    """The collected project in ``tmp_path`` (its store copied), with its learner line
    replaced by ``learner_line``."""
    import shutil

    p = make_project(tmp_path)
    shutil.copy(collected.db, p.db)
    if learner_line is not None:
        lines = p.learning.read_text().splitlines(keepends=True)
        i = next(i for i, ln in enumerate(lines) if ln.startswith("  learner:"))
        lines[i] = learner_line
        p.learning.write_text("".join(lines))
    return p


def _learned(db: Path) -> tuple[int, int]:
    """(models, learning-spec versions) in a store. The abstraction's rows and version are
    brought up to date before training, as for every learn (valid, idempotent work)."""
    import sqlite3

    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        return (c.execute("select count(*) from models").fetchone()[0],
                c.execute("select count(*) from specs where kind = 'learning'").fetchone()[0])


def _learner_line(p: Project) -> int:
    return next(i for i, ln in enumerate(p.learning.read_text().splitlines(), 1) if ln.startswith("  learner:"))


def _processes_naming(text: str) -> list[int]:
    """Pids of live processes whose command line contains ``text``."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes()
        except OSError:
            continue
        if text.encode() in cmd:
            found.append(int(d.name))
    return found


@pytest.mark.timeout(120)
def test_absurd_learner_is_stopped_by_the_default_budget(collected: Project, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """The issue's reproduction as written (no budget in the spec or on the command line)
    meets the default budget, lowered here to 3 s: exit 2 naming the learner line, no
    model and no spec version stored. (Before, `roll learn` ran for ever.)"""
    p = _copy(collected, tmp_path, ABSURD)
    monkeypatch.setattr("roll_cli.learning.spec.DEFAULT_FIT_BUDGET", 3.0, raising=False)
    before = _learned(p.db)
    t0 = time.perf_counter()
    out = invoke(["learn", "--spec", str(p.learning), "--store", str(p.db)])
    elapsed = time.perf_counter() - t0
    msg = assert_user_error(out, f"{p.learning}:{_learner_line(p)}:")
    assert "fit budget of 3 s" in msg and "no model was stored" in msg, msg
    assert elapsed < 3 + 30, elapsed  # the budget, plus loading and abstracting on a busy machine
    assert _learned(p.db) == before == (0, 0)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("where", ["option", "spec"])
def test_fit_budget_from_option_or_spec_stops_the_process_cleanly(where: str, collected: Project,
                                                                  tmp_path: Path) -> None:
    """`--fit-budget 2`, or `fit-budget: 2s` in the learner entry: a real `roll learn`
    process exits 2 with one line about 2 s into training, and leaves no training child
    running (looked up by the spec's path in every process's command line)."""
    if where == "spec":
        line = ABSURD.replace("params:", "fit-budget: 2s, params:")
        extra: list[str] = []
    else:
        line, extra = ABSURD, ["--fit-budget", "2"]
    p = _copy(collected, tmp_path, line)
    before = _learned(p.db)
    res = roll_proc(["learn", "--spec", str(p.learning), "--store", str(p.db), *extra], cwd=p.root, timeout=90,
                    env={"PYTHONPATH": str(ROOT)})
    assert res.returncode == 2, res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {p.learning}:{_learner_line(p)}:"), err
    assert "fit budget of 2 s" in err[0], err
    assert _learned(p.db) == before == (0, 0)
    assert _processes_naming(str(p.learning)) == []


def test_normal_learning_is_unchanged_and_fast_enough(collected: Project, tmp_path: Path) -> None:
    """A small spec learns within a small budget (the child process costs ~0.1-0.2 s) and
    its model is the one stored; the trusted loader loads it."""
    from sklearn.tree import DecisionTreeRegressor

    from roll_cli.learning import load_model
    from roll_cli.store import open_store

    p = _copy(collected, tmp_path, None)
    out = invoke(["learn", "--spec", str(p.learning), "--store", str(p.db), "--fit-budget", "60", "--json"])
    assert out.exit_code == 0, out.output
    with open_store(str(p.db)) as store:
        m = store.latest_model("nav_time")
        assert m is not None
        assert isinstance(load_model(m.blob, DecisionTreeRegressor), DecisionTreeRegressor)


def test_learner_errors_in_the_child_keep_their_message(collected: Project, tmp_path: Path) -> None:
    """An estimator failing on the data (more neighbours than rows) is still one line
    naming the learner line, from the child process."""
    p = _copy(collected, tmp_path, "  learner: {class: sklearn.neighbors.KNeighborsRegressor, "
                                   "params: {n_neighbors: 500}}\n")
    out = invoke(["learn", "--spec", str(p.learning), "--store", str(p.db)])
    msg = assert_user_error(out, f"{p.learning}:{_learner_line(p)}:")
    assert "KNeighborsRegressor failed while" in msg and "n_neighbors" in msg, msg


def test_a_training_process_that_dies_is_a_clean_error(collected: Project, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """A training child that dies without a result (as when the kernel kills it for
    memory) is one line, exit 2, no model."""
    p = _copy(collected, tmp_path, None)

    def dies(*_args: object) -> None:
        os._exit(9)

    import importlib

    # the module, not the function `train` that roll_cli.learning exports under its name
    monkeypatch.setattr(importlib.import_module("roll_cli.learning.train"), "_child", dies, raising=False)
    out = invoke(["learn", "--spec", str(p.learning), "--store", str(p.db)])
    msg = assert_user_error(out, f"{p.learning}:{_learner_line(p)}:")
    assert "without a result" in msg and "exit code 9" in msg, msg
    assert _learned(p.db) == (0, 0)


@pytest.mark.parametrize(("budget", "why"), [("-1", "positive"), ("0", "positive"), ("soon", "not a duration"),
                                              (".inf", "finite")])
def test_bad_fit_budget_in_the_spec_is_refused_with_its_line(budget: str, why: str, tmp_path: Path) -> None:
    p = make_project(tmp_path)
    p.learning.write_text(p.learning.read_text().replace("learner: {class:", f"learner: {{fit-budget: {budget}, class:"))
    out = invoke(["spec", "validate", str(p.learning)])
    msg = assert_user_error(out, f"{p.learning}:{_learner_line(p)}:")
    assert why in msg, msg
