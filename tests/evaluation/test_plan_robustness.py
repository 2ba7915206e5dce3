"""The shipped ``go-to`` handles the failures a robot programmer expects on the way:
the person blocking it (``navigation-blocked``) and a navigation that ran out of time
(``navigation-timeout``, e.g. while the person stood in the door), each retried a
bounded number of times; a goal that cannot be reached is not retried.

The ``go-to`` definition is taken from the shipped ``library.yaml`` and run in a toy
world whose first navigations fail as scripted."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from roll_cli.core.enums import FailureClass
from roll_cli.data import shipped
from roll_cli.plan.interpreter import Interpreter
from roll_cli.plan.parser import load_library
from roll_cli.world.toy import ToyAction, ToyWorld


class FlakyNavigation(ToyWorld):
    """A toy world whose first navigations fail with the given classes, in order."""

    def __init__(self, failures: list[str]) -> None:
        super().__init__()
        self.failures = list(failures)
        self.navigations = 0

    def start(self, primitive: str, args: Any) -> ToyAction:
        """Fail the next scripted navigation at once; otherwise the toy's own."""
        if primitive == "navigate":
            self.navigations += 1
            if self.failures:
                a = ToyAction(self, primitive)
                a.fail(self.failures.pop(0), "scripted failure")
                return a
        return super().start(primitive, args)


def _go_to(tmp_path: Path, world: ToyWorld) -> Any:
    doc = yaml.safe_load(Path(shipped("plans", "library.yaml")).read_text())
    plan_file = tmp_path / "go_to.yaml"
    plan_file.write_text(yaml.safe_dump({"plans": {"go-to": doc["plans"]["go-to"]}}))
    lib = load_library(plan_file, primitives=world.primitives(), functions=world.functions().keys())
    return Interpreter(lib, world).run("go-to", {"target": "table"}, seed=0)


@pytest.mark.parametrize("failures", [
    [FailureClass.NAVIGATION_TIMEOUT],
    [FailureClass.NAVIGATION_TIMEOUT, FailureClass.NAVIGATION_BLOCKED],
    [FailureClass.NAVIGATION_BLOCKED, FailureClass.NAVIGATION_TIMEOUT],
])
def test_go_to_drives_again_after_a_timeout_or_a_blocked_way(tmp_path: Path, failures: list[str]) -> None:
    world = FlakyNavigation([str(f) for f in failures])
    summary = _go_to(tmp_path, world)
    assert summary.status.value == "succeeded", summary
    assert world.navigations == len(failures) + 1


def test_go_to_gives_up_after_two_retries(tmp_path: Path) -> None:
    world = FlakyNavigation([str(FailureClass.NAVIGATION_TIMEOUT)] * 3)
    summary = _go_to(tmp_path, world)
    assert summary.status.value == "failed" and summary.failure_class == "navigation-timeout"
    assert world.navigations == 3


def test_go_to_does_not_retry_an_unreachable_goal(tmp_path: Path) -> None:
    world = FlakyNavigation([str(FailureClass.NAVIGATION_UNREACHABLE)])
    summary = _go_to(tmp_path, world)
    assert summary.status.value == "failed" and summary.failure_class == "navigation-unreachable"
    assert world.navigations == 1
