"""The report's figure7 page (stub: being written)."""

from __future__ import annotations

PAGE = None
