"""Learned functions: input conversion, newest model per call, fallback, no-model."""

from __future__ import annotations

import pytest

from roll_cli.core.enums import FailureClass
from roll_cli.core.errors import EvaluationError, SpecError
from roll_cli.core.geometry import Pose, distance
from roll_cli.expr import STDLIB, ExprEnv, Function, compile_expr
from roll_cli.learning import NoModelError, dump_model, learned_functions, predict_args, predict_rows, train
from tests.abstraction.factories import random_navs, true_nav_time
from tests.learning.helpers import nav_problem, rows_of, training_rows


class DictModels:
    """A ModelSource over a dict: the protocol's simplest real implementation (the
    store-backed one is tested in tests/stages)."""

    def __init__(self) -> None:
        self.models: dict[str, list[tuple[str, bytes]]] = {}
        self.loads = 0

    def add(self, name: str, spec_hash: str, blob: bytes) -> int:
        self.models.setdefault(name, []).append((spec_hash, blob))
        return len(self.models[name])

    def latest_version(self, name: str, spec_hash: str) -> int | None:
        for v in range(len(self.models.get(name, [])), 0, -1):
            if self.models[name][v - 1][0] == spec_hash:
                return v
        return None

    def blob(self, name: str, version: int) -> bytes:
        self.loads += 1
        return self.models[name][version - 1][1]


def _programmed(start, goal) -> float:
    return 2.0 + distance(start, goal) / 0.5


FALLBACKS = {"programmed": Function(_programmed, 2, 2)}


def test_fallback_then_model_then_newer_model(tmp_path) -> None:
    problem, a = nav_problem(tmp_path)
    src = DictModels()
    fns = learned_functions([problem], src, FALLBACKS)
    env = ExprEnv(functions={**STDLIB, **fns}, names=frozenset({"s", "g", "c"}))
    expr = compile_expr("nav_time(s, g, c)", env)
    s, g = Pose(0, 0, 0, 0), Pose(3, 0, 0, 0)
    ctx = {"s": s, "g": g, "c": False}
    impl = fns["nav_time"].fn

    assert expr(ctx) == pytest.approx(_programmed(s, g))  # no model yet: the fallback
    assert impl.last_version is None

    few = train(problem, training_rows(a, random_navs(12, seed=5)))
    src.add(problem.name, problem.code_hash, dump_model(few.estimator))
    v1 = expr(ctx)
    assert impl.last_version == 1 and v1 == pytest.approx(few.estimator.predict([[3.0, 0.0, 0.0]])[0])
    expr(ctx)
    assert src.loads == 1  # a version is deserialized once

    many = train(problem, training_rows(a, random_navs(300, seed=6)))
    src.add(problem.name, problem.code_hash, dump_model(many.estimator))
    v2 = expr(ctx)  # picked up on the next call, no restart
    assert impl.last_version == 2 and src.loads == 2
    assert abs(v2 - true_nav_time(s, g, False)) < abs(v1 - true_nav_time(s, g, False)) + 0.5
    # models trained for another version of the problem are never used
    src.add(problem.name, "other-version", b"junk")
    assert expr(ctx) == v2 and impl.last_version == 2


def test_no_model_and_no_fallback_fails_with_no_model(tmp_path) -> None:
    from tests.abstraction.factories import NAV_LEARNING

    problem, _ = nav_problem(tmp_path, NAV_LEARNING.replace('  fallback: "programmed(start, goal)"\n', ""))
    fn = learned_functions([problem], DictModels(), {})["nav_time"]
    with pytest.raises(NoModelError) as e:
        fn.fn(None, Pose(0, 0), Pose(1, 1), False)
    assert isinstance(e.value, EvaluationError) and e.value.failure_class == FailureClass.NO_MODEL.value


def test_refused_model_is_a_no_model_failure(tmp_path) -> None:
    problem, a = nav_problem(tmp_path)
    src = DictModels()
    src.add(problem.name, problem.code_hash, b"\x80\x04 a pickle, say")
    fn = learned_functions([problem], src, FALLBACKS)["nav_time"]
    with pytest.raises(NoModelError, match="refused"):
        fn.fn(None, Pose(0, 0), Pose(1, 1), False)
    with pytest.raises(NoModelError, match="refused"):  # remembered: the blob is not read again
        fn.fn(None, Pose(0, 0), Pose(1, 1), False)
    assert src.loads == 1
    # a newer, good version is used at once
    few = train(problem, training_rows(a, random_navs(12, seed=5)))
    src.add(problem.name, problem.code_hash, dump_model(few.estimator))
    assert isinstance(fn.fn(None, Pose(0, 0), Pose(1, 1), False), float)
    assert fn.fn.last_version == 2 and src.loads == 2


def test_bad_fallbacks(tmp_path) -> None:
    from tests.abstraction.factories import NAV_LEARNING

    problem, _ = nav_problem(tmp_path)
    with pytest.raises(SpecError, match="programmed"):
        learned_functions([problem], DictModels(), {})
    p2, _ = nav_problem(tmp_path, NAV_LEARNING.replace('"programmed(start, goal)"', "programmed"))
    with pytest.raises(SpecError, match=r"takes 2 argument"):
        learned_functions([p2], DictModels(), FALLBACKS)  # a bare name is called with all 3 params
    with pytest.raises(SpecError, match="two learning problems"):
        learned_functions([problem, problem], DictModels(), FALLBACKS)


def test_predict_rows_batch_conversion(tmp_path) -> None:
    problem, a = nav_problem(tmp_path)
    model = train(problem, training_rows(a, random_navs(100, seed=7))).estimator
    test = random_navs(5, seed=8, key0=500)
    batch = predict_rows(problem, model, [r.columns for r in rows_of(test)])
    singles = predict_args(problem, model, [{"start": e.value("start", "begin"), "goal": e.value("goal", "begin"),
                                             "carrying": e.value("carrying", "begin")} for e in test])
    assert len(batch) == 5 and batch == pytest.approx(singles)
    assert predict_rows(problem, model, []) == []
    with pytest.raises(EvaluationError, match="no column"):
        predict_rows(problem, model, [{"start@begin": Pose(0, 0)}])


def test_fallbacks_bound_later(tmp_path) -> None:
    from roll_cli.learning import bind_fallbacks

    problem, _ = nav_problem(tmp_path)
    fns = learned_functions([problem], DictModels(), None)
    args = (None, Pose(0, 0), Pose(1, 0), False)
    with pytest.raises(NoModelError, match="never bound"):
        fns["nav_time"].fn(*args)
    bind_fallbacks({**fns, "other": FALLBACKS["programmed"]}, FALLBACKS)
    assert fns["nav_time"].fn(*args) == pytest.approx(4.0)
    with pytest.raises(SpecError, match="programmed"):
        bind_fallbacks(fns, {})
