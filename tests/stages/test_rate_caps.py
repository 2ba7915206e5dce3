"""No silent rate caps (issue 17, part 3): an interval rate above the world's tick rate
is a warning, with file and line, at ``roll spec validate`` and ``roll collect``; and
static task-path warnings reach both commands."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from roll_cli.automata import load_experience_text
from roll_cli.cli.app import app
from roll_cli.stages.run import effective_rates, rate_warnings
from roll_cli.stages.specs import check_file

ROOT = Path(__file__).resolve().parents[2]
TOY_PLANS = ROOT / "tests" / "automata" / "plans" / "place.yaml"
runner = CliRunner()

SPEC = """\
automata:
  - automaton: nav
    invariant: {plan-execution: navigate}
    interval:
      rate: 20
      data: {x: fluent("robot")}
  - automaton: slow
    invariant: {plan-execution: navigate}
    interval: {rate: 5, data: {x: fluent("robot")}}
"""


@pytest.fixture
def spec(tmp_path: Path) -> Path:
    f = tmp_path / "fast.yaml"
    f.write_text(SPEC)
    return f


def test_rate_warning_names_file_line_and_cap(spec: Path) -> None:
    loaded = load_experience_text(SPEC, str(spec))
    [w] = rate_warnings([loaded], 0.1)
    assert w == f"{spec}:5: automaton 'nav': interval rate 20 Hz is capped at 10 Hz by the world's 0.1 s tick"
    assert rate_warnings([loaded], 0.01) == []  # a 100 Hz world gives 20 Hz
    assert effective_rates([loaded], 0.1) == {"fast/nav": 10.0, "fast/slow": 5.0}


def test_validate_warns_against_the_world(spec: Path) -> None:
    checked = check_file(spec, world="toy")
    assert checked.ok
    assert [w for w in checked.warnings if "capped" in w] == [
        f"{spec}:5: automaton 'nav': interval rate 20 Hz is capped at 10 Hz by the world's 0.1 s tick"]
    res = runner.invoke(app, ["spec", "validate", str(spec), "--world", "toy", "--json"])
    assert res.exit_code == 0, res.output
    [row] = json.loads(res.stdout)
    assert any("capped at 10 Hz" in w for w in row["warnings"])
    res = runner.invoke(app, ["spec", "validate", str(spec), "--world", "toy"])
    assert res.exit_code == 0 and "warning:" in res.stderr and "capped at 10 Hz" in res.stderr


def test_collect_warns_and_says_so_in_json(spec: Path, tmp_path: Path) -> None:
    store = f"sqlite:///{tmp_path / 's.db'}"
    res = runner.invoke(app, ["collect", "--spec", str(spec), "--plan", str(TOY_PLANS), "--plan-name", "set-table",
                              "--world", "toy", "--store", store, "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["warnings"] == [
        f"{spec}:5: automaton 'nav': interval rate 20 Hz is capped at 10 Hz by the world's 0.1 s tick"]
    assert "capped at 10 Hz" in res.stderr
    res = runner.invoke(app, ["collect", "--spec", str(spec), "--plan", str(TOY_PLANS), "--plan-name", "set-table",
                              "--world", "toy", "--store", store])
    assert res.exit_code == 0, res.output
    assert "warning:" in res.stderr and "capped at 10 Hz" in res.stderr


def test_validate_flags_paths_no_plan_produces(tmp_path: Path) -> None:
    f = tmp_path / "paths.yaml"
    f.write_text("automata:\n"
                 "  - automaton: a\n    invariant: {task-path: /set-the-table/place-object/go-to}\n"
                 "  - automaton: b\n    invariant: {task-path: '/set-the-table/go-to[3]'}\n"
                 "  - automaton: c\n    invariant: {task-path: '/set-the-table/go-to[2]'}\n")
    # the plan is not known: held to the shipped plans (set-the-table calls go-to twice)
    checked = check_file(f)
    assert checked.ok
    assert len(checked.warnings) == 2
    assert checked.warnings[0].startswith(f"{f}:3: task-path '/set-the-table/place-object/go-to' matches no task "
                                          "of any shipped plan")
    assert checked.warnings[1].startswith(f"{f}:5: task-path '/set-the-table/go-to[3]': no plan call")
    with_plan = check_file(f, plan=ROOT / "roll_cli" / "data" / "plans" / "set_table.yaml")
    assert [w.split(": ", 1)[0] for w in with_plan.warnings] == [f"{f}:3", f"{f}:5"]
    assert "the plans of set_table.yaml" in with_plan.warnings[0]


def test_validate_refuses_a_construct_segment(tmp_path: Path) -> None:
    f = tmp_path / "par.yaml"
    f.write_text("automaton: a\ninvariant: {task-path: /set-the-table/par/pick-up}\n")
    res = runner.invoke(app, ["spec", "validate", str(f)])
    assert res.exit_code == 2
    assert f"{f}:2:" in res.stderr and "'par' is a construct" in res.stderr
