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
        f = float(value)
        if math.isnan(f) or math.isinf(f):  # JSON's NaN/Infinity read back as floats
            return ValueKind.JSON, None, json.dumps(f)
        return ValueKind.NUM, f, None
    if isinstance(value, str):
        return ValueKind.STR, None, value
    if isinstance(value, Pose):
        return ValueKind.POSE, None, json.dumps([value.x, value.y, value.z, value.yaw])
    return ValueKind.JSON, None, json.dumps(to_plain(value))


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
        x, y, z, yaw = json.loads(text or "[0,0,0,0]")
        return Pose(x, y, z, yaw)
    return json.loads(text or "null")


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
