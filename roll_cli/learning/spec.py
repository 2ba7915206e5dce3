"""Learning-problem specs: YAML -> JSON Schema -> a frozen dataclass (see docs/learning.md)."""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

from roll_cli.core.durations import parse_duration as _parse_duration
from roll_cli.core.errors import SpecError
from roll_cli.spec.loader import line_of, read_yaml
from roll_cli.spec.schemas import validate

KEY = "learning-problem"
DEFAULT_LEARNER = "sklearn.tree.DecisionTreeRegressor"
DEFAULT_MIN_ROWS = 10
DEFAULT_CV_FOLDS = 5
#: Seconds ``roll learn`` lets a learner train (cross-validation and the final fit) when
#: neither the spec (``learner.fit-budget``) nor ``--fit-budget`` sets a budget.
DEFAULT_FIT_BUDGET = 600.0

_FUNCTION_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*\((.*)\)\s*$")


class Output(StrEnum):
    """What a learned function returns."""

    PREDICT = "predict"  # the estimator's prediction (a number, or a class label)
    PROBABILITY = "probability"  # classifiers: probability of the last class (``true`` for truth values)


@dataclass(frozen=True, slots=True)
class LearningSpec:
    """A parsed learning problem.

    Attributes:
        name: The problem's name; models are versioned under it.
        function: The name of the function it provides to plans.
        params: The function's parameters (raw inputs of the abstraction chain).
        experience: The abstraction reference as written (a name or a file relative to
            ``file``); the stages resolve it.
        features: Feature names (outputs of the abstraction), in order.
        target: The target feature.
        learner: Import path of the scikit-learn estimator class.
        learner_params: Constructor parameters of the learner.
        output: What the function returns.
        half_life: Recency weighting: seconds after which a sample's weight halves
            (``None``: all samples weigh the same).
        fallback: The programmed default used while no model exists: an expression over
            the parameters (``programmed_navigation_time(start, goal)``), or just a
            function name, which is then called with all the parameters.
        min_rows: Fewest training rows.
        cv_folds: Folds of the cross-validation.
        fit_budget: Seconds the learner may train (``learner.fit-budget``); ``None``:
            the caller's default (:data:`DEFAULT_FIT_BUDGET` for ``roll learn``).
        file: The spec file.
        doc_hash: Hash of the spec's own content.
        lines: Lines of the top-level keys.
        doc: Documentation text.
        text: The spec file's text.
    """

    name: str
    function: str
    params: tuple[str, ...]
    experience: str
    features: tuple[str, ...]
    target: str
    learner: str
    learner_params: Mapping[str, Any]
    output: Output
    half_life: float | None
    fallback: str | None
    min_rows: int
    cv_folds: int
    file: str
    doc_hash: str
    lines: Mapping[str, int | None] = field(default_factory=dict)
    doc: str = ""
    text: str = ""
    fit_budget: float | None = None

    def line(self, key: str) -> int | None:
        """The line of a top-level key of the spec."""
        return self.lines.get(key)


def parse_duration(v: Any, *, file: str, line: int | None, what: str = "a half-life") -> float:
    """Seconds from a number or a text such as ``90``, ``30min``, ``12h``, ``7d``."""
    try:
        secs = _parse_duration(v)
    except ValueError as exc:
        raise SpecError(str(exc), file=file, line=line) from None
    if not secs > 0 or secs == float("inf"):
        raise SpecError(f"{what} must be a positive, finite duration", file=file, line=line)
    return secs


def parse_function(text: str, *, file: str, line: int | None) -> tuple[str, tuple[str, ...]]:
    """``name(a, b)`` -> (``name``, (``a``, ``b``))."""
    m = _FUNCTION_RE.match(text)
    if not m:
        raise SpecError(f"function must look like name(param, ...), got {text!r}", file=file, line=line)
    params = tuple(p.strip() for p in m.group(2).split(",") if p.strip())
    if len(set(params)) != len(params):
        raise SpecError(f"function {m.group(1)!r} names a parameter twice", file=file, line=line)
    return m.group(1), params


def load_learning_spec(path: str | Path) -> LearningSpec:
    """Load, validate and parse a learning-problem spec.

    Raises:
        SpecError: malformed YAML, schema violations, a bad function signature or duration,
            an abstraction that cannot be found.
    """
    file = str(path)
    doc, text = read_yaml(path)
    validate(doc, "learning", file)
    return replace(parse_learning(doc, file), text=text)


def parse_learning(doc: Any, file: str) -> LearningSpec:
    """Turn a validated document into a :class:`LearningSpec`."""
    lp = doc[KEY]

    def ln(key: str) -> int | None:
        return line_of(doc, [KEY, key])

    function, params = parse_function(lp["function"], file=file, line=ln("function"))
    features = tuple(lp["features"])
    target = lp["target"]
    if target in features:
        raise SpecError(f"the target {target!r} is also listed as a feature", file=file, line=ln("target"))
    learner = lp.get("learner") or {}
    recency = lp.get("recency")
    half_life = (parse_duration(recency["half-life"], file=file, line=line_of(doc, [KEY, "recency", "half-life"]))
                 if recency else None)
    lines = {k: ln(k) for k in lp}
    lines["learner.class"] = line_of(doc, [KEY, "learner", "class"])
    lines["learner.params"] = line_of(doc, [KEY, "learner", "params"])
    lines["learner.fit-budget"] = line_of(doc, [KEY, "learner", "fit-budget"])
    budget = learner.get("fit-budget")
    fit_budget = (parse_duration(budget, file=file, line=lines["learner.fit-budget"], what="learner.fit-budget")
                  if budget is not None else None)
    return LearningSpec(
        name=lp["name"], function=function, params=params, experience=lp["experience"], features=features,
        target=target, learner=learner.get("class", DEFAULT_LEARNER),
        learner_params=dict(learner.get("params") or {}), output=Output(lp.get("output", "predict")),
        half_life=half_life, fallback=lp.get("fallback"), min_rows=int(lp.get("min-rows", DEFAULT_MIN_ROWS)),
        cv_folds=int(lp.get("cv-folds", DEFAULT_CV_FOLDS)), file=file,
        doc_hash=hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest(),
        lines=lines, doc=lp.get("doc", ""), fit_budget=fit_budget)
