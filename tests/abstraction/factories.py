"""Plain-data experience records for abstraction and learning tests (no simulation)."""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from roll_cli.core.enums import DataEvent, RunStatus, TaskStatus
from roll_cli.core.geometry import Pose
from roll_cli.core.records import Datum, Experience, RunInfo, RunSummary

NAV_HASH = "nav-spec-v1"
PLACE_HASH = "place-spec-v1"


def true_nav_time(start: Pose, goal: Pose, carrying: bool) -> float:
    """The ground truth the synthetic navigation data follow."""
    d = math.hypot(goal.x - start.x, goal.y - start.y)
    turn = abs(math.remainder(math.atan2(goal.y - start.y, goal.x - start.x) - start.yaw, 2 * math.pi))
    return 1.0 + d / 0.5 + turn / 0.8 + (1.5 if carrying else 0.0)


def nav(key: int, start: Pose, goal: Pose, carrying: bool = False, *, t0: float = 0.0,
        outcome: TaskStatus = TaskStatus.SUCCEEDED, spec_hash: str = NAV_HASH, cut_off: bool = False,
        noise: float = 0.0) -> Experience:
    """One activation of the ``navigation`` automaton of specs/navigation_time.yaml."""
    dur = true_nav_time(start, goal, carrying) + noise
    t1 = None if cut_off else t0 + dur
    data = [Datum("start", DataEvent.BEGIN, t0, start), Datum("goal", DataEvent.BEGIN, t0, goal),
            Datum("carrying", DataEvent.BEGIN, t0, carrying), Datum("time", DataEvent.BEGIN, t0, t0)]
    if t1 is not None:
        data += [Datum("time", DataEvent.END, t1, t1), Datum("outcome", DataEvent.END, t1, str(outcome))]
    for i in range(3):
        data.append(Datum("speed", DataEvent.INTERVAL, t0 + i, 0.5 * i, seq=i))
    return Experience(key=key, automaton="navigation", spec_hash=spec_hash, parent_key=None, occurrence=0,
                      task_id=key, t_begin=t0, t_end=t1,
                      outcome=TaskStatus.CANCELLED if cut_off else outcome,
                      failure_class="navigation-blocked" if outcome == TaskStatus.FAILED else None,
                      data=tuple(data))


def random_navs(n: int, seed: int, *, key0: int = 1, carrying_p: float = 0.3,
                spec_hash: str = NAV_HASH) -> list[Experience]:
    """``n`` successful navigations between random poses."""
    rnd = random.Random(seed)
    out = []
    t = 0.0
    for i in range(n):
        s = Pose(rnd.uniform(-2, 4), rnd.uniform(-2, 4), 0.0, rnd.uniform(-math.pi, math.pi))
        g = Pose(rnd.uniform(-2, 4), rnd.uniform(-2, 4), 0.0, rnd.uniform(-math.pi, math.pi))
        e = nav(key0 + i, s, g, rnd.random() < carrying_p, t0=t, noise=rnd.gauss(0, 0.1), spec_hash=spec_hash)
        t = (e.t_end or t) + 1.0
        out.append(e)
    return out


def place(key: int, robot: Pose, obj: Pose, grip_ok: Sequence[bool], *, arm: str = "left",
          t0: float = 0.0, spec_hash: str = PLACE_HASH) -> list[Experience]:
    """One ``place`` activation with one grip per entry of ``grip_ok`` and a release, with
    the data specs/place.yaml records."""
    exps: list[Experience] = []
    t = t0
    k = key + 1
    for i, ok in enumerate(grip_ok):
        exps.append(Experience(k, "place/grip", spec_hash, key, i, None, t, t + 2.0,
                               TaskStatus.SUCCEEDED if ok else TaskStatus.FAILED,
                               None if ok else "grip-out-of-reach",
                               (Datum("robot", DataEvent.BEGIN, t, robot), Datum("object", DataEvent.BEGIN, t, obj))))
        k += 1
        t += 2.0
    exps.append(Experience(k, "place/release", spec_hash, key, 0, None, t, t + 1.0, TaskStatus.SUCCEEDED, None,
                           (Datum("reached", DataEvent.END, t + 1.0, obj),)))
    ok = grip_ok[-1] if grip_ok else False
    # as specs/place.yaml records them: used-arm at the end (place-object binds its hand
    # after the task began)
    root = Experience(key, "place", spec_hash, None, 0, None, t0, t + 1.0,
                      TaskStatus.SUCCEEDED if ok else TaskStatus.FAILED, None,
                      (Datum("object-goal", DataEvent.BEGIN, t0, obj), Datum("used-arm", DataEvent.END, t + 1.0, arm),
                       Datum("outcome", DataEvent.END, t + 1.0, "succeeded" if ok else "failed")))
    return [root, *exps]


def write_run(store: Any, experiences: Sequence[Experience], *, plan: str = "set-the-table",
              spec: tuple[str, str] = ("navigation-time", NAV_HASH), seed: int = 0) -> list[int]:
    """Store one run with these experiences; returns their ids."""
    info = RunInfo(plan=plan, plan_file=None, world="toy", seed=seed)
    run_id = store.begin_run(info, datetime.now(UTC))
    spec_id = store.register_spec("experience", spec[0], spec[1], f"# {spec[0]} {spec[1]}\n")
    t_end = max((e.t_end or e.t_begin) for e in experiences) if experiences else 0.0
    summary = RunSummary(info=info, status=RunStatus.SUCCEEDED, sim_time=t_end, ticks=int(t_end * 10), tasks=())
    return store.finish_run(run_id, summary, list(experiences), {spec[1]: spec_id}, datetime.now(UTC))


def write_yaml(path: Path, text: str) -> Path:
    """Write a spec file and return its path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


NAV_ABSTRACTION = """\
abstraction:
  name: nav
  source: {experience: navigation}
  inputs: {start: start@begin, goal: goal@begin, carrying: carrying@begin, speed: speed@interval,
           speed_t: speed@interval_t}
  steps:
    - filter: "outcome == 'succeeded'"
    - features:
        duration: "t_end - t_begin"
        distance: "distance(start, goal)"
        turn: "abs(angle(start, goal))"
        carrying: "1 if carrying else 0"
        mean_speed: "mean(speed)"
        speed_area: "integral(speed, speed_t)"
        plan: plan
"""

NAV_LEARNING = """\
learning-problem:
  name: nav_time
  function: nav_time(start, goal, carrying)
  experience: nav
  features: [distance, turn, carrying]
  target: duration
  learner: {class: sklearn.tree.DecisionTreeRegressor, params: {random_state: 0, min_samples_leaf: 2}}
  fallback: "programmed(start, goal)"
  min-rows: 10
"""
