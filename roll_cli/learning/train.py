"""Training: abstract rows -> a fitted estimator and cross-validated metrics."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from enum import StrEnum
from typing import Any

from roll_cli.core.errors import LearningError
from roll_cli.learning.models import make_learner
from roll_cli.learning.problem import LearningProblem

#: One training row: (source experience id, features, collection time).
TrainingRow = tuple[int, Mapping[str, Any], "datetime | None"]


class TaskKind(StrEnum):
    """What the learner does."""

    REGRESSION = "regression"
    CLASSIFICATION = "classification"


@dataclass(frozen=True, slots=True)
class TrainedModel:
    """The outcome of :func:`train`.

    Attributes:
        estimator: The estimator fitted on all usable rows.
        kind: Regression or classification.
        metrics: Cross-validated metrics: ``mae`` and ``rmse`` (regression) or
            ``accuracy`` (classification), plus ``folds``.
        n_rows: Training rows used.
        n_dropped: Rows dropped because a feature or the target was missing.
        trained_on: Source experience ids of the rows used.
        classes: The classes of a classifier.
    """

    estimator: Any
    kind: TaskKind
    metrics: dict[str, float]
    n_rows: int
    n_dropped: int
    trained_on: tuple[int, ...]
    classes: tuple[Any, ...] = field(default_factory=tuple)


def _number(v: Any, name: str, sid: int) -> float:
    if isinstance(v, bool):
        return 1.0 if v else 0.0
    if isinstance(v, int | float):
        return float(v)
    raise LearningError(f"feature {name!r} of experience {sid} is {v!r} ({type(v).__name__}); learning "
                        "features must be numbers or truth values: compute a number in the abstraction")


def feature_vector(features: Mapping[str, Any], names: Sequence[str], sid: int = 0) -> list[float]:
    """The numeric vector of a feature mapping, in ``names`` order.

    Raises:
        LearningError: a value is not a number or truth value.
    """
    return [_number(features[n], n, sid) for n in names]


def recency_weights(times: Sequence[datetime | None], half_life: float) -> list[float]:
    """Weights ``0.5 ** (age / half_life)``, ages in seconds relative to the newest row;
    rows without a collection time weigh 1."""
    known = [t for t in times if t is not None]
    if not known:
        return [1.0] * len(times)
    newest = max(known)
    return [1.0 if t is None else 0.5 ** (max((newest - t).total_seconds(), 0.0) / half_life) for t in times]


def train(problem: LearningProblem, rows: Sequence[TrainingRow]) -> TrainedModel:
    """Fit the problem's learner on abstract rows and cross-validate it.

    Raises:
        LearningError: fewer usable rows than ``min-rows``, a single class for a
            classifier, non-numeric features, or a learner that cannot take sample weights
            when recency weighting is asked for.
    """
    import numpy as np
    from sklearn.base import is_classifier

    spec = problem.spec
    names = spec.features
    est = make_learner(spec.learner, spec.learner_params, file=spec.file, line=spec.line("learner"))
    classifier = is_classifier(est)
    X: list[list[float]] = []
    y: list[Any] = []
    ids: list[int] = []
    times: list[datetime | None] = []
    dropped = 0
    for sid, feats, at in rows:
        vals = [feats.get(n) for n in names]
        target = feats.get(spec.target)
        if any(v is None for v in vals) or target is None:
            dropped += 1
            continue
        X.append([_number(v, n, sid) for v, n in zip(vals, names, strict=True)])
        if classifier:
            y.append(target)
        else:
            y.append(_number(target, spec.target, sid))
        ids.append(sid)
        times.append(at)
    n = len(X)
    if n < spec.min_rows:
        missing = f", {dropped} more had a missing feature or target" if dropped else ""
        raise LearningError(
            f"learning problem {spec.name!r} needs at least {spec.min_rows} training rows of experience "
            f"{problem.experience!r} but has {n}{missing}; collect more experience (roll collect) and run "
            "roll abstract, or lower min-rows", file=spec.file, line=spec.line("min-rows") or spec.line("name"))
    Xa = np.asarray(X, dtype=float)
    ya = np.asarray(y) if classifier else np.asarray(y, dtype=float)
    classes: tuple[Any, ...] = ()
    if classifier:
        uniq = sorted(set(y), key=repr)
        if len(uniq) < 2:
            raise LearningError(f"learning problem {spec.name!r}: every training row has target {uniq[0]!r}; "
                                "a classifier needs at least two classes", file=spec.file, line=spec.line("target"))
    weights = recency_weights(times, spec.half_life) if spec.half_life else None
    fit_kw: dict[str, Any] = {}
    if weights is not None:
        import inspect

        if "sample_weight" not in inspect.signature(est.fit).parameters:
            raise LearningError(f"learner {spec.learner} cannot weight samples, so recency weighting "
                                "cannot be used with it", file=spec.file, line=spec.line("recency"))
        fit_kw["sample_weight"] = np.asarray(weights)
    metrics = _cross_validate(est, Xa, ya, weights, classifier, spec.cv_folds, spec.learner, spec.file,
                              spec.line("learner"))
    try:
        est.fit(Xa, ya, **fit_kw)
    except Exception as exc:  # the estimator's own checks (too few rows for its parameters, ...)
        raise _estimator_failed(spec.learner, "fitting on all rows", n, exc, spec.file, spec.line("learner")) from None
    if classifier:
        classes = tuple(c.item() if hasattr(c, "item") else c for c in est.classes_)
    return TrainedModel(est, TaskKind.CLASSIFICATION if classifier else TaskKind.REGRESSION, metrics, n,
                        dropped, tuple(ids), classes)


def _estimator_failed(learner: str, during: str, n: int, exc: Exception, file: str | None,
                      line: int | None) -> LearningError:
    """The user error for an exception the estimator raised (its parameters do not fit
    the data, e.g. more neighbours than rows)."""
    msg = str(exc) or type(exc).__name__
    return LearningError(f"learner {learner} failed while {during} ({n} rows): {type(exc).__name__}: {msg}; "
                         "change the learner's params or collect more experience", file=file, line=line)


def _cross_validate(est: Any, X: Any, y: Any, weights: list[float] | None, classifier: bool,
                    folds: int, learner: str = "the learner", file: str | None = None,
                    line: int | None = None) -> dict[str, float]:
    """k-fold cross-validated metrics of ``est`` on ``X``/``y``.

    Raises:
        LearningError: the estimator raised while splitting, fitting or predicting.
    """
    import numpy as np
    from sklearn.base import clone
    from sklearn.model_selection import KFold, StratifiedKFold

    n = len(X)
    k = max(2, min(folds, n))
    splitter: Any = KFold(n_splits=k, shuffle=True, random_state=0)
    if classifier:
        _, counts = np.unique(y, return_counts=True)
        if counts.min() >= k:
            splitter = StratifiedKFold(n_splits=k, shuffle=True, random_state=0)
    w = np.asarray(weights) if weights is not None else None
    pred = np.empty(n, dtype=object if classifier else float)
    try:
        for train_idx, test_idx in splitter.split(X, y):
            m = clone(est)
            kw = {"sample_weight": w[train_idx]} if w is not None else {}
            m.fit(X[train_idx], y[train_idx], **kw)
            pred[test_idx] = m.predict(X[test_idx])
    except Exception as exc:  # anything the estimator raises is about its params and the data
        raise _estimator_failed(learner, f"{k}-fold cross-validation", n, exc, file, line) from None
    if classifier:
        acc = float(np.mean([p == t for p, t in zip(pred, y, strict=True)]))
        return {"accuracy": acc, "folds": float(k)}
    err = pred.astype(float) - y
    return {"mae": float(np.mean(np.abs(err))), "rmse": float(math.sqrt(np.mean(err ** 2))), "folds": float(k)}
