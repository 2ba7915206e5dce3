"""World layout files, fuzzed: one value of the shipped kitchen replaced by an arbitrary
one (numbers of any size, NaN, strings, lists, nulls). ``roll spec validate`` ends with
exit 2 naming the file, or accepts the world; an accepted world is then built in
pybullet (DIRECT), which either works or raises a user error — never another exception.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from roll_cli.core.errors import RollError
from tests.hardening.helpers import assert_user_error, invoke
from tests.hardening.test_bad_input import TREES

ROOT = Path(__file__).resolve().parents[2]
KITCHEN = yaml.safe_load((ROOT / "data" / "worlds" / "kitchen.yaml").read_text())
KITCHEN["world"]["robot"]["urdf"] = str(ROOT / "data" / "robots" / "b21.urdf")


def _leaves(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in _leaves(v, (*path, k))] or [path]
    if isinstance(node, list):
        return [p for i, v in enumerate(node) for p in _leaves(v, (*path, i))] or [path]
    return [path]


LEAVES = [p for p in _leaves(KITCHEN) if p[-1] != "urdf"]


def _replaced(path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    doc = yaml.safe_load(yaml.safe_dump(KITCHEN))  # a deep copy
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return doc


def _check(path: tuple[Any, ...], value: Any) -> None:
    """The contract for the kitchen with ``path`` set to ``value``."""
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "world.yaml"
        try:
            f.write_text(yaml.safe_dump(_replaced(path, value)))
        except (ValueError, yaml.YAMLError):  # a value YAML cannot write (e.g. a lone surrogate)
            return
        out = invoke(["spec", "validate", str(f)])
        if out.exit_code == 2:
            assert_user_error(out, f)
            return
        assert out.exit_code == 0, out.output
        from roll_cli.world.kitchen import load_world

        try:
            world = load_world(f)
        except RollError as exc:  # found only while building (e.g. a place the robot cannot stand on)
            assert str(f) in str(exc) or exc.file is None, exc
            return
        world.close()


@pytest.mark.timeout(300)
@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(path=st.sampled_from(LEAVES), value=TREES)
def test_fuzzed_world_values(path: tuple[Any, ...], value: Any) -> None:
    _check(path, value)



def _value(path: tuple[Any, ...]) -> Any:
    node: Any = KITCHEN
    for k in path:
        node = node[k]
    return node


#: Numeric leaves: a world can be well-formed and still physically absurd.
NUMERIC = [p for p in LEAVES if isinstance(_value(p), int | float) and not isinstance(_value(p), bool)]
NUMBERS = st.one_of(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12),
                    st.sampled_from([0, 0.0, 1e-9, 1e-6, 1e6, 1e9, -1]))


@pytest.mark.timeout(300)
@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(path=st.sampled_from(NUMERIC), value=NUMBERS)
def test_fuzzed_world_numbers(path: tuple[Any, ...], value: float) -> None:
    """Well-formed but absurd numbers (0, 1e-9, 1e9, negative): each accepted world must
    build (the test's time limit catches one that cannot, like a 1e-9 m occupancy grid);
    the schema's bounds refuse what cannot be simulated."""
    _check(path, value)
