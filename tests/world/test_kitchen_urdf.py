"""The robot description: a URDF pybullet cannot load is a WorldError naming the file;
the base radius is read from the base's collision geometry, whatever its shape."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from roll_cli.core.errors import RollError, SpecError
from roll_cli.world.base import WorldError
from roll_cli.world.kitchen import load_world
from tests.world._kitchen import layout_variant

INERTIAL = ('<inertial><mass value="80.0"/>'
            '<inertia ixx="10" ixy="0" ixz="0" iyy="10" iyz="0" izz="4"/></inertial>')


def _robot(tmp_path: Path, body: str, name: str = "robot.urdf") -> Path:
    urdf = tmp_path / name
    urdf.write_text(body)
    return layout_variant(tmp_path, {"urdf: ../robots/b21.urdf": f"urdf: {urdf}"}, name=f"{urdf.stem}.yaml")


def _base(tmp_path: Path, collisions: str) -> Path:
    return _robot(tmp_path, f'<?xml version="1.0"?>\n<robot name="r"><link name="base_link">{INERTIAL}'
                            f'{collisions}</link></robot>\n')


@pytest.mark.parametrize("body, match, line", [
    ('<robot name="x"><link name="base_link">\n<oops>\n</robot>\n', "not well-formed XML", 3),
    ("this is not a robot\n", "not well-formed XML", 1),
    ('<?xml version="1.0"?>\n<html><body/></html>\n', "root element is not <robot>", 1),
])
def test_malformed_urdf_is_a_spec_error_naming_the_file(tmp_path: Path, body: str, match: str,
                                                        line: int | None) -> None:
    """The layout loader parses the URDF (expat, before pybullet): malformed XML is a
    SpecError at the URDF's line, naming the world that refers to it."""
    layout = _robot(tmp_path, body)
    with pytest.raises(SpecError, match=match) as err:
        load_world(layout)
    e = err.value
    assert isinstance(e, RollError)
    assert e.file == str(tmp_path / "robot.urdf") and e.line == line
    assert "robot description" in str(e) and str(layout) in str(e)


#: Well-formed URDF that pybullet refuses (a visual mesh that is not there).
PYBULLET_REFUSES = ('<robot name="r"><link name="base_link"><visual><geometry><mesh filename="missing.obj"/>'
                    '</geometry></visual></link></robot>')


def test_a_urdf_pybullet_refuses_is_a_world_error_naming_the_file(tmp_path: Path) -> None:
    layout = _robot(tmp_path, PYBULLET_REFUSES)
    with pytest.raises(WorldError, match="pybullet cannot load the robot description") as err:
        load_world(layout)
    assert isinstance(err.value, SpecError) and str(layout) in str(err.value)


def test_a_failed_load_closes_its_pybullet_client(tmp_path: Path) -> None:
    from roll_cli.world.kitchen._pybullet import import_pybullet

    pb = import_pybullet()
    layout = _robot(tmp_path, PYBULLET_REFUSES)
    before = pb.connect(pb.DIRECT)
    pb.disconnect(physicsClientId=before)
    for _ in range(3):
        with pytest.raises(WorldError):
            load_world(layout)
    after = pb.connect(pb.DIRECT)  # client ids are reused once freed: none leaked
    pb.disconnect(physicsClientId=after)
    assert after == before


def test_default_robot_radius_comes_from_the_urdf(tmp_path: Path) -> None:
    with load_world() as w:
        assert w.robot_radius == pytest.approx(0.3) and w.robot_mass == pytest.approx(100.0)
    big = _base(tmp_path, '<collision><geometry><cylinder radius="0.4" length="1.1"/></geometry></collision>')
    with load_world(big) as w:  # pybullet makes URDF cylinders meshes: formerly 0.3 m regardless
        assert w.robot_radius == pytest.approx(0.4, abs=1e-6) and w.robot_mass == pytest.approx(80.0)
        assert w.grid.inflate == pytest.approx(0.4 + w.robot.clearance)


@pytest.mark.parametrize("collisions, radius", [
    ('<collision><geometry><box size="0.4 0.6 1.1"/></geometry></collision>', math.hypot(0.2, 0.3)),
    ('<collision><geometry><sphere radius="0.35"/></geometry></collision>', 0.35),
    ('<collision><origin xyz="0.05 0 0"/><geometry><cylinder radius="0.25" length="1.1"/></geometry></collision>',
     0.30),
    ('<collision><origin xyz="0 0 0" rpy="1.5707963268 0 0"/><geometry><box size="0.4 0.6 0.8"/></geometry>'
     '</collision>', math.hypot(0.2, 0.4)),  # tipped over: its 0.8 m side lies in the floor plane
    ('<collision><geometry><capsule radius="0.2" length="0.6"/></geometry></collision>'
     '<collision><origin xyz="-0.1 0 0"/><geometry><sphere radius="0.3"/></geometry></collision>', 0.4),
])
def test_base_radius_is_circumscribed_in_the_floor_plane(tmp_path: Path, collisions: str, radius: float) -> None:
    with load_world(_base(tmp_path, collisions)) as w:
        assert w.robot_radius == pytest.approx(radius, abs=1e-5)


def test_a_base_without_collision_geometry_is_refused(tmp_path: Path) -> None:
    layout = _base(tmp_path, '<visual><geometry><box size="0.4 0.4 1.1"/></geometry></visual>')
    with pytest.raises(WorldError, match="no <collision> geometry") as err:
        load_world(layout)
    assert err.value.file == str(tmp_path / "robot.urdf")
