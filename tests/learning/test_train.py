"""Training: metrics, too little data, classes, weights."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from roll_cli.core.errors import LearningError
from roll_cli.learning import TaskKind, recency_weights, train
from tests.abstraction.factories import NAV_LEARNING, random_navs
from tests.learning.helpers import nav_problem, training_rows


def test_regression_tree_learns_navigation_time(tmp_path) -> None:
    problem, a = nav_problem(tmp_path)
    model = train(problem, training_rows(a, random_navs(120, seed=1)))
    assert model.kind is TaskKind.REGRESSION and model.n_rows == 120 and len(model.trained_on) == 120
    assert set(model.metrics) == {"mae", "rmse", "folds"} and model.metrics["folds"] == 5
    # the target spans several seconds; a tree on distance/turn/carrying predicts it well
    assert model.metrics["mae"] < 1.5 and model.metrics["rmse"] >= model.metrics["mae"]


def test_too_little_data_says_what_is_missing(tmp_path) -> None:
    problem, a = nav_problem(tmp_path)
    rows = training_rows(a, random_navs(6, seed=2))
    rows.append((99, {**rows[0][1], "distance": None}, None))
    with pytest.raises(LearningError, match=r"at least 10 training rows .* has 6, 1 more had a missing") as e:
        train(problem, rows)
    assert e.value.file == problem.spec.file


def test_non_numeric_feature_and_single_class(tmp_path) -> None:
    problem, a = nav_problem(tmp_path)
    rows = training_rows(a, random_navs(12, seed=3))
    bad = [(sid, {**f, "turn": "left"}, at) for sid, f, at in rows]
    with pytest.raises(LearningError, match="numbers or truth values"):
        train(problem, bad)
    clf_text = (NAV_LEARNING.replace("DecisionTreeRegressor", "DecisionTreeClassifier")
                .replace("target: duration", "target: plan"))
    clf, a2 = nav_problem(tmp_path, clf_text)
    with pytest.raises(LearningError, match="two classes"):
        train(clf, training_rows(a2, random_navs(12, seed=3)))


def test_recency_weights_halve_per_half_life() -> None:
    now = datetime(2026, 1, 2, tzinfo=UTC)
    w = recency_weights([now, now - timedelta(hours=1), now - timedelta(hours=2), None], 3600)
    assert w == pytest.approx([1.0, 0.5, 0.25, 1.0])


def test_recency_weighting_trains(tmp_path) -> None:
    weighted = NAV_LEARNING + "  recency: {half-life: 1h}\n"
    problem, a = nav_problem(tmp_path, weighted)
    t0 = datetime(2026, 1, 1, tzinfo=UTC)
    rows = [(sid, f, t0 + timedelta(minutes=i)) for i, (sid, f, _) in enumerate(training_rows(a, random_navs(20, 4)))]
    assert train(problem, rows).n_rows == 20
    knn_text = (weighted.replace("sklearn.tree.DecisionTreeRegressor", "sklearn.neighbors.KNeighborsRegressor")
                .replace("{random_state: 0, min_samples_leaf: 2}", "{n_neighbors: 3}"))
    knn, _ = nav_problem(tmp_path, knn_text)
    with pytest.raises(LearningError, match="cannot weight samples"):
        train(knn, rows)
