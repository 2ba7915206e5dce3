"""The conformance kit ``roll_cli.world.check_world``: both shipped worlds pass it, and
each deliberately broken world is caught with a message naming the failed check."""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from roll_cli.core.geometry import Pose
from roll_cli.world import WorldConformanceError, check_world
from roll_cli.world.builtin import TOY_INFO, kitchen, kitchen_small, toy
from roll_cli.world.toy import ToyWorld

TOY_ARGS: dict[str, dict[str, Any]] = {
    "move": {"goal": "counter"}, "navigate": {"goal": "table"}, "grip": {"object": "cup"},
    "release": {"object": "cup", "goal": "counter"}, "count": {"n": 3},
}
KITCHEN_ARGS: dict[str, dict[str, Any]] = {
    "navigate": {"goal": "table"}, "grip": {"object": "plate-1"}, "perceive": {"type": "plate"},
    "wipe": {"zone": "floor-a"}, "release": {"object": "plate-1", "goal": "table"},
}


def test_the_toy_world_conforms() -> None:
    report = check_world(toy, primitive_args=TOY_ARGS)
    assert report.world == "toy"
    assert {"reset", "declaration", "fluents", "determinism", "time", "close"} - set(report.checks) == {"time"}
    assert {f"primitive {p}" for p in TOY_INFO.primitives} <= set(report.checks)
    assert {f"cancel {p}" for p in TOY_INFO.primitives} <= set(report.checks)
    assert report.not_run == [] and report.still_running == []


def test_a_primitive_without_arguments_is_not_run_and_said_so() -> None:
    report = check_world(toy, primitive_args={})
    assert "beep" not in report.not_run  # needs no arguments: it is run
    assert set(report.not_run) == {"move", "navigate", "grip", "release", "count"}


@pytest.mark.parametrize("factory", [kitchen, kitchen_small], ids=["kitchen", "kitchen_small"])
def test_the_kitchens_conform(factory: Any) -> None:
    report = check_world(factory, primitive_args=KITCHEN_ARGS, ticks=150)
    assert "determinism" in report.checks and "cancel navigate" in report.checks
    assert report.not_run == []


# ---------------------------------------------------------------- broken worlds
_resets = itertools.count()


class NonDeterministic(ToyWorld):
    """Starts somewhere else at every reset, whatever the seed."""

    def reset(self, seed: int) -> None:
        self.start_pose = Pose(0.01 * next(_resets), 0.0)
        super().reset(seed)


class TimeGoesBack(ToyWorld):
    """Its clock runs backwards."""

    @property
    def time(self) -> float:
        return -super().time


class RaisesOnBadArguments(ToyWorld):
    """Raises instead of giving a FAILED action."""

    def start(self, primitive: str, args: Mapping[str, Any]) -> Any:
        if primitive in self._primitives and any(p not in args for p in self._primitives[primitive].required):
            raise TypeError(f"{primitive}() is missing an argument")
        return super().start(primitive, args)


class UndeclaredFluent(ToyWorld):
    """Has a fluent its declaration does not name."""

    def fluent_names(self) -> frozenset[str]:
        return super().fluent_names() | {"battery"}

    def fluent(self, name: str) -> Any:
        return 1.0 if name == "battery" else super().fluent(name)


class UnreadableFluent(ToyWorld):
    """Declares a fluent it cannot read."""

    def fluent_names(self) -> frozenset[str]:
        return super().fluent_names() | {"ghost"}


def _factory(cls: type[ToyWorld]) -> Any:
    def make(layout: Path | None, *, gui: bool) -> ToyWorld:
        return cls()

    make.info = TOY_INFO  # type: ignore[attr-defined]
    return make


def _failures(world: Any, **kw: Any) -> list[str]:
    with pytest.raises(WorldConformanceError) as exc:
        check_world(world, primitive_args=TOY_ARGS, **kw)
    assert str(exc.value).startswith("world 'toy' fails ")
    return list(exc.value.failures)


def test_a_non_deterministic_world_fails_the_determinism_check() -> None:
    failures = _failures(_factory(NonDeterministic))
    assert [f.split(":")[0] for f in failures] == ["determinism"]
    assert "two resets with seed 0 give different fluent traces" in failures[0]
    assert "fluent 'objects'" in failures[0] or "fluent 'robot'" in failures[0]


def test_a_fresh_world_that_differs_fails_the_determinism_check() -> None:
    class Drifts(ToyWorld):
        made = itertools.count()

        def __init__(self) -> None:
            super().__init__(start=Pose(float(next(Drifts.made)), 0.0))

    failures = _failures(_factory(Drifts))
    assert failures == [f for f in failures if f.startswith("determinism: a fresh world reset with seed 0")]
    assert len(failures) == 1


def test_time_going_backwards_is_caught() -> None:
    failures = _failures(TimeGoesBack())
    assert any(f.startswith("fluents: time: step() moved time from") and "not forward" in f for f in failures)
    assert any(f.startswith("primitive count: ") and "not forward" in f for f in failures)


def test_a_primitive_that_raises_on_bad_arguments_is_caught() -> None:
    failures = _failures(RaisesOnBadArguments())
    grip = [f for f in failures if f.startswith("primitive grip:")]
    assert grip and "start with no arguments (it requires object) raised TypeError" in grip[0]
    assert "must give an action already FAILED with bad-argument" in grip[0]
    assert not any(f.startswith("primitive beep") for f in failures)  # it has no required parameters


def test_a_fluent_not_declared_is_caught() -> None:
    failures = _failures(_factory(UndeclaredFluent))
    assert failures == ["declaration: fluent 'battery' is not declared"]


def test_a_declared_fluent_that_cannot_be_read_is_caught() -> None:
    failures = _failures(UnreadableFluent(), fluent_types=dict(TOY_INFO.fluents) | {"ghost": "number"})
    assert any(f.startswith("fluents: fluent 'ghost' cannot be read: KeyError") for f in failures)


def test_a_fluent_of_another_type_than_declared_is_caught() -> None:
    failures = _failures(ToyWorld(), fluent_types=dict(TOY_INFO.fluents) | {"robot": "bool"})
    assert any(f.startswith("fluents: fluent 'robot' is a Pose") and "not the declared bool" in f
               for f in failures)


def test_every_failed_check_is_listed() -> None:
    class Both(TimeGoesBack, RaisesOnBadArguments):
        pass

    failures = _failures(Both())
    checks = {f.split(":")[0] for f in failures}
    assert {"fluents", "primitive grip", "primitive count"} <= checks


def test_a_world_whose_close_raises_is_caught() -> None:
    class CloseRaises(ToyWorld):
        def close(self) -> None:
            raise RuntimeError("already closed")

    assert _failures(CloseRaises()) == ["close: raised RuntimeError: already closed"]
