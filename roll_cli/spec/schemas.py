"""The JSON Schemas shipped as package data, and validation with line numbers."""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

from roll_cli.core.errors import SpecError
from roll_cli.spec.loader import line_of

#: Spec kinds and the top-level key that identifies each in a file.
SCHEMA_KINDS: dict[str, str] = {
    "plan": "plans",
    "world": "world",
    "experience": "automata",
    "abstraction": "abstraction",
    "learning": "learning-problem",
    "behaviour": "behaviour-model",
}


@cache
def load_schema(kind: str) -> dict[str, Any]:
    """The JSON Schema of a spec kind (one of :data:`SCHEMA_KINDS`)."""
    if kind not in SCHEMA_KINDS:
        raise SpecError(f"unknown spec kind {kind!r}; known: {', '.join(SCHEMA_KINDS)}")
    text = resources.files("roll_cli.spec").joinpath("schemas", f"{kind}.schema.json").read_text("utf-8")
    return json.loads(text)


@cache
def _validator(kind: str) -> Any:
    import jsonschema

    schema = load_schema(kind)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def detect_kind(doc: Any, file: str) -> str:
    """Tell which kind of spec a loaded document is, from its top-level key."""
    if isinstance(doc, dict):
        for kind, key in SCHEMA_KINDS.items():
            if key in doc:
                return kind
        if "automaton" in doc:
            return "experience"
    keys = ", ".join(f"'{k}'" for k in SCHEMA_KINDS.values())
    raise SpecError(f"cannot tell what kind of spec this is: expected a top-level key, one of {keys}",
                    file=file, line=getattr(doc, "line", 1))


def _describe(error: Any) -> str:
    where = "/".join(str(p) for p in error.absolute_path)
    msg = error.message
    if len(msg) > 300:
        msg = msg[:300] + "..."
    return f"{msg} (at {where})" if where else msg


def validate(doc: Any, kind: str, file: str) -> None:
    """Validate a loaded document against its kind's schema.

    Raises:
        SpecError: naming the file, the line of the offending value and what is wrong.
            When there are several errors, the most relevant is raised first and up to
            four others follow, by line.
    """
    import jsonschema

    validator = _validator(kind)
    errors = list(validator.iter_errors(doc))
    if not errors:
        return
    # Prefer the most specific error of each branch (jsonschema's relevance heuristic).
    try:
        best = jsonschema.exceptions.best_match(errors)
    except TypeError:  # its ordering compares paths; a YAML key 0 beside 'goal' cannot be ordered
        best = min(errors, key=lambda e: (len(e.absolute_path), [str(p) for p in e.absolute_path]))
    line = line_of(doc, list(best.absolute_path))
    others = sorted(((line_of(doc, list(e.absolute_path)) or 0, _describe(_deepest(e)))
                     for e in errors if e is not best), key=lambda x: x[0])
    more = "".join(f"; also line {ln}: {msg}" if ln else f"; also: {msg}" for ln, msg in others[:_MORE])
    if len(others) > _MORE:
        more += f" (and {len(others) - _MORE} more problem(s))"
    raise SpecError(f"schema violation: {_describe(best)}{more}", file=file, line=line)


#: How many further schema problems an error message lists after the first.
_MORE = 4


def _deepest(error: Any) -> Any:
    """The most specific error inside one of jsonschema's (``oneOf`` errors nest)."""
    import jsonschema

    try:
        return jsonschema.exceptions.best_match([error])
    except TypeError:
        return error
