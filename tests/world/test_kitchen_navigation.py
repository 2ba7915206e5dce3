"""Navigation in the pybullet kitchen: real physics, durations from the simulation."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import pytest

from roll_cli.core.enums import ActionStatus, FailureClass
from roll_cli.core.geometry import Pose, wrap_angle
from roll_cli.world.kitchen import KitchenWorld, load_world
from tests.world._kitchen import layout_variant, run, wait

NO_PERSON = {"    absent: [25.0, 70.0]": "    absent: [25.0, 70.0]\n    enabled: false"}


@pytest.fixture(scope="module")
def quiet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[KitchenWorld]:
    """The default kitchen without the person: controlled conditions for physical effects."""
    w = load_world(layout_variant(tmp_path_factory.mktemp("w"), NO_PERSON))
    yield w
    w.close()


def test_reaches_goal_by_driving(quiet: KitchenWorld) -> None:
    w = quiet
    w.reset(3)
    goal = w.layout.places["table"]
    a = w.start("navigate", {"goal": goal})
    xs = [(w.fluent("robot").x, w.fluent("robot").y)]
    while a.status is ActionStatus.RUNNING:
        w.step()
        p = w.fluent("robot")
        xs.append((p.x, p.y))
    assert a.status is ActionStatus.SUCCEEDED, a.failure_message
    p = w.fluent("robot")
    assert math.hypot(p.x - goal.x, p.y - goal.y) < 0.06
    assert abs(wrap_angle(p.yaw - goal.yaw)) < 0.08
    steps = [math.hypot(b[0] - a_[0], b[1] - a_[1]) for a_, b in zip(xs, xs[1:], strict=False)]
    # no teleporting: every tick moves at most the speed limit (plus noise) times dt
    assert max(steps) <= w.robot.max_speed * w.dt * 1.3
    # it drove around the table: the path is longer than the straight line
    assert sum(steps) > math.hypot(goal.x - xs[0][0], goal.y - xs[0][1]) + 0.1
    assert w.time > w.programmed_navigation_time(w.robot.start, goal) * 0.8


def _nav_time(w: KitchenWorld, seed: int, start: Pose, goal: Pose) -> float:
    w.reset(seed)
    assert run(w, "navigate", goal=start).status is ActionStatus.SUCCEEDED
    a = run(w, "navigate", goal=goal)
    assert a.status is ActionStatus.SUCCEEDED, a.failure_message
    return a.duration


def test_duration_grows_with_distance(quiet: KitchenWorld) -> None:
    start = Pose(4.0, 1.0, 0.0, math.pi / 2)
    t1 = _nav_time(quiet, 1, start, Pose(4.0, 1.6, 0.0, math.pi / 2))
    t2 = _nav_time(quiet, 1, start, Pose(4.0, 2.6, 0.0, math.pi / 2))
    t3 = _nav_time(quiet, 1, start, Pose(4.0, 3.6, 0.0, math.pi / 2))
    assert t1 < t2 < t3


def test_carried_load_slows_navigation(quiet: KitchenWorld) -> None:
    w = quiet
    goal = w.layout.places["cupboard"]
    durations = {}
    for loaded in (False, True):
        w.reset(5)
        assert run(w, "navigate", goal="stove").status is ActionStatus.SUCCEEDED
        if loaded:
            g = run(w, "grip", object="pot", hand="both")
            assert g.status is ActionStatus.SUCCEEDED, g.failure_message
            assert w.fluent("carrying") and w.fluent("load-mass") == pytest.approx(2.8)
        else:
            wait(w, 3.0)
        a = run(w, "navigate", goal=goal)
        assert a.status is ActionStatus.SUCCEEDED, a.failure_message
        durations[loaded] = a.duration
    assert durations[True] > durations[False] * 1.15


def test_wet_floor_changes_motion(quiet: KitchenWorld) -> None:
    w = quiet
    zone = next(z for z in w.layout.zones if z.name == "floor-c")
    cx, cy = zone.center
    goal = Pose(zone.rect[2] - 0.15, cy + 0.35, 0.0, math.pi)
    durations = {}
    for wet in (False, True):
        w.reset(2)
        assert run(w, "navigate", goal=Pose(cx, cy)).status is ActionStatus.SUCCEEDED
        if wet:
            assert run(w, "wipe", zone="floor-c").status is ActionStatus.SUCCEEDED
            assert w.fluent("floor-wetness") == pytest.approx(1.0)
        else:
            wait(w, zone.area / 0.3)
            assert w.fluent("floor-wetness") == 0.0
        a = run(w, "navigate", goal=goal)
        assert a.status is ActionStatus.SUCCEEDED, a.failure_message
        durations[wet] = a.duration
    assert durations[True] > durations[False] * 1.2
    # the zone dries
    wait(w, zone.drying_time)
    assert w.fluent("floor-wetness") == 0.0


def test_unreachable_goals_fail_with_class(quiet: KitchenWorld) -> None:
    w = quiet
    w.reset(0)
    table = w.layout.furniture_named("table").pose
    for goal in (Pose(table.x, table.y), Pose(-3.0, 2.0), {"x": 5.9, "y": 2.5}):
        a = w.start("navigate", {"goal": goal})
        assert a.status is ActionStatus.FAILED
        assert a.failure_class == FailureClass.NAVIGATION_UNREACHABLE
    a = w.start("navigate", {"goal": "nowhere"})
    assert a.status is ActionStatus.FAILED and a.failure_class == FailureClass.BAD_ARGUMENT


def _person_at(tmp_path: Path, spot: str) -> KitchenWorld:
    return load_world(layout_variant(tmp_path, {
        "absent: [25.0, 70.0]": "absent: [0.5, 0.5]",
        "present: [6.0, 18.0]": "present: [1000.0, 1000.0]",
        "      - {x: 0.7, y: 3.2}\n      - {x: 0.9, y: 1.4}\n      - {x: 4.4, y: 0.75}": f"      - {spot}",
    }))


def test_person_standing_on_the_goal_blocks(tmp_path: Path) -> None:
    w = _person_at(tmp_path, "{x: 4.4, y: 0.75}")
    try:
        wait(w, 12.0)
        assert w.fluent("person-in-kitchen")
        a = run(w, "navigate", goal=Pose(4.4, 0.9))
        assert a.status is ActionStatus.FAILED
        assert a.failure_class == FailureClass.NAVIGATION_BLOCKED
    finally:
        w.close()


def test_routes_around_the_person(tmp_path: Path) -> None:
    w = _person_at(tmp_path, "{x: 4.4, y: 0.75}")
    try:
        wait(w, 12.0)
        pp = w.fluent("person")
        assert w.fluent("person-in-kitchen") and math.hypot(pp.x - 4.4, pp.y - 0.75) < 0.1
        assert run(w, "navigate", goal=Pose(3.6, 0.8)).status is ActionStatus.SUCCEEDED
        # the straight line to the goal runs through the person
        a = w.start("navigate", {"goal": Pose(5.2, 0.8)})
        closest = 9.0
        while a.status is ActionStatus.RUNNING:
            w.step()
            r, pp = w.fluent("robot"), w.fluent("person")
            closest = min(closest, math.hypot(r.x - pp.x, r.y - pp.y))
        assert a.status is ActionStatus.SUCCEEDED, a.failure_message
        assert closest > w.robot_radius + w.person_radius + 0.05
    finally:
        w.close()


def test_programmed_prediction_is_from_nominal_parameters(quiet: KitchenWorld) -> None:
    f = quiet.functions()["programmed_navigation_time"].fn
    a = Pose(1.0, 1.0, 0.0, 0.0)
    assert f(a, a) == 0.0
    t1, t2 = f(a, Pose(2.0, 1.0)), f(a, Pose(4.0, 1.0))
    rb = quiet.robot
    assert t1 == pytest.approx(1.0 / rb.max_speed + rb.max_speed / rb.max_accel)
    assert t2 > t1
    # turning costs time too
    assert f(a, Pose(1.0, 1.0, 0.0, math.pi / 2)) > 0.5


def test_cancel_brakes_and_stops(quiet: KitchenWorld) -> None:
    w = quiet
    w.reset(0)
    a = w.start("navigate", {"goal": "table"})
    wait(w, 3.0)
    assert w.fluent("robot-velocity") > 0.05
    a.cancel()
    w.step()
    assert w.fluent("robot-velocity") > 0.01  # it brakes, it does not stop dead
    wait(w, 2.0)
    p = w.fluent("robot")
    wait(w, 1.0)
    q = w.fluent("robot")
    assert w.fluent("robot-velocity") < 1e-3
    assert math.hypot(p.x - q.x, p.y - q.y) < 1e-3
    assert a.status is not ActionStatus.SUCCEEDED  # never advanced again
    # the base is free again
    b = run(w, "navigate", goal="table")
    assert b.status is ActionStatus.SUCCEEDED


def test_icy_floor_times_out(tmp_path: Path) -> None:
    # a floor zone with almost no friction over the whole room: the wheels slip, the
    # acceleration the floor allows is tiny, the drive takes far longer than predicted
    ice = {"  zones:\n": "  zones:\n    - {name: ice, rect: [0.0, 0.0, 6.0, 5.0], friction: 0.005}\n"}
    w = load_world(layout_variant(tmp_path, {**NO_PERSON, **ice}))
    try:
        start = w.fluent("robot")
        goal = Pose(start.x, start.y - 1.5, 0.0, start.yaw)
        a = run(w, "navigate", goal=goal)
        assert a.status is ActionStatus.FAILED and a.failure_class == FailureClass.NAVIGATION_TIMEOUT
        assert a.duration > 3 * w.programmed_navigation_time(start, goal)
        assert math.hypot(w.fluent("robot").x - start.x, w.fluent("robot").y - start.y) > 0.1  # it did move
    finally:
        w.close()
