"""Encoding of recorded values into plain data for the store, and back.

Kinds are explicit (one column says which), never guessed from the first value, which
was a known weakness of the original RoLL's MySQL store.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from enum import StrEnum
from typing import Any

from roll_cli.core.geometry import Pose


class ValueKind(StrEnum):
    """The stored kind of a datum's value."""

    NULL = "null"
    BOOL = "bool"
    NUM = "num"
    STR = "str"
    POSE = "pose"
    JSON = "json"


def encode_value(value: Any) -> tuple[ValueKind, float | None, str | None]:
    """Split a value into (kind, numeric column, text column).

    Numbers and bools go to the numeric column so the store can aggregate them in SQL;
    poses and structures go to the text column as JSON.
    """
    if value is None:
        return ValueKind.NULL, None, None
    if isinstance(value, bool):
        return ValueKind.BOOL, 1.0 if value else 0.0, None
    if isinstance(value, int | float):
        try:
            f = float(value)
        except OverflowError:  # an integer beyond floats: kept exactly, as a JSON number
            return ValueKind.JSON, None, strict_json(value)
        if not math.isfinite(f):  # strict JSON text "inf"/"-inf"/"nan"; read back as a float
            return ValueKind.JSON, None, strict_json(f)
        return ValueKind.NUM, f, None
    if isinstance(value, str):
        return ValueKind.STR, None, value
    if isinstance(value, Pose):
        return ValueKind.POSE, None, strict_json([value.x, value.y, value.z, value.yaw])
    return ValueKind.JSON, None, strict_json(value)


def decode_value(kind: str, num: float | None, text: str | None) -> Any:
    """Inverse of :func:`encode_value`."""
    k = ValueKind(kind)
    if k is ValueKind.NULL:
        return None
    if k is ValueKind.BOOL:
        return bool(num)
    if k is ValueKind.NUM:
        return float(num) if num is not None else None
    if k is ValueKind.STR:
        return text
    if k is ValueKind.POSE:
        return decode_pose(text or "[0,0,0,0]")
    v = json.loads(text or "null")
    if v.__class__ is str and v in _TAGGED:  # a top-level text is STR: this was a non-finite number
        return float(v)
    return v


def decode_pose(text: str) -> Pose:
    """A stored pose (``[x, y, z, yaw]``; a non-finite coordinate spelled as its tag)."""
    x, y, z, yaw = json.loads(text)
    return Pose(float(x), float(y), float(z), float(yaw))


#: The one convention for non-finite numbers in JSON (docs/decisions.md, "Non-finite numbers
#: in JSON"): strict JSON has no NaN or Infinity, so every JSON roll writes (output, export,
#: stored JSON columns) spells them as these strings; ``float()`` reads each of them back.
NONFINITE_JSON = {math.inf: "inf", -math.inf: "-inf"}
NAN_JSON = "nan"
_TAGGED = frozenset({"inf", "-inf", NAN_JSON})


def finite_or_tag(f: float) -> float | str:
    """A float as strict JSON carries it: itself if finite, else "inf", "-inf" or "nan"."""
    if math.isfinite(f):
        return f
    return NAN_JSON if math.isnan(f) else NONFINITE_JSON[f]


def _strict_plain(value: Any) -> Any:
    """:func:`to_plain`, then non-finite floats replaced by their tags (one walk)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else finite_or_tag(value)
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, Mapping) and not isinstance(value, Pose):
        return {str(k): _strict_plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict_plain(v) for v in value]
    plain = to_plain(value)  # poses, enums, rows with to_json, other sequences; repr() of the rest
    return plain if plain is value else _strict_plain(plain)


def strict_json(obj: Any, *, indent: int | None = None, sort_keys: bool = False) -> str:
    """The one way roll writes JSON: strict (no NaN/Infinity), non-finite floats as tags.

    Applies :func:`to_plain` first, so poses, enums and rows with ``to_json`` are accepted.
    """
    return json.dumps(_strict_plain(obj), indent=indent, sort_keys=sort_keys, allow_nan=False)


def to_plain(value: Any) -> Any:
    """Turn a value into JSON-able plain data (poses become dicts)."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, Pose):
        return value.to_json()
    if isinstance(value, StrEnum):
        return str(value)
    if isinstance(value, Mapping):
        return {str(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, Sequence):
        return [to_plain(v) for v in value]
    if hasattr(value, "to_json"):
        return value.to_json()
    return repr(value)
