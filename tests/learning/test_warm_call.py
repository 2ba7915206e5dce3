"""The warm learned-function call: O(1) in stored versions (the source's change token is
asked, the newest version only when the token moved), exact hot-swap; a source without a
token still works. (The trees' fast path: test_fast_predict.py.)"""

from __future__ import annotations

import pytest

from roll_cli.core.errors import RollError, StoreError
from roll_cli.core.geometry import Pose
from roll_cli.learning import LearnedFunction, NoModelError, dump_model, learned_functions, train
from roll_cli.learning.functions import learned_calls
from tests.abstraction.factories import random_navs
from tests.learning.helpers import nav_problem, training_rows
from tests.learning.test_functions import FALLBACKS, DictModels


class TokenModels(DictModels):
    """DictModels with a change token that moves on every ``add`` (as a store's does on a
    commit), counting how often each question is asked."""

    def __init__(self) -> None:
        super().__init__()
        self.token = 0
        self.tokens_asked = 0
        self.latest_asked = 0
        self.fail: RollError | None = None

    def add(self, name: str, spec_hash: str, blob: bytes) -> int:
        self.token += 1
        return super().add(name, spec_hash, blob)

    def change_token(self) -> int:
        self.tokens_asked += 1
        if self.fail is not None:
            raise self.fail
        return self.token

    def latest_version(self, name: str, spec_hash: str) -> int | None:
        self.latest_asked += 1
        return super().latest_version(name, spec_hash)


S, G = Pose(0, 0, 0, 0), Pose(3, 0, 0, 0)


def _blob(problem, a, n: int, seed: int) -> bytes:  # type: ignore[no-untyped-def]
    return dump_model(train(problem, training_rows(a, random_navs(n, seed=seed))).estimator)


def test_warm_calls_ask_only_the_token_and_new_versions_are_used_at_once(tmp_path) -> None:
    problem, a = nav_problem(tmp_path)
    src = TokenModels()
    fns = learned_functions([problem], src, FALLBACKS)
    f = fns["nav_time"].fn
    assert isinstance(f, LearnedFunction)
    for _ in range(5):
        f(None, S, G, False)  # the fallback, asked once
    assert src.latest_asked == 1 and src.tokens_asked == 5 and f.last_version is None

    for k in range(1, 4):  # many versions: still one token per call, one lookup per new version
        src.add(problem.name, problem.code_hash, _blob(problem, a, 12 + 40 * k, seed=k))
    for _ in range(10):
        f(None, S, G, False)
    assert f.last_version == 3 and src.latest_asked == 2 and src.loads == 1
    assert src.tokens_asked == 15

    src.add(problem.name, problem.code_hash, _blob(problem, a, 300, seed=9))
    f(None, S, G, False)  # the very next call uses the new version
    assert f.last_version == 4 and src.latest_asked == 3 and src.loads == 2
    assert learned_calls(fns) == {("nav_time", problem.name, None): 5, ("nav_time", problem.name, 3): 10,
                                  ("nav_time", problem.name, 4): 1}
    src.add(problem.name, "another-version", b"junk")  # the token moves, the answer stays
    f(None, S, G, False)
    assert f.last_version == 4 and src.latest_asked == 4 and src.loads == 2


def test_a_source_without_a_token_is_asked_on_every_call(tmp_path) -> None:
    problem, a = nav_problem(tmp_path)

    class Counting(DictModels):
        asked = 0

        def latest_version(self, name: str, spec_hash: str) -> int | None:
            Counting.asked += 1
            return super().latest_version(name, spec_hash)

    src = Counting()
    f = learned_functions([problem], src, FALLBACKS)["nav_time"].fn
    src.add(problem.name, problem.code_hash, _blob(problem, a, 40, seed=1))
    for _ in range(4):
        f(None, S, G, False)
    assert Counting.asked == 4 and src.loads == 1 and f.last_version == 1


def test_a_failing_token_is_a_no_model_failure_and_not_remembered(tmp_path) -> None:
    problem, a = nav_problem(tmp_path)
    src = TokenModels()
    f = learned_functions([problem], src, None)["nav_time"].fn
    src.add(problem.name, problem.code_hash, _blob(problem, a, 40, seed=1))
    v = f(None, S, G, False)
    src.fail = StoreError("store x: unreachable")
    with pytest.raises(NoModelError, match="cannot read models of 'nav_time'.*unreachable"):
        f(None, S, G, False)
    src.fail = None
    assert f(None, S, G, False) == v and f.last_version == 1
