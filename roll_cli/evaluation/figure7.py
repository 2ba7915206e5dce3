"""Figure 7 of the paper: the claims, the CSV, the plot and the report.

Everything here is a pure function of the measured rows
(``seed, iteration, plan, predictor, n_train, mae_s``); nothing is fitted or adjusted.
The claims are the ones our acceptance issue states, read off the paper's section 4.
"""

from __future__ import annotations

import csv
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

NATURAL = "natural"
ARTIFICIAL = "artificial"
PROGRAMMED = "programmed"
PREDICTORS = (PROGRAMMED, NATURAL, ARTIFICIAL)
CSV_COLUMNS = ("seed", "iteration", "plan", "predictor", "n_train", "mae_s")


@dataclass(frozen=True, slots=True)
class Row:
    """One point of Figure 7: one predictor's error in one iteration of one seed."""

    seed: int
    iteration: int
    plan: str
    predictor: str
    n_train: int
    mae_s: float


@dataclass(frozen=True, slots=True)
class Claim:
    """One claim of the paper, checked on the measured rows."""

    number: int
    text: str
    passed: bool
    measured: str


def window(rows: Sequence[Row], predictor: str, a: int, b: int) -> float:
    """W(a, b): the mean error of a predictor over iterations a..b (inclusive), over all
    seeds. NaN if there is no row."""
    vals = [r.mae_s for r in rows if r.predictor == predictor and a <= r.iteration <= b]
    return statistics.fmean(vals) if vals else float("nan")


def check_claims(rows: Sequence[Row], *, switch_at: int = 15, iterations: int = 30) -> list[Claim]:
    """Check the six claims. Windows follow the protocol: W(11,15) is the last five
    iterations before the switch, W(26,30) the last five of the run, W(16,20) the first
    five after the switch; with other lengths the windows move with them."""
    pre = (max(1, switch_at - 4), switch_at)
    post_first = (switch_at + 1, min(iterations, switch_at + 5))
    end = (max(switch_at + 1, iterations - 4), iterations)

    def w(p: str, win: tuple[int, int]) -> float:
        return window(rows, p, *win)

    def fmt(win: tuple[int, int]) -> str:
        return f"W({win[0]},{win[1]})"

    claims: list[Claim] = []
    nat, prog, art = w(NATURAL, pre), w(PROGRAMMED, pre), w(ARTIFICIAL, pre)
    claims.append(Claim(1, f"{fmt(pre)}: natural error ≤ 1.1 × programmed (about the same or slightly better)",
                        nat <= 1.1 * prog, f"natural {nat:.3f} s, programmed {prog:.3f} s, ratio {nat / prog:.2f}"))
    claims.append(Claim(2, f"{fmt(pre)}: artificial error ≥ 1.3 × programmed (clearly worse)",
                        art >= 1.3 * prog, f"artificial {art:.3f} s, programmed {prog:.3f} s, ratio {art / prog:.2f}"))
    has_post = iterations > switch_at
    if has_post:
        jump = window(rows, NATURAL, switch_at + 1, switch_at + 1)
        claims.append(Claim(3, f"iteration {switch_at + 1}: natural error ≥ 2 × its {fmt(pre)}",
                            jump >= 2 * nat, f"iteration {switch_at + 1}: {jump:.3f} s, {fmt(pre)}: {nat:.3f} s, "
                                             f"ratio {jump / nat:.2f}"))
        nat_e, prog_e, art_e = w(NATURAL, end), w(PROGRAMMED, end), w(ARTIFICIAL, end)
        claims.append(Claim(4, f"{fmt(end)}: natural beats programmed again", nat_e < prog_e,
                            f"natural {nat_e:.3f} s, programmed {prog_e:.3f} s, ratio {nat_e / prog_e:.2f}"))
        claims.append(Claim(5, f"{fmt(end)}: artificial still worse than programmed and natural",
                            art_e > prog_e and art_e > nat_e,
                            f"artificial {art_e:.3f} s, programmed {prog_e:.3f} s, natural {nat_e:.3f} s"))
        art_post = w(ARTIFICIAL, post_first)
        claims.append(Claim(6, f"artificial shows no decay at the switch: {fmt(post_first)} ≤ 1.5 × {fmt(pre)}",
                            art_post <= 1.5 * art, f"{fmt(post_first)} {art_post:.3f} s, {fmt(pre)} {art:.3f} s, "
                                                   f"ratio {art_post / art:.2f}"))
    return claims


def write_csv(rows: Sequence[Row], path: Path) -> Path:
    """Write ``figure7.csv``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for r in sorted(rows, key=lambda r: (r.seed, r.iteration, PREDICTORS.index(r.predictor))):
            w.writerow([r.seed, r.iteration, r.plan, r.predictor, r.n_train, f"{r.mae_s:.6f}"])
    return path


def read_csv(path: Path) -> list[Row]:
    """Read ``figure7.csv`` back."""
    with path.open() as f:
        return [Row(int(d["seed"]), int(d["iteration"]), d["plan"], d["predictor"], int(d["n_train"]),
                    float(d["mae_s"])) for d in csv.DictReader(f)]


def plot(rows: Sequence[Row], path: Path, *, switch_at: int | None = None) -> Path:
    """Draw ``figure7.png`` styled like the paper: the programmed function with vertical
    bars, natural with diamonds, artificial with triangles; with several seeds the mean
    and a band of min..max."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles: dict[str, dict[str, object]] = {
        PROGRAMMED: {"marker": "|", "markersize": 12, "color": "black", "label": "programmed function"},
        NATURAL: {"marker": "D", "markersize": 5, "color": "tab:blue", "label": "natural experience"},
        ARTIFICIAL: {"marker": "^", "markersize": 6, "color": "tab:red", "label": "artificial experience"},
    }
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    seeds = sorted({r.seed for r in rows})
    for p in PREDICTORS:
        its = sorted({r.iteration for r in rows if r.predictor == p})
        if not its:
            continue
        by_it: dict[int, list[float]] = {i: [] for i in its}
        for r in rows:
            if r.predictor == p:
                by_it[r.iteration].append(r.mae_s)
        means = [statistics.fmean(by_it[i]) for i in its]
        ax.plot(its, means, linestyle="-", linewidth=1.2, **styles[p])  # type: ignore[arg-type]
        if len(seeds) > 1:
            ax.fill_between(its, [min(by_it[i]) for i in its], [max(by_it[i]) for i in its],
                            color=styles[p]["color"], alpha=0.15, linewidth=0)  # type: ignore[arg-type]
    if switch_at:
        ax.axvline(switch_at + 0.5, color="grey", linestyle=":", linewidth=1)
        ax.text(switch_at + 0.7, ax.get_ylim()[1] * 0.95, "set the table → cook pasta", fontsize=8, color="grey",
                va="top")
    ax.set_xlabel("iteration")
    ax.set_ylabel("mean absolute prediction error [s]")
    title = "navigation time prediction" + (f" (mean and range over seeds {', '.join(map(str, seeds))})"
                                            if len(seeds) > 1 else f" (seed {seeds[0]})" if seeds else "")
    ax.set_title(title, fontsize=10)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def report(rows: Sequence[Row], claims: Sequence[Claim], path: Path, *, header: str = "",
           notes: Callable[[], str] | None = None, exit_note: str = "") -> Path:
    """Write ``report.md``: the command (``header``), the claims with their measured
    figures and PASS or FAIL, and what the command's exit code was (``exit_note``)."""
    lines = ["# Figure 7 reproduction", ""]
    if header:
        lines += [header, ""]
    if exit_note:
        lines += [exit_note, ""]
    lines += ["| # | claim | measured | result |", "|---|---|---|---|"]
    for c in claims:
        lines.append(f"| {c.number} | {c.text} | {c.measured} | {'PASS' if c.passed else 'FAIL'} |")
    lines.append("")
    seeds = sorted({r.seed for r in rows})
    lines += [f"Seeds: {', '.join(map(str, seeds))}. Rows: {len(rows)}. "
              "The error is the mean absolute error in seconds over the navigation tasks of one evaluation run.", ""]
    if notes is not None:
        lines += [notes(), ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    return path
