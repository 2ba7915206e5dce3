"""The report's automata page (stub: being written)."""

from __future__ import annotations

PAGE = None
