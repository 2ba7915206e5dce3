"""roll outside its checkout (issue 13, part 1): the shipped files are package data found
by name, nothing depends on the working directory, ``roll init`` writes a project whose
references stay inside it, and the conventional entry points work.

Every test here runs from an empty temporary directory (never the checkout)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from roll_cli.cli.app import app

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "roll_cli"
runner = CliRunner()


@pytest.fixture(autouse=True)
def _elsewhere(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run from an empty directory, as a user of an installed roll does."""
    work = tmp_path / "elsewhere"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.delenv("ROLL_STORE", raising=False)


def roll(*args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROLL_")}
    return subprocess.run([sys.executable, "-m", "roll_cli", *args], capture_output=True, text=True, timeout=300,
                          env=env, check=False)


# -- shipped files, by name ----------------------------------------------------------------


def test_the_shipped_files_are_package_data_under_roll_cli_data() -> None:
    from roll_cli.data import names, shipped_root

    assert shipped_root() == (PACKAGE / "data").resolve()
    assert names("worlds") == ["kitchen", "kitchen_l", "kitchen_small"]
    assert names("robots") == ["b21"]
    assert set(names("plans")) == {"library", "set_table", "cook_pasta", "random_navigation", "clean_floor",
                                   "timed_tour"}
    assert "navigation_time" in names("specs", "learn") and "navigation" in names("specs", "abstract")


def test_the_old_places_in_a_checkout_are_relative_symlinks_to_the_package_data() -> None:
    for link, target in (("plans", "roll_cli/data/plans"), ("specs", "roll_cli/data/specs"),
                         ("data/worlds", "../roll_cli/data/worlds"), ("data/robots", "../roll_cli/data/robots")):
        p = ROOT / link
        assert p.is_symlink() and os.readlink(p) == target, link
        assert p.resolve() == (PACKAGE / "data" / Path(link).name).resolve()


def test_a_world_name_is_the_shipped_world_and_the_default_is_the_shipped_kitchen() -> None:
    from roll_cli.world.kitchen import load_layout

    kitchen = (PACKAGE / "data" / "worlds" / "kitchen.yaml").resolve()
    assert Path(load_layout().file).resolve() == kitchen
    assert Path(load_layout("kitchen").file).resolve() == kitchen
    small = load_layout("kitchen_small")
    assert small.name == "kitchen-small"
    assert load_layout("kitchen-small").file == small.file  # the name runs record works too
    assert load_layout("kitchen").robot.urdf == (PACKAGE / "data" / "robots" / "b21.urdf").resolve()


def test_an_unknown_world_name_is_one_error_listing_the_shipped_ones() -> None:
    res = runner.invoke(app, ["world", "show", "--world", "kichen", "--out", "map.png"])
    assert res.exit_code == 2
    assert "no world of that name ships with roll (shipped: kitchen, kitchen_l, kitchen_small" in res.output
    assert "./kichen.yaml" in res.output
    assert not Path("map.png").exists()


def test_a_path_is_the_users_file_not_a_shipped_one(tmp_path: Path) -> None:
    from roll_cli.world.kitchen import load_layout

    mine = Path("kitchen.yaml")  # a user's file that shadows no shipped name: it has a suffix
    text = (PACKAGE / "data" / "worlds" / "kitchen.yaml").read_text().replace("name: kitchen", "name: my-kitchen")
    mine.write_text(text.replace("urdf: ../robots/b21.urdf", "urdf: b21"))
    assert load_layout("kitchen.yaml").name == "my-kitchen"
    assert load_layout("./kitchen.yaml").name == "my-kitchen"
    assert load_layout("kitchen").name == "kitchen"  # the name is still roll's kitchen


def test_a_relative_urdf_is_relative_to_the_world_file_never_the_working_directory(tmp_path: Path) -> None:
    from roll_cli.core.errors import SpecError
    from roll_cli.world.kitchen import load_layout

    worlds = tmp_path / "w"
    worlds.mkdir()
    robot = (PACKAGE / "data" / "robots" / "b21.urdf").read_text()
    Path("b21.urdf").write_text(robot)  # in the working directory only
    text = (PACKAGE / "data" / "worlds" / "kitchen.yaml").read_text().replace("urdf: ../robots/b21.urdf",
                                                                            "urdf: b21.urdf")
    (worlds / "k.yaml").write_text(text)
    with pytest.raises(SpecError, match="not found"):
        load_layout(worlds / "k.yaml")
    (worlds / "b21.urdf").write_text(robot)
    assert load_layout(worlds / "k.yaml").robot.urdf == (worlds / "b21.urdf").resolve()


def test_an_unknown_robot_name_is_refused_with_the_line(tmp_path: Path) -> None:
    from roll_cli.core.errors import SpecError
    from roll_cli.world.kitchen import load_layout

    text = (PACKAGE / "data" / "worlds" / "kitchen.yaml").read_text().replace("urdf: ../robots/b21.urdf", "urdf: b12")
    (tmp_path / "k.yaml").write_text(text)
    with pytest.raises(SpecError, match=r"no robot of that name ships with roll \(shipped: b21\)") as exc:
        load_layout(tmp_path / "k.yaml")
    assert exc.value.line == 19


def test_figure7_uses_the_shipped_plans_and_specs_wherever_it_runs() -> None:
    from roll_cli.stages import experiment

    files = [experiment.SPEC, *experiment.ABSTRACTIONS, *experiment.MODELS.values(), *experiment.PLANS.values(),
             experiment.ARTIFICIAL_PLAN]
    for f in files:
        assert f.is_absolute() and f.is_file(), f
        assert f.resolve().is_relative_to((PACKAGE / "data").resolve()), f


def test_evaluate_model_names_are_shipped_learning_specs_and_paths_are_the_users() -> None:
    from roll_cli.core.errors import SpecError
    from roll_cli.stages.evaluate import _resolve_model

    assert _resolve_model("navigation_time") == (PACKAGE / "data" / "specs" / "learn" / "navigation_time.yaml").resolve()
    with pytest.raises(SpecError, match="no learning spec of that name ships with roll"):
        _resolve_model("navigation_tim")
    with pytest.raises(SpecError, match="no such learning spec"):
        _resolve_model("specs/learn/navigation_time.yaml")  # not here: the working directory is empty
    Path("mine.yaml").write_text("x: 1\n")
    assert _resolve_model("mine.yaml") == Path("mine.yaml")


def test_an_abstraction_name_is_looked_up_beside_the_referencing_file_then_among_the_shipped(tmp_path: Path) -> None:
    from roll_cli.abstraction import resolve_ref

    learn = tmp_path / "proj" / "specs" / "learn"
    learn.mkdir(parents=True)
    spec = learn / "mine.yaml"
    spec.write_text("learning: {}\n")
    shipped = (PACKAGE / "data" / "specs" / "abstract" / "navigation.yaml").resolve()
    assert resolve_ref("navigation", spec, "abstract") == shipped
    own = learn.parent / "abstract" / "navigation.yaml"
    own.parent.mkdir()
    own.write_text("abstraction: {}\n")
    assert resolve_ref("navigation", spec, "abstract") == own.resolve()


def test_model_simulate_finds_the_recording_spec_among_the_shipped_specs() -> None:
    import hashlib

    from roll_cli.stages.model import find_spec_by_hash

    f = PACKAGE / "data" / "specs" / "navigation_time.yaml"
    h = hashlib.sha256(f.read_text(encoding="utf-8").encode()).hexdigest()
    assert find_spec_by_hash(h) is not None
    assert find_spec_by_hash(h).resolve() == f.resolve()


def test_spec_validate_and_world_show_work_from_an_empty_directory() -> None:
    res = runner.invoke(app, ["spec", "validate", str(PACKAGE / "data" / "specs" / "navigation_time.yaml")])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["world", "show", "--world", "kitchen_small", "--out", "map.png"])
    assert res.exit_code == 0, res.output
    assert Path("map.png").stat().st_size > 1000


# -- roll init ---------------------------------------------------------------------------


EXPECTED_PLANS = {"library", "set_table", "cook_pasta", "random_navigation", "clean_floor", "timed_tour"}


def test_init_writes_the_starter_project() -> None:
    res = runner.invoke(app, ["init", "proj"])
    assert res.exit_code == 0, res.output
    proj = Path("proj")
    assert {p.stem for p in (proj / "plans").glob("*.yaml")} == EXPECTED_PLANS
    shipped_specs = sorted(p.relative_to(PACKAGE / "data" / "specs")
                           for p in (PACKAGE / "data" / "specs").rglob("*.yaml"))
    assert sorted(p.relative_to(proj / "specs") for p in (proj / "specs").rglob("*.yaml")) == shipped_specs
    assert (proj / "specs" / "abstract").is_dir() and (proj / "specs" / "learn").is_dir()
    for rel in shipped_specs:
        assert (proj / "specs" / rel).read_text() == (PACKAGE / "data" / "specs" / rel).read_text()
    assert (proj / "plans" / "set_table.yaml").read_text() == (PACKAGE / "data" / "plans" / "set_table.yaml").read_text()
    readme = (proj / "README.md").read_text()
    assert "roll collect" in readme and "roll learn" in readme and "roll evaluate" in readme
    world = (proj / "worlds" / "kitchen.yaml").read_text()
    assert "urdf: b21 " in world and "../robots" not in world


def test_init_project_world_loads_with_the_shipped_robot() -> None:
    from roll_cli.world.kitchen import load_layout

    assert runner.invoke(app, ["init", "proj"]).exit_code == 0
    mine = load_layout("proj/worlds/kitchen.yaml")
    shipped = load_layout("kitchen")
    assert mine.robot.urdf == shipped.robot.urdf
    assert (mine.furniture, mine.places, mine.objects) == (shipped.furniture, shipped.places, shipped.objects)


def test_init_references_resolve_inside_the_project() -> None:
    """Every import, collect: and abstraction reference of the copies resolves within DIR:
    loaded with the project as the only allowed root, nothing refers outside it."""
    from roll_cli.abstraction import load_chain, resolve_ref
    from roll_cli.learning.spec import load_learning_spec
    from roll_cli.plan import load_library
    from roll_cli.spec.files import Scope, real_path
    from roll_cli.world.toy import ToyWorld

    assert runner.invoke(app, ["init", "proj"]).exit_code == 0
    proj = real_path("proj")

    def only(f: Path) -> Scope:
        return Scope(real_path(f), (proj,))

    for f in sorted((proj / "specs" / "abstract").glob("*.yaml")):
        chain = load_chain(f, scope=only(f))
        for a in chain:
            assert Path(a.file).resolve().is_relative_to(proj), a.file
            collect = getattr(a.source, "collect", None)
            assert collect is None or Path(collect).resolve().is_relative_to(proj), collect
    for f in sorted((proj / "specs" / "learn").glob("*.yaml")):
        ls = load_learning_spec(f)
        assert resolve_ref(ls.experience, ls.file, "abstract", scope=only(f)).is_relative_to(proj)
    from roll_cli.world.kitchen import load_world

    w = load_world("proj/worlds/kitchen.yaml")
    try:
        prims, funcs = w.primitives(), tuple(w.functions())
    finally:
        w.close()
    del ToyWorld
    for f in sorted((proj / "plans").glob("*.yaml")):
        lib = load_library(f, primitives=prims, functions=(*funcs, "navigation_time"), scope=only(f))
        assert lib is not None


def test_init_refuses_to_overwrite_a_file_and_writes_nothing() -> None:
    proj = Path("proj")
    (proj / "plans").mkdir(parents=True)
    (proj / "notes.txt").write_text("mine\n")  # a non-empty directory is fine ...
    (proj / "plans" / "set_table.yaml").write_text("my plan\n")  # ... but no file of the user's is replaced
    res = runner.invoke(app, ["init", "proj"])
    assert res.exit_code == 2
    assert "refusing to overwrite proj/plans/set_table.yaml" in res.output
    assert (proj / "plans" / "set_table.yaml").read_text() == "my plan\n"
    assert sorted(p.name for p in proj.rglob("*") if p.is_file()) == ["notes.txt", "set_table.yaml"]
    res = runner.invoke(app, ["init", "proj", "--force"])
    assert res.exit_code == 0, res.output
    assert (proj / "plans" / "set_table.yaml").read_text() == (PACKAGE / "data" / "plans" / "set_table.yaml").read_text()
    assert (proj / "notes.txt").read_text() == "mine\n"


def test_init_into_a_file_is_one_error() -> None:
    Path("proj").write_text("a file\n")
    res = runner.invoke(app, ["init", "proj"])
    assert res.exit_code == 2
    assert "not a directory" in res.output
    assert Path("proj").read_text() == "a file\n"


def test_init_json_lists_the_files() -> None:
    import json

    res = runner.invoke(app, ["init", "p", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert "worlds/kitchen.yaml" in doc["files"] and "specs/learn/navigation_time.yaml" in doc["files"]


# -- entry points ----------------------------------------------------------------------------


def test_python_dash_m_roll_cli_and_version() -> None:
    import tomllib

    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    res = roll("--version")
    assert res.returncode == 0, res.stderr
    assert res.stdout == f"roll {version}\n"
    res = roll("-h")
    assert res.returncode == 0 and "Usage: " in res.stdout and "init" in res.stdout


def test_dash_h_is_help_on_every_command() -> None:
    import typer

    root = typer.main.get_command(app)

    def walk(cmd: object, path: list[str]) -> list[list[str]]:
        out = [path]
        if hasattr(cmd, "commands"):  # a group (typer's own click or click's)
            for name, sub in cmd.commands.items():
                out += walk(sub, [*path, name])
        return out

    paths = walk(root, [])
    assert len(paths) > 20
    for path in paths:
        res = runner.invoke(app, [*path, "-h"])
        assert res.exit_code == 0, (path, res.output)
        assert "Usage: " in res.output and "--help" in res.output, path


def test_a_model_name_is_refused_when_the_stores_newest_model_was_trained_from_another_spec() -> None:
    """``--model navigation_time`` after the user trained their edited copy: scoring the
    shipped spec's older model by name would be silent; it is refused, naming both."""
    from types import SimpleNamespace

    from roll_cli.core.errors import SpecError
    from roll_cli.stages.evaluate import _check_shipped_is_newest

    class Store:
        def __init__(self, versions: list[tuple[int, dict[str, str]]]) -> None:
            self.versions = versions

        def model_versions(self, name: str) -> list[tuple[int, dict[str, str]]]:
            assert name == "navigation_time"
            return self.versions

    problem = SimpleNamespace(name="navigation_time", code_hash="shipped", spec=SimpleNamespace(file="s.yaml"))
    _check_shipped_is_newest(Store([]), "navigation_time", problem)  # nothing trained yet: model_for says so
    _check_shipped_is_newest(Store([(2, {"code_hash": "shipped"}), (1, {"code_hash": "x"})]), "navigation_time",
                             problem)
    with pytest.raises(SpecError, match=r"newest model 'navigation_time' in the store \(v2\) was trained from "
                                        r"another version of it"):
        _check_shipped_is_newest(Store([(2, {"code_hash": "edited"}), (1, {"code_hash": "shipped"})]),
                                 "navigation_time", problem)
    # a path is the user's choice of spec: never second-guessed
    _check_shipped_is_newest(Store([(2, {"code_hash": "edited"})]), "specs/learn/navigation_time.yaml", problem)
