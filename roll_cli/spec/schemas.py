"""The JSON Schemas shipped as package data, and validation with line numbers."""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

from roll_cli.core.errors import SpecError
from roll_cli.spec.files import quote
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


def _describe(error: Any, named: bool = True) -> str:
    """One schema problem in words. For a file the user named, a value of the file is
    quoted on one short line (:func:`roll_cli.spec.files.quote`); for a file the user did
    not name, neither its values nor its keys are shown (:func:`_safe_message`)."""
    if not named:
        return _safe_message(error)
    where = "/".join(quote(p, 24) if not isinstance(p, (str, int)) else str(p)[:24] for p in error.absolute_path)
    msg = error.message
    inst = error.instance
    try:
        shown = repr(inst)
    except Exception:
        shown = ""
    if shown and msg.startswith(shown):  # jsonschema starts most messages with the value's repr
        msg = quote(inst) + msg[len(shown):]
    msg = msg.replace("\n", " ")
    if len(msg) > 300:
        msg = msg[:299] + "…"
    return f"{msg} (at {where})" if where else msg


def _safe_message(error: Any) -> str:
    """A schema problem described by the schema alone (the words come from roll's schema,
    never from the document)."""
    v, want = error.validator, error.validator_value
    if v == "type":
        return f"a value is not of type {want if isinstance(want, str) else ' or '.join(want)}"
    if v == "required" and isinstance(error.instance, dict):
        missing = [k for k in want if k not in error.instance]
        return f"a required key is missing ({', '.join(map(str, missing))})" if missing else "a required key is missing"
    if v in ("additionalProperties", "unevaluatedProperties"):
        return "a key is not allowed here"
    if v == "propertyNames":
        return "a key is not a valid name"
    if v in ("enum", "const"):
        return "a value is not one of those allowed"
    if v in ("pattern", "format"):
        return "a value does not have the required form"
    if v in ("minLength", "maxLength", "minItems", "maxItems", "minProperties", "maxProperties"):
        return f"a value breaks the schema's {v} of {want}"
    if v in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "multipleOf"):
        return f"a number breaks the schema's {v} of {want}"
    if v in ("oneOf", "anyOf", "allOf", "not"):
        return "a value matches none of the allowed forms"
    return f"the schema's {v} check failed"


def validate(doc: Any, kind: str, file: str, *, named: bool = True) -> None:
    """Validate a loaded document against its kind's schema.

    Args:
        doc: The loaded document.
        kind: Its kind (one of :data:`SCHEMA_KINDS`).
        file: Its file.
        named: ``False`` for a file the user did not name (a referenced file): the error
            then gives its name and line but none of its values or keys.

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
    line = line_of(doc, list(best.absolute_path)) or 1
    others = sorted(((line_of(doc, list(e.absolute_path)) or 0, _describe(_deepest(e), named))
                     for e in errors if e is not best), key=lambda x: x[0])
    more = "".join(f"; also line {ln}: {msg}" if ln else f"; also: {msg}" for ln, msg in others[:_MORE])
    if len(others) > _MORE:
        more += f" (and {len(others) - _MORE} more problem(s))"
    raise SpecError(f"schema violation: {_describe(best, named)}{more}", file=file, line=line)


#: How many further schema problems an error message lists after the first.
_MORE = 4


def _deepest(error: Any) -> Any:
    """The most specific error inside one of jsonschema's (``oneOf`` errors nest)."""
    import jsonschema

    try:
        return jsonschema.exceptions.best_match([error])
    except TypeError:
        return error
