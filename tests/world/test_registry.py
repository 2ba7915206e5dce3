"""Worlds found by name through the entry-point group ``roll.worlds`` (roll's own are
registered like a third party's), ``roll world list``, and broken plug-ins as one line."""

from __future__ import annotations

import json
import subprocess
import sys
import types
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest
from typer.testing import CliRunner

from roll_cli.cli.app import app
from roll_cli.core.errors import SpecError
from roll_cli.data import find_world
from roll_cli.stages.specs import list_worlds
from roll_cli.world import WorldRegistry
from roll_cli.world.base import WorldError
from roll_cli.world.registry import GROUP

runner = CliRunner()
SHIPPED = {"kitchen", "kitchen_small", "toy"}


@pytest.fixture
def plugin(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    """A module of plug-in factories, importable as ``h1_fake_worlds``."""
    from roll_cli.world.toy import ToyWorld

    mod = types.ModuleType("h1_fake_worlds")

    def good(layout: Path | None, *, gui: bool) -> ToyWorld:
        """a toy under another name"""
        return ToyWorld(name="good")

    def raises(layout: Path | None, *, gui: bool) -> ToyWorld:
        raise RuntimeError("no robot attached")

    def not_a_world(layout: Path | None, *, gui: bool) -> object:
        return object()

    mod.good, mod.raises, mod.not_a_world, mod.constant = good, raises, not_a_world, 42
    monkeypatch.setitem(sys.modules, "h1_fake_worlds", mod)
    return mod


def _registry(**points: str) -> WorldRegistry:
    return WorldRegistry([EntryPoint(name, value, GROUP) for name, value in points.items()])


def test_roll_registers_its_own_worlds_as_entry_points() -> None:
    reg = WorldRegistry()
    assert SHIPPED <= set(reg.names())
    for name in SHIPPED:
        entry = reg.spec(name)
        assert entry.distribution == "roll-cli"
        assert entry.value == f"roll_cli.world.builtin:{name}"
        assert entry.doc


def test_world_names_and_files_resolve_as_before() -> None:
    reg = WorldRegistry()
    assert reg.resolve(None) == ("kitchen", None)
    assert reg.resolve("toy") == ("toy", None)
    assert reg.resolve("kitchen_small") == ("kitchen_small", None)
    # the name a layout gives itself (what runs record) is still that layout
    assert reg.resolve("kitchen-small") == ("kitchen", find_world("kitchen_small"))
    assert reg.resolve("worlds/mine.yaml") == ("kitchen", Path("worlds/mine.yaml"))
    assert reg.resolve("./kitchen") == ("kitchen", Path("./kitchen"))


def test_an_unknown_name_is_one_error_listing_the_registered_worlds(plugin: types.ModuleType) -> None:
    with pytest.raises(SpecError) as exc:
        WorldRegistry().make("kichen")
    msg = str(exc.value)
    assert "\n" not in msg
    assert "no world of that name ships with roll (shipped: kitchen, kitchen_l, kitchen_small, toy)" in msg
    assert "./kichen.yaml" in msg
    with pytest.raises(SpecError, match=r"or is registered by another package \(good\)"):
        _registry(good="h1_fake_worlds:good").make("kichen")


def test_the_registry_builds_the_shipped_worlds() -> None:
    from roll_cli.world.toy import ToyWorld

    toy = WorldRegistry().make("toy")
    assert isinstance(toy, ToyWorld)
    kitchen = WorldRegistry().make("kitchen_small")
    try:
        assert kitchen.name == "kitchen-small"
    finally:
        kitchen.close()


def test_a_plugin_world_is_built_by_its_name(plugin: types.ModuleType) -> None:
    world = _registry(good="h1_fake_worlds:good").make("good")
    assert world.name == "good"
    assert _registry(good="h1_fake_worlds:good").spec("good").doc == "a toy under another name"


@pytest.mark.parametrize(("value", "says"), [
    ("h1_no_such_module:make", "entry point h1_no_such_module:make does not load: ModuleNotFoundError"),
    ("h1_fake_worlds:missing", "entry point h1_fake_worlds:missing does not load: AttributeError"),
    ("h1_fake_worlds:constant", "entry point h1_fake_worlds:constant is a int, not a factory"),
    ("h1_fake_worlds:raises", "factory h1_fake_worlds:raises raised RuntimeError: no robot attached"),
    ("h1_fake_worlds:not_a_world", "factory h1_fake_worlds:not_a_world returned a object, not a World"),
])
def test_a_broken_plugin_is_one_line_naming_its_entry_point(plugin: types.ModuleType, value: str,
                                                           says: str) -> None:
    with pytest.raises(WorldError) as exc:
        _registry(bad=value).make("bad")
    assert exc.value.message.startswith("world 'bad': ")
    assert says in exc.value.message
    assert "\n" not in exc.value.message


def test_a_name_registered_twice_is_refused(plugin: types.ModuleType) -> None:
    reg = WorldRegistry([EntryPoint("w", "h1_fake_worlds:good", GROUP), EntryPoint("w", "h1_fake_worlds:raises", GROUP),
                         EntryPoint("w", "h1_fake_worlds:good", GROUP)])  # the same one twice is one
    with pytest.raises(WorldError, match="world 'w' is registered more than once"):
        reg.make("w")


def test_the_toy_world_refuses_a_layout_file() -> None:
    from roll_cli.world.builtin import toy

    with pytest.raises(WorldError, match="the toy world has no layout file"):
        toy(Path("kitchen.yaml"), gui=False)


def test_world_list_shows_each_world_and_a_broken_one_as_a_row(plugin: types.ModuleType) -> None:
    reg = WorldRegistry([*WorldRegistry()._all()["toy"],
                         EntryPoint("good", "h1_fake_worlds:good", GROUP),
                         EntryPoint("bad", "h1_no_such_module:make", GROUP)])
    rows = {r.name: r for r in list_worlds(reg)}
    assert rows["toy"].declared and rows["toy"].fluents["robot"] == "pose"
    assert rows["toy"].primitives == ("move", "navigate", "grip", "release", "beep", "count")
    good = rows["good"]  # no declaration: the world was built to ask it
    assert not good.declared and good.error is None
    assert "robot" in good.fluents and good.fluents["robot"] is None and "beep" in good.primitives
    assert rows["bad"].error is not None and "does not load" in rows["bad"].error
    assert rows["bad"].to_json()["fluents"] == {}


def test_roll_world_list_json_and_table() -> None:
    res = runner.invoke(app, ["world", "list", "--json"])
    assert res.exit_code == 0, res.output
    rows = {r["name"]: r for r in json.loads(res.stdout)}
    assert SHIPPED <= set(rows)
    assert rows["kitchen"]["primitives"] == ["navigate", "grip", "release", "perceive", "wipe"]
    assert rows["kitchen"]["fluents"]["held-left"] == "string?"
    table = runner.invoke(app, ["world", "list"], env={"COLUMNS": "80"})
    assert table.exit_code == 0
    assert max(len(ln) for ln in table.output.splitlines()) <= 80
    assert "kitchen_small" in table.output and "perceive" in table.output


def test_spec_validate_checks_a_plan_against_the_world_given() -> None:
    plan = Path(__file__).parents[1] / "fixtures" / "roll_grid_world" / "roll_specs" / "patrol.yaml"
    res = runner.invoke(app, ["spec", "validate", str(plan)])
    assert res.exit_code == 2 and "unknown plan or primitive 'drive-to'" in res.output


def test_spec_validate_with_the_toy_world_knows_its_primitives(tmp_path: Path) -> None:
    plan = tmp_path / "beeps.yaml"
    plan.write_text("plans:\n  beeps:\n    body:\n      - beep: {}\n      - count: {n: 2}\n")
    assert runner.invoke(app, ["spec", "validate", str(plan), "--world", "toy"]).exit_code == 0
    res = runner.invoke(app, ["spec", "validate", str(plan)])  # the kitchen has no beep
    assert res.exit_code == 2 and "beep" in res.output


def test_a_missing_store_cli_is_not_swallowed() -> None:
    """``roll store`` would silently disappear if its module failed to import."""
    code = "import sys; sys.modules['roll_cli.cli.store_cmd'] = None\nimport roll_cli.cli.app\n"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode != 0
    assert "ImportError" in res.stderr or "ModuleNotFoundError" in res.stderr


def test_gui_without_a_display_is_refused_by_the_kitchen_but_ignored_by_the_toy(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(SpecError, match="--gui needs a display"):
        WorldRegistry().make("kitchen", gui=True)
    assert WorldRegistry().make("toy", gui=True).name == "toy"
