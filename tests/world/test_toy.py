"""The toy world: kinematics, durations from the work done, failures, fluents."""

from __future__ import annotations

import math

import pytest

from roll_cli.core.enums import ActionStatus
from roll_cli.core.geometry import Pose
from roll_cli.world.base import Action, World
from roll_cli.world.toy import Box, ToyAction, ToyWorld


def run_until_done(w: ToyWorld, a: ToyAction, limit: int = 10_000) -> int:
    ticks = 0
    while a.status is ActionStatus.RUNNING:
        w.step()
        ticks += 1
        assert ticks < limit
    return ticks


def test_implements_the_world_protocol() -> None:
    w = ToyWorld()
    assert isinstance(w, World)
    assert isinstance(w.start("beep", {}), Action)
    assert set(w.primitives()) == {"move", "navigate", "grip", "release", "beep", "count"}
    assert w.fluent_names() == {"robot", "time", "timestep", "carrying", "held-left", "held-right",
                                "person-in-kitchen", "robot-velocity", "load-mass", "objects"}
    with pytest.raises(KeyError):
        w.fluent("nope")


@pytest.mark.parametrize("speed, dist, ticks", [(1.0, 2.0, 20), (0.5, 2.0, 40), (1.0, 0.25, 3), (2.0, 3.0, 15)])
def test_move_takes_distance_over_speed(speed: float, dist: float, ticks: int) -> None:
    w = ToyWorld(dt=0.1, speed=speed)
    a = w.start("move", {"goal": Pose(0.0, dist)})
    velocities = []
    n = 0
    while a.status is ActionStatus.RUNNING:
        w.step()
        n += 1
        velocities.append(w.fluent("robot-velocity"))
    assert n == ticks and a.status is ActionStatus.SUCCEEDED
    assert w.time == pytest.approx(ticks * 0.1)
    assert w.fluent("timestep") == w.time == pytest.approx(ticks * 0.1)
    assert (w.robot.x, w.robot.y) == pytest.approx((0.0, dist))
    assert a.result == w.robot
    assert velocities[0] == pytest.approx(speed)
    w.step()
    assert w.fluent("robot-velocity") == 0.0
    assert w.functions()["programmed_navigation_time"].fn(Pose(0, 0), Pose(0, dist)) == pytest.approx(dist / speed)


def test_navigate_is_move_and_accepts_place_names() -> None:
    w = ToyWorld()
    a = w.start("navigate", {"goal": "table"})
    run_until_done(w, a)
    assert w.robot == w.places["table"]
    assert w.robot.yaw == pytest.approx(math.pi / 2)


def test_blocked_goal_fails_navigation_blocked() -> None:
    w = ToyWorld(obstacles=[Box(1.0, -0.5, 2.0, 0.5)])
    a = w.start("move", {"goal": Pose(1.5, 0.0)})
    n = run_until_done(w, a)
    assert a.status is ActionStatus.FAILED and a.failure_class == "navigation-blocked"
    assert n == 10 and w.robot.x == pytest.approx(0.9)


def test_second_base_action_is_resource_busy_and_cancel_stops() -> None:
    w = ToyWorld()
    a = w.start("move", {"goal": Pose(5, 0)})
    b = w.start("navigate", {"goal": Pose(0, 5)})
    assert b.status is ActionStatus.FAILED and b.failure_class == "resource-busy"
    w.step()
    w.step()
    a.cancel()
    assert a.status is ActionStatus.FAILED and w.fluent("robot-velocity") == 0.0
    w.step()
    assert w.robot.x == pytest.approx(0.2)
    c = w.start("move", {"goal": Pose(0.2, 1)})  # the base is free again
    assert c.status is ActionStatus.RUNNING


def test_grip_and_release() -> None:
    w = ToyWorld()
    run_until_done(w, w.start("move", {"goal": "counter"}))
    g = w.start("grip", {"object": "cup", "hand": "left"})
    assert run_until_done(w, g) == 10 and g.status is ActionStatus.SUCCEEDED
    assert w.fluent("held-left") == "cup" and w.fluent("carrying") is True
    assert w.fluent("load-mass") == pytest.approx(0.3)
    busy = w.start("grip", {"object": "plate", "hand": "left"})
    assert busy.failure_class == "hand-busy"
    heavy = w.start("grip", {"object": "anvil"})
    assert heavy.failure_class == "grip-too-heavy"
    assert w.start("grip", {"object": "ghost"}).failure_class == "object-not-found"
    assert w.start("grip", {"object": "plate", "hand": "middle"}).failure_class == "bad-argument"
    run_until_done(w, w.start("move", {"goal": "table"}))
    assert w.objects["cup"].x == pytest.approx(2.0) and w.objects["cup"].y == pytest.approx(3.0)
    far = w.start("release", {"object": "cup", "goal": Pose(9, 9)})
    assert far.failure_class == "place-unreachable"
    r = w.start("release", {"object": "cup", "goal": Pose(2.0, 3.5)})
    assert run_until_done(w, r) == 5 and r.status is ActionStatus.SUCCEEDED
    assert w.fluent("carrying") is False and w.objects["cup"] == Pose(2.0, 3.5)
    assert w.start("release", {"object": "cup", "goal": Pose(2, 3)}).failure_class == "not-holding"


def test_out_of_reach_and_bad_arguments() -> None:
    w = ToyWorld()
    assert w.start("grip", {"object": "cup"}).failure_class == "grip-out-of-reach"
    assert w.start("move", {"goal": "nowhere"}).failure_class == "bad-argument"
    assert w.start("move", {}).failure_class == "bad-argument"
    assert w.start("count", {"n": -1}).failure_class == "bad-argument"
    assert w.start("fly", {}).failure_class == "bad-argument"


def test_beep_count_and_person_schedule() -> None:
    w = ToyWorld(person_schedule=[(0.2, 0.4)])
    assert run_until_done(w, w.start("beep", {})) == 1
    c = w.start("count", {"n": 4})
    seen = []
    while c.status is ActionStatus.RUNNING:
        w.step()
        seen.append(w.fluent("person-in-kitchen"))
    assert c.result == 4 and seen == [True, True, False, False]
    assert w.start("count", {"n": 0}).status is ActionStatus.SUCCEEDED


def test_reset_restores_the_initial_state() -> None:
    w = ToyWorld()
    run_until_done(w, w.start("move", {"goal": Pose(1, 1)}))
    w.reset(3)
    assert w.time == 0.0 and w.robot == Pose(0, 0) and w.seed == 3
    assert w.functions()["object_mass"].fn("pot") == 2.5
    assert w.functions()["place_pose"].fn("sink") == Pose(-1.0, 2.0)
