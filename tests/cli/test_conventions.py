"""The CLI follows typer's and click's conventions (issue 13, part 3): help without
``<bool>``/``<list[Path]>``, choices click refuses, help for every option, tables that
wrap at 80 columns, values for people, what a run computed, words instead of dumps,
errors as JSON under ``--json``, progress as "run k of N", and no leftovers."""

from __future__ import annotations

import io
import json
import re
from collections.abc import Iterator
from dataclasses import replace
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
import typer.main
from typer.testing import CliRunner

from roll_cli.cli.app import app
from roll_cli.core.enums import RunStatus
from roll_cli.core.geometry import Pose
from roll_cli.store import open_store
from tests.hardening.helpers import make_project
from tests.store import factory

runner = CliRunner()


def _roll(*args: str, columns: int = 200) -> Any:
    res = runner.invoke(app, list(args), env={"COLUMNS": str(columns)})
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res


def _commands(cmd: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    yield path, cmd
    for name, sub in sorted(getattr(cmd, "commands", {}).items()):
        yield from _commands(sub, (*path, name))


TREE = list(_commands(typer.main.get_command(app)))


@pytest.fixture(autouse=True)
def _no_env_store(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROLL_STORE", raising=False)


# -- help ----------------------------------------------------------------------------


@pytest.mark.parametrize("path", [p for p, _ in TREE], ids=lambda p: " ".join(("roll", *p)))
def test_help_shows_no_bool_or_list_types(path: tuple[str, ...]) -> None:
    res = _roll(*path, "--help")
    assert res.exit_code == 0, res.output
    assert "<bool>" not in res.output and "list[" not in res.output, res.output


def test_flags_and_repeatable_options_show_click_metavars() -> None:
    out = _roll("run", "--help").output
    assert re.search(r"--learned\s+<path>", out) and re.search(r"--json\s+Print", out), out
    out = _roll("spec", "validate", "--help").output
    assert re.search(r"files\.\.\.\s+<path>", out), out


def test_every_option_and_argument_has_help() -> None:
    missing = [f"roll {' '.join(path)} {p.opts[0] if p.opts else p.name}"
               for path, cmd in TREE for p in cmd.params if not (getattr(p, "help", None) or "").strip()]
    assert not missing, missing


CHOICES = [
    (("spec", "show", "specs/place.yaml"), "--format", ("tree", "mermaid")),
    (("store", "export", "-a", "place"), "--format", ("csv", "jsonl", "parquet", "mcap")),
    (("model", "simulate", "m.json"), "--sampler", ("empirical", "fitted")),
    (("model", "simulate", "m.json"), "--chain", ("auto", "markov", "sequences")),
    (("agenda",), "--correction", ("bh", "holm")),
]


@pytest.mark.parametrize(("cmd", "option", "values"), CHOICES, ids=lambda v: v if isinstance(v, str) else None)
def test_fixed_values_are_choices_listed_and_refused_by_click(cmd: tuple[str, ...], option: str,
                                                              values: tuple[str, ...], tmp_path: Path) -> None:
    words = [c for c in cmd if not c.startswith("-") and "." not in c and c not in ("place",)]
    out = _roll(*words, "--help").output
    assert "<" + "|".join(values) + ">" in out, out
    store = () if cmd[0] == "spec" else ("--store", str(tmp_path / "none.db"))
    res = _roll(*cmd, option, "nope", *store)
    assert res.exit_code == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "nope" in lines[0] and values[0] in lines[0], lines
    assert not (tmp_path / "none.db").exists()


# -- errors under --json ---------------------------------------------------------------


def test_user_error_under_json_is_a_json_object_on_stdout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.yaml").write_text("plans:\n  p:\n    body:\n      - navigate: {goal: \"'counter\"}\n")
    res = _roll("run", "bad.yaml", "--world", "toy", "--store", "r.db", "--json")
    assert res.exit_code == 2
    err = json.loads(res.stdout)["error"]
    assert set(err) == {"message", "file", "line"} and err["file"].endswith("bad.yaml") and err["line"] == 4
    assert res.stderr.startswith(f"error: {err['file']}:4: {err['message']}")
    assert len(res.stderr.strip().splitlines()) == 1
    plain = _roll("run", "bad.yaml", "--world", "toy", "--store", "r.db")
    assert plain.exit_code == 2 and plain.stdout == ""  # without --json nothing on stdout
    assert not (tmp_path / "r.db").exists()


def test_usage_error_under_json_is_a_json_object_too() -> None:
    res = _roll("collect", "--plan", "p.yaml", "--json")
    assert res.exit_code == 2
    assert json.loads(res.stdout) == {"error": {"message": "Missing option '--spec'.", "file": None, "line": None}}
    assert res.stderr.strip().splitlines() == ["error: Missing option '--spec'. (see roll collect --help)"]
    res = _roll("store", "runs", "--bogus", "--json")
    assert res.exit_code == 2 and "--bogus" in json.loads(res.stdout)["error"]["message"]


# -- tables and values -----------------------------------------------------------------


def _store_with_runs(db: Path) -> None:
    t0 = datetime(2026, 12, 15, 7, 1, 2, tzinfo=UTC)
    with open_store(str(db), create=True) as s:
        for plan, command in [("timed-tour", "run"), ("random-navigation", "collect"),
                              ("set-the-table", "experiment"), ("cook-pasta", "evaluate"), ("old-plan", None)]:
            rid = s.begin_run(replace(factory.info(plan=plan, goal=Pose(1.3775639349536928, 2.1, 0.0, 0.5236)),
                                      command=command), t0)
            s.finish_run(rid, factory.summary(status=RunStatus.SUCCEEDED), [], {}, t0 + timedelta(seconds=3))
        s.begin_run(factory.info(plan="a-rather-long-plan-name-that-must-wrap"), t0)


def test_store_runs_wraps_at_80_columns_and_names_the_command(tmp_path: Path) -> None:
    db = tmp_path / "r.db"
    _store_with_runs(db)
    res = _roll("store", "runs", "--store", str(db), columns=80)
    assert res.exit_code == 0, res.output
    assert "…" not in res.output, res.output
    assert max(len(ln) for ln in res.output.splitlines()) <= 80
    for word in ("succeeded", "incomplete", "2026-12-15", "07:01:02", "experiment", "evaluate", "collect"):
        assert word in res.output, (word, res.output)
    rows = {ln.split()[0]: ln for ln in res.output.splitlines() if ln.strip()[:1].isdigit()}
    assert "—" in rows["5"] and " run " in rows["1"]  # run 5 is as old as the column: no command
    assert json.loads(_roll("store", "runs", "--store", str(db), "--json").stdout)[1]["command"] is None


def test_store_stats_gives_automata_their_own_table(tmp_path: Path) -> None:
    db = tmp_path / "r.db"
    with open_store(str(db), create=True) as s:
        sid = s.register_spec("experience", "k", "h0", "text")
        run = s.begin_run(factory.info(), datetime.now(UTC))
        s.finish_run(run, factory.summary(), factory.tree("h0"), {"h0": sid})
    out = _roll("store", "stats", "--store", str(db), columns=80).output
    assert "experiences by automaton" in out
    assert not re.search(r"│ {2,}place", out), out  # no automaton indented under "evaluations"
    assert re.search(r"│ place/grip\s+│\s+\d+ │", out), out


def test_values_for_people() -> None:
    from roll_cli.cli.render import human

    assert human(Pose(1.3775639349536928, 2.1, 0.0, 0.5236)) == "(1.38, 2.10, yaw 0.52)"
    assert human({"goal": Pose(1.0, -2.0), "n": 3, "ok": True}) == "goal: (1.00, -2.00, yaw 0), n: 3, ok: true"
    assert human(111.8) == "111.8" and human(0.004321) == "0.0043" and human(12345678.9) == "1.2e+07"
    assert human(list(range(20))).endswith(", … 12 more]")


def test_store_show_rounds_values_and_names_a_construct_once(tmp_path: Path) -> None:
    db = tmp_path / "r.db"
    _store_with_runs(db)
    out = _roll("store", "show", "1", "--store", str(db)).output
    assert "goal: (1.38, 2.10, yaw 0.52)" in out and "Pose(" not in out, out
    assert "[green]" not in out  # the status is drawn, not its markup
    assert "command" in out and " run " in out


# -- roll run --------------------------------------------------------------------------

TIMED = """\
plans:
  timed:
    params: {n: 2}
    body:
      - let: {i: 0, eta: 0.0}
      - loop:
          while: "i < n"
          body:
            - set: {eta: "eta + nav_time(fluent('robot'), place_pose('counter'), fluent('carrying'))"}
            - navigate: {goal: "'counter'"}
            - navigate: {goal: "'start'"}
            - set: {i: "i + 1"}
      - return: eta
"""


def test_run_draws_every_task_it_counts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    proj = make_project(tmp_path)
    monkeypatch.chdir(tmp_path)
    res = _roll("run", "plan.yaml", "--world", "toy", "--store", "r.db", "--args", "{n: 12}")
    assert res.exit_code == 0, res.output
    m = re.search(r"(\d+) tasks", res.stdout)
    assert m is not None, res.stdout
    tree_lines = [ln for ln in res.stdout.splitlines() if re.match(r"^[\s│]*[├└]── ", ln)]
    assert len(tree_lines) == int(m.group(1)) > 30, res.stdout
    assert "let let" not in res.stdout and "result: 12" in res.stdout
    assert proj.db.name != "r.db"  # the project's own store is untouched


def test_run_bounds_a_very_large_tree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    make_project(tmp_path)
    monkeypatch.chdir(tmp_path)
    from roll_cli.cli import render

    monkeypatch.setattr(render, "RUN_TREE_LIMIT", 10)
    res = _roll("run", "plan.yaml", "--world", "toy", "--store", "r.db", "--args", "{n: 12}")
    n = int(re.search(r"(\d+) tasks", res.stdout).group(1))  # type: ignore[union-attr]
    assert f"… {n - 10} more tasks (roll store show 1 --all)" in res.stdout, res.stdout


def test_run_prints_its_result_and_the_model_versions_its_calls_used(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    proj = make_project(tmp_path)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "timed.yaml").write_text(TIMED)
    common = ["--world", "toy", "--store", "r.db"]
    before = json.loads(_roll("run", "timed.yaml", *common, "--learned", str(proj.learning), "--json").stdout)
    assert before["learned_calls"] == [{"function": "nav_time", "model": "nav_time", "version": None, "calls": 2}]
    assert isinstance(before["result"], float) and before["result"] > 0
    assert before["stored_by_automaton"] == {"robot-path": 1} and "stored_experiences" not in before
    assert _roll("collect", "--spec", str(proj.spec), "--plan", "plan.yaml", *common, "--args", "{n: 4}",
                 "--runs", "2").exit_code == 0
    assert _roll("learn", "--spec", str(proj.learning), "--store", "r.db").exit_code == 0
    after = json.loads(_roll("run", "timed.yaml", *common, "--learned", str(proj.learning), "--json").stdout)
    assert after["learned_calls"] == [{"function": "nav_time", "model": "nav_time", "version": 1, "calls": 2}]
    text = _roll("run", "timed.yaml", *common, "--learned", str(proj.learning)).stdout
    assert "nav_time(): 2 call(s) answered by model nav_time v1" in text, text
    assert re.search(r"result: \d+\.\d\d\n", text), text


def test_failed_run_prints_its_error_message(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "div.yaml").write_text("plans:\n  div:\n    params: {n: 0}\n    body:\n      - let: {x: \"1 / n\"}\n")
    res = _roll("run", "div.yaml", "--world", "toy", "--store", "r.db")
    assert res.exit_code == 1
    assert "division by zero" in res.stderr and "expression-error" in res.stderr, res.stderr
    assert res.stdout.count("division by zero") == 1, res.stdout  # once, at the task that failed


# -- abstract, learn, collect ----------------------------------------------------------


def test_abstract_and_learn_print_words_not_dumps(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    proj = make_project(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert _roll("collect", "--spec", str(proj.spec), "--plan", "plan.yaml", "--world", "toy", "--store", "r.db",
                 "--args", "{n: 4}", "--runs", "2").exit_code == 0
    ab = _roll("abstract", "--spec", str(proj.abstraction), "--store", "r.db", columns=100)
    le = _roll("learn", "--spec", str(proj.learning), "--store", "r.db", columns=100)
    assert ab.exit_code == 0 and le.exit_code == 0, ab.output + le.output
    for out in (ab.stdout, le.stdout):
        assert not re.search(r"\b[0-9a-f]{12}\b", out), out  # no (cut) hashes
        assert "['" not in out and "None" not in out and "watermark" not in out, out
        assert "new_experience_rows" not in out and "_" not in out.replace("nav_time", ""), out
    assert "16 new source row(s) read, 16 abstract row(s) stored" in ab.stdout, ab.stdout
    assert "trained on 16 row(s) of abstraction nav" in le.stdout and "3-fold cross-validation: MAE" in le.stdout
    assert "the abstraction was up to date" in le.stdout, le.stdout


def test_learn_leaves_no_empty_data_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    proj = make_project(tmp_path)
    monkeypatch.chdir(tmp_path)
    res = _roll("learn", "--spec", str(proj.learning))  # the default store: data/roll.db, no experience
    assert res.exit_code == 2, res.output
    assert not (tmp_path / "data").exists()


def test_a_data_directory_that_holds_something_else_stays(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    proj = make_project(tmp_path)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "notes.txt").write_text("mine")
    assert _roll("learn", "--spec", str(proj.learning)).exit_code == 2
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["notes.txt"]


def test_progress_says_run_k_of_n_with_an_eta(monkeypatch: pytest.MonkeyPatch) -> None:
    from rich.console import Console

    from roll_cli.cli import render

    buf = io.StringIO()
    monkeypatch.setattr(render, "err_console", Console(file=buf, width=120, force_terminal=False))
    with render.progress_bar("collecting", 3, unit="run") as advance:
        advance(0)
        advance(1, "succeeded")
        advance(1, "failed")
    out = buf.getvalue()
    assert "collecting: run 3 of 3 (last: failed)" in out and "ETA" in out, out
