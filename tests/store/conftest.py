"""Store tests name their store explicitly; a ROLL_STORE of the environment must not leak in."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _no_env_store(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROLL_STORE", raising=False)
