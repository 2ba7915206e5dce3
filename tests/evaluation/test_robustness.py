"""Robustness of the Figure 7 claims over seeds: per-seed passes, the pooled ratio and
its bootstrap interval over seeds, and claim 3's second reading; on hand-made rows."""

from __future__ import annotations

import math

import pytest

from roll_cli.evaluation.figure7 import ARTIFICIAL, NATURAL, PROGRAMMED, Row, check_claims, second_reading
from roll_cli.evaluation.robustness import percentile, robustness, robustness_markdown


def _seed_rows(seed: int, *, art: float = 2.0, nat_switch: float = 4.0) -> list[Row]:
    """Paper-shaped curves for one seed: programmed 1 s; artificial ``art`` s throughout;
    natural 3 s, 1 s over W(11,15), ``nat_switch`` at iteration 16, then 2 s and 0.8 s."""
    nat = [3.0] * 10 + [1.0] * 5 + [nat_switch] + [2.0] * 9 + [0.8] * 5
    out = []
    for i in range(1, 31):
        plan = "set-the-table" if i <= 15 else "cook-pasta"
        out += [Row(seed, i, plan, PROGRAMMED, 0, 1.0), Row(seed, i, plan, NATURAL, 7 * i, nat[i - 1]),
                Row(seed, i, plan, ARTIFICIAL, 30 * i, art)]
    return out


def _by(robs: list, label: str):  # noqa: ANN001, ANN202 - a test helper
    return next(r for r in robs if r.label == label)


def test_counts_the_seeds_on_which_each_claim_holds() -> None:
    # claim 2 (artificial >= 1.3 x programmed) holds on seeds 1, 2 and 4, not on seed 3
    rows = [*_seed_rows(1, art=2.0), *_seed_rows(2, art=1.8), *_seed_rows(3, art=1.1), *_seed_rows(4, art=1.5)]
    robs = robustness(rows)
    assert [r.label for r in robs] == ["1", "2", "3", "4", "5", "6"]
    c2 = _by(robs, "2")
    assert (c2.holds, c2.seeds, c2.failed_seeds) == (3, 4, (3,))
    assert c2.holds_text == "holds on 3 of 4 seeds"
    assert c2.seed_ratios == pytest.approx({1: 2.0, 2: 1.8, 3: 1.1, 4: 1.5})
    assert all(r.holds == 4 for r in robs if r.label != "2")


def test_the_pooled_ratio_is_the_claims_tables() -> None:
    rows = [*_seed_rows(1, art=2.0, nat_switch=1.0), *_seed_rows(2, art=1.2, nat_switch=5.0)]
    robs = robustness(rows)
    for c in check_claims(rows):
        r = _by(robs, str(c.number))
        assert r.pooled_ratio == pytest.approx(c.ratio) and r.pooled_passed is c.passed
    # claim 3 holds pooled (3.0 / 1.0) but on one seed of two
    c3 = _by(robs, "3")
    assert c3.pooled_passed and c3.pooled_ratio == pytest.approx(3.0) and (c3.holds, c3.failed_seeds) == (1, (1,))


def test_the_bootstrap_interval_resamples_seeds() -> None:
    """Two seeds with artificial/programmed ratios 1.1 and 2.0: a resample is {a, a},
    {a, b} or {b, b} (probabilities 1/4, 1/2, 1/4), so the 5 % and 95 % quantiles are the
    two seeds' own ratios, and the pooled ratio (1.55) lies inside."""
    rows = [*_seed_rows(1, art=1.1), *_seed_rows(2, art=2.0)]
    c2 = _by(robustness(rows), "2")
    assert c2.ci_low == pytest.approx(1.1) and c2.ci_high == pytest.approx(2.0)
    assert c2.pooled_ratio == pytest.approx(1.55) and c2.ci_low < c2.pooled_ratio < c2.ci_high


def test_the_interval_narrows_with_seeds_and_is_reproducible() -> None:
    arts = [1.1, 2.0, 1.4, 1.7, 1.2, 1.9, 1.5, 1.6, 1.3, 1.8]
    rows = [r for s, a in enumerate(arts, start=1) for r in _seed_rows(s, art=a)]
    c2 = _by(robustness(rows), "2")
    few = _by(robustness(rows[: 2 * 90]), "2")
    assert c2.ci_high - c2.ci_low < few.ci_high - few.ci_low
    assert min(arts) < c2.ci_low < c2.pooled_ratio < c2.ci_high < max(arts)
    again = _by(robustness(rows), "2")
    assert (again.ci_low, again.ci_high) == (c2.ci_low, c2.ci_high)  # a fixed bootstrap seed
    other = _by(robustness(rows, seed=1), "2")
    assert (other.ci_low, other.ci_high) != (c2.ci_low, c2.ci_high)


def test_one_seed_gives_a_point_interval() -> None:
    c5 = _by(robustness(_seed_rows(7)), "5")
    assert c5.seeds == 1 and c5.ci_low == c5.ci_high == pytest.approx(c5.pooled_ratio)


def test_claim_5_ratio_is_against_the_better_of_programmed_and_natural() -> None:
    c5 = next(c for c in check_claims(_seed_rows(1, art=2.0)) if c.number == 5)
    assert c5.ratio == pytest.approx(2.0 / 1.0) and c5.passed
    c5 = next(c for c in check_claims(_seed_rows(1, art=0.9)) if c.number == 5)
    assert c5.ratio == pytest.approx(0.9) and not c5.passed


def test_percentile_is_linear_between_order_statistics() -> None:
    assert percentile([3.0, 1.0, 2.0, 4.0], 0.5) == pytest.approx(2.5)
    assert percentile(list(map(float, range(101))), 0.05) == pytest.approx(5.0)
    assert percentile([1.0, 2.0], 0.05) == pytest.approx(1.05)
    assert math.isnan(percentile([], 0.5))


def _second(seed: int, nat: float) -> list[Row]:
    return [Row(seed, 16, "cook-pasta", PROGRAMMED, 0, 1.0), Row(seed, 16, "cook-pasta", NATURAL, 105, nat),
            Row(seed, 16, "cook-pasta", ARTIFICIAL, 450, 2.0)]


def test_second_reading_compares_the_pre_switch_tree_with_its_window() -> None:
    rows = [*_seed_rows(1, nat_switch=0.5), *_seed_rows(2, nat_switch=0.5)]  # the protocol's claim 3 fails
    second = [*_second(1, 3.0), *_second(2, 1.0)]
    sr = second_reading(rows, second)
    assert sr is not None and sr.label == "3b" and sr.reading == "second"
    assert sr.ratio == pytest.approx(2.0) and sr.passed  # (3.0 + 1.0) / 2 over W(11,15) = 1.0
    assert "second reading" in sr.text
    robs = robustness(rows, second)
    assert [r.label for r in robs] == ["1", "2", "3", "4", "5", "6", "3b"]
    b = _by(robs, "3b")
    assert (b.holds, b.failed_seeds) == (1, (2,)) and b.seed_ratios == pytest.approx({1: 3.0, 2: 1.0})
    assert b.ci_low == pytest.approx(1.0) and b.ci_high == pytest.approx(3.0)
    assert _by(robs, "3").holds == 0
    assert second_reading(rows, []) is None


def test_markdown_table_states_each_claim_by_its_seeds() -> None:
    rows = [*_seed_rows(1, art=2.0), *_seed_rows(2, art=1.1)]
    md = robustness_markdown(robustness(rows))
    lines = md.splitlines()
    assert lines[0].startswith("| # | ratio tested | test | holds on | pooled ratio |")
    assert "| 2 | artificial / programmed | ≥ 1.3 | 1 of 2 seeds | 1.55 | 1.10–2.00 | 2 |" in lines
    assert "| PASS |" not in md and "| FAIL |" not in md  # the claims table's counts stay its own
