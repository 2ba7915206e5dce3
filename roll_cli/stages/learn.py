"""``roll learn``: train a learning problem on its (freshly updated) experience, store the
model with skops; and the learned functions plans call, served from the store."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.abstraction import Abstraction, compile_chain, load_chain, resolve_ref
from roll_cli.core.errors import SpecError
from roll_cli.expr import Function
from roll_cli.learning import (
    LearningProblem,
    LearningSpec,
    dump_loadable,
    learned_functions,
    load_learning_spec,
    load_model,
    make_problem,
    resolve_learner,
    train,
)
from roll_cli.spec.files import scope_of
from roll_cli.stages.abstract import (
    AbstractResult,
    SpecVersions,
    raw_spec_hash,
    stored_rows,
    update,
    version_text,
)

if TYPE_CHECKING:
    from roll_cli.learning.functions import Selector
    from roll_cli.store import ExperienceStore


@dataclass(frozen=True, slots=True)
class LearnResult:
    """What ``roll learn`` did.

    Attributes:
        name: The learning problem (and model) name.
        function: The function it provides, with its parameters.
        version: The stored model version.
        spec_hash: The problem's version (spec content and experience version).
        experience: The abstraction it learned from.
        experience_hash: That abstraction's version.
        learner: The estimator class.
        kind: ``regression`` or ``classification``.
        n_rows: Training rows.
        n_dropped: Rows dropped for a missing feature or target.
        metrics: Cross-validated metrics.
        abstraction: What updating the experience did.
    """

    name: str
    function: str
    version: int
    spec_hash: str
    experience: str
    experience_hash: str
    learner: str
    kind: str
    n_rows: int
    n_dropped: int
    metrics: Mapping[str, float]
    abstraction: AbstractResult

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json`` and the CLI's words: ``new_experience_rows`` are the
        rows that bringing the abstraction up to date added before training (0: it was
        up to date), not the training rows (``training_rows``)."""
        return {
            "name": self.name, "function": self.function, "version": self.version,
            "spec_hash": self.spec_hash, "experience": self.experience,
            "experience_version": self.experience_hash, "learner": self.learner, "kind": self.kind,
            "training_rows": self.n_rows, "dropped_rows": self.n_dropped,
            **{f"cv_{k}": (round(v, 4) if k != "folds" else int(v)) for k, v in self.metrics.items()},
            "new_experience_rows": self.abstraction.written,
        }


def problem_on_store(store: SpecVersions, spec: str | Path | LearningSpec) -> tuple[LearningProblem, Abstraction]:
    """Load a learning problem and compile its abstraction chain against the store's raw
    spec version; the problem's input conversion uses that chain's feature code.

    Raises:
        SpecError: a bad learning spec or abstraction, or features and parameters that do
            not fit the abstraction.
    """
    ls = spec if isinstance(spec, LearningSpec) else load_learning_spec(spec)
    resolve_learner(ls.learner, file=ls.file, line=ls.line("learner"))
    scope = scope_of(ls.file)  # the learning spec is the file the user named; its abstractions are not
    afile = resolve_ref(ls.experience, ls.file, "abstract", line=ls.line("experience"), scope=scope)
    chain = load_chain(afile, scope=scope, named=False)
    if not ls.experience.endswith((".yaml", ".yml")) and chain[-1].name != ls.experience:
        raise SpecError(f"{afile} defines abstraction {chain[-1].name!r}, not {ls.experience!r}", file=ls.file,
                        line=ls.line("experience"))
    a = compile_chain(chain, raw_spec_hash(store, chain[0]))
    if ls.target not in a.feature_names:
        raise SpecError(f"target {ls.target!r} is not a feature of abstraction {a.name!r} "
                        f"(its features: {', '.join(a.feature_names)})", file=ls.file, line=ls.line("target"))
    conv = a.conversion(ls.params, ls.features, file=ls.file, line=ls.line("function"))
    return make_problem(ls, conv, a.name, a.content_hash, a.lineage, a.code_hash), a


def check_learning_spec(spec: str | Path) -> LearningProblem:
    """Load and fully check a learning spec without a store (schema, learner, the
    abstraction chain and its expressions, features, target, fallback syntax); for
    ``roll spec validate``. Fallback function names are checked when the functions are
    built, against the world's functions."""
    class _NoStore:
        def spec_hashes(self, automaton: str) -> list[tuple[str, int]]:
            return []

    return problem_on_store(_NoStore(), spec)[0]


def learn(spec: str | Path, store_url: str, *, lock_timeout: float | None = None,
          fit_budget: float | None = None) -> LearnResult:
    """``roll learn --spec FILE``: update the experience, train, cross-validate, store.

    Training runs in a child process stopped after ``fit_budget`` seconds (``--fit-budget``;
    default: the spec's ``learner.fit-budget``, else
    :data:`roll_cli.learning.spec.DEFAULT_FIT_BUDGET`).

    Raises:
        SpecError: a bad spec. LearningError: too little data (says how much is missing),
            a single class, non-numeric features, a learner that did not finish within
            its fit budget (no model is stored). StoreError: a bad store.
    """
    from roll_cli.learning.spec import DEFAULT_FIT_BUDGET
    from roll_cli.stages.session import open_for_writing

    # everything that can be checked without the store is checked before it is opened
    # (or created): a bad spec leaves no new store file behind
    check_learning_spec(spec)
    with open_for_writing(store_url, lock_timeout=lock_timeout) as store:
        problem, a = problem_on_store(store, spec)
        upd = update(store, a)  # incremental and idempotent: valid work even if training fails
        ls = problem.spec
        budget = fit_budget if fit_budget is not None else (ls.fit_budget or DEFAULT_FIT_BUDGET)
        model = train(problem, stored_rows(store, a), fit_budget=budget)
        # the model must load with the trusted loader of use time, else it is never stored
        # (a model trained in a child process already was, from the bytes stored here)
        blob = model.blob if model.blob is not None else dump_loadable(
            model.estimator, resolve_learner(ls.learner), learner=ls.learner, file=ls.file, line=ls.line("learner"))
        store.register_spec("learning", problem.name, problem.content_hash,
                            version_text(ls.text, ls.file, (*problem.lineage, problem.content_hash)))
        meta = {"function": ls.function, "params": list(ls.params), "features": list(ls.features),
                "target": ls.target, "learner": ls.learner, "learner_params": dict(ls.learner_params),
                "kind": str(model.kind), "output": str(ls.output), "experience": problem.experience,
                "experience_hash": problem.experience_hash, "lineage": list(problem.lineage),
                "code_hash": problem.code_hash,
                "classes": list(model.classes), "dropped_rows": model.n_dropped, "spec_file": ls.file}
        metrics = {**model.metrics, "n_train": model.n_rows}
        version = store.save_model(problem.name, problem.content_hash, blob, metrics, model.trained_on, meta)
        return LearnResult(
            name=problem.name, function=f"{ls.function}({', '.join(ls.params)})", version=version,
            spec_hash=problem.content_hash, experience=problem.experience, experience_hash=problem.experience_hash,
            learner=ls.learner, kind=str(model.kind), n_rows=model.n_rows, n_dropped=model.n_dropped,
            metrics=model.metrics, abstraction=upd)


class StoreModelSource:
    """A :class:`roll_cli.learning.ChangeTokenSource` and
    :class:`roll_cli.learning.PinnedModelSource` on an open store: the newest model
    version whose code hash is the problem's (models whose inputs mean something else are
    never used), the registry's pins, and the store's change token (which moves on a pin
    or an unpin too), so that a warm learned-function call asks the store for that number
    alone while nothing changed."""

    def __init__(self, store: ExperienceStore) -> None:
        self.store = store

    def change_token(self) -> int:
        """The store's change token (:meth:`ExperienceStore.change_token`)."""
        return self.store.change_token()

    def latest_version(self, name: str, code_hash: str) -> int | None:
        """Newest version of ``name`` with ``code_hash``; ``None`` if there is none. One
        indexed query for the number alone: no blob, no metadata."""
        return self.store.latest_model_version(name, code_hash)

    def pinned_version(self, name: str) -> int | None:
        """The pinned version of ``name`` (``roll models pin``), ``None`` if none."""
        return self.store.pinned_version(name)

    def version_code_hash(self, name: str, version: int) -> str | None:
        """The code hash of one version (``""``: stored without one); ``None``: no such version."""
        return self.store.model_code_hash(name, version)

    def blob(self, name: str, version: int) -> bytes:
        """The skops bytes of one version (the learned function caches the model it loads)."""
        return bytes(self.store.model(name, version).blob)


def learned_functions_on_store(store: ExperienceStore, learned_specs: Sequence[str | Path],
                               fallbacks: Mapping[str, Function] | None = None) -> dict[str, Function]:
    """The learned functions of learning specs, served from ``store``: each from its
    pinned version if it has one, else the newest -- or as a spec's ``@`` alias says
    (``FILE@pinned``, ``FILE@newest``, ``FILE@3``; docs/models.md).

    Args:
        store: An open store; it must stay open while the functions are used.
        learned_specs: Learning spec files, each with an optional ``@`` alias.
        fallbacks: Functions the specs' ``fallback:`` expressions may call (the world's
            functions). ``None``: bind them later with
            :func:`roll_cli.learning.bind_fallbacks` once the world is open.

    Raises:
        SpecError: bad specs, aliases or fallbacks; ``@pinned`` of a problem with no pin,
            ``@N`` of a version that does not exist or was trained from another version
            of the spec (checked now, before any run).
    """
    from roll_cli.plan.parser import split_model_alias

    refs: list[tuple[Path, str | None]] = []
    for f in learned_specs:
        ref, alias = split_model_alias(str(f))
        refs.append((Path(ref), alias))
    return learned_functions_from_refs(store, refs, fallbacks)


def learned_functions_from_refs(store: ExperienceStore, refs: Sequence[tuple[Path, str | None]],
                                fallbacks: Mapping[str, Function] | None = None) -> dict[str, Function]:
    """:func:`learned_functions_on_store` of (spec file, alias text) pairs
    (:func:`roll_cli.stages.session.learning_refs_for`)."""
    from roll_cli.learning.functions import parse_selector

    problems = []
    selectors = []
    for f, alias in refs:
        problem = problem_on_store(store, f)[0]
        selector = parse_selector(alias, what=f"learning spec {f}: model alias")
        check_selector(store, problem, selector)
        problems.append(problem)
        selectors.append(selector)
    return learned_functions(problems, StoreModelSource(store), fallbacks, selectors)


def check_selector(store: ExperienceStore, problem: LearningProblem, selector: Selector) -> None:
    """Refuse, before any run, a ``@pinned`` of a problem without a pin, and a pinned
    (by ``@pinned`` or by a plain reference) or explicit version that does not exist or
    has another code hash. ``@newest`` and a plain reference without a pin are always
    accepted: before any model, the fallback answers.

    Raises:
        SpecError: naming the problem, with the spec file.
    """
    from roll_cli.learning.functions import NoModelError, resolve_version

    if selector == "newest":
        return
    try:
        resolve_version(problem, StoreModelSource(store), selector)
    except NoModelError as exc:
        raise SpecError(exc.message, file=problem.spec.file) from None


def learned_functions_for(store: ExperienceStore, learned_specs: Sequence[str | Path],
                          plan_file: str | Path | None = None) -> dict[str, Function]:
    """The learned functions of the given learning specs and of those ``plan_file``
    declares under ``learned:`` (:func:`roll_cli.stages.session.learning_refs_for`, with
    their ``@`` aliases), reading models from ``store``.

    It lives here, beside :func:`learned_functions_on_store`, not in
    :mod:`~roll_cli.stages.session`: the session module imports no stage, so the stage
    modules stay acyclic (an import-linter contract)."""
    from roll_cli.stages.session import learning_refs_for

    refs = learning_refs_for(plan_file, learned_specs)
    if not refs:
        return {}
    return learned_functions_from_refs(store, refs)


def model_for(store: ExperienceStore, problem: LearningProblem, version: int | None = None, *,
              selector: Selector = None) -> tuple[int, Any]:
    """A stored model of a problem, deserialized with the trusted-type check: a given
    version, or the one ``selector`` picks (plain: the pinned version if the problem
    has a pin, else the newest for the problem's version; see
    :func:`roll_cli.learning.functions.resolve_version`).

    Raises:
        LearningError: there is no such model (or the alias cannot be served: no pin,
            another code hash); ModelRefused: the blob is refused.
    """
    from roll_cli.core.errors import LearningError
    from roll_cli.learning.functions import NoModelError, resolve_version

    src = StoreModelSource(store)
    v = version
    if v is None:
        try:
            got = resolve_version(problem, src, selector)
        except NoModelError as exc:
            raise LearningError(exc.message, file=problem.spec.file) from None
        v = None if got is None else got[0]
    if v is None:
        raise LearningError(f"no model of learning problem {problem.name!r} for its current version; run roll learn",
                            file=problem.spec.file)
    return v, load_model(src.blob(problem.name, v), resolve_learner(problem.spec.learner))
