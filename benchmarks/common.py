"""Helpers for side-by-side measurements: medians with min and max, and ratios."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Stat:
    """Median, min and max of repeated measurements (seconds or any unit)."""

    median: float
    lo: float
    hi: float
    n: int

    def fmt(self, unit: str = "s", scale: float = 1.0, digits: int = 3) -> str:
        """``median (min–max) unit``."""
        return (f"{self.median * scale:.{digits}f} {unit} "
                f"(min {self.lo * scale:.{digits}f}, max {self.hi * scale:.{digits}f}, n={self.n})")


def stat(values: Sequence[float]) -> Stat:
    """Summarise measurements."""
    return Stat(statistics.median(values), min(values), max(values), len(values))


def side_by_side(fns: dict[str, Callable[[], object]], reps: int) -> dict[str, list[float]]:
    """Time each function ``reps`` times, interleaved (a, b, a, b, ...) so that the
    machine's noise hits all of them alike. Returns wall seconds per function."""
    out: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(reps):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            out[name].append(time.perf_counter() - t0)
    return out


def ratio_stat(num: Sequence[float], den: Sequence[float]) -> Stat:
    """Per-repetition ratios num/den, summarised."""
    return stat([a / b for a, b in zip(num, den, strict=True)])
