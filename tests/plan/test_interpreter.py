"""The interpreter's exact event sequences on the toy world, failure handling, limits."""

from __future__ import annotations

from pathlib import Path

import pytest

from roll_cli.core.enums import RunStatus, TaskKind, TaskStatus
from roll_cli.core.errors import EvaluationError, SpecError
from roll_cli.core.geometry import Pose
from roll_cli.expr import Function
from roll_cli.plan import Interpreter, PlanLibrary, PlanListener, load_library
from roll_cli.world.toy import Box, ToyWorld
from tests.plan.recording import Recorder, load, run, write

S, F, C = "succeeded", "failed", "cancelled"


def test_seq_of_primitives_exact_events_and_ticks(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - beep: null
              - count: {n: 2}
        """)
    assert rec.events == [
        ("run-begin", "main"),
        ("begin", "/main", 0.0),
        ("begin", "/main/beep", 0.0),
        ("tick", 1, 0.1),
        ("end", "/main/beep", S, 0.1),
        ("begin", "/main/count", 0.1),
        ("tick", 2, 0.2),
        ("tick", 3, 0.3),
        ("end", "/main/count", S, 0.3),
        ("end", "/main", S, 0.3),
        ("run-end", "succeeded"),
    ]
    assert summary.status is RunStatus.SUCCEEDED
    assert summary.ticks == 3
    assert summary.sim_time == pytest.approx(0.3)
    assert [(r.id, r.parent_id, r.path, r.kind) for r in summary.tasks] == [
        (1, None, "/main", TaskKind.PLAN),
        (2, 1, "/main/beep", TaskKind.PRIMITIVE),
        (3, 1, "/main/count", TaskKind.PRIMITIVE),
    ]
    assert summary.tasks[2].result == 2
    assert summary.tasks[2].args == {"n": 2}


def test_par_interleaves_branches_per_tick(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - par:
                  - count: {n: 2}
                  - seq:
                      - beep: null
                      - beep: null
                      - beep: null
        """)
    assert rec.events[1:-1] == [
        ("begin", "/main", 0.0),
        ("begin", "/main/par", 0.0),
        ("begin", "/main/count", 0.0),
        ("begin", "/main/seq", 0.0),
        ("begin", "/main/beep", 0.0),
        ("tick", 1, 0.1),
        ("end", "/main/beep", S, 0.1),
        ("begin", "/main/beep", 0.1),
        ("tick", 2, 0.2),
        ("end", "/main/count", S, 0.2),
        ("end", "/main/beep", S, 0.2),
        ("begin", "/main/beep", 0.2),
        ("tick", 3, 0.3),
        ("end", "/main/beep", S, 0.3),
        ("end", "/main/seq", S, 0.3),
        ("end", "/main/par", S, 0.3),
        ("end", "/main", S, 0.3),
    ]
    par = summary.tasks[1]
    assert par.kind is TaskKind.PAR and par.result == [2, None]
    # ids increase in begin order; parents are right
    assert [(r.id, r.parent_id, r.name) for r in summary.tasks] == [
        (1, None, "main"), (2, 1, "par"), (3, 2, "count"), (4, 2, "seq"),
        (5, 4, "beep"), (6, 4, "beep"), (7, 4, "beep"),
    ]


def test_pursue_ends_with_first_branch_and_cancels_the_rest(tmp_path: Path) -> None:
    world = ToyWorld()
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - pursue:
                  - navigate: {goal: "make_pose(10, 0)"}
                  - seq:
                      - beep: null
                      - beep: null
                    label: timer
        """, world=world, ticks=False)
    assert rec.events[1:-1] == [
        ("begin", "/main", 0.0),
        ("begin", "/main/pursue", 0.0),
        ("begin", "/main/navigate", 0.0),
        ("begin", "/main/seq", 0.0),
        ("begin", "/main/beep", 0.0),
        ("end", "/main/beep", S, 0.1),
        ("begin", "/main/beep", 0.1),
        ("end", "/main/beep", S, 0.2),
        ("end", "/main/seq", S, 0.2),
        ("end", "/main/navigate", C, 0.2),
        ("end", "/main/pursue", S, 0.2),
        ("end", "/main", S, 0.2),
    ]
    assert summary.status is RunStatus.SUCCEEDED
    # the cancelled navigation stopped the robot where it was: two ticks of 0.1 m
    assert world.robot.x == pytest.approx(0.2)
    assert world.fluent("robot-velocity") == 0.0
    seq = next(e for e in rec.began if e.task.name == "seq")
    assert seq.task.label == "timer"


def test_par_failure_cancels_siblings_children_first(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - par:
                  - seq:
                      - count: {n: 10}
                  - seq:
                      - beep: null
                      - fail: {class: broken, message: the beeper broke}
        """, ticks=False)
    assert rec.task_events() == [
        ("begin", "/main", 0.0),
        ("begin", "/main/par", 0.0),
        ("begin", "/main/seq", 0.0),
        ("begin", "/main/count", 0.0),
        ("begin", "/main/seq", 0.0),
        ("begin", "/main/beep", 0.0),
        ("end", "/main/beep", S, 0.1),
        ("begin", "/main/fail", 0.1),
        ("end", "/main/fail", F, 0.1, "broken"),
        ("end", "/main/seq", F, 0.1, "broken"),
        ("end", "/main/count", C, 0.1, "broken"),
        ("end", "/main/seq", C, 0.1, "broken"),
        ("end", "/main/par", F, 0.1, "broken"),
        ("end", "/main", F, 0.1, "broken"),
    ]
    assert summary.status is RunStatus.FAILED
    assert summary.failure_class == "broken"
    assert summary.failure_message == "the beeper broke"
    assert [r.status for r in summary.tasks] == [F, F, C, C, F, S, F]


def test_try_in_order_tries_until_one_succeeds(tmp_path: Path) -> None:
    world = ToyWorld(obstacles=[Box(0.5, -1.0, 1.0, 1.0)])
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - try-in-order:
                  - navigate: {goal: "make_pose(2, 0)"}
                  - fail: {class: second}
                  - count: {n: 1}
                bind: r
              - return: r
        """, world=world, ticks=False)
    assert rec.task_events() == [
        ("begin", "/main", 0.0),
        ("begin", "/main/try-in-order", 0.0),
        ("begin", "/main/navigate", 0.0),
        # ticks 1-4 drive to x = 0.4; the step of tick 5 would enter the box at x = 0.5
        ("end", "/main/navigate", F, 0.5, "navigation-blocked"),
        ("begin", "/main/fail", 0.5),
        ("end", "/main/fail", F, 0.5, "second"),
        ("begin", "/main/count", 0.5),
        ("end", "/main/count", S, 0.6),
        ("end", "/main/try-in-order", S, 0.6),
        ("var", "r", 1, 0.6, True),
        ("end", "/main", S, 0.6),
    ]
    assert summary.result == 1


def test_try_in_order_fails_with_the_last_failure(tmp_path: Path) -> None:
    summary, _ = run(tmp_path, """
        plans:
          main:
            body:
              - try-in-order:
                  - fail: {class: first}
                  - fail: {class: last, message: nothing worked}
        """)
    assert (summary.status, summary.failure_class, summary.failure_message) == (
        RunStatus.FAILED, "last", "nothing worked")


RETRY = """
    plans:
      main:
        params: {fail_until: 2, cls: "'flaky'"}
        body:
          - let: {attempts: 0}
          - with-retry:
              times: 3
              on: [flaky]
              body:
                - set: {attempts: attempts + 1}
                - beep: null
                - if:
                    cond: attempts <= fail_until
                    then:
                      - fail: {class: flaky}
                    else:
                      - fail: {class: other}
          - return: attempts
    """


def test_with_retry_retries_listed_classes(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, RETRY, ticks=False)
    # attempts 1 and 2 fail 'flaky' and are retried; attempt 3 fails 'other', not retried
    assert summary.status is RunStatus.FAILED and summary.failure_class == "other"
    ends = [e for e in rec.task_events() if e[0] == "end" and e[1] in ("/main/fail", "/main/with-retry")]
    assert ends == [
        ("end", "/main/fail", F, 0.1, "flaky"),
        ("end", "/main/fail", F, 0.2, "flaky"),
        ("end", "/main/fail", F, 0.3, "other"),
        ("end", "/main/with-retry", F, 0.3, "other"),
    ]


def test_with_retry_gives_up_after_times_retries(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, RETRY, args={"fail_until": 100}, ticks=False)
    assert summary.failure_class == "flaky"
    assert sum(1 for e in rec.task_events() if e[:2] == ("end", "/main/beep")) == 4  # 1 + 3 retries
    assert summary.sim_time == pytest.approx(0.4)


def test_with_retry_succeeds_after_retries(tmp_path: Path) -> None:
    text = RETRY.replace("- fail: {class: other}", "- beep: null")
    summary, rec = run(tmp_path, text, ticks=False)
    assert summary.status is RunStatus.SUCCEEDED and summary.result == 3
    vars_ = [e for e in rec.task_events() if e[0] == "var"]
    assert vars_ == [
        ("var", "attempts", 0, 0.0, True),
        ("var", "attempts", 1, 0.0, False),
        ("var", "attempts", 2, 0.1, False),
        ("var", "attempts", 3, 0.2, False),
    ]
    assert summary.sim_time == pytest.approx(0.4)


def test_wait_for_a_fluent(tmp_path: Path) -> None:
    world = ToyWorld(person_schedule=[(0.3, 0.6)])
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - wait-for: "fluent('person-in-kitchen')"
              - wait-for: "not fluent('person-in-kitchen')"
              - wait: 0.25
        """, world=world, ticks=False)
    assert rec.task_events() == [
        ("begin", "/main", 0.0),
        ("begin", "/main/wait-for", 0.0),
        ("end", "/main/wait-for", S, 0.3),
        ("begin", "/main/wait-for", 0.3),
        ("end", "/main/wait-for", S, 0.6),
        ("begin", "/main/wait", 0.6),
        ("end", "/main/wait", S, 0.9),
        ("end", "/main", S, 0.9),
    ]


def test_wait_for_timeout_fails_with_timeout(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - wait-for: {cond: "fluent('carrying')", timeout: 0.5}
        """, ticks=False)
    assert rec.task_events()[-2:] == [
        ("end", "/main/wait-for", F, 0.5, "timeout"),
        ("end", "/main", F, 0.5, "timeout"),
    ]
    assert summary.status is RunStatus.FAILED and summary.ticks == 5


def test_if_loop_for_each_let_set(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - let: {n: 0, items: "['a', 'b']", seen: "[]"}
              - loop:
                  while: n < 2
                  body:
                    - set: {n: n + 1}
              - loop:
                  times: 2
                  body:
                    - beep: null
              - for-each:
                  var: it
                  in: items
                  body:
                    - set: {seen: "seen + [it]"}
              - if:
                  cond: n == 2 and seen == ['a', 'b']
                  then:
                    - return: "'yes'"
                  else:
                    - return: "'no'"
        """, ticks=False)
    assert rec.task_events() == [
        ("begin", "/main", 0.0),
        ("begin", "/main/let", 0.0),
        ("var", "n", 0, 0.0, True),
        ("var", "items", ["a", "b"], 0.0, True),
        ("var", "seen", [], 0.0, True),
        ("end", "/main/let", S, 0.0),
        ("begin", "/main/loop", 0.0),
        ("begin", "/main/set", 0.0),
        ("var", "n", 1, 0.0, False),
        ("end", "/main/set", S, 0.0),
        ("begin", "/main/set", 0.0),
        ("var", "n", 2, 0.0, False),
        ("end", "/main/set", S, 0.0),
        ("end", "/main/loop", S, 0.0),
        ("begin", "/main/loop", 0.0),
        ("begin", "/main/beep", 0.0),
        ("end", "/main/beep", S, 0.1),
        ("begin", "/main/beep", 0.1),
        ("end", "/main/beep", S, 0.2),
        ("end", "/main/loop", S, 0.2),
        ("begin", "/main/for-each", 0.2),
        ("var", "it", "a", 0.2, True),
        ("begin", "/main/set", 0.2),
        ("var", "seen", ["a"], 0.2, False),
        ("end", "/main/set", S, 0.2),
        ("var", "it", "b", 0.2, False),
        ("begin", "/main/set", 0.2),
        ("var", "seen", ["a", "b"], 0.2, False),
        ("end", "/main/set", S, 0.2),
        ("end", "/main/for-each", S, 0.2),
        ("begin", "/main/if", 0.2),
        ("end", "/main/if", S, 0.2),
        ("end", "/main", S, 0.2),
    ]
    assert summary.result == "yes"


def test_plan_calls_arguments_defaults_return_values_labels(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - go-to: {target: "'counter'"}
                label: fetch-trip
                bind: where
              - double: {x: "where.x"}
                bind: d
              - return: "[where.x, d]"
          go-to:
            params: {target: null, margin: 0}
            body:
              - navigate: {goal: "place_pose(target)"}
                label: drive
                bind: reached
              - return: reached
          double:
            params: [x]
            body:
              - return: x * 2
        """, ticks=False)
    assert rec.task_events() == [
        ("begin", "/main", 0.0),
        ("begin", "/main/go-to", 0.0),
        ("begin", "/main/go-to/navigate", 0.0),
        ("end", "/main/go-to/navigate", S, 2.0),
        ("var", "reached", Pose(2.0, 0.0), 2.0, True),
        ("end", "/main/go-to", S, 2.0),
        ("var", "where", Pose(2.0, 0.0), 2.0, True),
        ("begin", "/main/double", 2.0),
        ("end", "/main/double", S, 2.0),
        ("var", "d", 4.0, 2.0, True),
        ("end", "/main", S, 2.0),
    ]
    assert summary.result == [2.0, 4.0]
    go_to = rec.began[1]
    assert go_to.task.kind is TaskKind.PLAN and go_to.task.label == "fetch-trip"
    assert dict(go_to.task.args) == {"target": "counter", "margin": 0}
    assert dict(go_to.scope) == {"target": "counter", "margin": 0, "reached": Pose(2.0, 0.0)}  # live view
    nav = rec.began[2]
    assert nav.task.label == "drive" and nav.task.depth == 2 and nav.task.parent_id == go_to.task.id
    assert dict(nav.scope) == {"goal": Pose(2.0, 0.0)}
    assert rec.ended[-1].result == [2.0, 4.0]
    # the task tree keeps each plan call's local variables (its arguments apart)
    by_path = {t.path: t for t in summary.tasks}
    assert dict(by_path["/main"].locals) == {"where": Pose(2.0, 0.0), "d": 4.0}
    assert dict(by_path["/main/go-to"].locals) == {"reached": Pose(2.0, 0.0)}
    assert dict(by_path["/main/double"].locals) == {}
    assert dict(by_path["/main/go-to/navigate"].locals) == {}   # primitives have arguments only


def test_task_locals_keep_a_reassigned_parameter(tmp_path: Path) -> None:
    summary, _ = run(tmp_path, """
        plans:
          main:
            body:
              - sub: {n: 1}
          sub:
            params: [n]
            body:
              - set: {n: "n + 41"}
              - let: {m: n}
        """, ticks=False)
    sub = next(t for t in summary.tasks if t.path == "/main/sub")
    assert dict(sub.args) == {"n": 1} and dict(sub.locals) == {"n": 42, "m": 42}


def test_return_inside_par_ends_plan_and_cancels_branches(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - par:
                  - count: {n: 5}
                  - seq:
                      - beep: null
                      - return: 7
              - beep: null
        """, ticks=False)
    assert rec.task_events() == [
        ("begin", "/main", 0.0),
        ("begin", "/main/par", 0.0),
        ("begin", "/main/count", 0.0),
        ("begin", "/main/seq", 0.0),
        ("begin", "/main/beep", 0.0),
        ("end", "/main/beep", S, 0.1),
        ("end", "/main/seq", S, 0.1),
        ("end", "/main/count", C, 0.1),
        ("end", "/main/par", S, 0.1),
        ("end", "/main", S, 0.1),
    ]
    assert summary.result == 7


def test_fail_with_class_and_default_message(tmp_path: Path) -> None:
    summary, _ = run(tmp_path, """
        plans:
          main:
            body:
              - fail: {class: no-cup}
        """)
    assert summary.failure_class == "no-cup"
    assert "plans.yaml:4" in summary.failure_message


def test_world_failure_classes_propagate(tmp_path: Path) -> None:
    summary, _ = run(tmp_path, """
        plans:
          main:
            body:
              - grip: {object: "'cup'", hand: "'left'"}
        """)
    defaulted, _ = run(tmp_path, """
        plans:
          main:
            body:
              - grip: {object: "'cup'"}
        """)
    assert defaulted.tasks[1].args == {"object": "cup", "hand": "right"}  # the primitive's default
    assert summary.status is RunStatus.FAILED
    assert summary.failure_class == "grip-out-of-reach"
    assert summary.tasks[1].args == {"object": "cup", "hand": "left"}
    assert summary.sim_time == 0.0 and summary.ticks == 0


def test_expression_error_at_run_time_names_file_and_line(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - let: {zero: 0}
              - beep: null
              - let: {x: "1 / zero"}
        """, ticks=False)
    assert rec.task_events()[-2:] == [("end", "/main/let", F, 0.1, "expression-error"),
                                      ("end", "/main", F, 0.1, "expression-error")]
    assert "plans.yaml:6" in summary.failure_message
    assert "ZeroDivisionError" in summary.failure_message


def test_bad_primitive_argument_fails_the_call_task(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - navigate: {goal: "place_pose('nowhere')"}
        """, ticks=False)
    assert rec.task_events() == [
        ("begin", "/main", 0.0),
        ("begin", "/main/navigate", 0.0),
        ("end", "/main/navigate", F, 0.0, "expression-error"),
        ("end", "/main", F, 0.0, "expression-error"),
    ]
    assert "unknown place 'nowhere'" in summary.failure_message
    assert "plans.yaml:4" in summary.failure_message


class NoModel(EvaluationError):
    failure_class = "no-model"


def test_function_error_with_failure_class(tmp_path: Path) -> None:
    def predict(a: object) -> float:
        raise NoModel("no model trained for nav-time")

    world = ToyWorld()
    lib = load_library_with(tmp_path, world, """
        plans:
          main:
            body:
              - call: "predicted_time(1)"
                bind: p
        """, functions=["predicted_time"])
    summary = Interpreter(lib, world, functions={"predicted_time": Function(predict, 1, 1)}).run("main")
    assert summary.failure_class == "no-model"
    assert "no model trained" in summary.failure_message
    assert summary.tasks[1].kind is TaskKind.CALL and summary.tasks[1].status is TaskStatus.FAILED


def load_library_with(tmp_path: Path, world: ToyWorld, text: str, functions: list[str]) -> PlanLibrary:
    return load_library(write(tmp_path, text), primitives=world.primitives(),
                        functions=[*world.functions().keys(), *functions])


def test_call_of_a_world_function_binds_its_value(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - call: "programmed_navigation_time(fluent('robot'), place_pose('table'))"
                bind: eta
              - return: "round(eta, 3)"
        """, ticks=False)
    assert summary.result == pytest.approx(3.606)
    assert rec.task_events()[1:3] == [("begin", "/main/call", 0.0), ("end", "/main/call", S, 0.0)]


class Exploding(PlanListener):
    def __init__(self) -> None:
        self.calls = 0

    def on_task_begin(self, event: object) -> None:
        self.calls += 1
        if self.calls == 2:
            raise RuntimeError("boom")


def test_a_raising_listener_is_detached_and_the_plan_goes_on(tmp_path: Path) -> None:
    world = ToyWorld()
    lib = load(write(tmp_path, """
        plans:
          main:
            body:
              - beep: null
              - beep: null
              - beep: null
        """), world)
    bad, good = Exploding(), Recorder(ticks=False)
    summary = Interpreter(lib, world, listeners=[bad, good]).run("main")
    assert summary.status is RunStatus.SUCCEEDED
    assert bad.calls == 2  # not called again after it raised
    assert len(summary.listener_errors) == 1
    assert "Exploding.on_task_begin raised RuntimeError: boom" in summary.listener_errors[0]
    assert len([e for e in good.events if e[0] == "begin"]) == 4  # the other listener saw all
    assert good.summaries[0].listener_errors == summary.listener_errors


def test_hooks_only_go_to_listeners_that_override_them(tmp_path: Path) -> None:
    class EndsOnly(PlanListener):
        def __init__(self) -> None:
            self.n = 0

        def on_task_end(self, event: object) -> None:
            self.n += 1

    world = ToyWorld()
    lib = load(write(tmp_path, "plans:\n  main:\n    body:\n      - count: {n: 3}\n"), world)
    ends = EndsOnly()
    interp = Interpreter(lib, world, listeners=[ends])
    summary = interp.run("main")
    assert ends.n == 2 and summary.ticks == 3
    assert interp._h_tick == () and interp._h_begin == () and len(interp._h_end) == 1


RANDOM = """
    plans:
      main:
        body:
          - let: {a: "uniform(0, 10)", b: "randint(1, 6)", c: "choice(['x', 'y', 'z'])"}
          - wait: "uniform(0, 1)"
          - return: "[a, b, c, time()]"
    """


def test_runs_are_deterministic_for_a_seed(tmp_path: Path) -> None:
    s1, r1 = run(tmp_path, RANDOM, seed=7)
    s2, r2 = run(tmp_path, RANDOM, seed=7)
    s3, _ = run(tmp_path, RANDOM, seed=8)
    assert s1.result == s2.result and r1.events == r2.events
    assert s1.tasks == s2.tasks
    assert s1.result != s3.result
    assert s1.info.seed == 7


def test_timeout_aborts_the_run(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - par:
                  - count: {n: 100}
                  - wait-for: "false"
        """, ticks=False, max_sim_time=1.0)
    assert summary.status is RunStatus.FAILED and summary.failure_class == "timeout"
    assert summary.ticks == 11
    assert rec.task_events()[-4:] == [
        ("end", "/main/count", C, 1.1, "timeout"),
        ("end", "/main/wait-for", C, 1.1, "timeout"),
        ("end", "/main/par", C, 1.1, "timeout"),
        ("end", "/main", C, 1.1, "timeout"),
    ]


def test_a_loop_that_never_waits_hits_the_task_limit(tmp_path: Path) -> None:
    summary, _ = run(tmp_path, """
        plans:
          main:
            body:
              - let: {i: 0}
              - loop:
                  while: "true"
                  body:
                    - set: {i: i + 1}
        """, ticks=False, max_tasks=500)
    assert summary.status is RunStatus.FAILED and summary.failure_class == "task-limit"
    assert len(summary.tasks) == 500
    assert all(r.status is not TaskStatus.RUNNING for r in summary.tasks)


def test_bounded_recursion(tmp_path: Path) -> None:
    text = """
        plans:
          down:
            params: [n]
            body:
              - if:
                  cond: n > 0
                  then:
                    - down: {n: n - 1}
                      bind: r
                    - return: r + 1
              - return: 0
        """
    summary, _ = run(tmp_path, text, args={"n": 10})
    assert summary.status is RunStatus.SUCCEEDED and summary.result == 10
    deep, _ = run(tmp_path, text, args={"n": 100})
    assert deep.status is RunStatus.FAILED and deep.failure_class == "recursion-limit"


def test_run_arguments_are_checked(tmp_path: Path) -> None:
    world = ToyWorld()
    lib = load(write(tmp_path, "plans:\n  p:\n    params: [x]\n    body:\n      - beep: null\n"), world)
    interp = Interpreter(lib, world)
    with pytest.raises(SpecError, match="needs argument"):
        interp.run("p")
    with pytest.raises(SpecError, match="no parameter"):
        interp.run("p", {"x": 1, "y": 2})
    with pytest.raises(SpecError, match=r"unknown plan 'q' \(known plans: p\)"):
        interp.run("q")
    assert interp.run("p", {"x": 1}).status is RunStatus.SUCCEEDED


def test_cancelled_plan_inside_pursue_ends_children_first(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - pursue:
                  - patrol: null
                  - wait: 0.15
          patrol:
            body:
              - loop:
                  times: 10
                  body:
                    - navigate: {goal: "make_pose(1, 0)"}
        """, ticks=False)
    assert rec.task_events() == [
        ("begin", "/main", 0.0),
        ("begin", "/main/pursue", 0.0),
        ("begin", "/main/patrol", 0.0),
        ("begin", "/main/patrol/loop", 0.0),
        ("begin", "/main/patrol/navigate", 0.0),
        ("begin", "/main/wait", 0.0),
        ("end", "/main/wait", S, 0.2),
        ("end", "/main/patrol/navigate", C, 0.2),
        ("end", "/main/patrol/loop", C, 0.2),
        ("end", "/main/patrol", C, 0.2),
        ("end", "/main/pursue", S, 0.2),
        ("end", "/main", S, 0.2),
    ]
    patrol = rec.ended[3]
    assert patrol.task.name == "patrol" and patrol.failure_class is None
    assert summary.status is RunStatus.SUCCEEDED


def test_scopes_and_variable_owners(tmp_path: Path) -> None:
    events: list[object] = []

    class Scopes(PlanListener):
        def on_task_end(self, event):  # type: ignore[no-untyped-def]
            events.append((event.task.name, dict(event.scope)))

        def on_variable(self, event):  # type: ignore[no-untyped-def]
            events.append(("var", event.task.name, event.task.kind, event.name))

    world = ToyWorld()
    lib = load(write(tmp_path, """
        plans:
          main:
            body:
              - sub: {a: 1}
          sub:
            params: [a]
            body:
              - let: {b: a + 1}
              - count: {n: b}
        """), world)
    Interpreter(lib, world, listeners=[Scopes()]).run("main")
    assert events == [
        ("var", "sub", TaskKind.PLAN, "b"),
        ("let", {"a": 1, "b": 2}),
        ("count", {"n": 2}),
        ("sub", {"a": 1, "b": 2}),
        ("main", {}),
    ]


class BrokenWorld(ToyWorld):
    """A toy world whose simulation raises on the third tick (fault injection)."""

    def step(self) -> None:
        super().step()
        if self._ticks == 3:
            raise RuntimeError("physics exploded")


def test_an_exception_in_the_world_ends_the_run_as_error(tmp_path: Path) -> None:
    summary, rec = run(tmp_path, """
        plans:
          main:
            body:
              - par:
                  - count: {n: 10}
                  - count: {n: 10}
        """, world=BrokenWorld(), ticks=False)
    assert summary.status is RunStatus.ERROR
    assert summary.failure_message == "RuntimeError: physics exploded"
    assert [e for e in rec.task_events() if e[0] == "end"] == [
        ("end", "/main/count", C, 0.3, "internal-error"),
        ("end", "/main/count", C, 0.3, "internal-error"),
        ("end", "/main/par", C, 0.3, "internal-error"),
        ("end", "/main", C, 0.3, "internal-error"),
    ]
