"""How robust each Figure 7 claim is over seeds: on how many seeds it holds, and the
pooled ratio with a bootstrap interval over seeds.

A pooled pass on three seeds can hide a claim that holds on one of them (docs/figure7.md).
For each claim this module reports:

* **holds on k of n seeds**: the claim checked on each seed's rows alone
  (:func:`roll_cli.evaluation.figure7.check_claims` on one seed);
* **the pooled ratio**: the ratio the claim tests (``Claim.ratio``), on all seeds'
  rows, as ``report.md``'s claims table has it;
* **a bootstrap interval of the pooled ratio over seeds** (percentile method): resample
  the seeds with replacement :data:`BOOTSTRAP_RESAMPLES` times with
  ``random.Random(BOOTSTRAP_SEED)``, recompute the pooled ratio on each resample (a seed
  drawn twice counts twice), and take the 5 % and 95 % quantiles (linear interpolation,
  numpy's default). The seed is the unit: the iterations of one seed share its store and
  its trees, so they are not independent samples.

Everything is a pure function of the measured rows; stdlib only (no numpy, so importing
it stays cheap). Per resample only per-seed sums are added up, so 2000 resamples of ten
seeds take well under a second.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass

from roll_cli.evaluation.figure7 import (
    CLAIM_TESTS,
    NATURAL,
    Claim,
    Row,
    WindowMean,
    check_claims,
    claims_from,
    second_reading,
    second_reading_from,
)

#: Bootstrap resamples of the seeds.
BOOTSTRAP_RESAMPLES = 2000
#: The bootstrap's random seed (fixed: the same rows give the same interval).
BOOTSTRAP_SEED = 0
#: The interval's confidence.
CONFIDENCE = 0.90


@dataclass(frozen=True, slots=True)
class ClaimRobustness:
    """One claim over several seeds.

    Attributes:
        label: ``1`` .. ``6``, or ``3b`` for claim 3's second reading.
        text: The claim, as the claims table states it.
        ratio_name: What the ratio is (e.g. ``natural / programmed``).
        test: The test the ratio must pass (e.g. ``≤ 1.1``).
        seeds: How many seeds were checked.
        holds: On how many of them the claim holds.
        failed_seeds: The seeds on which it does not hold.
        seed_ratios: The ratio of each seed, by seed.
        pooled_ratio: The ratio on all seeds' rows.
        pooled_passed: Whether the claim holds on all seeds' rows together.
        ci_low: Lower end of the bootstrap interval of the pooled ratio.
        ci_high: Upper end.
    """

    label: str
    text: str
    ratio_name: str
    test: str
    seeds: int
    holds: int
    failed_seeds: tuple[int, ...]
    seed_ratios: dict[int, float]
    pooled_ratio: float
    pooled_passed: bool
    ci_low: float
    ci_high: float

    @property
    def holds_text(self) -> str:
        """``holds on 7 of 10 seeds``."""
        return f"holds on {self.holds} of {self.seeds} seed{'s' if self.seeds != 1 else ''}"

    def to_json(self) -> dict[str, object]:
        """Plain data."""
        return {"claim": self.label, "text": self.text, "ratio": self.ratio_name, "test": self.test,
                "seeds": self.seeds, "holds": self.holds, "failed_seeds": list(self.failed_seeds),
                "seed_ratios": {str(k): _num(v) for k, v in self.seed_ratios.items()},
                "pooled_ratio": _num(self.pooled_ratio), "pooled_passed": self.pooled_passed,
                "ci": [_num(self.ci_low), _num(self.ci_high)], "confidence": CONFIDENCE}


def _num(x: float) -> float | None:
    return None if math.isnan(x) else round(x, 4)


class _SeedSums:
    """Per seed and window: the sum and count of a predictor's errors, cached."""

    def __init__(self, rows: Sequence[Row]) -> None:
        self.by_seed: dict[int, list[Row]] = {}
        for r in rows:
            self.by_seed.setdefault(r.seed, []).append(r)
        self._cache: dict[tuple[int, str, int, int], tuple[float, int]] = {}

    def sums(self, seed: int, p: str, a: int, b: int) -> tuple[float, int]:
        key = (seed, p, a, b)
        got = self._cache.get(key)
        if got is None:
            vals = [r.mae_s for r in self.by_seed.get(seed, ()) if r.predictor == p and a <= r.iteration <= b]
            got = self._cache[key] = (math.fsum(vals), len(vals))
        return got

    def mean_over(self, counts: dict[int, int]) -> WindowMean:
        """The window mean over a multiset of seeds (seed -> times drawn)."""
        def mean(p: str, a: int, b: int) -> float:
            total, n = 0.0, 0
            for s, k in counts.items():
                t, c = self.sums(s, p, a, b)
                total += k * t
                n += k * c
            return total / n if n else float("nan")
        return mean


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q`` quantile (0..1) of ``values`` by linear interpolation between order
    statistics (numpy's default method); NaN for no values."""
    v = sorted(values)
    if not v:
        return float("nan")
    pos = q * (len(v) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (pos - lo)


def robustness(rows: Sequence[Row], second: Sequence[Row] = (), *, switch_at: int = 15, iterations: int = 30,
               resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED,
               confidence: float = CONFIDENCE) -> list[ClaimRobustness]:
    """Each claim over the seeds of ``rows``: per-seed passes, the pooled ratio and its
    bootstrap interval over seeds (see the module doc). ``second`` are the rows of
    claim 3's second reading (:func:`roll_cli.evaluation.figure7.second_reading`); with
    them a ``3b`` entry follows claim 3."""
    seeds = sorted({r.seed for r in rows})
    if not seeds:
        return []
    sums, sums2 = _SeedSums(rows), _SeedSums(second)
    second_seeds = sorted({r.seed for r in second if r.predictor == NATURAL and r.iteration == switch_at + 1})

    def claims_on(mean: WindowMean, mean2: WindowMean | None) -> list[Claim]:
        out = claims_from(mean, switch_at=switch_at, iterations=iterations)
        if mean2 is not None:
            out.append(second_reading_from(mean2, mean, switch_at=switch_at))
        return out

    pooled = check_claims(rows, switch_at=switch_at, iterations=iterations)
    sr = second_reading(rows, second, switch_at=switch_at)
    if sr is not None:
        pooled.append(sr)
    per_seed: dict[int, list[Claim]] = {}
    for s in seeds:
        one = {s: 1}
        per_seed[s] = claims_on(sums.mean_over(one), sums2.mean_over(one) if s in second_seeds else None)

    rng = random.Random(seed)
    boot: dict[str, list[float]] = {c.label: [] for c in pooled}
    for _ in range(resamples):
        counts: dict[int, int] = {}
        for s in rng.choices(seeds, k=len(seeds)):
            counts[s] = counts.get(s, 0) + 1
        with_second = sr is not None and all(s in second_seeds for s in counts)
        for c in claims_on(sums.mean_over(counts), sums2.mean_over(counts) if with_second else None):
            if not math.isnan(c.ratio):
                boot[c.label].append(c.ratio)

    tail = (1.0 - confidence) / 2
    out: list[ClaimRobustness] = []
    for c in pooled:
        mine = {s: next((x for x in per_seed[s] if x.label == c.label), None) for s in seeds}
        checked = {s: x for s, x in mine.items() if x is not None}
        name, test = CLAIM_TESTS.get(c.number, ("", ""))
        if c.reading == "second":
            name = "natural, iter. 15 tree / before" if switch_at == 15 else "natural, pre-switch tree / before"
        out.append(ClaimRobustness(
            label=c.label, text=c.text, ratio_name=name, test=test, seeds=len(checked),
            holds=sum(x.passed for x in checked.values()),
            failed_seeds=tuple(s for s, x in checked.items() if not x.passed),
            seed_ratios={s: x.ratio for s, x in checked.items()},
            pooled_ratio=c.ratio, pooled_passed=c.passed,
            ci_low=percentile(boot[c.label], tail), ci_high=percentile(boot[c.label], 1.0 - tail)))
    return out


def _fmt(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{x:.2f}"


def robustness_markdown(robs: Sequence[ClaimRobustness]) -> str:
    """The robustness table as Markdown (``report.md`` and docs/figure7.md)."""
    lines = [f"| # | ratio tested | test | holds on | pooled ratio | {CONFIDENCE:.0%} interval over seeds "
             "| seeds where it fails |", "|---|---|---|---|---|---|---|"]
    for r in robs:
        failed = ", ".join(map(str, r.failed_seeds)) or "none"
        lines.append(f"| {r.label} | {r.ratio_name} | {r.test} | {r.holds} of {r.seeds} seeds | "
                     f"{_fmt(r.pooled_ratio)} | {_fmt(r.ci_low)}–{_fmt(r.ci_high)} | {failed} |")
    return "\n".join(lines)


__all__ = ["BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "CONFIDENCE", "ClaimRobustness", "percentile", "robustness",
           "robustness_markdown"]
