"""The report's overview page (stub: being written)."""

from __future__ import annotations

PAGE = None
