"""Learners by import path (``sklearn.`` only) and models as skops bytes (never pickle).

Loading refuses anything that is not a skops archive and any type outside an explicit
trusted list: the expected estimator class, scikit-learn estimators it may contain (the
trees of a forest, a pipeline's steps), the support types in
:data:`TRUSTED_SUPPORT_TYPES` (exact names, each reviewed in docs/learning.md; they
include the kernels of :data:`TRUSTED_KERNEL_TYPES`), and the plain builtins and numpy
types of :data:`TRUSTED_PLAIN_TYPES`.

A learner's params may construct objects, written like the learner (``{class: ...,
params: ...}``): scikit-learn estimators (a ``Pipeline``'s steps) and trusted kernels
only (:func:`make_learner`).

The file is over 450 lines because the trust list, the archive checks and the loader
belong together: a change to one is reviewed with the others.

Before any of that, and before skops sees the bytes, the archive's size is checked from
its zip central directory alone (:func:`check_archive`): the members' declared sizes
against :data:`MAX_MODEL_BYTES` and :data:`MAX_SCHEMA_BYTES`, their compression ratio
against :data:`MAX_COMPRESSION_RATIO`, and the header of every ``.npy`` array with a
bounded read. A decompression bomb is refused without being decompressed. These limits
are separate from the type trust list.
"""

from __future__ import annotations

import ast
import importlib
import io
import json
import math
import re
import struct
import zipfile
from collections.abc import Mapping
from typing import Any

from roll_cli.core.errors import LearningError, SpecError

_PATH_RE = re.compile(r"^sklearn(\.[A-Za-z_][A-Za-z0-9_]*)+$")

#: Gaussian-process kernels (not estimators): trusted in a model, and the only classes
#: besides estimators that a learner's params may construct (``{class: ..., params: ...}``).
TRUSTED_KERNEL_TYPES: frozenset[str] = frozenset({
    "sklearn.gaussian_process.kernels.ConstantKernel",
    "sklearn.gaussian_process.kernels.RBF",
    "sklearn.gaussian_process.kernels.Matern",
    "sklearn.gaussian_process.kernels.RationalQuadratic",
    "sklearn.gaussian_process.kernels.DotProduct",
    "sklearn.gaussian_process.kernels.WhiteKernel",
    "sklearn.gaussian_process.kernels.Sum",
    "sklearn.gaussian_process.kernels.Product",
    "sklearn.gaussian_process.kernels.Exponentiation",
})
#: scikit-learn helper types (not estimators) that models may contain, by exact name
#: (each is reviewed in docs/learning.md, "Trusted types").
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
    # neural networks (MLPRegressor, MLPClassifier): the solver's state, plain Python
    # objects holding arrays and floats (docs/learning.md, "Trusted types")
    "sklearn.neural_network._stochastic_optimizers.AdamOptimizer",
    "sklearn.neural_network._stochastic_optimizers.SGDOptimizer",
    # HistGradientBoosting*: its trees (arrays of nodes and bitsets) and its losses
    "sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor",
    "sklearn._loss.loss.AbsoluteError",
    "sklearn._loss.loss.PinballLoss",
    "sklearn._loss.loss.HalfPoissonLoss",
    "sklearn._loss.loss.HalfGammaLoss",
    "sklearn._loss._loss.CyAbsoluteError",
    "sklearn._loss._loss.CyPinballLoss",
    "sklearn._loss._loss.CyHalfPoissonLoss",
    "sklearn._loss._loss.CyHalfGammaLoss",
    "sklearn._loss.link.LogLink",
    # KNeighbors* with p=1, p>2 or metric=chebyshev (EuclideanDistance64 is above)
    "sklearn.metrics._dist_metrics.ManhattanDistance64",
    "sklearn.metrics._dist_metrics.ChebyshevDistance64",
    "sklearn.metrics._dist_metrics.MinkowskiDistance64",
}) | TRUSTED_KERNEL_TYPES
#: Plain types that every model may contain.
TRUSTED_PLAIN_TYPES: frozenset[str] = frozenset({
    "builtins.list", "builtins.dict", "builtins.tuple", "builtins.str", "builtins.int", "builtins.float",
    "builtins.bool", "builtins.NoneType", "builtins.bytes", "builtins.slice", "builtins.type",
    "numpy.ndarray", "numpy.dtype", "numpy.float64", "numpy.float32", "numpy.int64", "numpy.int32",
    "numpy.bool_", "numpy.random._mt19937.MT19937", "numpy.random.mtrand.RandomState",
    "numpy.random.mtrand._rand", "numpy.random._pickle.__randomstate_ctor",
    "numpy.core.multiarray._reconstruct", "numpy._core.multiarray._reconstruct",
    # HistGradientBoosting*: its seed (a numpy scalar) and feature-subsampling generator;
    # skops rebuilds the generator's bit generator only from numpy's own bit generator
    # classes and reports any other name as an untrusted type (refused here)
    "numpy.uint64", "numpy.random._generator.Generator",
})


#: Largest total uncompressed size of a model archive (all members). A fitted decision
#: tree of the shipped problems is ~140 KB, a 100-tree forest on 2000 rows ~20 MB, a
#: 1000-stage gradient boosting ~26 MB: this leaves a margin of ten and more.
MAX_MODEL_BYTES = 256 * 2**20
#: Largest uncompressed ``schema.json`` (it is parsed as JSON, ~2.6 bytes of memory per
#: byte). A 1000-stage gradient boosting writes 21 MB of schema.
MAX_SCHEMA_BYTES = 64 * 2**20
#: Most members of an archive (a 1000-stage gradient boosting has ~4000).
MAX_MODEL_MEMBERS = 100_000
#: Largest ratio of uncompressed to compressed size of a member larger than
#: :data:`RATIO_FREE_BYTES`. roll stores members uncompressed (ratio 1); deflated skops
#: archives reach ~64 (schema.json); deflate's own limit is ~1032.
MAX_COMPRESSION_RATIO = 200
#: Members up to this size are not held to :data:`MAX_COMPRESSION_RATIO`.
RATIO_FREE_BYTES = 2**20
#: Largest ``.npy`` header (numpy's own default limit for untrusted files).
MAX_NPY_HEADER_BYTES = 10_000

_NPY_MAGIC = b"\x93NUMPY"


class ModelRefused(LearningError):
    """A stored model is not a skops archive, is too large, or contains types outside the
    trusted list."""


def _one_line(exc: BaseException, limit: int = 160) -> str:
    """``Type: message`` of an exception, cut to its first line and ``limit`` characters
    (library messages may span lines or quote the archive's content)."""
    text = (str(exc).strip().splitlines() or [""])[0]
    if len(text) > limit:
        text = text[:limit] + "…"
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _mib(n: int) -> str:
    return f"{n / 2**20:.1f} MiB"


def check_archive(blob: bytes) -> zipfile.ZipFile:
    """Open a model archive after checking its sizes against the caps, reading nothing
    but its central directory and the (bounded) headers of its ``.npy`` members.

    Returns:
        The open archive (over ``blob``).

    Raises:
        ModelRefused: not a zip archive, too many members, a member or the total larger
            than the caps, a member compressed beyond :data:`MAX_COMPRESSION_RATIO`, or a
            ``.npy`` member whose header is too long or declares more data than it holds.
    """
    try:
        z = zipfile.ZipFile(io.BytesIO(blob))
        infos = z.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError, struct.error) as exc:
        raise ModelRefused(f"the stored model is not a skops archive ({type(exc).__name__})") from None
    if len(infos) > MAX_MODEL_MEMBERS:
        raise ModelRefused(f"the stored model is refused: it has {len(infos)} archive members, more than the "
                           f"limit of {MAX_MODEL_MEMBERS}")
    total = 0
    for info in infos:
        size = info.file_size
        cap = MAX_SCHEMA_BYTES if info.filename == "schema.json" else MAX_MODEL_BYTES
        if size > cap:
            raise ModelRefused(f"the stored model is refused: its member {info.filename[:80]!r} would unpack to "
                               f"{_mib(size)}, more than the limit of {_mib(cap)}")
        if size > RATIO_FREE_BYTES and size > MAX_COMPRESSION_RATIO * max(info.compress_size, 1):
            raise ModelRefused(f"the stored model is refused: its member {info.filename[:80]!r} is compressed "
                               f"{size // max(info.compress_size, 1)} to 1, more than the limit of "
                               f"{MAX_COMPRESSION_RATIO} (a decompression bomb)")
        total += size
    if total > MAX_MODEL_BYTES:
        raise ModelRefused(f"the stored model is refused: it would unpack to {_mib(total)}, more than the limit "
                           f"of {_mib(MAX_MODEL_BYTES)}")
    for info in infos:
        if info.filename.endswith(".npy"):
            _check_npy(z, info)
    return z


def _check_npy(z: zipfile.ZipFile, info: zipfile.ZipInfo) -> None:
    """Check one ``.npy`` member's header with a bounded read: its length, and that the
    array it declares fits in the member."""
    name = info.filename[:80]

    def refuse(why: str) -> ModelRefused:
        return ModelRefused(f"the stored model is refused: its array {name!r} {why}")

    try:
        with z.open(info) as f:
            head = f.read(12)
            if len(head) < 10 or head[:6] != _NPY_MAGIC:
                raise refuse("is not a numpy array file")
            major = head[6]
            if major == 1:
                (hlen,), start = struct.unpack("<H", head[8:10]), 10
            elif major in (2, 3):
                if len(head) < 12:
                    raise refuse("is not a numpy array file")
                (hlen,), start = struct.unpack("<I", head[8:12]), 12
            else:
                raise refuse(f"has an unknown .npy format version {major}")
            if hlen > MAX_NPY_HEADER_BYTES:
                raise refuse(f"has a header of {hlen} bytes, more than the limit of {MAX_NPY_HEADER_BYTES}")
            if start + hlen > info.file_size:
                raise refuse("is shorter than its header")
            raw = head[start:] + f.read(start + hlen - len(head))
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, NotImplementedError, RuntimeError) as exc:
        raise refuse(f"cannot be read ({_one_line(exc)})") from None
    try:
        header = ast.literal_eval(raw.decode("utf-8" if major == 3 else "latin1"))
        shape, descr = header["shape"], header["descr"]
        if not isinstance(shape, tuple) or not all(isinstance(d, int) and d >= 0 for d in shape):
            raise ValueError("bad shape")
        import numpy as np

        dtype = np.dtype(np.lib.format.descr_to_dtype(descr))
    except Exception:  # any malformed header (literal_eval and numpy raise many kinds)
        raise refuse("has a malformed header") from None
    declared = math.prod(shape) * dtype.itemsize
    if declared > info.file_size - start - hlen:
        raise refuse(f"declares {declared} bytes of data but holds {info.file_size - start - hlen}")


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
    parameter constraints. A param may construct an object (see :func:`_build_param`):
    ``steps: [[scale, {class: sklearn.preprocessing.StandardScaler}], [svr, {class:
    sklearn.svm.SVR}]]`` for a ``Pipeline``, ``kernel: {class: ...RBF, params: {...}}``.

    Raises:
        SpecError: bad path (see :func:`resolve_learner`), unknown or invalid parameters.
    """
    cls = resolve_learner(path, file=file, line=line)
    built = {k: _build_param(v, path, file, line, 0) for k, v in params.items()}
    return _construct(cls, path, built, file, line)


#: Deepest nesting of constructed objects in a learner's params.
_MAX_PARAM_DEPTH = 8


def _construct(cls: type, path: str, params: Mapping[str, Any], file: str | None, line: int | None) -> Any:
    """``cls(**params)``, checked against its own parameter constraints; a ``memory``
    (a ``Pipeline``'s cache folder) is refused: a spec writes no files."""
    if params.get("memory") is not None:
        raise SpecError(f"learner {path!r}: memory is not allowed (it caches fits in a folder on disk); "
                        "leave it out", file=file, line=line)
    try:
        obj = cls(**dict(params))
        validate = getattr(obj, "_validate_params", None)
        if callable(validate):
            validate()
    except (TypeError, ValueError) as exc:
        raise SpecError(f"learner {path!r}: bad parameters: {exc}", file=file, line=line) from None
    return obj


def _build_param(value: Any, learner: str, file: str | None, line: int | None, depth: int) -> Any:
    """A learner parameter from its YAML value: a mapping of just ``class`` (and
    ``params``) is an object to construct (a scikit-learn estimator, e.g. a ``Pipeline``
    step, or a kernel of :data:`TRUSTED_KERNEL_TYPES`); a list that holds one becomes a
    tuple (``steps: [[scale, {class: ...}], ...]`` gives ``(name, estimator)`` pairs).
    Anything else is kept as it is.

    Raises:
        SpecError: a class that is not a public scikit-learn estimator or trusted kernel,
            bad parameters, or nesting deeper than :data:`_MAX_PARAM_DEPTH`.
    """
    if depth > _MAX_PARAM_DEPTH:
        raise SpecError(f"learner {learner!r}: its params nest objects deeper than {_MAX_PARAM_DEPTH}",
                        file=file, line=line)
    if isinstance(value, Mapping):
        if "class" in value and set(value) <= {"class", "params"}:
            path = value["class"]
            sub = value.get("params") or {}
            if not isinstance(path, str) or not isinstance(sub, Mapping):
                raise SpecError(f"learner {learner!r}: an object in its params needs a class name and a mapping "
                                "of params", file=file, line=line)
            cls = _resolve_part(path, learner, file, line)
            built = {k: _build_param(v, learner, file, line, depth + 1) for k, v in sub.items()}
            return _construct(cls, path, built, file, line)
        return {k: _build_param(v, learner, file, line, depth + 1) for k, v in value.items()}
    if isinstance(value, list):
        items = [_build_param(v, learner, file, line, depth + 1) for v in value]
        return tuple(items) if any(not isinstance(v, _PLAIN) for v in items) else items
    return value


_PLAIN = (str, int, float, bool, type(None), list, dict, tuple)


def _resolve_part(path: str, learner: str, file: str | None, line: int | None) -> type:
    """The class of an object inside a learner's params: a public scikit-learn estimator
    (it need not predict: ``StandardScaler``) or a kernel of :data:`TRUSTED_KERNEL_TYPES`."""
    if not _PATH_RE.match(path):
        raise SpecError(f"learner {learner!r}: {path!r} in its params is not allowed: objects there are "
                        "scikit-learn estimators or kernels given as 'sklearn.module.Class'", file=file, line=line)
    module, _, cls_name = path.rpartition(".")
    if cls_name.startswith("_") or any(p.startswith("_") for p in module.split(".")):
        raise SpecError(f"learner {learner!r}: {path!r} in its params names a private module or class",
                        file=file, line=line)
    try:
        cls = getattr(importlib.import_module(module), cls_name, None)
    except ImportError:
        raise SpecError(f"learner {learner!r}: no module {module!r} (in its params)", file=file, line=line) from None
    from sklearn.base import BaseEstimator

    if isinstance(cls, type) and (issubclass(cls, BaseEstimator) or qualified_name(cls) in TRUSTED_KERNEL_TYPES):
        return cls
    raise SpecError(f"learner {learner!r}: {path!r} in its params is neither a scikit-learn estimator nor a "
                    "trusted kernel (docs/learning.md)", file=file, line=line)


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
    blob = dump_model(estimator)
    load_dumped(blob, expected, learner=learner, file=file, line=line)
    return blob


def load_dumped(blob: bytes, expected: type | str, *, learner: str | None = None, file: str | None = None,
                line: int | None = None) -> Any:
    """Load freshly made skops bytes with :func:`load_model`, the trusted loader of use
    time, as the check of :func:`dump_loadable`; returns the estimator.

    Raises:
        LearningError: the model would be refused; it says why.
    """
    want = expected if isinstance(expected, str) else qualified_name(expected)
    try:
        return load_model(blob, expected)
    except ModelRefused as exc:
        why = exc.message.replace("the stored model", "its model")
        raise LearningError(f"learner {learner or want} makes models that roll would refuse to load, so nothing "
                            f"was stored: {why}; only the types of docs/learning.md are trusted and models are "
                            "size-limited (see docs/learning.md), use another learner or smaller params",
                            file=file, line=line) from None


def _types_in(z: zipfile.ZipFile) -> set[str]:
    try:
        schema = json.loads(z.read("schema.json"))
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError, RecursionError) as exc:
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
        ModelRefused: not a skops archive, larger than the caps (see :func:`check_archive`;
            checked before anything is decompressed), an untrusted type, or not the
            expected class.
    """
    want = expected if isinstance(expected, str) else qualified_name(expected)
    if not isinstance(blob, bytes | bytearray | memoryview):
        raise ModelRefused(f"the stored model is not bytes but {type(blob).__name__}")
    blob = bytes(blob)
    with check_archive(blob) as z:  # sizes first: nothing is decompressed before this
        found = _types_in(z)
    bad = sorted(t for t in found if not _trusted(t, want))
    if bad:
        raise ModelRefused(f"the stored model contains untrusted types: {', '.join(bad)}")
    import skops.io as sio

    try:
        untrusted = sio.get_untrusted_types(data=blob)
    except Exception as exc:  # skops raises many kinds on broken archives
        raise ModelRefused(f"the stored model cannot be loaded: {_one_line(exc)}") from None
    # skops also names what our schema walk cannot see as a type (methods, e.g.
    # 'sklearn.tree._classes.DecisionTreeRegressor.fit'): each must pass the same check
    bad = sorted(t for t in untrusted if not _trusted(t, want))
    if bad:
        raise ModelRefused(f"the stored model contains untrusted types: {', '.join(bad)}")
    try:
        model = sio.loads(blob, trusted=untrusted)
    except Exception as exc:  # skops raises many kinds on broken archives
        raise ModelRefused(f"the stored model cannot be loaded: {_one_line(exc)}") from None
    got = qualified_name(type(model))
    if got != want:
        raise ModelRefused(f"the stored model is a {got}, expected a {want}")
    return model
