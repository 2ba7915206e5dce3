"""The Figure 7 claim checks, the CSV round trip and the plot, on hand-made rows."""

from __future__ import annotations

from pathlib import Path

import pytest

from roll_cli.evaluation import score
from roll_cli.evaluation.figure7 import (
    ARTIFICIAL,
    NATURAL,
    PROGRAMMED,
    Row,
    check_claims,
    plot,
    read_csv,
    report,
    window,
    write_csv,
)


def _rows(nat: list[float], art: list[float], prog: list[float]) -> list[Row]:
    out = []
    for i, (n, a, p) in enumerate(zip(nat, art, prog, strict=True), start=1):
        plan = "set-the-table" if i <= 15 else "cook-pasta"
        out += [Row(1, i, plan, NATURAL, 7 * i, n), Row(1, i, plan, ARTIFICIAL, 30 * i, a),
                Row(1, i, plan, PROGRAMMED, 0, p)]
    return out


def paper_like() -> list[Row]:
    """Curves shaped like the paper's Figure 7."""
    nat = [3.0] * 10 + [1.0] * 5 + [4.0] + [2.0] * 9 + [0.8] * 5
    art = [2.0] * 30
    prog = [1.0] * 30
    return _rows(nat, art, prog)


def test_score_mae_rmse_bias() -> None:
    s = score("x", [1.0, 3.0], [2.0, 2.0], n_train=5)
    assert (s.n, s.mae, s.rmse, s.bias, s.n_train) == (2, 1.0, 1.0, 0.0, 5)
    with pytest.raises(ValueError):
        score("x", [], [])


def test_window_is_mean_over_inclusive_range() -> None:
    rows = paper_like()
    assert window(rows, NATURAL, 11, 15) == pytest.approx(1.0)
    assert window(rows, NATURAL, 15, 16) == pytest.approx(2.5)


def test_paper_shaped_curves_pass_all_claims() -> None:
    claims = check_claims(paper_like())
    assert [c.number for c in claims] == [1, 2, 3, 4, 5, 6]
    assert all(c.passed for c in claims), [c for c in claims if not c.passed]


def test_each_claim_can_fail() -> None:
    # natural far worse than programmed before the switch: claim 1 fails
    nat = [3.0] * 30
    claims = {c.number: c.passed for c in check_claims(_rows(nat, [2.0] * 30, [1.0] * 30))}
    assert claims[1] is False and claims[3] is False and claims[4] is False
    # artificial as good as programmed: claims 2 and 5 fail
    claims = {c.number: c.passed for c in check_claims(_rows([1.0] * 30, [1.0] * 30, [1.0] * 30))}
    assert claims[2] is False and claims[5] is False
    # artificial decays at the switch: claim 6 fails
    art = [2.0] * 15 + [4.0] * 15
    claims = {c.number: c.passed for c in check_claims(_rows([1.0] * 30, art, [1.0] * 30))}
    assert claims[6] is False


def test_csv_round_trip_plot_and_report(tmp_path: Path) -> None:
    rows = paper_like()
    csv_path = write_csv(rows, tmp_path / "figure7.csv")
    assert csv_path.read_text().splitlines()[0] == "seed,iteration,plan,predictor,n_train,mae_s"
    back = read_csv(csv_path)
    assert sorted(back, key=lambda r: (r.iteration, r.predictor)) == sorted(rows, key=lambda r: (r.iteration, r.predictor))
    png = plot(rows + [Row(2, r.iteration, r.plan, r.predictor, r.n_train, r.mae_s * 1.1) for r in rows],
               tmp_path / "figure7.png", switch_at=15)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = report(rows, check_claims(rows), tmp_path / "report.md").read_text()
    assert md.count("PASS") == 6 and "FAIL" not in md
