"""Training: abstract rows -> a fitted estimator and cross-validated metrics.

With a fit budget, the learner trains (cross-validation and the final fit) in a child
process that is killed when the budget is spent: a thread cannot be stopped, and a
learner's settings (``n_estimators: 100000000``) can make it run for ever. The child is
forked where that is safe (Linux: it inherits the imported scikit-learn, ~20 ms instead
of ~3 s of a fresh interpreter), limits OpenMP to one thread (GNU OpenMP hangs in a
forked child of a process that used it), and hands back skops bytes, which the parent
loads with the trusted loader of use time: the fitted model never crosses as a pickle.
"""

from __future__ import annotations

import math
import os
import sys
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from enum import StrEnum
from typing import Any

from roll_cli.core.errors import LearningError
from roll_cli.learning.models import dump_model, load_dumped, make_learner, resolve_learner
from roll_cli.learning.problem import LearningProblem

#: Seconds a killed training child gets to go before the parent stops waiting for it.
_REAP_S = 5.0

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
        blob: The estimator's skops bytes, already loaded back with the trusted loader
            (training in a child process makes them); ``None`` when trained in-process.
    """

    estimator: Any
    kind: TaskKind
    metrics: dict[str, float]
    n_rows: int
    n_dropped: int
    trained_on: tuple[int, ...]
    classes: tuple[Any, ...] = field(default_factory=tuple)
    blob: bytes | None = None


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


def train(problem: LearningProblem, rows: Sequence[TrainingRow], *, fit_budget: float | None = None) -> TrainedModel:
    """Fit the problem's learner on abstract rows and cross-validate it.

    Args:
        problem: The learning problem.
        rows: Its training rows.
        fit_budget: Seconds the cross-validation and the final fit may take together;
            they then run in a child process that is killed at the budget (see the
            module docstring). ``None``: in this process, without a bound.

    Raises:
        LearningError: fewer usable rows than ``min-rows``, a single class for a
            classifier, non-numeric features, a learner that cannot take sample weights
            when recency weighting is asked for, a learner that fails on the data, or
            (with ``fit_budget``) one that did not finish within it.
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
    if weights is not None:
        import inspect

        if "sample_weight" not in inspect.signature(est.fit).parameters:
            raise LearningError(f"learner {spec.learner} cannot weight samples, so recency weighting "
                                "cannot be used with it", file=spec.file, line=spec.line("recency"))
    blob: bytes | None = None
    if fit_budget is None:
        est, metrics = _fit(est, Xa, ya, weights, classifier, spec.cv_folds, spec.learner, spec.file,
                            spec.line("learner"))
    else:
        line = spec.line("learner.fit-budget") or spec.line("learner")
        blob, metrics = _fit_in_child(spec.learner, dict(spec.learner_params), Xa, ya, weights, classifier,
                                      spec.cv_folds, fit_budget, spec.file, line)
        est = load_dumped(blob, resolve_learner(spec.learner), learner=spec.learner, file=spec.file, line=line)
    if classifier:
        classes = tuple(c.item() if hasattr(c, "item") else c for c in est.classes_)
    return TrainedModel(est, TaskKind.CLASSIFICATION if classifier else TaskKind.REGRESSION, metrics, n,
                        dropped, tuple(ids), classes, blob)


def _fit(est: Any, X: Any, y: Any, weights: list[float] | None, classifier: bool, folds: int, learner: str,
         file: str | None, line: int | None) -> tuple[Any, dict[str, float]]:
    """Cross-validate ``est``, then fit it on all rows: (the fitted estimator, metrics)."""
    import numpy as np

    metrics = _cross_validate(est, X, y, weights, classifier, folds, learner, file, line)
    fit_kw = {"sample_weight": np.asarray(weights)} if weights is not None else {}
    try:
        est.fit(X, y, **fit_kw)
    except Exception as exc:  # the estimator's own checks (too few rows for its parameters, ...)
        raise _estimator_failed(learner, "fitting on all rows", len(X), exc, file, line) from None
    return est, metrics


def _start_method() -> str:
    """``fork`` on Linux (cheap, and safe with the OpenMP limit of the child), else
    ``spawn`` (macOS system libraries are not fork-safe)."""
    return "fork" if sys.platform.startswith("linux") else "spawn"


def _child(conn: Any, budget: float, learner: str, params: dict[str, Any], X: Any, y: Any,
           weights: list[float] | None, classifier: bool, folds: int, file: str | None, line: int | None) -> None:
    """The training child: fit, send ``("ok", skops bytes, metrics)``, a user error
    ``("error", message)`` or a bug ``("bug", traceback)``."""
    try:
        if hasattr(os, "fork"):  # a backstop should the parent die: SIGALRM's default ends the child
            import signal

            signal.signal(signal.SIGALRM, signal.SIG_DFL)
            signal.alarm(max(1, math.ceil(budget + _REAP_S)))
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="openmp"):
            est, metrics = _fit(make_learner(learner, params, file=file, line=line), X, y, weights, classifier,
                                folds, learner, file, line)
        conn.send(("ok", dump_model(est), metrics))
    except LearningError as exc:
        conn.send(("error", exc.message))
    except BaseException:  # a bug: the parent shows it as one
        conn.send(("bug", traceback.format_exc()))
    finally:
        conn.close()


def _fit_in_child(learner: str, params: dict[str, Any], X: Any, y: Any, weights: list[float] | None,
                  classifier: bool, folds: int, budget: float, file: str | None,
                  line: int | None) -> tuple[bytes, dict[str, float]]:
    """:func:`_fit` in a child process killed after ``budget`` seconds: (skops bytes,
    metrics).

    Raises:
        LearningError: the learner failed, did not finish within ``budget``, or its
            process died (e.g. out of memory).
    """
    import multiprocessing as mp

    # what both sides use is imported before the fork, once: the child inherits it
    import sklearn.model_selection  # noqa: F401
    import skops.io  # noqa: F401

    ctx = mp.get_context(_start_method())
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(send, budget, learner, params, X, y, weights, classifier, folds, file,
                                            line), daemon=True, name="roll-learn-fit")
    proc.start()
    send.close()
    try:
        if not recv.poll(budget):
            k = max(2, min(folds, len(X)))
            raise LearningError(
                f"learner {learner} did not finish training within its fit budget of {budget:g} s ({k}-fold "
                f"cross-validation and the final fit on {len(X)} rows); it was stopped and no model was stored: "
                "choose smaller learner params (e.g. n_estimators), or raise learner.fit-budget in the spec "
                "or --fit-budget", file=file, line=line)
        try:
            msg = recv.recv()
        except (EOFError, OSError):
            proc.join(_REAP_S)
            raise LearningError(f"learner {learner} stopped while training without a result (its process ended "
                                f"with {_ended(proc.exitcode)}, e.g. out of memory); no model was stored: choose "
                                "smaller learner params", file=file, line=line) from None
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(_REAP_S)
        recv.close()
    if msg[0] == "ok":
        return msg[1], msg[2]
    if msg[0] == "error":
        raise LearningError(msg[1], file=file, line=line)
    raise RuntimeError(f"training failed in its child process:\n{msg[1]}")


def _ended(code: int | None) -> str:
    if code is None:
        return "no exit code"
    if code < 0:
        import signal

        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"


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
