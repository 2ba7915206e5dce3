"""The kitchen floor's zones: friction, wetness while and after wiping, drying."""

from __future__ import annotations

from roll_cli.world.kitchen.frames import SimClock
from roll_cli.world.kitchen.layout import Layout


class Floor:
    """Friction and wetness of the floor zones.

    Args:
        layout: The world layout (its zones and the floor's friction).
        clock: The world's simulation clock.

    Attributes:
        wet: Zone -> (time it was left wet, its level then).
        wiping: Zone -> (time the wiping began, its duration), while a wipe runs.
    """

    def __init__(self, layout: Layout, clock: SimClock) -> None:
        self.layout = layout
        self.clock = clock
        self.wet: dict[str, tuple[float, float]] = {}
        self.wiping: dict[str, tuple[float, float]] = {}

    def reset(self) -> None:
        """Dry every zone."""
        self.wet = {}
        self.wiping = {}

    def friction_at(self, x: float, y: float) -> float:
        """Friction coefficient of the floor at (x, y): the lowest of the zones there, else the floor's."""
        mus = [z.friction for z in self.layout.zones if z.contains(x, y)]
        return min(mus) if mus else self.layout.room.floor_friction

    def wetness_at(self, x: float, y: float) -> float:
        """Wetness 0..1 at floor point (x, y): the wettest zone there."""
        if not self.wet and not self.wiping:
            return 0.0
        best = 0.0
        for z in self.layout.zones:
            if z.contains(x, y):
                best = max(best, self.zone_wetness(z.name))
        return best

    def zone_wetness(self, name: str) -> float:
        """Wetness 0..1 of zone ``name`` now."""
        t = self.clock.time
        if name in self.wiping:
            t0, dur = self.wiping[name]
            return min(1.0, (t - t0) / dur) if dur > 0 else 1.0
        if name not in self.wet:
            return 0.0
        t_wet, level = self.wet[name]
        zone = next(z for z in self.layout.zones if z.name == name)
        return max(0.0, level - (t - t_wet) / zone.drying_time)

    def start_wiping(self, name: str, duration: float) -> None:
        """A wipe of zone ``name`` begins now and lasts ``duration`` seconds."""
        self.wiping[name] = (self.clock.time, duration)

    def finish_wiping(self, name: str) -> None:
        """The wipe of ``name`` is done: the zone is fully wet now."""
        self.wiping.pop(name, None)
        self.wet[name] = (self.clock.time, 1.0)

    def stop_wiping(self, name: str) -> None:
        """The wipe of ``name`` stops early: the zone keeps the wetness it reached."""
        lvl = self.zone_wetness(name)
        self.wiping.pop(name, None)
        self.wet[name] = (self.clock.time, lvl)
