"""The top-down map renders layouts and live worlds."""

from __future__ import annotations

from pathlib import Path

from roll_cli.core.enums import ActionStatus
from roll_cli.world.kitchen import load_layout, load_world
from roll_cli.world.kitchen.render import render_map
from tests.world._kitchen import SMALL


def test_render_layout_and_world_with_path(tmp_path: Path) -> None:
    out = render_map(load_layout(SMALL), tmp_path / "small.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    w = load_world()
    try:
        a = w.start("navigate", {"goal": "table"})
        path = []
        while a.status is ActionStatus.RUNNING:
            w.step()
            path.append((w.fluent("robot").x, w.fluent("robot").y))
        out2 = render_map(w, tmp_path / "kitchen.png", path)
    finally:
        w.close()
    assert out2.stat().st_size > out.stat().st_size * 0.5 > 0
