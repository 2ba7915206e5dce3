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
    # 7 natural examples per set-the-table run, 30 artificial per iteration (as the paper)
    assert int(by[(15, "artificial")]["n_train"]) == 450
    assert int(by[(30, "artificial")]["n_train"]) == 900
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


def test_claim_2_artificial_clearly_worse(result: Figure7Result) -> None:
    c = claim(result, 2)
    assert c.passed, c.measured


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
