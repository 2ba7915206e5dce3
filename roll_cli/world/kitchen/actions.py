"""The kitchen's primitive actions: each a small controller the world advances per tick.

:class:`KitchenAction` declares its override points, in the style of py_trees'
``Behaviour``:

========================  ==========================================================
override                  ``control()`` (before physics, once per tick while running),
                          ``after()`` (after physics: progress and end conditions),
                          ``on_cancel()`` (the cancel hook: called once, when a running
                          action is cancelled, before the world lets it go)
do not override           ``fail()``, ``succeed()``, ``cancel()`` (they keep the status
                          and the world's bookkeeping consistent; defining one in a
                          subclass raises ``TypeError`` when the class is created)
========================  ==========================================================

Actions use the world's components (``world.base``, ``world.hands``, ``world.person``,
``world.floor``, ``world.objects``) through their public methods.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

from roll_cli.core.enums import ActionStatus, FailureClass
from roll_cli.core.geometry import Pose, wrap_angle

if TYPE_CHECKING:
    from roll_cli.world.kitchen.world import KitchenWorld

#: A timed phase's callback: called with the action when the phase's time is up.
PhaseCallback = Callable[["KitchenAction"], object]


class KitchenAction:
    """Base of the kitchen's actions (implements the :class:`~roll_cli.world.base.Action`
    protocol). See the module docstring for which methods a subclass overrides.

    Attributes:
        status: RUNNING until it succeeds or fails.
        result: Its value once it succeeded.
        failure_class: The failure class once it failed.
        failure_message: Detail once it failed.
    """

    name = "action"
    #: Methods a subclass must not override.
    FINAL: ClassVar[tuple[str, ...]] = ("fail", "succeed", "cancel")

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for name in KitchenAction.FINAL:
            if name in cls.__dict__:
                raise TypeError(f"{cls.__name__} overrides KitchenAction.{name}(), which subclasses must not "
                                "override (override control(), after() or on_cancel())")

    def __init__(self, world: KitchenWorld) -> None:
        self.world = world
        self.status = ActionStatus.RUNNING
        self.result: Any = None
        self.failure_class: str | None = None
        self.failure_message: str | None = None
        #: Whether :meth:`cancel` stopped it (its status stays RUNNING, as it never ended).
        self.cancelled = False
        self.t_start = world.time

    def fail(self, cls: FailureClass | str, msg: str) -> KitchenAction:
        """End the action as FAILED (do not override)."""
        self.status = ActionStatus.FAILED
        self.failure_class = str(cls)
        self.failure_message = msg
        self.world.action_ended(self)
        return self

    def succeed(self, result: Any) -> None:
        """End the action as SUCCEEDED (do not override)."""
        self.status = ActionStatus.SUCCEEDED
        self.result = result
        self.world.action_ended(self)

    def cancel(self) -> None:
        """Stop at once; the world will not advance the action again (do not override:
        override :meth:`on_cancel`). Cancelling again, or after the action ended, does
        nothing."""
        if self.status is ActionStatus.RUNNING and not self.cancelled:
            self.cancelled = True
            self.on_cancel()
            self.world.action_ended(self)

    def control(self) -> None:
        """Override: before physics, set commands (called once per tick while running)."""

    def after(self) -> None:
        """Override: after physics, check progress and end conditions (once per tick)."""

    def on_cancel(self) -> None:
        """Override: the cancel hook, called once when the running action is cancelled."""


class Navigate(KitchenAction):
    """Drive the base to a goal pose: A* path, then a velocity controller with
    acceleration limits, turning on the spot, slowing near obstacles and under load,
    replanning around the person, and a final yaw alignment."""

    name = "navigate"
    LOOKAHEAD = 0.3
    TURN_IN_PLACE = 0.6
    BLOCK_TIMEOUT = 20.0
    REPLAN_PERIOD = 0.5

    def __init__(self, world: KitchenWorld, goal: Pose) -> None:
        super().__init__(world)
        self.goal = goal
        self.path: list[tuple[float, float]] = []
        self.idx = 1
        self.phase = "drive"
        self.blocked_since: float | None = None
        self.last_plan = -1e9
        start = world.base.pose
        self.timeout = 3.0 * world.programmed_navigation_time(start, goal) + 20.0
        grid = world.grid
        if not grid.is_free(goal.x, goal.y):
            self.fail(FailureClass.NAVIGATION_UNREACHABLE,
                      f"goal ({goal.x:.2f}, {goal.y:.2f}) is inside an obstacle or outside the room")
            return
        if not self._replan():
            if world.person.discs() and grid.plan((start.x, start.y), (goal.x, goal.y)) is not None:
                self.phase = "blocked"  # only the person is in the way: wait and replan
                self.blocked_since = world.time
                return
            self.fail(FailureClass.NAVIGATION_UNREACHABLE,
                      f"no path from ({start.x:.2f}, {start.y:.2f}) to ({goal.x:.2f}, {goal.y:.2f})")

    def _replan(self) -> bool:
        """Plan a path from here around the sensed person; False when there is none."""
        w = self.world
        self.last_plan = w.time
        p = w.base.pose
        if math.hypot(self.goal.x - p.x, self.goal.y - p.y) < w.robot.goal_tolerance:
            self.path = [(p.x, p.y), (self.goal.x, self.goal.y)]
            self.idx = 1
            return True
        discs = w.person.discs()
        free = w.grid.with_discs(discs) if discs else None
        path = w.grid.plan((p.x, p.y), (self.goal.x, self.goal.y), free)
        if path is None:
            return False
        self.path = path
        self.idx = 1
        return True

    def _path_hits_person(self) -> bool:
        """Whether the next 2.5 m of the path pass the sensed person too closely."""
        w = self.world
        pp = w.person.xy_near()
        if pp is None:
            return False
        p = w.base.pose
        r = w.person_radius + w.robot_radius + 0.1
        pts = [(p.x, p.y)] + self.path[self.idx:]
        travelled = 0.0
        for a, b in zip(pts, pts[1:], strict=False):
            if _seg_dist(pp, a, b) < r:
                return True
            travelled += math.hypot(b[0] - a[0], b[1] - a[1])
            if travelled > 2.5:
                break
        return False

    def control(self) -> None:
        """Follow the path (or wait, or align): set the base's velocity command."""
        w = self.world
        rb = w.robot
        dt = w.dt
        base = w.base
        p = base.pose
        a_lim, alpha_lim, v_lim = base.limits()
        v_cur, w_cur = base.v, base.w
        v_des = 0.0
        w_des = 0.0
        if self.phase == "drive":
            if w.time - self.last_plan >= self.REPLAN_PERIOD and self._path_hits_person():
                if not self._replan():
                    self.phase = "blocked"
                    self.blocked_since = w.time
            if self.phase == "drive":
                gx, gy = self.goal.x, self.goal.y
                while (self.idx < len(self.path) - 1
                       and math.hypot(self.path[self.idx][0] - p.x, self.path[self.idx][1] - p.y) < self.LOOKAHEAD):
                    self.idx += 1
                tx, ty = self.path[self.idx]
                d_goal = math.hypot(gx - p.x, gy - p.y)
                rem = math.hypot(tx - p.x, ty - p.y) + _path_len(self.path, self.idx)
                if d_goal < rb.goal_tolerance:
                    self.phase = "align"
                else:
                    e = wrap_angle(math.atan2(ty - p.y, tx - p.x) - p.yaw)
                    ae = abs(e)
                    w_turn = min(rb.max_turn_rate, math.sqrt(2.0 * alpha_lim * ae), ae / dt)
                    if ae > self.TURN_IN_PLACE:
                        v_des = 0.0
                        w_des = math.copysign(w_turn, e)
                    else:
                        free = base.free_ahead()
                        slow = (free - 0.02) / rb.slow_distance
                        v_clear = v_lim * min(1.0, max(slow, 0.12)) if free > 0.02 else 0.0
                        v_brake = math.sqrt(2.0 * a_lim * max(rem - 0.5 * rb.goal_tolerance, 0.0))
                        v_des = min(v_lim, v_clear, v_brake) * max(math.cos(e), 0.0)
                        v_des = max(v_des, min(0.05, v_clear, rem))
                        w_des = math.copysign(min(w_turn, 2.5 * ae), e)
        if self.phase == "blocked":
            if w.time - self.last_plan >= 1.0:
                if self._replan():
                    self.phase = "drive"
                    self.blocked_since = None
            if self.blocked_since is not None and w.time - self.blocked_since > self.BLOCK_TIMEOUT:
                base.command(0.0, 0.0)
                self.fail(FailureClass.NAVIGATION_BLOCKED,
                          f"the way to ({self.goal.x:.2f}, {self.goal.y:.2f}) stayed blocked by the person "
                          f"for {self.BLOCK_TIMEOUT:.0f} s")
                return
        if self.phase == "align":
            e = wrap_angle(self.goal.yaw - p.yaw)
            ae = abs(e)
            if abs(v_cur) > 1e-3:
                w_des = 0.0
            else:
                w_des = math.copysign(min(rb.max_turn_rate, math.sqrt(2.0 * alpha_lim * ae), ae / dt), e)
        # acceleration limits
        dv = a_lim * dt
        v_cmd = min(max(v_des, v_cur - dv), v_cur + dv)
        dw = alpha_lim * dt
        w_cmd = min(max(w_des, w_cur - dw), w_cur + dw)
        base.command(v_cmd, w_cmd)

    def after(self) -> None:
        """Succeed once aligned and still; fail on timeout."""
        w = self.world
        if self.status is not ActionStatus.RUNNING:
            return
        base = w.base
        if self.phase == "align":
            p = base.pose
            if abs(wrap_angle(self.goal.yaw - p.yaw)) < w.robot.yaw_tolerance and abs(base.w) < 0.25:
                base.command(0.0, 0.0)
                base.hold_still()
                self.succeed(base.pose)
                return
        if w.time - self.t_start > self.timeout:
            base.command(0.0, 0.0)
            self.fail(FailureClass.NAVIGATION_TIMEOUT,
                      f"did not reach ({self.goal.x:.2f}, {self.goal.y:.2f}) within {self.timeout:.1f} s")

    def on_cancel(self) -> None:
        """Nothing to do: without a navigation the world brakes the base at its
        acceleration limits."""


class Timed(KitchenAction):
    """An action made of timed phases: a list of (duration, callback), each callback
    run when its phase's time is up; ``on_cancel`` of :meth:`start_phases` is its cancel hook."""

    def __init__(self, world: KitchenWorld, name: str) -> None:
        super().__init__(world)
        self.name = name
        self.phases: list[tuple[float, PhaseCallback | None]] = []
        self.t_phase = world.time
        self.k = 0
        self._cancel_hook: PhaseCallback | None = None

    def start_phases(self, phases: list[tuple[float, PhaseCallback | None]], *,
                     on_cancel: PhaseCallback | None = None) -> KitchenAction:
        """Begin the timed phases (callbacks run when a phase's time is up); ``on_cancel``
        is called with the action if it is cancelled while running."""
        self.phases = phases
        self.t_phase = self.world.time
        self._cancel_hook = on_cancel
        return self

    def after(self) -> None:
        """Run the callbacks of the phases whose time is up."""
        w = self.world
        while self.status is ActionStatus.RUNNING and self.k < len(self.phases):
            dur, cb = self.phases[self.k]
            if w.time - self.t_phase + 1e-9 < dur:
                return
            self.t_phase += dur
            self.k += 1
            if cb is not None:
                cb(self)

    def on_cancel(self) -> None:
        """Call the cancel hook given to :meth:`start_phases`, if any."""
        if self._cancel_hook is not None:
            self._cancel_hook(self)


def _path_len(path: list[tuple[float, float]], idx: int) -> float:
    """Length of ``path`` from point ``idx`` on."""
    return sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(path[idx:], path[idx + 1:], strict=False))


def _seg_dist(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    """Distance of point ``p`` from segment ``a``-``b``."""
    ax, ay = a
    bx, by = b
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / L2))
    return math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy)
