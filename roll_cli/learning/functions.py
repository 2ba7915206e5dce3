"""Learned functions: callable from plan expressions, served from the newest model.

A learned function takes the raw values a plan has (poses, flags), converts them into
features with the abstraction's compiled feature expressions, and predicts with the
newest model version of its problem. A model trained while the robot works is used on
the next call without a restart; before any model exists the function calls the named
programmed fallback, or fails with ``no-model``.

The warm call is O(1) in the number of stored versions: a source with a
:meth:`ChangeTokenSource.change_token` (the store's) is asked for that number on every
call, and only when it changed for the newest version number; only a new version's blob
is read and deserialized (once; the model is cached per version). A source without a
token (any other :class:`ModelSource`) is asked for the newest version on every call.
Which version: a learned function has a *selector* (:data:`Selector`, from the ``@``
alias of the spec reference that made it, see docs/models.md): ``None`` (a plain
reference) uses the pinned version when the problem has a pin and the newest
otherwise; ``"pinned"`` only the pinned one; ``"newest"`` the newest, pin or not; a
number that version. A pin is asked of a :class:`PinnedModelSource` (the store's); a
pinned or explicit version trained from other learner code (another code hash) is
refused, as the newest is never taken from another code hash. Each call is counted
with its version and how that version was chosen (:func:`models_used`).

Decision trees predict one sample through their public ``check_input=False`` path on
the same float32 input their checked path would build (:func:`_fast_predictor`), so the
call costs little more than the tree's own walk; the answers are identical.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

from roll_cli.core.enums import FailureClass
from roll_cli.core.errors import EvaluationError, LearningError, RollError, SpecError
from roll_cli.expr import STDLIB, ExprEnv, Function, compile_expr
from roll_cli.learning.models import load_model, resolve_learner
from roll_cli.learning.problem import LearningProblem
from roll_cli.learning.spec import Output
from roll_cli.learning.train import feature_vector


class NoModelError(EvaluationError):
    """A learned function has no usable model and no fallback; the interpreter turns it
    into a task failure of class ``no-model``."""

    failure_class: str = FailureClass.NO_MODEL.value


@runtime_checkable
class ModelSource(Protocol):
    """Where the models of learning problems come from (the stages build one on the store)."""

    def latest_version(self, name: str, code_hash: str) -> int | None:
        """The newest model version of problem ``name`` whose inputs mean what this
        problem's do (its :attr:`LearningProblem.code_hash`), or ``None``. Called on every
        function call: keep it cheap."""
        ...

    def blob(self, name: str, version: int) -> bytes:
        """The skops bytes of a model version."""
        ...


@runtime_checkable
class ChangeTokenSource(ModelSource, Protocol):
    """A :class:`ModelSource` that can say cheaply whether anything may have changed."""

    def change_token(self) -> int:
        """A number that differs from the previous call's whenever a model may have been
        stored since (false alarms allowed, misses never). Called on every function call
        before anything else: keep it a few microseconds."""
        ...


@runtime_checkable
class PinnedModelSource(ModelSource, Protocol):
    """A :class:`ModelSource` that knows the registry's pins and each version's code hash."""

    def pinned_version(self, name: str) -> int | None:
        """The pinned version of problem ``name``, ``None`` if it has no pin. Asked only
        when the change token moved (or on every call, without a token)."""
        ...

    def version_code_hash(self, name: str, version: int) -> str | None:
        """The code hash version ``version`` of ``name`` was trained with (``""`` for a
        version stored without one); ``None``: there is no such version."""
        ...


#: Which model version a learned function uses: ``None`` (plain: the pinned version if
#: the problem has a pin, else the newest), ``"pinned"``, ``"newest"``, or a version number.
Selector = int | str | None
#: How the version that answered a call was chosen.
PINNED, NEWEST, EXPLICIT, FALLBACK = "pinned", "newest", "explicit", "fallback"


#: The largest model version (a signed 64-bit integer in both stores).
MAX_VERSION = 2**63 - 1


def parse_selector(alias: str | None, *, what: str = "model alias") -> Selector:
    """The :data:`Selector` of an ``@`` alias's text (``pinned``, ``newest`` or a
    version number >= 1); ``None`` for no alias.

    Raises:
        SpecError: anything else.
    """
    if alias is None:
        return None
    if alias in (PINNED, NEWEST):
        return alias
    if alias.isascii() and alias.isdigit() and 1 <= int(alias[:30]) <= MAX_VERSION:
        return int(alias)
    raise SpecError(f"{what} @{alias[:40]!r}: expected @pinned, @newest or @N (a model version from 1 to "
                    f"{MAX_VERSION})")


def selector_text(selector: Selector) -> str:
    """``@pinned``, ``@newest``, ``@3``, or ``""`` for the plain reference."""
    return "" if selector is None else f"@{selector}"


#: A learned function's answer to "which model?": (version, estimator, fast predictor
#: or ``None``, the calls counter's key (version, how chosen)), or ``None`` for "no
#: model: use the fallback".
_Found = tuple[int, Any, Any, tuple[int, str]] | None
_FALLBACK_KEY: tuple[int | None, str] = (None, FALLBACK)


def resolve_version(problem: LearningProblem, source: ModelSource, selector: Selector = None,
                    code_hashes: dict[int, str] | None = None) -> tuple[int, str] | None:
    """The model version ``selector`` picks for ``problem`` from ``source``, with how it
    was chosen (:data:`PINNED`, :data:`NEWEST`, :data:`EXPLICIT`); ``None``: no model
    yet (only for a plain or ``newest`` selector: the fallback answers). ``code_hashes``
    caches the code hash of versions already looked up (a stored version never changes).

    Raises:
        NoModelError: ``@pinned`` without a pin; ``@N`` of a version that does not
            exist; a pinned or explicit version trained with another code hash; a pin
            or a version asked of a source that knows no pins.
        RollError: the source failed (e.g. the store is unreachable).
    """
    p = problem
    pins = source if isinstance(source, PinnedModelSource) else None
    if selector == NEWEST or (selector is None and pins is None):
        v = source.latest_version(p.name, p.code_hash)
        return None if v is None else (v, NEWEST)
    if pins is None:
        raise NoModelError(f"{p.function}(): {p.name}{selector_text(selector)} needs a model registry "
                           "(a store) to pick a version from")
    if isinstance(selector, int):
        return _checked(p, pins, selector, EXPLICIT, code_hashes), EXPLICIT
    pin = pins.pinned_version(p.name)
    if pin is None:
        if selector == PINNED:
            raise NoModelError(f"{p.function}(): learning problem {p.name!r} has no pinned version "
                               f"({p.name}@pinned); pin one with roll models pin {p.name} VERSION")
        v = source.latest_version(p.name, p.code_hash)
        return None if v is None else (v, NEWEST)
    return _checked(p, pins, pin, PINNED, code_hashes), PINNED


def _checked(p: LearningProblem, pins: PinnedModelSource, version: int, how: str,
             known: dict[int, str] | None) -> int:
    code = None if known is None else known.get(version)
    if code is None:
        code = pins.version_code_hash(p.name, version)
        if code is not None and known is not None:
            known[version] = code
    if code is None:
        raise NoModelError(f"{p.function}(): learning problem {p.name!r} has no model version {version}"
                           + (" (it is pinned: roll models unpin or pin another)" if how == PINNED else ""))
    if code != p.code_hash:
        raise NoModelError(f"{p.function}(): model {p.name!r} v{version} ({how}) was trained from another "
                           f"version of its learning spec or abstraction (code hash {code[:12] or 'none'}, this "
                           f"spec's {p.code_hash[:12]}): it is not used; pin a version trained from this spec "
                           "or retrain with roll learn")
    return version
#: The token a function has not seen yet (no source returns it: tokens are ints).
_UNSEEN: object = object()


class LearnedFunction:
    """The implementation behind a learned :class:`Function` (see the module docstring).

    Args:
        problem: The learning problem.
        source: Where models come from.
        fallback: The programmed default, used while no model exists.
        selector: Which version (:data:`Selector`; ``None``: pinned, else newest).
    """

    def __init__(self, problem: LearningProblem, source: ModelSource, fallback: Function | None = None,
                 selector: Selector = None) -> None:
        self.problem = problem
        self.source = source
        self.fallback = fallback
        self.selector = selector
        self._expected = resolve_learner(problem.spec.learner, file=problem.spec.file)
        self._cache: dict[int, Any] = {}
        #: Versions whose blob was refused, with the reason: a stored version never
        #: changes, so its refusal is remembered and the blob is not read again.
        self._refused: dict[int, str] = {}
        #: The model version used by the last call (``None``: the fallback was used).
        self.last_version: int | None = None
        #: Calls answered so far, by (model version, how it was chosen); ``(None,
        #: "fallback")``: by the fallback. One dict update per call (see
        #: :func:`learned_calls`, :func:`models_used`).
        self.chosen_calls: dict[tuple[int | None, str], int] = {}
        #: The source's change token (``None``: it has none) and the answer found at the
        #: token last seen: while the token stays, the answer stays.
        self._token = source.change_token if isinstance(source, ChangeTokenSource) else None
        self._seen: object = _UNSEEN
        self._found: _Found = None
        self._fast: dict[int, Any] = {}
        #: The code hash of each version looked up (pinned or explicit): asked once.
        self._code_hashes: dict[int, str] = {}

    @property
    def calls(self) -> dict[int | None, int]:
        """Calls answered so far, by model version (``None``: by the fallback)."""
        out: dict[int | None, int] = {}
        for (version, _how), n in self.chosen_calls.items():
            out[version] = out.get(version, 0) + n
        return out

    def model(self) -> tuple[int, Any] | None:
        """The model the selector picks (pinned, else newest, by default) as (version,
        estimator), or ``None`` if there is none.

        Raises:
            NoModelError: the stored model is refused (not skops, untrusted types).
        """
        found = self._current()
        return None if found is None else (found[0], found[1])

    def _current(self) -> _Found:
        """:meth:`model` with the fast predictor; asks the source only when its change
        token moved (or on every call, when it has none)."""
        token = self._token
        if token is None:
            return self._lookup()
        try:
            seen = token()  # before the lookup: a model stored meanwhile shows next time
        except RollError as exc:
            raise NoModelError(f"{self.problem.function}(): cannot read models of {self.problem.name!r}: "
                               f"{exc}") from None
        if seen == self._seen:
            return self._found
        found = self._lookup()
        self._seen, self._found = seen, found  # only an answer is remembered, never a failure
        return found

    def _lookup(self) -> _Found:
        p = self.problem
        try:
            got = resolve_version(p, self.source, self.selector, self._code_hashes)
        except NoModelError:
            raise
        except RollError as exc:  # e.g. the store became unreachable
            raise NoModelError(f"{p.function}(): cannot read models of {p.name!r}: {exc}") from None
        if got is None:
            return None
        version, how = got
        est = self._cache.get(version)
        if est is None:
            why = self._refused.get(version)
            if why is None:
                try:
                    est = load_model(self.source.blob(p.name, version), self._expected)
                except LearningError as exc:
                    why = self._refused[version] = exc.message
                except RollError as exc:  # transient (e.g. the store is unreachable): not remembered
                    raise NoModelError(f"{p.function}(): cannot read model version {version} of {p.name!r}: "
                                       f"{exc}") from None
            if why is not None:
                raise NoModelError(f"{p.function}(): model version {version} of {p.name!r} is refused: "
                                   f"{why}") from None
            self._cache.clear()  # one version at a time (a pin change loads the other again)
            self._cache[version] = est
            self._fast = {version: _fast_predictor(p, est)}
        return version, est, self._fast.get(version), (version, how)

    def __call__(self, ctx: Any, *args: Any) -> Any:
        p = self.problem
        found = self._current()
        calls = self.chosen_calls
        if found is None:
            self.last_version = None
            fb = self.fallback
            if fb is None:
                unbound = (f" and its fallback {p.spec.fallback!r} was never bound to the world's functions"
                           if p.spec.fallback else " and it has no fallback")
                raise NoModelError(f"{p.function}(): no model of learning problem {p.name!r} has been trained "
                                   f"yet{unbound}; run roll learn")
            calls[_FALLBACK_KEY] = calls.get(_FALLBACK_KEY, 0) + 1
            return fb.fn(ctx, *args) if fb.needs_ctx else fb.fn(*args)
        version, est, fast, key = found
        self.last_version = version
        calls[key] = calls.get(key, 0) + 1
        feats = p.conversion.features(dict(zip(p.spec.params, args, strict=True)))
        try:
            x = [feature_vector(feats, p.spec.features)]
        except LearningError as exc:
            raise EvaluationError(f"{p.function}(): {exc.message}") from None
        if fast is not None:
            got = fast(x)
            if got is not _SLOW:
                return got
        return _output(p, est, x)[0]


#: What a fast predictor returns when the checked path must answer instead.
_SLOW: object = object()
#: The largest finite float32: larger values would become infinite in the cast.
_F32_MAX = 3.4028234663852886e38
#: Estimator classes whose ``predict``/``predict_proba`` take ``check_input=False``.
_CHECK_INPUT_FREE = frozenset({"sklearn.tree._classes.DecisionTreeRegressor",
                               "sklearn.tree._classes.DecisionTreeClassifier"})


def _fast_predictor(p: LearningProblem, est: Any) -> Any:
    """A one-sample predictor for a single-output decision tree, or ``None``.

    scikit-learn's checked ``predict`` costs ~10x the tree walk on one sample (input
    validation). The fast path builds the input the checked path builds (float64, then
    float32, C order), skips the check through the tree's public ``check_input=False``
    and gives the same answer; input the check would treat specially (a non-finite
    value, also one that overflows float32) returns :data:`_SLOW`, and the checked path
    answers (or raises) as before. The feature count is checked once, here.
    """
    import numpy as np

    cls = type(est)
    if (f"{cls.__module__}.{cls.__qualname__}" not in _CHECK_INPUT_FREE or getattr(est, "n_outputs_", 0) != 1
            or getattr(est, "n_features_in_", -1) != len(p.spec.features)):
        return None
    proba = p.spec.output is Output.PROBABILITY
    if proba and not hasattr(est, "predict_proba"):
        return None
    f32, asarray, big = np.float32, np.asarray, _F32_MAX
    run = est.predict_proba if proba else est.predict

    def fast(x: list[list[float]]) -> Any:
        for v in x[0]:
            if not -big <= v <= big:  # NaN fails too
                return _SLOW
        out = run(asarray(x, dtype=float).astype(f32), check_input=False)
        if proba:
            return float(out[0, -1])
        v = out[0]
        return v.item() if hasattr(v, "item") else v

    return fast


def _output(p: LearningProblem, est: Any, X: list[list[float]]) -> list[Any]:
    import numpy as np

    Xa = np.asarray(X, dtype=float)
    if p.spec.output is Output.PROBABILITY:
        return [float(v) for v in est.predict_proba(Xa)[:, -1]]
    return [v.item() if hasattr(v, "item") else v for v in est.predict(Xa)]


def learned_function(problem: LearningProblem, source: ModelSource, fallback: Function | None = None,
                     selector: Selector = None) -> Function:
    """The expression-language :class:`Function` of one learning problem."""
    n = len(problem.spec.params)
    impl = LearnedFunction(problem, source, fallback, selector)
    return Function(fn=impl, min_args=n, max_args=n, needs_ctx=True,
                    doc=f"learned: {problem.spec.function}({', '.join(problem.spec.params)}) "
                        f"[{problem.name}{selector_text(selector)}]")


def learned_calls(functions: Mapping[str, Function]) -> dict[tuple[str, str, int | None], int]:
    """The calls the learned functions among ``functions`` have answered so far, by
    (function name, learning problem, model version; ``None``: the fallback answered).
    Take it before and after a run: the difference is the run's (see the run stage)."""
    out: dict[tuple[str, str, int | None], int] = {}
    for name, f in functions.items():
        impl = f.fn
        if isinstance(impl, LearnedFunction):
            for version, n in impl.calls.items():
                out[(name, impl.problem.name, version)] = n
    return out


def learned_choices(functions: Mapping[str, Function]) -> dict[tuple[str, str, int | None, str], int]:
    """:func:`learned_calls` with how each version was chosen: by (function name,
    learning problem, model version, ``pinned``/``newest``/``explicit``/``fallback``)."""
    out: dict[tuple[str, str, int | None, str], int] = {}
    for name, f in functions.items():
        impl = f.fn
        if isinstance(impl, LearnedFunction):
            for (version, how), n in impl.chosen_calls.items():
                out[(name, impl.problem.name, version, how)] = n
    return out


def models_used(before: Mapping[tuple[str, str, int | None, str], int],
                functions: Mapping[str, Function]) -> list[dict[str, Any]]:
    """The learned models called since ``before`` (a :func:`learned_choices` taken
    then), as plain data for the run's record (``runs.models``): one entry per function,
    version and how it was chosen, with the number of calls, sorted; the fallback's
    calls have ``version`` ``None`` and ``chosen`` ``"fallback"``."""
    out: list[dict[str, Any]] = []
    for key, n in learned_choices(functions).items():
        calls = n - before.get(key, 0)
        if calls:
            fn, model, version, how = key
            out.append({"function": fn, "model": model, "version": version, "chosen": how, "calls": calls})
    out.sort(key=lambda m: (m["function"], m["version"] is None, m["version"] or 0, m["chosen"]))
    return out


def compile_fallback(problem: LearningProblem, fallbacks: Mapping[str, Function]) -> Function | None:
    """The problem's programmed default as a function of its parameters, or ``None``.

    ``fallback: programmed_navigation_time(start, goal)`` is an expression over the
    parameters, calling functions of ``fallbacks`` (and the stdlib); a bare name ``f``
    means ``f(param1, param2, ...)``. Functions that need the evaluation context cannot be
    used here.

    Raises:
        SpecError: unknown functions or names, wrong number of arguments.
    """
    s = problem.spec
    if s.fallback is None:
        return None
    text = s.fallback.strip()
    if text.isidentifier():
        if text not in fallbacks:
            known = ", ".join(sorted(fallbacks)) or "none"
            raise SpecError(f"fallback {text!r} is not a known function (known: {known})", file=s.file,
                            line=s.line("fallback"))
        text = f"{text}({', '.join(s.params)})"
    ctx_fns = sorted(n for n, f in fallbacks.items() if f.needs_ctx)
    env = ExprEnv(functions={**STDLIB, **{n: f for n, f in fallbacks.items() if not f.needs_ctx}},
                  names=frozenset(s.params))
    try:
        compiled = compile_expr(text, env, file=s.file, line=s.line("fallback"))
    except SpecError as exc:
        hint = f" (functions that need the plan's context cannot be fallbacks: {', '.join(ctx_fns)})" if ctx_fns else ""
        raise SpecError(f"fallback: {exc.message}{hint}", file=s.file, line=s.line("fallback")) from None
    params = s.params

    def call(*args: Any) -> Any:
        return compiled(dict(zip(params, args, strict=True)))

    n = len(params)
    return Function(fn=call, min_args=n, max_args=n, doc=f"fallback of {s.function}: {text}")


def learned_functions(problems: Sequence[LearningProblem], model_source: ModelSource,
                      fallbacks: Mapping[str, Function] | None,
                      selectors: Sequence[Selector] | None = None) -> dict[str, Function]:
    """The learned functions of several problems, by function name.

    Args:
        problems: The learning problems.
        model_source: Where their models come from.
        fallbacks: Programmed functions by name (e.g. the world's functions) that the
            problems' ``fallback:`` expressions may call. ``None``: bind them later with
            :func:`bind_fallbacks` (until then a call without a model fails ``no-model``).
        selectors: Which version each problem's function uses (:data:`Selector`), in
            the order of ``problems``; ``None``: every one plain (pinned, else newest).

    Raises:
        SpecError: a bad fallback (see :func:`compile_fallback`), or two problems
            providing the same function.
    """
    out: dict[str, Function] = {}
    chosen = list(selectors) if selectors is not None else [None] * len(problems)
    for p, selector in zip(problems, chosen, strict=True):
        s = p.spec
        if s.function in out:
            raise SpecError(f"two learning problems provide function {s.function!r}", file=s.file,
                            line=s.line("function"))
        fb = compile_fallback(p, fallbacks) if fallbacks is not None else None
        out[s.function] = learned_function(p, model_source, fb, selector)
    return out


def bind_fallbacks(functions: Mapping[str, Function], fallbacks: Mapping[str, Function]) -> None:
    """Compile and attach the programmed fallbacks of learned functions made with
    ``fallbacks=None``, once the world's functions are known (e.g. when a session opens).
    Functions that are not learned ones are ignored.

    Raises:
        SpecError: a fallback names an unknown function or has the wrong arguments.
    """
    for f in functions.values():
        impl = f.fn
        if isinstance(impl, LearnedFunction):
            impl.fallback = compile_fallback(impl.problem, fallbacks)


def predict_rows(problem: LearningProblem, model: Any, raw_rows: Sequence[Mapping[str, Any]]) -> list[Any]:
    """Predict for raw experience rows with a given model: batch input conversion + predict.

    Args:
        problem: The learning problem.
        model: A fitted estimator (e.g. from :func:`roll_cli.learning.load_model`).
        raw_rows: Raw rows by column (``start@begin``, ...), e.g. the rows of
            ``store.flatten`` as mappings or :attr:`SourceRow.columns`.

    Raises:
        EvaluationError: a row lacks a column or a feature fails on it.
    """
    if not raw_rows:
        return []
    conv = problem.conversion
    names = problem.spec.features
    X = []
    for i, row in enumerate(raw_rows):
        feats = conv.features(conv.args_from_columns(row))
        try:
            X.append(feature_vector(feats, names, i))
        except LearningError as exc:
            raise EvaluationError(exc.message) from None
    return _output(problem, model, X)


def predict_args(problem: LearningProblem, model: Any, args: Sequence[Mapping[str, Any]]) -> list[Any]:
    """Predict for calls given as parameter mappings (``{"start": ..., "goal": ...}``)."""
    conv = problem.conversion
    X = [feature_vector(conv.features(a), problem.spec.features, i) for i, a in enumerate(args)]
    return _output(problem, model, X) if X else []
