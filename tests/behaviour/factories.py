"""Synthetic experience trees with known transition, outcome and duration laws, written
to a real store through its API (begin_run / finish_run)."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from roll_cli.core.enums import DataEvent, RunStatus, TaskStatus
from roll_cli.core.geometry import Pose
from roll_cli.core.records import Datum, Experience, RunInfo, RunSummary

SPEC_TEXT = "# synthetic place/grip/release spec\n"
SPEC_HASH = hashlib.sha256(SPEC_TEXT.encode()).hexdigest()

#: The chain of the synthetic ``place`` automaton: from each state, the successor
#: probabilities (the child modes are ``grip`` and ``release``).
CHAIN: dict[str, dict[str, float]] = {
    "START": {"grip": 0.9, "release": 0.1},
    "grip": {"release": 0.6, "grip": 0.25, "END": 0.15},
    "release": {"END": 0.8, "grip": 0.2},
}
#: Lognormal durations (s, scale) of the child modes; residual time of place per activation.
DURATION = {"grip": (0.25, 3.0), "release": (0.3, 2.0)}
RESIDUAL = (1.0, 0.5)  # uniform [1, 1.5)
#: Failure probability of each mode, and its failure class.
FAIL = {"grip": (0.2, "grip-out-of-reach"), "release": (0.05, "place-unreachable")}


@dataclass
class Truth:
    """What was generated (to compare the learnt model with)."""

    transitions: dict[str, dict[str, int]] = field(default_factory=dict)
    place_durations: list[float] = field(default_factory=list)
    outcomes: dict[str, dict[str, int]] = field(default_factory=dict)


def _count(d: dict[str, dict[str, int]], a: str, b: str) -> None:
    d.setdefault(a, {}).setdefault(b, 0)
    d[a][b] += 1


def synthetic_places(n: int, seed: int, truth: Truth, key0: int = 1) -> list[Experience]:
    """``n`` activations of ``place`` with children drawn from :data:`CHAIN`.

    Children follow one another without gaps after a residual lead-in; a ``place`` fails
    when its last child failed. Each grip records the robot's and the object's pose at
    begin (the object at distance 0.3..1.0 m) and grip failure depends on it: far grips
    (> 0.7 m) always fail, near ones with the probability of :data:`FAIL`.
    """
    rng = np.random.default_rng(seed)
    out: list[Experience] = []
    key = key0
    t = 0.0
    for _ in range(n):
        pkey = key
        key += 1
        t0 = t
        t += float(rng.uniform(RESIDUAL[0], RESIDUAL[0] + RESIDUAL[1]))
        state = "START"
        kids: list[Experience] = []
        occ: dict[str, int] = {}
        while True:
            succ = CHAIN[state]
            nxt = str(rng.choice(list(succ), p=list(succ.values())))
            _count(truth.transitions, state, nxt)
            if nxt == "END":
                break
            s, scale = DURATION[nxt]
            d = float(scale * np.exp(s * rng.standard_normal()))
            p_fail, cls = FAIL[nxt]
            data: list[Datum] = []
            if nxt == "grip":
                dist = float(rng.uniform(0.3, 1.0))
                data = [Datum("robot", DataEvent.BEGIN, t, Pose(0.0, 0.0)),
                        Datum("object", DataEvent.BEGIN, t, Pose(dist, 0.0))]
                failed = dist > 0.7 or rng.random() < p_fail
            else:
                failed = rng.random() < p_fail
            outcome = TaskStatus.FAILED if failed else TaskStatus.SUCCEEDED
            _count(truth.outcomes, nxt, f"failed:{cls}" if failed else "succeeded")
            kids.append(Experience(key=key, automaton=f"place/{nxt}", spec_hash=SPEC_HASH, parent_key=pkey,
                                   occurrence=occ.get(nxt, 0), task_id=None, t_begin=t, t_end=t + d,
                                   outcome=outcome, failure_class=cls if failed else None, data=tuple(data)))
            occ[nxt] = occ.get(nxt, 0) + 1
            key += 1
            t += d
            state = nxt
        last_failed = bool(kids) and kids[-1].outcome is TaskStatus.FAILED
        cls = kids[-1].failure_class if last_failed else None
        _count(truth.outcomes, "place", f"failed:{cls}" if last_failed else "succeeded")
        truth.place_durations.append(t - t0)
        out.append(Experience(key=pkey, automaton="place", spec_hash=SPEC_HASH, parent_key=None, occurrence=0,
                              task_id=None, t_begin=t0, t_end=t,
                              outcome=TaskStatus.FAILED if last_failed else TaskStatus.SUCCEEDED,
                              failure_class=cls))
        out.extend(kids)
        t += 0.5
    return out


def write_run(store: Any, experiences: Sequence[Experience], *, plan: str = "synthetic", seed: int = 0) -> int:
    """Store one run holding these experiences; returns the run id."""
    info = RunInfo(plan=plan, plan_file=None, world="toy", seed=seed)
    run_id = store.begin_run(info, datetime.now(UTC))
    spec_id = store.register_spec("experience", "synthetic", SPEC_HASH, SPEC_TEXT)
    t_end = max((e.t_end or e.t_begin) for e in experiences) if experiences else 0.0
    summary = RunSummary(info=info, status=RunStatus.SUCCEEDED, sim_time=t_end, ticks=int(t_end * 10), tasks=())
    store.finish_run(run_id, summary, list(experiences), {SPEC_HASH: spec_id}, datetime.now(UTC))
    return run_id
