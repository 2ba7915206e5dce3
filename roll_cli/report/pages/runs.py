"""The report's runs page (stub: being written)."""

from __future__ import annotations

PAGE = None
