"""The report's models page (stub: being written)."""

from __future__ import annotations

PAGE = None
