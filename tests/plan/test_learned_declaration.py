"""A plan file declares the learning specs of the learned functions it calls
(``learned: [FILE...]``): the parser locates them (data only), the stages load them as
if given with ``--learned``, and ``roll spec validate`` accepts every shipped file as it
is. ``spec validate --json`` tells the kind of a file that fails."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

from roll_cli.cli.app import app
from roll_cli.core.errors import SpecError
from roll_cli.plan import declared_learning_specs, load_library
from roll_cli.stages.session import learning_specs_for
from roll_cli.world.toy import ToyWorld

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()

LEARNING = """
learning-problem:
  name: {name}
  function: {function}(start, goal, carrying)
  experience: navigation
  features: [distance, turn, carrying]
  target: duration
  fallback: programmed_navigation_time(start, goal)
"""


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text).lstrip())
    return path


def _project(tmp_path: Path) -> Path:
    """plans/ calling ``eta`` (declared in the imported library) and specs/learn/."""
    _write(tmp_path / "specs/learn/eta.yaml", LEARNING.format(name="eta", function="eta"))
    _write(tmp_path / "specs/learn/eta_other.yaml", LEARNING.format(name="eta-other", function="eta"))
    _write(tmp_path / "specs/learn/speed.yaml", LEARNING.format(name="speed", function="speed"))
    _write(tmp_path / "plans/lib.yaml", """
        learned: [../specs/learn/eta.yaml, ../specs/learn/speed.yaml]
        plans:
          ask:
            body:
              - return: "eta(fluent('robot'), place_pose('table'), false)"
        """)
    return _write(tmp_path / "plans/main.yaml", """
        imports: [lib.yaml]
        learned: [../specs/learn/speed.yaml]
        plans:
          main:
            body:
              - let: {a: "speed(fluent('robot'), place_pose('table'), false)"}
              - ask: {}
        """)


def test_declared_specs_are_located_relative_to_the_declaring_file(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    main = _project(tmp_path)
    learn = (tmp_path / "specs/learn").resolve()
    # the main file's first, then the imports'; each once
    assert declared_learning_specs(main) == (learn / "speed.yaml", learn / "eta.yaml")
    world = ToyWorld()
    lib = load_library(main, primitives=world.primitives(), functions=[*world.functions(), "eta", "speed"])
    assert lib.learned == (str(learn / "speed.yaml"), str(learn / "eta.yaml"))
    # without the functions the plans still do not compile: the parser reads no learning spec
    with pytest.raises(SpecError, match="unknown function 'speed'"):
        load_library(main, primitives=world.primitives(), functions=list(world.functions()))


def test_the_command_line_overrides_a_declared_spec_of_the_same_function(tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    main = _project(tmp_path)
    learn = (tmp_path / "specs/learn").resolve()
    assert learning_specs_for(main) == [learn / "speed.yaml", learn / "eta.yaml"]
    other = Path("specs/learn/eta_other.yaml")
    assert learning_specs_for(main, [other]) == [other, learn / "speed.yaml"]  # eta from the command line
    same = Path("specs/learn/speed.yaml")
    assert learning_specs_for(main, [same]) == [same, learn / "eta.yaml"]  # the same file once
    assert learning_specs_for(None, [other]) == [other]


@pytest.mark.parametrize("ref, words", [
    ("../specs/learn/missing.yaml", "learned: learning spec '../specs/learn/missing.yaml' does not exist"),
    ("../specs/learn/eta.txt", "must be a .yaml file"),
    ("/etc/hostname.yaml", "outside"),
])
def test_a_bad_declaration_names_the_file_and_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, ref: str,
                                                   words: str) -> None:
    monkeypatch.chdir(tmp_path)
    _project(tmp_path)
    bad = _write(tmp_path / "plans/bad.yaml", f"""
        plans:
          main:
            body:
              - beep: null
        learned:
          - {ref}
        """)
    with pytest.raises(SpecError) as info:
        declared_learning_specs(bad)
    assert info.value.file == str(bad.resolve()) and info.value.line == 6
    assert words in info.value.message


def test_the_declaration_is_checked_by_the_schema(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    bad = _write(tmp_path / "plans/bad.yaml", """
        learned: ../specs/learn/eta.yaml
        plans:
          main:
            body:
              - beep: null
        """)
    with pytest.raises(SpecError, match="schema violation") as info:
        declared_learning_specs(bad)
    assert info.value.line == 1


SHIPPED = ["plans/*.yaml", "specs/*.yaml", "specs/abstract/*.yaml", "specs/learn/*.yaml", "data/worlds/*.yaml"]


def test_spec_validate_passes_on_every_shipped_file(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    files = sorted(str(p) for pattern in SHIPPED for p in Path().glob(pattern))
    assert "plans/timed_tour.yaml" in files and len(files) > 20
    r = runner.invoke(app, ["spec", "validate", *files, "--json"])
    assert r.exit_code == 0, r.output
    results = json.loads(r.stdout)
    assert [x["file"] for x in results if not x["ok"]] == []
    assert {x["file"]: x["kind"] for x in results}["plans/timed_tour.yaml"] == "plan"


@pytest.mark.parametrize("text, kind", [
    ("plans:\n  main:\n    body:\n      - nosuch: {}\n", "plan"),  # loads, then fails
    ("plans:\n  main: {body: [\n", "plan"),  # malformed YAML: told from the text
    ("doc: x\nautomata: [\n", "experience"),
    ("world:\n  name: [\n", "world"),
    ("something: 1\n", None),  # no top-level key tells it
])
def test_validate_json_gives_the_kind_of_a_failed_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, text: str,
                                                       kind: str | None) -> None:
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    r = runner.invoke(app, ["spec", "validate", "bad.yaml", "--json"])
    assert r.exit_code == 2
    got = [x for x in json.loads(r.stdout) if x["file"] == "bad.yaml"]
    assert len(got) == 1 and got[0]["ok"] is False and got[0]["kind"] == kind and got[0]["error"]


def test_timed_tour_runs_without_learned_once_a_model_exists(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The shipped plan serves its declared navigation-time model: the fallback before
    ``roll learn``, the stored model after, with no ``--learned``."""
    from roll_cli.stages.learn import learn
    from roll_cli.stages.run import collect

    monkeypatch.chdir(ROOT)
    monkeypatch.delenv("ROLL_STORE", raising=False)
    store = str(tmp_path / "roll.db")

    def tour() -> dict[str, object]:
        r = runner.invoke(app, ["run", "plans/timed_tour.yaml", "--store", store, "--seed", "4", "--json",
                                "--no-trace"])
        assert r.exit_code == 0, r.output
        return json.loads(r.stdout)

    before = tour()
    assert [(c["function"], c["version"]) for c in before["learned_calls"]] == [("navigation_time", None)]
    collect(["specs/navigation_time.yaml"], "plans/random_navigation.yaml", store, runs=1, seed=7, args={"n": 12})
    assert learn("specs/learn/navigation_time.yaml", store).n_rows >= 10
    after = tour()
    calls = after["learned_calls"]
    assert [(c["function"], c["model"], c["version"]) for c in calls] == [("navigation_time", "navigation_time", 1)]
    assert calls[0]["calls"] == 6  # one prediction before each of the six drives
    assert after["result"] != pytest.approx(before["result"], abs=1e-6)
