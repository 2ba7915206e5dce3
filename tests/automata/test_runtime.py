"""The automata runtime driven by hand-made event sequences: exact experiences."""

from __future__ import annotations

from pathlib import Path

import pytest

from roll_cli.automata import AutomataListener, load_experience_spec, load_experience_text
from roll_cli.core.enums import DataEvent, TaskKind, TaskStatus
from roll_cli.core.geometry import Pose
from roll_cli.expr import Function
from tests.automata._driver import Driver, Fluents, fake_functions

SPECS = Path(__file__).resolve().parents[2] / "specs"
B, E, IV = DataEvent.BEGIN, DataEvent.END, DataEvent.INTERVAL
OK, FAILED, CANCELLED = TaskStatus.SUCCEEDED, TaskStatus.FAILED, TaskStatus.CANCELLED
PRIM = TaskKind.PRIMITIVE


def rows(listener: AutomataListener) -> list[tuple]:
    """(automaton, key, parent_key, occurrence, task_id, t_begin, t_end, outcome, failure)."""
    return [(x.automaton, x.key, x.parent_key, x.occurrence, x.task_id, x.t_begin, x.t_end, x.outcome,
             x.failure_class) for x in listener.experiences()]


def data(exp) -> list[tuple]:  # type: ignore[no-untyped-def]
    return [(d.name, d.event, d.t, d.value, d.seq) for d in exp.data]


def test_place_records_grip_and_release_only_inside_place_object() -> None:
    where = {"cup": Pose(1.0, 2.0)}
    fns = fake_functions(object_pose=Function(fn=lambda o: where[o], min_args=1, max_args=1))
    spec = load_experience_spec(SPECS / "place.yaml")
    f = Fluents(robot=Pose(0.0, 0.0))
    lst = AutomataListener([spec], functions=fns, fluents=f)
    d = Driver(lst, f)
    d.run_begin()
    root = d.begin("set-table")
    stray = d.begin("grip", root, kind=PRIM, args={"object": "cup", "hand": "left"})  # outside place
    d.tick(2)
    d.end(stray)
    cup = "cup"
    p1 = d.begin("place-object", root, args={"object": cup, "goal": [3.0, 4.0]},
                 scope={"object": cup, "goal": [3.0, 4.0], "hand": "right"})
    seq = d.begin("seq", p1, kind=TaskKind.SEQ)
    f.set(robot=Pose(0.5, 0.5))
    g1 = d.begin("grip", seq, kind=PRIM, args={"object": cup, "hand": "right"})
    d.tick(3)
    d.end(g1, FAILED, failure="grip-bad-approach")
    g2 = d.begin("grip", seq, kind=PRIM, args={"object": cup, "hand": "right"})
    d.tick(1)
    d.end(g2)
    r1 = d.begin("release", seq, kind=PRIM, args={"object": cup, "goal": [3.0, 4.0]})
    d.tick(2)
    where["cup"] = Pose(3.0, 4.0)  # the object moved
    d.end(r1)
    d.end(seq)
    d.end(p1)
    d.tick(1)
    p2 = d.begin("place-object", root, args={"object": cup, "goal": [0.0, 1.0]},
                 scope={"object": cup, "goal": [0.0, 1.0], "hand": "left"})
    g3 = d.begin("grip", p2, kind=PRIM, args={"object": cup, "hand": "left"})
    d.tick(1)
    d.end(g3)
    d.end(p2, FAILED, failure="place-unreachable")
    d.end(root)
    d.run_end()

    assert rows(lst) == [
        ("place", 1, None, 0, 3, 0.2, 0.8, OK, None),
        ("place/grip", 2, 1, 0, 5, 0.2, 0.5, FAILED, "grip-bad-approach"),
        ("place/grip", 3, 1, 1, 6, 0.5, 0.6, OK, None),
        ("place/release", 4, 1, 0, 7, 0.6, 0.8, OK, None),
        ("place", 5, None, 1, 8, 0.9, 1.0, FAILED, "place-unreachable"),
        ("place/grip", 6, 5, 0, 9, 0.9, 1.0, OK, None),
    ]
    exps = lst.experiences()
    assert data(exps[0]) == [("object-goal", B, 0.2, Pose(3.0, 4.0), 0), ("used-arm", E, 0.8, "right", 0),
                             ("outcome", E, 0.8, "succeeded", 0)]
    assert data(exps[1]) == [("robot", B, 0.2, Pose(0.5, 0.5), 0), ("object", B, 0.2, Pose(1.0, 2.0), 0),
                             ("time", B, 0.2, 0.2, 0), ("time", E, 0.5, 0.5, 0)]
    assert data(exps[3]) == [("time", B, 0.6, 0.6, 0), ("reached", E, 0.8, Pose(3.0, 4.0), 0),
                             ("time", E, 0.8, 0.8, 0)]
    assert exps[4].value("outcome", E) == "failed"
    assert lst.errors == []


def test_heavy_lift_guard_counts_only_heavy_objects() -> None:
    masses = {"pot": 3.5, "cup": 0.3}
    fns = {"object_mass": Function(fn=lambda o: masses[o], min_args=1, max_args=1)}
    spec = load_experience_spec(SPECS / "heavy_lift.yaml", functions=fns,
                                fluent_names={"timestep", "held-left", "held-right", "robot"})
    f = Fluents(held_left=None, held_right=None)
    lst = AutomataListener([spec], functions=fns, fluents=f)
    d = Driver(lst, f)
    d.run_begin()
    root = d.begin("cook")
    g = d.begin("grip", root, kind=PRIM, args={"object": "cup", "hand": "left"})
    d.tick(2)
    f.set(held_left="cup")
    d.end(g)
    g = d.begin("grip", root, kind=PRIM, args={"object": "pot", "hand": "both"})
    d.tick(4)
    f.set(held_left="pot", held_right="pot")
    d.end(g)
    g = d.begin("grip", root, kind=PRIM, args={"object": "pot", "hand": "right"})
    d.tick(1)
    d.end(g, FAILED, failure="grip-too-heavy")
    d.end(root)
    d.run_end()
    assert rows(lst) == [
        ("heavy-lift", 1, None, 0, 3, 0.2, 0.6, OK, None),
        ("heavy-lift", 2, None, 1, 4, 0.6, 0.7, FAILED, "grip-too-heavy"),
    ]
    e = lst.experiences()[0]
    assert e.value("mass", B) == 3.5 and e.value("hand", B) == "both"
    assert e.value("both-hands", E) is True
    assert e.value("time-needed", E) == pytest.approx(0.4)
    assert lst.experiences()[1].value("failure", E) == "grip-too-heavy"


def test_fluent_anchor_edges_per_tick_and_interval_samples() -> None:
    spec = load_experience_spec(SPECS / "person_in_kitchen.yaml")  # interval at 2 Hz
    f = Fluents(person_in_kitchen=False, robot=Pose(0.0, 0.0), person=None)
    lst = AutomataListener([spec], fluents=f)
    d = Driver(lst, f)
    d.run_begin()
    root = d.begin("set-table")
    d.tick(3)                                     # t = 0.3, nobody there
    f.set(person_in_kitchen=True, person="p@0.4")
    d.tick(1)                                     # t = 0.4: rising edge
    for _ in range(11):                           # ticks t = 0.5 .. 1.5
        f.set(person=f"p@{d.time + 0.1:.1f}")
        d.tick(1)
    f.set(person_in_kitchen=False)
    d.tick(1)                                     # t = 1.6: falling edge
    d.tick(2)
    f.set(person_in_kitchen=True, person="p@1.9")
    d.tick(1)                                     # t = 1.9: second visit, cut off by the run end
    d.tick(1)
    d.end(root)
    d.run_end()
    assert rows(lst) == [
        ("person-in-kitchen", 1, None, 0, None, 0.4, 1.6, OK, None),
        ("person-in-kitchen", 2, None, 1, None, 1.9, 2.0, CANCELLED, None),
    ]
    first = lst.experiences()[0]
    samples = [(d_.t, d_.value, d_.seq) for d_ in first.data if d_.event is IV]
    assert samples == [(0.4, "p@0.4", 0), (0.9, "p@0.9", 1), (1.4, "p@1.4", 2)]
    assert first.value("time", B) == 0.4 and first.value("time", E) == 1.6
    assert first.value("stayed", E) == pytest.approx(1.2)


def test_fluent_anchor_true_at_run_begin_starts_at_zero() -> None:
    spec = load_experience_spec(SPECS / "person_in_kitchen.yaml")
    f = Fluents(person_in_kitchen=True, robot=Pose(1.0, 1.0), person="p")
    lst = AutomataListener([spec], fluents=f)
    d = Driver(lst, f)
    d.run_begin()
    d.tick(2)
    f.set(person_in_kitchen=False)
    d.tick(1)
    d.run_end()
    assert rows(lst) == [("person-in-kitchen", 1, None, 0, None, 0.0, 0.3, OK, None)]


COMBINED = """
automata:
  - automaton: carry-nav
    invariant: {plan-execution: navigate, fluent: carrying}
    begin: {goal: local("goal"), t: fluent("timestep")}
    end: {outcome: status(), t: fluent("timestep")}
"""


def test_combined_anchor_active_while_task_runs_and_condition_holds() -> None:
    spec = load_experience_text(COMBINED, "combined.yaml")
    f = Fluents(carrying=False)
    lst = AutomataListener([spec], fluents=f)
    d = Driver(lst, f)
    d.run_begin()
    root = d.begin("fetch")
    n1 = d.begin("navigate", root, kind=PRIM, args={"goal": "table"})
    d.tick(2)
    f.set(carrying=True)
    d.tick(2)          # rising at 0.3
    f.set(carrying=False)
    d.tick(1)          # falling at 0.5
    f.set(carrying=True)
    d.tick(1)          # rising at 0.6
    d.end(n1, FAILED, failure="navigation-blocked")   # ended by its task at 0.6
    d.tick(1)
    n2 = d.begin("navigate", root, kind=PRIM, args={"goal": "sink"})  # carrying at begin: active at once
    d.tick(2)
    d.end(n2)
    other = d.begin("perceive", root, kind=PRIM, args={"type": "cup"})  # carrying, but not navigate
    d.tick(1)
    d.end(other)
    d.end(root)
    d.run_end()
    assert rows(lst) == [
        ("carry-nav", 1, None, 0, 2, 0.3, 0.5, OK, None),
        ("carry-nav", 2, None, 1, 2, 0.6, 0.6, FAILED, "navigation-blocked"),
        ("carry-nav", 3, None, 2, 3, 0.7, 0.9, OK, None),
    ]
    assert [e.value("goal", B) for e in lst.experiences()] == ["table", "table", "sink"]


def test_navigation_only_while_cleaning() -> None:
    spec = load_experience_spec(SPECS / "navigation_while_cleaning.yaml")
    f = Fluents(robot=Pose(0.0, 0.0), robot_velocity=0.0, floor_wetness=0.0)
    lst = AutomataListener([spec], functions=fake_functions(), fluents=f)
    d = Driver(lst, f, dt=0.05)
    d.run_begin()
    root = d.begin("household")
    n0 = d.begin("navigate", root, kind=PRIM, args={"goal": Pose(1.0, 0.0)})  # not cleaning
    d.tick(4)
    d.end(n0)
    clean = d.begin("clean-floor", root)
    loop = d.begin("loop", clean, kind=TaskKind.LOOP)
    goto = d.begin("go-to", loop, args={"target": "sink"})
    n1 = d.begin("navigate", goto, kind=PRIM, args={"goal": Pose(2.0, 1.0)})
    for i in range(5):
        f.set(robot_velocity=0.1 * (i + 1))
        d.tick(1)
    d.end(n1)
    d.end(goto)
    w = d.begin("wipe", loop, kind=PRIM, args={"zone": "a"})
    d.tick(2)
    d.end(w)
    d.end(loop)
    d.end(clean)
    n2 = d.begin("navigate", root, kind=PRIM, args={"goal": Pose(0.0, 0.0)})  # after cleaning
    d.tick(3)
    d.end(n2)
    d.end(root)
    d.run_end()
    assert rows(lst) == [
        ("cleaning", 1, None, 0, 3, 0.2, 0.55, OK, None),
        ("cleaning/navigation", 2, 1, 0, 6, 0.2, 0.45, OK, None),
    ]
    nav = lst.experiences()[1]
    assert nav.value("goal", B) == Pose(2.0, 1.0)
    samples = [(x.t, x.value, x.seq) for x in nav.data if x.event is IV]
    assert samples == [(0.2, 0.0, 0), (0.3, pytest.approx(0.2), 1), (0.4, pytest.approx(0.4), 2)]


def test_task_label_and_task_path_anchors() -> None:
    text = """
automata:
  - automaton: drive
    invariant: {task-label: drive}
    end: {outcome: status()}
  - automaton: nav-in-cleaning
    invariant: {task-path: /clean-floor/**/navigate}
  - automaton: any-goto-nav
    invariant: {task-path: go-to/navigate}
"""
    spec = load_experience_text(text, "anchors.yaml")
    f = Fluents()
    lst = AutomataListener([spec], fluents=f)
    d = Driver(lst, f)
    d.run_begin()
    root = d.begin("clean-floor")
    a = d.begin("navigate", root, kind=PRIM, label="drive")              # /clean-floor/navigate
    d.tick(1)
    d.end(a)
    g = d.begin("go-to", root)
    b = d.begin("navigate", g, kind=PRIM)                                 # /clean-floor/go-to/navigate
    d.tick(1)
    d.end(b)
    d.end(g)
    s = d.begin("seq", root, kind=TaskKind.SEQ, label="drive")            # a label on a control task
    d.end(s)
    d.end(root)
    d.run_end()
    assert [(r[0], r[4]) for r in rows(lst)] == [
        ("drive", 2), ("nav-in-cleaning", 2), ("nav-in-cleaning", 4), ("any-goto-nav", 4), ("drive", 5),
    ]
    assert [r[3] for r in rows(lst)] == [0, 0, 1, 0, 1]


def test_fluent_child_of_program_parent_ends_with_parent() -> None:
    text = """
automata:
  - automaton: place
    invariant: {plan-execution: place-object}
    children:
      - automaton: person
        invariant: {fluent: person-in-kitchen}
        begin:
          t: fluent("timestep")
          hand: local("hand", "place")
        end: {t: fluent("timestep"), outcome: status()}
"""
    spec = load_experience_text(text, "child.yaml")
    f = Fluents(person_in_kitchen=True)
    lst = AutomataListener([spec], fluents=f)
    d = Driver(lst, f)
    d.run_begin()
    d.tick(1)   # a person is there, but no place-object runs: nothing
    p = d.begin("place-object", scope={"hand": "left"})
    d.tick(1)
    f.set(person_in_kitchen=False)
    d.tick(1)
    f.set(person_in_kitchen=True)
    d.tick(1)
    d.end(p)
    d.tick(2)
    d.run_end()
    assert rows(lst) == [
        ("place", 1, None, 0, 1, 0.1, 0.4, OK, None),
        ("place/person", 2, 1, 0, None, 0.1, 0.3, OK, None),
        ("place/person", 3, 1, 1, None, 0.4, 0.4, OK, None),
    ]
    assert [e.value("hand", B) for e in lst.experiences()[1:]] == ["left", "left"]
    assert lst.experiences()[2].value("outcome", E) == "succeeded"


def test_values_are_copied_at_record_time() -> None:
    text = """
automaton: plan
invariant: {plan-execution: fetch}
begin: {items: local("items"), info: local("info")}
end: {items: local("items")}
"""
    spec = load_experience_text(text, "copy.yaml")
    f = Fluents()
    lst = AutomataListener([spec], fluents=f)
    d = Driver(lst, f)
    scope = {"items": ["cup"], "info": {"n": [1]}}
    t = d.begin("fetch", scope=scope)
    scope["items"].append("plate")     # mutated in place by the plan
    scope["info"]["n"].append(2)
    d.end(t)
    scope["items"].append("fork")      # after the end
    e = lst.experiences()[0]
    assert e.value("items", B) == ["cup"]
    assert e.value("info", B) == {"n": [1]}
    assert e.value("items", E) == ["cup", "plate"]


def test_runtime_errors_record_none_and_a_note() -> None:
    text = """
automaton: nav
invariant: {plan-execution: navigate}
guard: local("goal") != "nowhere"
begin: {goal: pose(local("goal")), missing: local("nope"), ok: 1 + 1}
"""
    spec = load_experience_text(text, "errors.yaml")
    f = Fluents()
    lst = AutomataListener([spec], fluents=f)
    d = Driver(lst, f)
    n = d.begin("navigate", kind=PRIM, args={"goal": "table"})
    d.end(n)
    n2 = d.begin("navigate", kind=PRIM, args={})       # the guard itself fails: not counted
    d.end(n2)
    assert rows(lst) == [("nav", 1, None, 0, 1, 0.0, 0.0, OK, None)]
    e = lst.experiences()[0]
    assert data(e) == [("goal", B, 0.0, None, 0), ("missing", B, 0.0, None, 0), ("ok", B, 0.0, 2, 0)]
    assert [(x.spec, x.automaton, x.datum, x.event) for x in lst.errors] == [
        ("errors.yaml", "nav", "goal", B), ("errors.yaml", "nav", "missing", B),
        ("errors.yaml", "nav", "guard", None)]
    assert "not a pose" in lst.errors[0].message
    assert "has no variable 'nope'" in lst.errors[1].message
    assert "errors.yaml: automaton 'nav', goal at begin" in str(lst.errors[0])


def test_cut_off_run_and_reset() -> None:
    spec = load_experience_spec(SPECS / "navigation_time.yaml")
    f = Fluents(robot=Pose(0.0, 0.0), carrying=False)
    lst = AutomataListener([spec], functions=fake_functions(), fluents=f)
    d = Driver(lst, f)
    d.run_begin()
    n = d.begin("navigate", kind=PRIM, args={"goal": [1.0, 1.0]})
    d.tick(2)
    assert rows(lst) == [("navigation", 1, None, 0, 1, 0.0, None, CANCELLED, None)]
    assert [x.event for x in lst.experiences()[0].data] == [B, B, B, B]
    d.run_end()   # the run ended while navigate was active
    assert rows(lst) == [("navigation", 1, None, 0, 1, 0.0, 0.2, CANCELLED, None)]
    assert lst.experiences()[0].value("outcome", E) == "cancelled"
    del n
    lst.reset()
    assert lst.experiences() == []
    d2 = Driver(lst, f)
    d2.run_begin()
    n = d2.begin("navigate", kind=PRIM, args={"goal": [2.0, 0.0]})
    d2.tick(1)
    d2.end(n)
    d2.run_end()
    d2.run_begin()   # a second run without reset() starts fresh too
    assert lst.experiences() == []


def test_interval_rate_above_tick_rate_samples_once_per_tick() -> None:
    text = """
automaton: fast
invariant: {plan-execution: navigate}
interval: {rate: 100, data: {t: fluent("timestep")}}
"""
    spec = load_experience_text(text, "fast.yaml")
    f = Fluents()
    lst = AutomataListener([spec], fluents=f)
    d = Driver(lst, f)
    n = d.begin("navigate", kind=PRIM)
    d.tick(3)
    d.end(n)
    d.tick(2)
    assert [(x.t, x.value, x.seq) for x in lst.experiences()[0].data] == [
        (0.0, 0.0, 0), (0.1, 0.1, 1), (0.2, 0.2, 2), (0.3, 0.3, 3)]


def test_nested_same_plan_uses_the_nearest_parent_activation() -> None:
    text = """
automaton: fetch
invariant: {plan-execution: fetch}
children:
  - automaton: grip
    invariant: {plan-execution: grip}
"""
    spec = load_experience_text(text, "nested.yaml")
    lst = AutomataListener([spec])
    d = Driver(lst, Fluents())
    outer = d.begin("fetch")
    inner = d.begin("fetch", outer)
    g = d.begin("grip", inner, kind=PRIM)
    d.end(g)
    d.end(inner)
    g2 = d.begin("grip", outer, kind=PRIM)
    d.end(g2)
    d.end(outer)
    assert [(r[0], r[1], r[2], r[3]) for r in rows(lst)] == [
        ("fetch", 1, None, 0), ("fetch", 2, None, 1), ("fetch/grip", 3, 2, 0), ("fetch/grip", 4, 1, 0)]


def test_dispatch_floor_with_100_automata() -> None:
    """The documented floor: a task matching none of 100 automata costs <= 2 µs per
    begin+end (measured ~0.2 µs; the bound leaves room for slow machines)."""
    from benchmarks import dispatch_bench

    dispatch_bench.REPS = 20_000
    pair_ns, tick_ns = dispatch_bench.measure(100)
    assert pair_ns <= 2000, pair_ns
    assert tick_ns <= 1000, tick_ns


def test_expression_condition_and_several_specs_in_one_listener() -> None:
    fast = load_experience_text("""
automaton: fast
invariant: {fluent: 'fluent("robot-velocity") > 0.5'}
begin: {v: fluent("robot-velocity")}
""", "fast.yaml")
    grip = load_experience_spec(SPECS / "grip.yaml")
    f = Fluents(robot_velocity=0.0, robot=Pose(0.0, 0.0))
    lst = AutomataListener([fast, grip], fluents=f)
    d = Driver(lst, f)
    d.run_begin()
    for v in (0.2, 0.6, 0.9, 0.4, 0.7):
        f.set(robot_velocity=v)
        d.tick(1)
    g = d.begin("grip", kind=PRIM, args={"object": "cup", "hand": "left"})
    f.set(robot_velocity=0.1)
    d.tick(1)
    d.end(g)
    d.run_end()
    assert [(r[0], r[1], r[5], r[6]) for r in rows(lst)] == [
        ("fast", 1, 0.2, 0.4), ("fast", 2, 0.5, 0.6), ("grip", 3, 0.5, 0.6)]
    exps = lst.experiences()
    assert [e.value("v", B) for e in exps[:2]] == [0.6, 0.7]
    assert exps[0].spec_hash == fast.content_hash and exps[2].spec_hash == grip.content_hash
    assert fast.content_hash != grip.content_hash


def test_guard_is_evaluated_only_at_each_rising_edge() -> None:
    spec = load_experience_text("""
automaton: fast-visit
invariant: {fluent: person-in-kitchen}
guard: fluent("robot-velocity") > 1
""", "guarded.yaml")
    f = Fluents(person_in_kitchen=False, robot_velocity=0.0)
    lst = AutomataListener([spec], fluents=f)
    d = Driver(lst, f)
    d.run_begin()
    f.set(person_in_kitchen=True)
    d.tick(1)                        # 0.1: edge, guard false: does not count
    f.set(robot_velocity=2.0)
    d.tick(2)                        # guard true now, but no new edge
    f.set(person_in_kitchen=False)
    d.tick(1)                        # 0.4: falls
    f.set(person_in_kitchen=True)
    d.tick(1)                        # 0.5: edge, guard true
    f.set(person_in_kitchen=False)
    d.tick(1)                        # 0.6
    d.run_end()
    assert rows(lst) == [("fast-visit", 1, None, 0, None, 0.5, 0.6, OK, None)]
