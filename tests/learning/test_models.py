"""Learners by import path and skops models with an explicit trusted-type check."""

from __future__ import annotations

import fractions

import numpy as np
import pytest

from roll_cli.core.errors import SpecError
from roll_cli.learning import ModelRefused, dump_model, load_model, make_learner


def _fitted(path: str = "sklearn.tree.DecisionTreeRegressor", **params):
    est = make_learner(path, params)
    rng = np.random.default_rng(0)
    X = rng.random((30, 3))
    y = X[:, 0] > 0.5 if "Classifier" in path else X[:, 0] * 3
    return est.fit(X, y), X


def test_round_trip_predicts_the_same() -> None:
    est, X = _fitted(max_depth=3)
    back = load_model(dump_model(est), "sklearn.tree._classes.DecisionTreeRegressor")
    assert np.allclose(back.predict(X), est.predict(X))
    forest, X = _fitted("sklearn.ensemble.RandomForestRegressor", n_estimators=3, random_state=0)
    assert np.allclose(load_model(dump_model(forest), type(forest)).predict(X), forest.predict(X))


def test_refuses_non_skops_and_untrusted_types() -> None:
    import pickle

    est, _ = _fitted()
    with pytest.raises(ModelRefused, match="not a skops archive"):
        load_model(pickle.dumps(est), type(est))  # noqa: S301 - the point is that it is refused
    with pytest.raises(ModelRefused, match="not a skops archive"):
        load_model(b"PK\x03\x04 not really a zip", type(est))
    est.extra_ = fractions.Fraction(1, 3)
    with pytest.raises(ModelRefused, match="untrusted types: fractions.Fraction"):
        load_model(dump_model(est), type(est))
    clf, _ = _fitted("sklearn.tree.DecisionTreeClassifier")
    with pytest.raises(ModelRefused, match="expected a sklearn.tree._classes.DecisionTreeRegressor"):
        load_model(dump_model(clf), "sklearn.tree._classes.DecisionTreeRegressor")


@pytest.mark.parametrize("path, msg", [
    ("os.system", "not allowed"),
    ("sklearn.nothere.Tree", "no module"),
    ("sklearn.tree.export_text", "not a scikit-learn estimator"),
    ("sklearn.tree._classes.DecisionTreeRegressor", "private"),
])
def test_learner_paths_are_restricted(path: str, msg: str) -> None:
    with pytest.raises(SpecError, match=msg):
        make_learner(path, {}, file="x.yaml", line=3)


def test_bad_learner_params() -> None:
    with pytest.raises(SpecError, match="bad parameters"):
        make_learner("sklearn.tree.DecisionTreeRegressor", {"max_depht": 3})
    with pytest.raises(SpecError, match="bad parameters"):
        make_learner("sklearn.tree.DecisionTreeRegressor", {"max_depth": -3})
