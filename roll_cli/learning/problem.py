"""A learning problem at run time: its spec, its input conversion, its version."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from roll_cli.core.errors import SpecError
from roll_cli.learning.spec import LearningSpec, Output


@runtime_checkable
class InputConverter(Protocol):
    """Turns a learned function's raw arguments into its features, with the compiled
    feature expressions of the abstraction chain (built by
    :meth:`roll_cli.abstraction.Abstraction.conversion`, handed in by the stages)."""

    params: tuple[str, ...]
    feature_names: tuple[str, ...]

    def features(self, args: Mapping[str, Any]) -> dict[str, Any]:
        """Feature name -> value for one call's arguments (parameter name -> raw value)."""
        ...

    def args_from_columns(self, columns: Mapping[str, Any]) -> dict[str, Any]:
        """The parameters' values read from a raw experience row (``start@begin`` ...)."""
        ...


@dataclass(frozen=True, slots=True)
class LearningProblem:
    """A learning problem ready to train and to serve.

    Attributes:
        spec: The parsed spec.
        conversion: Raw arguments -> features (same code as the abstraction's features).
        experience: Name of the abstraction it learns from.
        experience_hash: Content hash of that abstraction's version.
        content_hash: This problem's version: its spec content and its experience's version.
        lineage: Content hashes from the raw spec to the abstraction.
        code_hash: Hash of what a model's inputs mean: this spec's content and the
            abstraction chain's spec contents, not the raw data version. A learned function
            serves only models with its code hash (see :class:`ModelSource`).
    """

    spec: LearningSpec
    conversion: InputConverter
    experience: str
    experience_hash: str
    content_hash: str
    lineage: tuple[str, ...] = ()
    code_hash: str = ""

    @property
    def name(self) -> str:
        """The problem's (and its models') name."""
        return self.spec.name

    @property
    def function(self) -> str:
        """The name of the function it provides."""
        return self.spec.function


def make_problem(spec: LearningSpec, conversion: InputConverter, experience: str, experience_hash: str,
                 lineage: Sequence[str] = (), experience_code_hash: str = "") -> LearningProblem:
    """Check a spec against its conversion and build the problem.

    Raises:
        SpecError: the conversion does not provide the spec's parameters and features, a
            learner or params that :func:`~roll_cli.learning.models.make_learner` refuses,
            or ``output: probability`` with a learner that is no classifier.
    """
    if tuple(conversion.params) != spec.params or tuple(conversion.feature_names) != spec.features:
        raise SpecError("the input conversion does not match the function's parameters and features",
                        file=spec.file, line=spec.line("function"))
    from roll_cli.learning.models import make_learner

    # the learner and its params (and the objects they construct, e.g. a Pipeline's steps)
    # are checked here, so `roll spec validate` and `roll learn` refuse them before any store
    est = make_learner(spec.learner, spec.learner_params, file=spec.file,
                       line=spec.line("learner.params") or spec.line("learner"))
    if spec.output is Output.PROBABILITY:
        from sklearn.base import is_classifier

        if not is_classifier(est):
            raise SpecError("output: probability needs a classifier learner", file=spec.file,
                            line=spec.line("output"))
    h = hashlib.sha256(f"{spec.doc_hash}\0{experience_hash}".encode()).hexdigest()
    code = hashlib.sha256(f"{spec.doc_hash}\0{experience_code_hash}".encode()).hexdigest()
    return LearningProblem(spec, conversion, experience, experience_hash, h, tuple(lineage), code)
