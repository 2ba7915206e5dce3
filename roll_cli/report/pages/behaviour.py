"""The report's behaviour page (stub: being written)."""

from __future__ import annotations

PAGE = None
