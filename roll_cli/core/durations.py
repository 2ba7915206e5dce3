"""Durations written as text in specs and on the command line: the one parser."""

from __future__ import annotations

import re

_PART = re.compile(r"(\d+(?:\.\d+)?)\s*(w|d|h|min|m|s)")
_UNITS = {"w": 604_800.0, "d": 86_400.0, "h": 3_600.0, "min": 60.0, "m": 60.0, "s": 1.0}

#: How durations are written, for error messages.
DURATION_HELP = "seconds, or text like 45s, 30m (or 30min), 12h, 7d, 2w, 1d12h"


def parse_duration(text: str | int | float) -> float:
    """Seconds from a number of seconds or text such as ``7d``, ``30min`` or ``1d12h``.

    Raises:
        ValueError: the text is not such a duration (callers add the file and line).
    """
    if isinstance(text, bool):
        raise ValueError(f"not a duration: {text!r} (use {DURATION_HELP})")
    if isinstance(text, int | float):
        return float(text)
    t = str(text).strip().lower()
    try:
        return float(t)
    except ValueError:
        pass
    parts = _PART.findall(t)
    if not parts or _PART.sub("", t).strip():
        raise ValueError(f"not a duration: {text!r} (use {DURATION_HELP})")
    return sum(float(n) * _UNITS[u] for n, u in parts)
