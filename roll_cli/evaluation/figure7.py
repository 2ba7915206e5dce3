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
    """One claim of the paper, checked on the measured rows.

    ``ratio`` is the one figure the claim tests (:data:`CLAIM_TESTS` gives the test per
    claim); NaN when not given. ``reading`` is ``"protocol"`` for the six claims of the
    protocol and ``"second"`` for claim 3's second reading (:func:`second_reading`).
    """

    number: int
    text: str
    passed: bool
    measured: str
    ratio: float = float("nan")
    reading: str = "protocol"

    @property
    def label(self) -> str:
        """``3`` for a protocol claim, ``3b`` for a second reading."""
        return f"{self.number}b" if self.reading == "second" else str(self.number)


def window(rows: Sequence[Row], predictor: str, a: int, b: int) -> float:
    """W(a, b): the mean error of a predictor over iterations a..b (inclusive), over all
    seeds. NaN if there is no row."""
    vals = [r.mae_s for r in rows if r.predictor == predictor and a <= r.iteration <= b]
    return statistics.fmean(vals) if vals else float("nan")


def check_claims(rows: Sequence[Row], *, switch_at: int = 15, iterations: int = 30) -> list[Claim]:
    """Check the six claims. Windows follow the protocol: W(11,15) is the last five
    iterations before the switch, W(26,30) the last five of the run, W(16,20) the first
    five after the switch; with other lengths the windows move with them."""
    return claims_from(lambda p, a, b: window(rows, p, a, b), switch_at=switch_at, iterations=iterations)


#: A window mean: ``(predictor, a, b) -> W(a, b)`` of that predictor (see :func:`window`).
WindowMean = Callable[[str, int, int], float]


def claims_from(mean: WindowMean, *, switch_at: int = 15, iterations: int = 30) -> list[Claim]:
    """The six claims from window means (:func:`check_claims` on rows; the bootstrap of
    :mod:`roll_cli.evaluation.robustness` on resampled seeds)."""
    pre = (max(1, switch_at - 4), switch_at)
    post_first = (switch_at + 1, min(iterations, switch_at + 5))
    end = (max(switch_at + 1, iterations - 4), iterations)

    def w(p: str, win: tuple[int, int]) -> float:
        return mean(p, *win)

    def fmt(win: tuple[int, int]) -> str:
        return f"W({win[0]},{win[1]})"

    claims: list[Claim] = []
    nat, prog, art = w(NATURAL, pre), w(PROGRAMMED, pre), w(ARTIFICIAL, pre)
    r1, r2 = _ratio(nat, prog), _ratio(art, prog)
    claims.append(Claim(1, f"{fmt(pre)}: natural error ≤ 1.1 × programmed (about the same or slightly better)",
                        nat <= 1.1 * prog, f"natural {nat:.3f} s, programmed {prog:.3f} s, ratio {r1:.2f}", r1))
    claims.append(Claim(2, f"{fmt(pre)}: artificial error ≥ 1.3 × programmed (clearly worse)",
                        art >= 1.3 * prog, f"artificial {art:.3f} s, programmed {prog:.3f} s, ratio {r2:.2f}", r2))
    has_post = iterations > switch_at
    if has_post:
        jump = mean(NATURAL, switch_at + 1, switch_at + 1)
        r3 = _ratio(jump, nat)
        claims.append(Claim(3, f"iteration {switch_at + 1}: natural error ≥ 2 × its {fmt(pre)}",
                            jump >= 2 * nat, f"iteration {switch_at + 1}: {jump:.3f} s, {fmt(pre)}: {nat:.3f} s, "
                                             f"ratio {r3:.2f}", r3))
        nat_e, prog_e, art_e = w(NATURAL, end), w(PROGRAMMED, end), w(ARTIFICIAL, end)
        r4, r5 = _ratio(nat_e, prog_e), _ratio(art_e, max(prog_e, nat_e))
        claims.append(Claim(4, f"{fmt(end)}: natural beats programmed again", nat_e < prog_e,
                            f"natural {nat_e:.3f} s, programmed {prog_e:.3f} s, ratio {r4:.2f}", r4))
        claims.append(Claim(5, f"{fmt(end)}: artificial still worse than programmed and natural",
                            art_e > prog_e and art_e > nat_e,
                            f"artificial {art_e:.3f} s, programmed {prog_e:.3f} s, natural {nat_e:.3f} s", r5))
        art_post = w(ARTIFICIAL, post_first)
        r6 = _ratio(art_post, art)
        claims.append(Claim(6, f"artificial shows no decay at the switch: {fmt(post_first)} ≤ 1.5 × {fmt(pre)}",
                            art_post <= 1.5 * art, f"{fmt(post_first)} {art_post:.3f} s, {fmt(pre)} {art:.3f} s, "
                                                   f"ratio {r6:.2f}", r6))
    return claims


def _ratio(a: float, b: float) -> float:
    """``a / b``; NaN when ``b`` is 0 or NaN (a claim on no rows)."""
    return a / b if b == b and b != 0 else float("nan")


#: What each claim's ``ratio`` is and the test it must pass (the report's "test" column).
CLAIM_TESTS = {
    1: ("natural / programmed", "≤ 1.1"),
    2: ("artificial / programmed", "≥ 1.3"),
    3: ("natural at switch / before", "≥ 2"),
    4: ("natural / programmed", "< 1"),
    5: ("artificial / max(prog., natural)", "> 1"),
    6: ("artificial after / before", "≤ 1.5"),
}


def second_reading(rows: Sequence[Row], second: Sequence[Row], *, switch_at: int = 15) -> Claim | None:
    """Claim 3 read as the paper's sentence reads: the error of the tree that was *only*
    trained on the first plan when it is presented with the new one.

    ``second`` holds the iteration-``switch_at`` models' errors on iteration
    ``switch_at + 1``'s evaluation run (predictor :data:`NATURAL`; made by
    :func:`roll_cli.stages.experiment.run_seed` before step 1 of that iteration adds a
    cooking run to the training set). The claim compares that error with the protocol's
    W(switch_at-4, switch_at) of the natural tree, like claim 3. ``None`` when
    ``second`` has no such row.
    """
    it = switch_at + 1
    seeds = {r.seed for r in second if r.predictor == NATURAL and r.iteration == it}
    if not seeds:
        return None
    first = [r for r in rows if r.seed in seeds]
    return second_reading_from(lambda p, a, b: window(second, p, a, b), lambda p, a, b: window(first, p, a, b),
                               switch_at=switch_at)


def second_reading_from(second: WindowMean, protocol: WindowMean, *, switch_at: int = 15) -> Claim:
    """Claim 3's second reading from window means of the second-reading rows and of the
    protocol's rows (see :func:`second_reading`)."""
    it = switch_at + 1
    pre = (max(1, switch_at - 4), switch_at)
    before = second(NATURAL, it, it)
    nat = protocol(NATURAL, *pre)
    ratio = _ratio(before, nat)
    return Claim(3, f"second reading: the iteration-{switch_at} natural tree (no cooking run learned) on "
                    f"iteration {it}'s evaluation run ≥ 2 × W({pre[0]},{pre[1]})", before >= 2 * nat,
                 f"iteration-{switch_at} tree on iteration {it}: {before:.3f} s, W({pre[0]},{pre[1]}): {nat:.3f} s, "
                 f"ratio {ratio:.2f}", ratio, reading="second")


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
