"""World layout files: schema, cross-references, errors with file and line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from roll_cli.core.errors import SpecError
from roll_cli.world.kitchen import load_layout, load_world
from tests.world._kitchen import KITCHEN, SMALL, layout_variant


def test_default_and_second_layout_load() -> None:
    a = load_layout(None)
    b = load_layout(SMALL)
    assert a.name == "kitchen" and b.name == "kitchen-small"
    assert {"table", "cupboard", "stove", "sink", "counter"} <= set(a.places) & set(b.places)
    assert any(o.mass > 2.0 for o in a.objects)
    assert a.person is not None and a.zones


def test_unknown_furniture_names_file_and_line(tmp_path: Path) -> None:
    p = layout_variant(tmp_path, {"mass: 2.8, size: [0.28, 0.28, 0.18], at: stove":
                                  "mass: 2.8, size: [0.28, 0.28, 0.18], at: oven"})
    with pytest.raises(SpecError) as e:
        load_layout(p)
    line = next(i for i, t in enumerate(p.read_text().splitlines(), 1) if "at: oven" in t)
    assert e.value.file == str(p) and e.value.line == line
    assert "oven" in e.value.message


def test_schema_violation_has_line(tmp_path: Path) -> None:
    p = layout_variant(tmp_path, {"type: pot, shape: cylinder, mass: 2.8": "type: pot, shape: cylinder, mass: -1"})
    with pytest.raises(SpecError) as e:
        load_layout(p)
    line = next(i for i, t in enumerate(p.read_text().splitlines(), 1) if "mass: -1" in t)
    assert e.value.line == line and "schema" in e.value.message


def test_malformed_yaml_has_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("world:\n  name: x\n  room: {size: [3, 3]\n  robot: 1\n")
    with pytest.raises(SpecError) as e:
        load_world(p)
    assert e.value.file == str(p) and e.value.line is not None


def test_place_inside_furniture_and_missing_file(tmp_path: Path) -> None:
    p = layout_variant(tmp_path, {"table: {x: 1.38, y: 2.0, yaw: 0.0}": "table: {x: 2.5, y: 2.0, yaw: 0.0}"})
    with pytest.raises(SpecError, match="inside furniture 'table'"):
        load_layout(p)
    with pytest.raises(SpecError, match="no such file"):
        load_layout(tmp_path / "nope.yaml")


def test_import_does_not_load_pybullet() -> None:
    code = "import sys, roll_cli.world, roll_cli.world.kitchen; print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_default_path_resolves_from_elsewhere(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert load_layout(None).file.endswith(str(KITCHEN.relative_to(KITCHEN.parents[2])))


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_non_finite_numbers_are_refused_with_line(tmp_path: Path, value: str) -> None:
    """YAML reads .nan/.inf as floats and JSON Schema's number accepts them; a world is
    physical, so they are refused (a NaN arm time used to run and 'succeed')."""
    text = KITCHEN.read_text()
    old = next(t for t in text.splitlines() if "arm_base_time:" in t)
    p = layout_variant(tmp_path, {old: old.split(":")[0] + ": " + value})
    with pytest.raises(SpecError) as e:
        load_layout(p)
    line = next(i for i, t in enumerate(p.read_text().splitlines(), 1) if "arm_base_time:" in t)
    assert e.value.line == line and "arm_base_time" in e.value.message
    assert "finite" in e.value.message or "minimum" in e.value.message  # -inf: the schema's minimum says it
