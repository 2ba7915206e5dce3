"""Helpers of the kitchen world tests (real pybullet, DIRECT mode)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from roll_cli.core.enums import ActionStatus

REPO = Path(__file__).resolve().parents[2]
KITCHEN = REPO / "data" / "worlds" / "kitchen.yaml"
SMALL = REPO / "data" / "worlds" / "kitchen_small.yaml"


def run(world: Any, primitive: str, max_time: float = 300.0, **args: Any) -> Any:
    """Start a primitive and step the world until it ends; returns the action."""
    a = world.start(primitive, args)
    t_end = world.time + max_time
    while a.status is ActionStatus.RUNNING:
        assert world.time < t_end, f"{primitive} did not end within {max_time} s"
        world.step()
    a.duration = world.time - a.t_start
    return a


def wait(world: Any, seconds: float) -> None:
    """Let simulated time pass."""
    n = round(seconds / world.dt)
    for _ in range(n):
        world.step()


def layout_variant(tmp_path: Path, replacements: dict[str, str], name: str = "variant.yaml") -> Path:
    """A copy of the default kitchen with text replaced (each old text must occur)."""
    text = KITCHEN.read_text()
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new)
    text = text.replace("urdf: ../robots/b21.urdf", f"urdf: {REPO / 'data' / 'robots' / 'b21.urdf'}")
    p = tmp_path / name
    p.write_text(text)
    return p
