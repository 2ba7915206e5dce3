"""The simulated person walks in and out on a seeded schedule, without teleporting."""

from __future__ import annotations

import math

from roll_cli.world.kitchen import load_world


def test_person_walks_in_and_out() -> None:
    w = load_world()
    try:
        w.reset(0)
        spec = w.layout.person
        assert spec is not None
        inside, steps, prev = [], [], w.fluent("person")
        while w.time < 120.0:
            w.step()
            p = w.fluent("person")
            steps.append(math.hypot(p.x - prev.x, p.y - prev.y))
            inside.append(w.fluent("person-in-kitchen"))
            prev = p
        assert not inside[0]
        entries = sum(1 for a, b in zip(inside, inside[1:], strict=False) if b and not a)
        exits = sum(1 for a, b in zip(inside, inside[1:], strict=False) if a and not b)
        assert entries >= 1 and exits >= 1
        assert max(steps) <= spec.speed * w.dt * 1.05  # walking speed, never a jump
        # the schedule is seeded: another seed, other times
        w.reset(1)
        other = []
        while w.time < 120.0:
            w.step()
            other.append(w.fluent("person-in-kitchen"))
        assert other != inside
    finally:
        w.close()
