"""The acceptance test: the paper's Figure 7 protocol, run in full through the stages
(collect, abstract, learn, evaluate) on a real store and the pybullet kitchen, for one
fixed seed; each of the paper's claims is one test.

A claim that does not emerge from the honest simulation is marked
``xfail(strict=True)`` with the figures measured when it was marked, so the test turns
red the day the claim starts to hold. Nothing here (nor in the world or the protocol)
knows which data is natural; see docs/figure7.md for why a claim fails.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import pytest

from roll_cli.evaluation.figure7 import CSV_COLUMNS, Claim
from roll_cli.stages.experiment import Figure7Result, figure7

ROOT = Path(__file__).resolve().parents[2]
SEED = 1


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> Figure7Result:
    out = tmp_path_factory.mktemp("figure7")
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        return figure7([SEED], iterations=30, switch_at=15, out=out, jobs=2)
    finally:
        os.chdir(cwd)


def claim(result: Figure7Result, n: int) -> Claim:
    return next(c for c in result.claims if c.number == n)


def test_outputs(result: Figure7Result) -> None:
    with (result.out / "figure7.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 30 * 3
    by = {(int(r["iteration"]), r["predictor"]): r for r in rows}
    # 30 artificial navigation tasks per iteration and about 7 natural ones per
    # set-the-table run, as in the paper; n_train counts the successful ones (a random goal
    # can be unreachable or time out), so it may fall a little short of 450 and 900.
    assert 430 <= int(by[(15, "artificial")]["n_train"]) <= 450
    assert 860 <= int(by[(30, "artificial")]["n_train"]) <= 900
    assert 90 <= int(by[(15, "natural")]["n_train"]) <= 120
    assert {r["plan"] for r in rows if int(r["iteration"]) <= 15} == {"set-the-table"}
    assert {r["plan"] for r in rows if int(r["iteration"]) > 15} == {"cook-pasta"}
    assert all(float(r["mae_s"]) > 0 for r in rows)
    assert (result.out / "figure7.png").read_bytes()[:4] == b"\x89PNG"
    report = (result.out / "report.md").read_text()
    assert report.count("| PASS |") + report.count("| FAIL |") == 6


def test_claim_1_natural_about_programmed(result: Figure7Result) -> None:
    c = claim(result, 1)
    assert c.passed, c.measured


@pytest.mark.xfail(strict=True, reason=(
    "does not emerge for seed 1: W(11,15) artificial 1.835 s vs programmed 1.856 s, ratio 0.99 < 1.3 "
    "(seeds 1-10: holds on 2 of 10, pooled 1.21). Random goals cover the same kitchen, "
    "so the artificial tree also learns the detours around the table; see docs/figure7.md"))
def test_claim_2_artificial_clearly_worse(result: Figure7Result) -> None:
    c = claim(result, 2)
    assert c.passed, c.measured


@pytest.mark.xfail(strict=True, reason=(
    "does not emerge for seed 1: iteration 16 natural 0.199 s vs W(11,15) 0.873 s, ratio 0.23 < 2 "
    "(seeds 1-10: holds on 1 of 10, pooled 0.59). At iteration 16 the natural tree has already learned the first "
    "cook-pasta run's 10 navigations (step 1 precedes step 4), and those short moves between fixed "
    "places repeat with little variation; see docs/figure7.md"))
def test_claim_3_natural_jumps_at_the_switch(result: Figure7Result) -> None:
    c = claim(result, 3)
    assert c.passed, c.measured


def test_claim_4_natural_beats_programmed_again(result: Figure7Result) -> None:
    c = claim(result, 4)
    assert c.passed, c.measured


def test_claim_5_artificial_still_worse(result: Figure7Result) -> None:
    c = claim(result, 5)
    assert c.passed, c.measured


def test_claim_6_artificial_no_decay(result: Figure7Result) -> None:
    c = claim(result, 6)
    assert c.passed, c.measured
