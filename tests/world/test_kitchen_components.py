"""The kitchen world's seams after the split: the Grasp record, the primitive registry,
the actions' declared override points and cancel hook, the removed dead code, and the
deprecated ``noise.perception_pose`` key."""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest

from roll_cli.core.enums import ActionStatus, FailureClass
from roll_cli.world.kitchen import KitchenWorld, load_layout, load_world
from tests.world._kitchen import KITCHEN, SMALL, layout_variant, run, wait

PRIMITIVE_NAMES = ["navigate", "grip", "release", "perceive", "wipe"]


@pytest.fixture(scope="module")
def world() -> Iterator[KitchenWorld]:
    w = load_world()
    yield w
    w.close()


def test_a_grasp_is_a_frozen_slotted_record(world: KitchenWorld) -> None:
    from roll_cli.world.kitchen.hands import Grasp

    w = world
    w.reset(1)
    assert run(w, "navigate", goal="cupboard").status is ActionStatus.SUCCEEDED
    assert run(w, "grip", object="plate-1", hand="right").status is ActionStatus.SUCCEEDED
    g = w.hands.grasps["plate-1"]
    assert type(g) is Grasp and not hasattr(g, "__dict__")
    assert g.hand == "right" and g.held and not g.moving and g.duration >= w.dt
    assert g.height == pytest.approx(0.02) and g.target[0] == (0.12, -0.14, 0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.moving = True  # type: ignore[misc]
    assert [f.name for f in dataclasses.fields(Grasp)] == [
        "constraint", "hand", "held", "moving", "force", "start", "target", "t0", "duration", "height"]


def test_the_registry_lists_exactly_the_primitives(world: KitchenWorld) -> None:
    from roll_cli.world.kitchen.primitives import PRIMITIVES

    assert list(PRIMITIVES) == PRIMITIVE_NAMES
    assert list(world.primitives()) == PRIMITIVE_NAMES
    assert {n: p.spec for n, p in PRIMITIVES.items()} == dict(world.primitives())
    assert all(p.spec.name == n for n, p in PRIMITIVES.items())
    with pytest.raises(TypeError):
        PRIMITIVES["fly"] = PRIMITIVES["wipe"]  # type: ignore[index]


def test_start_dispatches_through_the_registry(world: KitchenWorld, monkeypatch: pytest.MonkeyPatch) -> None:
    from roll_cli.world.kitchen import world as world_module
    from roll_cli.world.kitchen.actions import KitchenAction
    from roll_cli.world.kitchen.primitives import PRIMITIVES, Primitive

    calls: list[Mapping[str, Any]] = []

    def fake(w: KitchenWorld, args: Mapping[str, Any]) -> KitchenAction:
        calls.append(args)
        return KitchenAction(w).fail(FailureClass.BAD_ARGUMENT, "from the fake starter")

    world.reset(0)
    table = dict(PRIMITIVES)
    table["wipe"] = Primitive(PRIMITIVES["wipe"].spec, fake)
    table["dance"] = Primitive(PRIMITIVES["wipe"].spec, fake)
    monkeypatch.setattr(world_module, "PRIMITIVES", table)
    a = world.start("wipe", {"zone": "floor-a"})
    assert a.failure_message == "from the fake starter" and calls == [{"zone": "floor-a"}]
    assert world.start("dance", {}).failure_message == "from the fake starter"  # a new entry is all it takes
    monkeypatch.setattr(world_module, "PRIMITIVES", {})
    a = world.start("navigate", {"goal": "table"})
    assert a.status is ActionStatus.FAILED and a.failure_message == "unknown primitive 'navigate'"


def test_starter_errors_become_bad_argument(world: KitchenWorld) -> None:
    world.reset(0)
    a = world.start("navigate", {})
    assert (a.failure_class, a.failure_message) == (FailureClass.BAD_ARGUMENT, "navigate: missing argument 'goal'")
    a = world.start("grip", {"object": "plate-1", "hand": "middle"})
    assert a.failure_message == "grip: hand must be 'left', 'right' or 'both', not 'middle'"


def test_subclasses_may_not_override_the_final_methods() -> None:
    from roll_cli.world.kitchen.actions import KitchenAction

    for name in ("fail", "succeed", "cancel"):
        with pytest.raises(TypeError, match=f"overrides KitchenAction.{name}"):
            type("Bad", (KitchenAction,), {name: lambda self, *a: None})

    class Fine(KitchenAction):  # the declared override points are fine
        def control(self) -> None: ...

        def after(self) -> None: ...

        def on_cancel(self) -> None: ...


def test_the_cancel_hook_of_a_subclass_is_called_once(world: KitchenWorld) -> None:
    from roll_cli.world.kitchen.actions import KitchenAction

    class Counting(KitchenAction):
        hooked = 0

        def on_cancel(self) -> None:
            Counting.hooked += 1

    world.reset(0)
    a = Counting(world)
    a.cancel()
    a.cancel()
    assert Counting.hooked == 1 and a.cancelled and a.status is ActionStatus.RUNNING
    done = Counting(world)
    done.succeed(1)
    done.cancel()
    assert Counting.hooked == 1  # an ended action has nothing to cancel


def test_cancel_hooks_are_declared_not_patched(world: KitchenWorld) -> None:
    w = world
    w.reset(1)
    assert run(w, "navigate", goal="cupboard").status is ActionStatus.SUCCEEDED
    g = w.start("grip", {"object": "plate-1", "hand": "right"})
    assert "cancel_cb" not in vars(g)
    while "plate-1" not in w.hands.grasps:  # attached, still lifting
        w.step()
    assert g.status is ActionStatus.RUNNING
    g.cancel()
    assert not w.hands.grasps and w.fluent("held-right") is None and w.hands.busy["right"] is None
    w.step()
    assert run(w, "grip", object="plate-1", hand="right").status is ActionStatus.SUCCEEDED  # the arm is free


def test_cancelling_a_wipe_keeps_the_wetness_reached(world: KitchenWorld) -> None:
    w = world
    w.reset(0)
    zone = next(z for z in w.layout.zones if z.name == "floor-b")
    cx, cy = zone.center
    assert run(w, "navigate", goal=w.functions()["place_offset"].fn("stove", -0.2)).status is ActionStatus.SUCCEEDED
    a = w.start("wipe", {"zone": "floor-b"})
    assert a.status is ActionStatus.RUNNING, a.failure_message
    wait(w, 1.0)
    a.cancel()
    level = w.floor.zone_wetness("floor-b")
    assert 0.0 < level < 1.0 and "floor-b" not in w.floor.wiping
    wait(w, 1.0)
    assert 0.0 < w.floor.zone_wetness("floor-b") < level  # drying from where the wipe stopped


def test_the_dead_code_is_gone() -> None:
    from roll_cli.world.kitchen.actions import Navigate, Timed
    from roll_cli.world.kitchen.grid import OccupancyGrid
    from roll_cli.world.kitchen.layout import Noise

    assert not hasattr(KitchenWorld, "laser_scan") and not hasattr(OccupancyGrid, "clearance_at")
    assert "perception_pose" not in {f.name for f in dataclasses.fields(Noise)}
    src = Path(Navigate.__init__.__code__.co_filename).read_text()
    assert "replans" not in src and "on_tick" not in src and "cancel_cb" not in src
    assert not hasattr(Timed, "on_tick")


def test_perception_pose_is_accepted_with_a_deprecation_warning(tmp_path: Path) -> None:
    p = layout_variant(tmp_path, {"    wet_slip: 0.15": "    perception_pose: 0.005\n    wet_slip: 0.15"})
    with pytest.warns(FutureWarning, match=r"variant\.yaml:\d+: noise\.perception_pose is deprecated and ignored"):
        layout = load_layout(p)
    assert layout.noise.wet_slip == 0.15 and not hasattr(layout.noise, "perception_pose")


def test_the_shipped_worlds_load_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for path in (KITCHEN, SMALL):
            load_layout(path)
