"""``roll report``: a self-contained HTML report of a store."""

from __future__ import annotations
