"""The decision trees' one-sample fast path gives exactly the checked ``predict``'s
answers; what the check would treat specially goes the checked way."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roll_cli.learning import ChangeTokenSource, train
from roll_cli.learning.functions import _SLOW, _fast_predictor
from tests.abstraction.factories import random_navs
from tests.learning.helpers import nav_problem, training_rows
from tests.learning.test_warm_call import TokenModels


def test_token_models_is_a_change_token_source() -> None:
    assert isinstance(TokenModels(), ChangeTokenSource)


@pytest.mark.parametrize("output", ["value", "class", "probability"])
def test_the_trees_fast_path_answers_exactly_as_predict(tmp_path, output: str) -> None:
    from tests.abstraction.factories import NAV_LEARNING

    text = NAV_LEARNING
    if output != "value":
        text = (text.replace("sklearn.tree.DecisionTreeRegressor", "sklearn.tree.DecisionTreeClassifier")
                .replace("target: duration", "target: carrying").replace("[distance, turn, carrying]",
                                                                         "[distance, turn]")
                + ("  output: probability\n" if output == "probability" else ""))
    problem, a = nav_problem(tmp_path, text)
    est = train(problem, training_rows(a, random_navs(200, seed=3))).estimator
    fast = _fast_predictor(problem, est)
    assert fast is not None
    rng = np.random.default_rng(0)
    n = len(problem.spec.features)
    for x in [*rng.normal(0, 4, (300, n)).tolist(), [1e-40] * n, [3.4e38] * n]:
        want = est.predict_proba(np.asarray([x]))[:, -1][0] if output == "probability" else est.predict(
            np.asarray([x]))[0]
        got = fast([x])
        assert got == want.item() and type(got) is type(want.item())
    # what the check would refuse (or treat specially) goes the checked way
    for bad in ([math.nan] * n, [math.inf] * n, [1e39] * n):
        assert fast([bad]) is _SLOW


def test_other_learners_have_no_fast_path(tmp_path) -> None:
    from tests.abstraction.factories import NAV_LEARNING

    problem, a = nav_problem(tmp_path, NAV_LEARNING.replace(
        "{class: sklearn.tree.DecisionTreeRegressor, params: {random_state: 0, min_samples_leaf: 2}}",
        "{class: sklearn.neighbors.KNeighborsRegressor, params: {n_neighbors: 3}}"))
    est = train(problem, training_rows(a, random_navs(60, seed=3))).estimator
    assert _fast_predictor(problem, est) is None
