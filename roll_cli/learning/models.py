"""Learners by import path (``sklearn.`` only) and models as skops bytes (never pickle).

Loading refuses anything that is not a skops archive and any type outside an explicit
trusted list: the expected estimator class, scikit-learn estimators it may contain (the
trees of a forest), the support types in :data:`TRUSTED_SUPPORT_TYPES`, and plain
builtins and numpy containers.
"""

from __future__ import annotations

import importlib
import io
import json
import re
import zipfile
from collections.abc import Mapping
from typing import Any

from roll_cli.core.errors import LearningError, SpecError

_PATH_RE = re.compile(r"^sklearn(\.[A-Za-z_][A-Za-z0-9_]*)+$")

#: scikit-learn helper types (not estimators) that models may contain.
TRUSTED_SUPPORT_TYPES: frozenset[str] = frozenset({
    "sklearn.tree._tree.Tree",
    "sklearn._loss.loss.HalfSquaredError",
    "sklearn._loss.loss.HalfBinomialLoss",
    "sklearn._loss.loss.HalfMultinomialLoss",
    "sklearn._loss.link.IdentityLink",
    "sklearn._loss.link.LogitLink",
    "sklearn._loss.link.MultinomialLogit",
    "sklearn._loss._loss.CyHalfSquaredError",
    "sklearn._loss._loss.CyHalfBinomialLoss",
    "sklearn._loss._loss.CyHalfMultinomialLoss",
    "sklearn.utils._bunch.Bunch",
    "sklearn._loss.link.Interval",
    "sklearn.neighbors._kd_tree.KDTree",
    "sklearn.neighbors._ball_tree.BallTree",
    "sklearn.metrics._dist_metrics.EuclideanDistance64",
    "sklearn.dummy.DummyRegressor",
    "sklearn.dummy.DummyClassifier",
})
#: Plain types that every model may contain.
TRUSTED_PLAIN_TYPES: frozenset[str] = frozenset({
    "builtins.list", "builtins.dict", "builtins.tuple", "builtins.str", "builtins.int", "builtins.float",
    "builtins.bool", "builtins.NoneType", "builtins.bytes", "builtins.slice", "builtins.type",
    "numpy.ndarray", "numpy.dtype", "numpy.float64", "numpy.float32", "numpy.int64", "numpy.int32",
    "numpy.bool_", "numpy.random._mt19937.MT19937", "numpy.random.mtrand.RandomState",
    "numpy.random.mtrand._rand", "numpy.random._pickle.__randomstate_ctor",
    "numpy.core.multiarray._reconstruct", "numpy._core.multiarray._reconstruct",
})


class ModelRefused(LearningError):
    """A stored model is not a skops archive, or contains types outside the trusted list."""


def resolve_learner(path: str, *, file: str | None = None, line: int | None = None) -> type:
    """The estimator class of an import path; only ``sklearn.`` modules are allowed.

    Raises:
        SpecError: not a ``sklearn.`` path, no such module or class, not an estimator.
    """
    if not _PATH_RE.match(path):
        raise SpecError(f"learner {path!r} is not allowed: learners are scikit-learn estimators "
                        "given as 'sklearn.module.Class'", file=file, line=line)
    module, _, cls_name = path.rpartition(".")
    if cls_name.startswith("_") or any(p.startswith("_") for p in module.split(".")):
        raise SpecError(f"learner {path!r} names a private module or class", file=file, line=line)
    try:
        mod = importlib.import_module(module)
    except ImportError:
        raise SpecError(f"learner {path!r}: no module {module!r}", file=file, line=line) from None
    cls = getattr(mod, cls_name, None)
    from sklearn.base import BaseEstimator

    if not isinstance(cls, type) or not issubclass(cls, BaseEstimator):
        raise SpecError(f"learner {path!r}: {cls_name!r} is not a scikit-learn estimator class in {module}",
                        file=file, line=line)
    if not callable(getattr(cls, "predict", None)):  # a transformer cannot be cross-validated or called
        raise SpecError(f"learner {path!r}: {cls_name!r} does not predict (it has no predict method); "
                        "use a regressor or a classifier", file=file, line=line)
    return cls


def make_learner(path: str, params: Mapping[str, Any], *, file: str | None = None, line: int | None = None) -> Any:
    """A fresh, unfitted estimator with ``params``, checked against the estimator's own
    parameter constraints.

    Raises:
        SpecError: bad path (see :func:`resolve_learner`), unknown or invalid parameters.
    """
    cls = resolve_learner(path, file=file, line=line)
    try:
        est = cls(**dict(params))
        validate = getattr(est, "_validate_params", None)
        if callable(validate):
            validate()
    except (TypeError, ValueError) as exc:
        raise SpecError(f"learner {path!r}: bad parameters: {exc}", file=file, line=line) from None
    return est


def qualified_name(cls: type) -> str:
    """``module.Class`` of a class."""
    return f"{cls.__module__}.{cls.__qualname__}"


def dump_model(estimator: Any) -> bytes:
    """Serialize a fitted estimator with skops."""
    import skops.io as sio

    return sio.dumps(estimator)


def dump_loadable(estimator: Any, expected: type | str, *, learner: str | None = None, file: str | None = None,
                  line: int | None = None) -> bytes:
    """Serialize a fitted estimator with skops and load it back with :func:`load_model`,
    the trusted loader of use time: a model that would be refused is never stored.

    Args:
        estimator: The fitted estimator.
        expected: The estimator class (or its ``module.Class`` name) the spec names.
        learner: The learner as the spec names it, for the error message.
        file: The learning spec, for the error message.
        line: Its learner line.

    Returns:
        The skops bytes.

    Raises:
        LearningError: the model contains types outside the trusted list (or cannot be
            loaded again); it says which.
    """
    want = expected if isinstance(expected, str) else qualified_name(expected)
    blob = dump_model(estimator)
    try:
        load_model(blob, expected)
    except ModelRefused as exc:
        why = exc.message.replace("the stored model", "its model")
        raise LearningError(f"learner {learner or want} makes models that roll would refuse to load, so nothing "
                            f"was stored: {why}; only the types of docs/learning.md are trusted, use another "
                            "learner", file=file, line=line) from None
    return blob


def _types_in(blob: bytes) -> set[str]:
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as z:
            schema = json.loads(z.read("schema.json"))
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise ModelRefused(f"the stored model is not a skops archive ({type(exc).__name__})") from None
    found: set[str] = set()
    stack: list[Any] = [schema]
    while stack:
        o = stack.pop()
        if isinstance(o, dict):
            if "__module__" in o and "__class__" in o:
                found.add(f"{o['__module__']}.{o['__class__']}")
            stack.extend(o.values())
        elif isinstance(o, list):
            stack.extend(o)
    return found


def _trusted(name: str, expected: str) -> bool:
    if name == expected or name in TRUSTED_PLAIN_TYPES or name in TRUSTED_SUPPORT_TYPES:
        return True
    if not name.startswith("sklearn."):
        return False
    module, _, cls_name = name.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), cls_name, None)
    except ImportError:
        return False
    from sklearn.base import BaseEstimator

    return isinstance(cls, type) and issubclass(cls, BaseEstimator)


def load_model(blob: bytes, expected: type | str) -> Any:
    """Deserialize a model, refusing anything but the expected estimator and trusted types.

    Args:
        blob: skops bytes.
        expected: The estimator class (or its ``module.Class`` name) the model must be.

    Raises:
        ModelRefused: not a skops archive, an untrusted type, or not the expected class.
    """
    import skops.io as sio

    want = expected if isinstance(expected, str) else qualified_name(expected)
    if not isinstance(blob, bytes | bytearray | memoryview):
        raise ModelRefused(f"the stored model is not bytes but {type(blob).__name__}")
    blob = bytes(blob)
    bad = sorted(t for t in _types_in(blob) if not _trusted(t, want))
    if bad:
        raise ModelRefused(f"the stored model contains untrusted types: {', '.join(bad)}")
    try:
        untrusted = sio.get_untrusted_types(data=blob)
    except Exception as exc:  # skops raises many kinds on broken archives
        raise ModelRefused(f"the stored model cannot be loaded: {type(exc).__name__}: {exc}") from None
    # skops also names what our schema walk cannot see as a type (methods, e.g.
    # 'sklearn.tree._classes.DecisionTreeRegressor.fit'): each must pass the same check
    bad = sorted(t for t in untrusted if not _trusted(t, want))
    if bad:
        raise ModelRefused(f"the stored model contains untrusted types: {', '.join(bad)}")
    try:
        model = sio.loads(blob, trusted=untrusted)
    except Exception as exc:  # skops raises many kinds on broken archives
        raise ModelRefused(f"the stored model cannot be loaded: {type(exc).__name__}: {exc}") from None
    got = qualified_name(type(model))
    if got != want:
        raise ModelRefused(f"the stored model is a {got}, expected a {want}")
    return model
