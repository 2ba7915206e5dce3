"""The ``roll`` CLI end to end: typer's runner in-process, and real subprocesses where
stdout must be clean JSON. Real pybullet kitchen, real SQLite files."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from roll_cli.cli.app import app

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()


@pytest.fixture(autouse=True)
def _in_repo(monkeypatch: pytest.MonkeyPatch) -> None:
    """The commands below name the shipped plans and specs relative to the repository."""
    monkeypatch.chdir(ROOT)


def roll(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "roll_cli.cli.app", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_help_lists_the_stage_commands() -> None:
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    for cmd in ("run", "collect", "abstract", "learn", "evaluate", "spec", "store", "experiment", "model",
                "agenda"):
        assert cmd in res.output


def test_run_json_summary_and_store(tmp_path: Path) -> None:
    db = tmp_path / "roll.db"
    res = roll("run", "plans/set_table.yaml", "--store", str(db), "--seed", "3", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)  # stdout is pure JSON
    assert set(out) >= {"run_id", "plan", "status", "sim_time", "task_count", "tasks_per_primitive"}
    assert out["plan"] == "set-the-table" and out["status"] == "succeeded"
    assert out["tasks_per_primitive"]["navigate"] >= 5
    assert out["sim_time"] > 30
    assert out["experiences"] == 0 and out["stored_by_automaton"] == {"robot-path": 1}  # no spec; the path trace
    with sqlite3.connect(db) as c:
        (n_runs,) = c.execute("select count(*) from runs").fetchone()
        (n_tasks,) = c.execute("select count(*) from tasks where run_id = ?", (out["run_id"],)).fetchone()
    assert n_runs == 1 and n_tasks == out["task_count"]


def test_collect_json_counts_experiences(tmp_path: Path) -> None:
    db = tmp_path / "roll.db"
    res = roll("collect", "--spec", "specs/navigation_time.yaml", "--spec", "specs/person_in_kitchen.yaml",
               "--plan", "plans/random_navigation.yaml", "--args", "{n: 4}", "--runs", "2", "--store", str(db),
               "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert len(out["runs"]) == 2
    assert out["experiences"]["navigation"] == sum(r["tasks_per_primitive"]["navigate"] for r in out["runs"])


def test_collect_reports_run_time_automaton_errors_and_silent_automata(tmp_path: Path) -> None:
    """A datum that can only fail at run time is named (spec, automaton, datum, event),
    counted, shown, kept with the run; an automaton that recorded nothing is listed."""
    spec = tmp_path / "mass.yaml"
    spec.write_text("automata:\n  - automaton: navm\n    invariant: {plan-execution: navigate}\n"
                    "    begin: {m: object_mass(local(\"goal\")), ok: 1}\n"
                    "  - automaton: never\n    invariant: {task-label: no-such-label}\n")
    db = tmp_path / "roll.db"
    res = roll("collect", "--spec", str(spec), "--plan", "plans/set_table.yaml", "--store", str(db), "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["experiences"] == {"navm": 7, "never": 0}
    (err,) = out["automaton_errors"]
    assert err.startswith(f"automaton error: {spec}: automaton 'navm', m at begin")
    assert "unknown object" in err and err.endswith("(7 times in this run)")
    with sqlite3.connect(db) as c:
        (stored,) = c.execute("select listener_errors from runs").fetchone()
    assert json.loads(stored) == [err]
    shown = roll("collect", "--spec", str(spec), "--plan", "plans/set_table.yaml", "--store", str(db))
    assert shown.returncode == 0
    assert "warning: automaton error:" in shown.stderr and "never" in shown.stdout


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("plans:\n  p:\n    body:\n      - nosuchthing: {}\n", "nosuchthing"),
        ("plans:\n  p:\n    body: [ {seq: [}\n", "malformed YAML"),
        ("plans:\n  p:\n    body:\n      - let: {x: \"__import__('os')\"}\n", "__import__"),
        ("plans:\n  p:\n    body:\n      - wait: !!python/object/apply:os.system ['true']\n", "tags"),
    ],
)
def test_bad_plan_exits_2_with_file_and_line_and_writes_nothing(tmp_path: Path, content: str, needle: str) -> None:
    plan = tmp_path / "bad.yaml"
    plan.write_text(content)
    db = tmp_path / "roll.db"
    res = runner.invoke(app, ["run", str(plan), "--store", str(db)])
    assert res.exit_code == 2, res.output
    assert str(plan) in res.output and needle in res.output
    assert ":" + str(content.count("\n")) in res.output or ":3" in res.output or ":4" in res.output
    if db.exists():
        with sqlite3.connect(db) as c:
            assert c.execute("select count(*) from runs").fetchone() == (0,)


def test_unknown_plan_name_exits_2(tmp_path: Path) -> None:
    res = runner.invoke(app, ["run", "plans/set_table.yaml", "--plan-name", "nope", "--store", str(tmp_path / "r.db")])
    assert res.exit_code == 2
    assert "nope" in res.output and "set-the-table" in res.output


def test_unknown_fluent_in_spec_exits_2_with_line(tmp_path: Path) -> None:
    spec = tmp_path / "s.yaml"
    spec.write_text("automata:\n  - automaton: a\n    invariant: {plan-execution: navigate}\n"
                    "    begin:\n      x: fluent(\"no-such-fluent\")\n")
    res = runner.invoke(app, ["collect", "--spec", str(spec), "--plan", "plans/set_table.yaml",
                              "--store", str(tmp_path / "r.db")])
    assert res.exit_code == 2
    assert f"{spec}:5" in res.output and "no-such-fluent" in res.output


def test_spec_validate_all_shipped_files(tmp_path: Path) -> None:
    files = sorted(str(p.relative_to(ROOT)) for pattern in ("specs/*.yaml", "specs/abstract/*.yaml",
                                                            "specs/learn/*.yaml", "plans/*.yaml", "data/worlds/*.yaml")
                   for p in ROOT.glob(pattern))
    assert len(files) >= 15
    res = runner.invoke(app, ["spec", "validate", *files, "--learned", "specs/learn/navigation_time.yaml"])
    assert res.exit_code == 0, res.output
    # the plan that calls the learned function declares its learning spec (learned:)
    res = runner.invoke(app, ["spec", "validate", "plans/timed_tour.yaml"])
    assert res.exit_code == 0, res.output
    # a plan that does not declare it names an unknown function, and how to declare it
    undeclared = tmp_path / "tour.yaml"
    undeclared.write_text((ROOT / "plans/timed_tour.yaml").read_text()
                          .replace("learned: [../specs/learn/navigation_time.yaml]\n", "")
                          .replace("imports: [library.yaml]", f"imports: [{ROOT / 'plans/library.yaml'}]"))
    res = runner.invoke(app, ["spec", "validate", str(undeclared)])
    assert res.exit_code == 2 and "navigation_time" in res.output and "--learned" in res.output
    assert "learned:" in res.output


def test_spec_validate_checks_a_plans_fluents_and_primitives(tmp_path: Path) -> None:
    plan = tmp_path / "p.yaml"
    plan.write_text('plans:\n  p:\n    body:\n      - let: {x: "fluent(\'nope\')"}\n')
    res = runner.invoke(app, ["spec", "validate", str(plan)])
    assert res.exit_code == 2 and f"{plan}:4" in res.output and "unknown fluent 'nope'" in res.output


def test_spec_validate_schema_violation_names_line(tmp_path: Path) -> None:
    spec = tmp_path / "s.yaml"
    spec.write_text("automata:\n  - automaton: a\n    invariant: {plan-execution: 42}\n")
    res = runner.invoke(app, ["spec", "validate", str(spec)])
    assert res.exit_code == 2
    assert f"{spec}:3" in res.output and "schema" in res.output


def test_spec_validate_checks_every_file_and_lists_schema_problems(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("automata:\n  - automaton: a\n    invariant: {plan-execution: 42}\n"
                   "  - automaton: b\n    invariant: {plan-execution: navigate}\n    begin: [1, 2]\n")
    res = roll("spec", "validate", "specs/place.yaml", str(bad), "specs/grip.yaml", str(tmp_path / "nope.yaml"),
               "--json")
    assert res.returncode == 2
    out = json.loads(res.stdout)
    assert [(r["file"], r["ok"]) for r in out] == [("specs/place.yaml", True), (str(bad), False),
                                                   ("specs/grip.yaml", True), (str(tmp_path / "nope.yaml"), False)]
    assert out[1]["line"] == 6 and "also line 3:" in out[1]["error"] and "42" in out[1]["error"]
    plain = roll("spec", "validate", "specs/place.yaml", str(bad), "specs/grip.yaml")
    assert plain.returncode == 2
    assert "ok specs/place.yaml" in plain.stdout and "ok specs/grip.yaml" in plain.stdout
    assert f"error: {bad}:6:" in plain.stderr


def test_spec_show_mermaid() -> None:
    res = runner.invoke(app, ["spec", "show", "specs/place.yaml", "--format", "mermaid"])
    assert res.exit_code == 0
    assert "place" in res.output and "grip" in res.output and "release" in res.output


def test_world_show_writes_png(tmp_path: Path) -> None:
    out = tmp_path / "map.png"
    res = runner.invoke(app, ["world", "show", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_bytes()[:4] == b"\x89PNG"
    res = roll("world", "show", "--out", str(out), "--json")
    assert res.returncode == 2 and "give --force" in res.stderr, res.stderr  # an existing file is kept
    res = roll("world", "show", "--out", str(out), "--json", "--force")
    assert res.returncode == 0, res.stderr
    shown = json.loads(res.stdout)
    assert shown["world_name"] == "kitchen" and shown["world"].endswith("kitchen.yaml") and shown["run"] is None


def test_spec_validate_behaviour_spec_with_learned_functions(tmp_path: Path) -> None:
    spec = tmp_path / "beh.yaml"
    spec.write_text(f"""behaviour-model:
  automaton: place
  learned: [{ROOT / 'specs' / 'learn' / 'grip_success.yaml'}]
  conditions:
    - node: place/grip
      given: "grip_success(begin('robot'), begin('object'))"
      bins: [0, 0.5, 1.0]
""")
    assert runner.invoke(app, ["spec", "validate", str(spec)]).exit_code == 0
    spec.write_text(spec.read_text().replace("  learned:", "  # learned:"))
    res = runner.invoke(app, ["spec", "validate", str(spec)])
    assert res.exit_code == 2 and "grip_success" in res.output


def test_spec_show_json_lists_automata_and_data() -> None:
    res = roll("spec", "show", "specs/place.yaml", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    (place,) = out["automata"]
    assert place["anchor"] == {"kind": "plan-execution", "target": "place-object", "fluent": None}
    assert ("used-arm", "end") in [(d["name"], d["event"]) for d in place["data"]]
    assert [c["path"] for c in place["children"]] == ["place/grip", "place/release"]


def test_output_into_a_closed_pipe_exits_quietly(tmp_path: Path) -> None:
    """``roll ... | head -1``: no error message, exit 141 as a SIGPIPE'd tool."""
    proc = subprocess.Popen([sys.executable, "-m", "roll_cli.cli.app", "spec", "show", "specs/place.yaml", "--json"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before the command writes (it takes ~0.3 s to start)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, err
    assert err == ""


def test_experiment_figure7_json_short_protocol(tmp_path: Path) -> None:
    res = roll("experiment", "figure7", "--seeds", "5", "--iterations", "2", "--switch-at", "1",
               "--artificial", "5", "--out", str(tmp_path), "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert len(out["rows"]) == 2 * 3
    assert {r["predictor"] for r in out["rows"]} == {"programmed", "natural", "artificial"}
    assert [r["plan"] for r in out["rows"][::3]] == ["set-the-table", "cook-pasta"]
    assert len(out["claims"]) == 6
    for f in ("figure7.csv", "figure7.png", "report.md"):
        assert (tmp_path / f).exists()
    # each stored evaluation says what it scored: the model versions of that iteration
    from roll_cli.store import open_store

    with open_store(str(tmp_path / "stores" / "seed-5.db"), create=False) as s:
        evs = sorted(s.evaluations("figure7"), key=lambda e: e.id)
    assert [e.meta["models"]["natural"]["version"] for e in evs] == [1, 2]
    assert {e.meta["plan"] for e in evs} == {"set-the-table", "cook-pasta"}
    assert evs[0].meta["baselines"] == {"programmed": "programmed_navigation_time"}


def test_run_records_driven_path_for_world_show(tmp_path: Path) -> None:
    db = tmp_path / "roll.db"
    res = runner.invoke(app, ["run", "plans/set_table.yaml", "--store", str(db), "--json"])
    assert res.exit_code == 0, res.output
    from roll_cli.store import open_store

    with open_store(str(db), create=False) as store:
        path = store.pose_track(1, ["robot-path"])
    assert len(path) > 50  # 2 Hz over a 100+ s run
    steps = [((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5 for a, b in zip(path, path[1:], strict=False)]
    assert max(steps) < 0.6 / 2 + 0.05  # never faster than the top speed at 2 Hz: nothing teleports
    out = tmp_path / "map.png"
    res = runner.invoke(app, ["world", "show", "--run", "1", "--store", str(db), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 10_000


def test_run_record_all_beside_the_path_trace(tmp_path: Path) -> None:
    db = tmp_path / "roll.db"
    res = runner.invoke(app, ["run", "plans/set_table.yaml", "--store", str(db), "--record-all", "--json"])
    assert res.exit_code == 0, res.output
    with sqlite3.connect(db) as c:
        autos = dict(c.execute("select automaton, count(*) from experiences group by automaton").fetchall())
        (n_fluent_values,) = c.execute(
            "select count(*) from data_values d join experiences e on d.experience_id = e.id "
            "where e.automaton = 'record-all'").fetchone()
        (ticks,) = c.execute("select ticks from runs").fetchone()
    assert autos == {"record-all": 1, "robot-path": 1}
    assert n_fluent_values >= ticks * 10  # every fluent (11 of them) at every tick
