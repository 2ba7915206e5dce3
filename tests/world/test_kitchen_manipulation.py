"""Gripping, releasing, perceiving and wiping in the pybullet kitchen."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from roll_cli.core.enums import ActionStatus, FailureClass
from roll_cli.core.geometry import Pose
from roll_cli.world.kitchen import KitchenWorld, load_world
from tests.world._kitchen import run


@pytest.fixture(scope="module")
def world() -> Iterator[KitchenWorld]:
    w = load_world()
    yield w
    w.close()


def test_grip_fails_from_far_and_bad_approach(world: KitchenWorld) -> None:
    w = world
    w.reset(0)
    a = run(w, "grip", object="plate-1", hand="right")
    assert a.status is ActionStatus.FAILED and a.failure_class == FailureClass.GRIP_OUT_OF_REACH
    assert a.duration > 0  # trying takes time
    cup = w.layout.places["cupboard"]
    # at the cupboard but facing away from it
    assert run(w, "navigate", goal=Pose(cup.x, cup.y, 0.0, cup.yaw + math.pi / 2)).status is ActionStatus.SUCCEEDED
    a = run(w, "grip", object="plate-1", hand="right")  # within reach of the right arm, but off-heading
    assert a.status is ActionStatus.FAILED and a.failure_class == FailureClass.GRIP_BAD_APPROACH
    assert w.fluent("held-right") is None


def test_grip_from_good_pose_attaches_and_release_puts_down(world: KitchenWorld) -> None:
    w = world
    w.reset(1)
    start_pose = w.fluent("objects")["plate-1"]
    assert run(w, "navigate", goal="cupboard").status is ActionStatus.SUCCEEDED
    a = run(w, "grip", object="plate-1", hand="right")
    assert a.status is ActionStatus.SUCCEEDED, a.failure_message
    assert 1.0 < a.duration < 6.0
    assert w.fluent("held-right") == "plate-1" and w.fluent("carrying")
    assert w.fluent("load-mass") == pytest.approx(0.4)
    assert run(w, "navigate", goal="table").status is ActionStatus.SUCCEEDED
    robot, held = w.fluent("robot"), w.fluent("objects")["plate-1"]
    assert math.hypot(held.x - robot.x, held.y - robot.y) < 0.3  # it came along
    assert math.hypot(held.x - start_pose.x, held.y - start_pose.y) > 2.0
    goal = w.functions()["place_offset"].fn("table", 0.67, -0.2)
    r = run(w, "release", object="plate-1", goal=goal)
    assert r.status is ActionStatus.SUCCEEDED, r.failure_message
    assert w.fluent("held-right") is None and not w.fluent("carrying")
    for _ in range(10):
        w.step()
    p = w.fluent("objects")["plate-1"]
    top = w.layout.furniture_named("table").top
    assert math.hypot(p.x - goal.x, p.y - goal.y) < 0.03
    assert p.z == pytest.approx(top + 0.01, abs=0.01)
    assert r.result.x == pytest.approx(p.x, abs=0.01)
    n = run(w, "release", object="plate-1", goal=goal)
    assert n.status is ActionStatus.FAILED and n.failure_class == FailureClass.NOT_HOLDING


def test_heavy_object_needs_both_hands(world: KitchenWorld) -> None:
    w = world
    w.reset(2)
    assert w.functions()["object_mass"].fn("pot") > 2.0
    assert run(w, "navigate", goal="stove").status is ActionStatus.SUCCEEDED
    a = run(w, "grip", object="pot", hand="right")
    assert a.status is ActionStatus.FAILED and a.failure_class == FailureClass.GRIP_TOO_HEAVY
    b = run(w, "grip", object="pot", hand="both")
    assert b.status is ActionStatus.SUCCEEDED, b.failure_message
    assert w.fluent("held-left") == w.fluent("held-right") == "pot"
    c = run(w, "grip", object="pasta", hand="left")
    assert c.status is ActionStatus.FAILED and c.failure_class == FailureClass.HAND_BUSY


def test_perceive_sees_what_is_in_view(world: KitchenWorld) -> None:
    w = world
    w.reset(0)
    cup = w.layout.places["cupboard"]
    assert run(w, "navigate", goal="cupboard").status is ActionStatus.SUCCEEDED
    seen = run(w, "perceive", type="plate")
    assert seen.status is ActionStatus.SUCCEEDED and set(seen.result) <= {"plate-1", "plate-2"} and seen.result
    assert run(w, "navigate", goal=Pose(cup.x, cup.y, 0.0, cup.yaw + math.pi)).status is ActionStatus.SUCCEEDED
    miss = run(w, "perceive", type="plate")
    assert miss.status is ActionStatus.FAILED and miss.failure_class == FailureClass.OBJECT_NOT_VISIBLE


def test_bad_arguments_fail_without_raising(world: KitchenWorld) -> None:
    w = world
    w.reset(0)
    for prim, args in [("grip", {"object": "unicorn", "hand": "right"}), ("grip", {"object": "cup-1", "hand": "tail"}),
                       ("wipe", {"zone": "roof"}), ("perceive", {"type": 3}), ("fly", {}), ("navigate", {})]:
        a = w.start(prim, args)
        assert a.status is ActionStatus.FAILED and a.failure_class == FailureClass.BAD_ARGUMENT, (prim, args)


def test_wipe_needs_to_be_at_the_zone(world: KitchenWorld) -> None:
    w = world
    w.reset(0)
    a = run(w, "wipe", zone="floor-a")
    assert a.status is ActionStatus.FAILED and a.failure_class == FailureClass.PLACE_UNREACHABLE


def test_world_functions(world: KitchenWorld) -> None:
    w = world
    w.reset(4)
    f = {k: v.fn for k, v in w.functions().items()}
    assert f["is_place"]("table") and not f["is_place"]("plate-1")
    assert f["objects_of_type"]("plate") == ["plate-1", "plate-2"]
    assert f["object_type"]("pot") == "pot"
    poses = [f["random_free_pose"]() for _ in range(20)]
    assert all(w.grid.is_free(p.x, p.y) for p in poses) and len({(p.x, p.y) for p in poses}) == 20
    grid = f["grid_free_poses"](0.5)
    assert len(grid) > 20 and all(w.grid.is_free(p.x, p.y) for p in grid)
    assert len(f["grid_free_poses"](1.0)) < len(grid)
    w.reset(4)
    assert f["random_free_pose"]() == poses[0]  # seeded
