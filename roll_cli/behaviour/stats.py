"""Statistics for behaviour models and the learning agenda (scipy underneath).

Everything here is a pure function of plain numbers: empirical summaries, parametric
fits of duration distributions with a goodness-of-fit figure, the two-sample tests of
the agenda, their effect sizes, and multiple-testing corrections.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

#: Quantiles reported for every duration distribution.
QUANTILES: tuple[float, ...] = (0.05, 0.25, 0.5, 0.75, 0.95)

#: Parametric families tried for durations (scipy.stats names, location fixed at 0).
FAMILIES: tuple[str, ...] = ("lognorm", "gamma", "weibull_min", "norm")

_FAMILY_LABEL = {"lognorm": "lognormal", "gamma": "gamma", "weibull_min": "weibull", "norm": "normal"}

#: A fit whose own Kolmogorov-Smirnov p-value is below this is *rejected*: it is kept in
#: the model (marked), never chosen over an accepted family, and never sampled from.
FIT_REJECT_P = 0.05


def quantile(xs: Sequence[float], q: float) -> float:
    """The ``q`` quantile of ``xs`` by linear interpolation (numpy's default)."""
    import numpy as np

    return float(np.quantile(np.asarray(xs, dtype=float), q))


def summary(xs: Sequence[float]) -> dict[str, Any]:
    """Count, mean, sd (ddof 1), min, max and the :data:`QUANTILES` of ``xs``.

    Args:
        xs: The values; may be empty (then only ``n`` is given).
    """
    import numpy as np

    a = np.asarray(xs, dtype=float)
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "mean": float(a.mean()),
        "sd": float(a.std(ddof=1)) if a.size > 1 else 0.0,
        "min": float(a.min()),
        "max": float(a.max()),
        "quantiles": {f"{q:g}": float(np.quantile(a, q)) for q in QUANTILES},
    }


def fit_duration(xs: Sequence[float]) -> dict[str, Any] | None:
    """Fit the :data:`FAMILIES` by maximum likelihood and keep the one with the lowest AIC
    among those their own Kolmogorov-Smirnov test does not reject.

    Families with location 0 (lognormal, gamma, Weibull) are only tried when every value
    is positive. Goodness of fit: the Kolmogorov-Smirnov statistic and p-value of each
    fit (optimistic, as the parameters were estimated from the same data: a rejection at
    p < :data:`FIT_REJECT_P` is therefore a clear one). When every family is rejected,
    the lowest-AIC one is returned with ``rejected: true`` and ``use: "empirical"``: the
    fitted sampler then draws from the observed durations instead.

    Returns:
        ``{"family", "scipy", "params", "ks_statistic", "ks_pvalue", "aic", "rejected",
        "use", "candidates"}`` (each candidate with ``rejected``), or ``None`` when there
        are fewer than 3 values or they are all equal.
    """
    import numpy as np
    from scipy import stats

    a = np.asarray(xs, dtype=float)
    if a.size < 3 or float(a.max() - a.min()) <= 1e-12:
        return None
    cands: list[dict[str, Any]] = []
    for fam in FAMILIES:
        if fam != "norm" and float(a.min()) <= 0.0:
            continue
        dist = getattr(stats, fam)
        try:
            params = dist.fit(a) if fam == "norm" else dist.fit(a, floc=0.0)
            ll = float(np.sum(dist.logpdf(a, *params)))
        except (ValueError, RuntimeError, FloatingPointError):
            continue
        if not math.isfinite(ll):
            continue
        k = 2  # free parameters: (mean, sd) or (shape, scale) with loc fixed
        ks = stats.kstest(a, fam, args=params)
        names = [*(dist.shapes.split(", ") if dist.shapes else []), "loc", "scale"]
        cands.append({
            "family": _FAMILY_LABEL[fam],
            "scipy": fam,
            "params": {n: float(v) for n, v in zip(names, params, strict=True)},
            "ks_statistic": float(ks.statistic),
            "ks_pvalue": float(ks.pvalue),
            "aic": 2 * k - 2 * ll,
            "rejected": bool(ks.pvalue < FIT_REJECT_P),
        })
    if not cands:
        return None
    cands.sort(key=lambda c: c["aic"])
    best = dict(next((c for c in cands if not c["rejected"]), cands[0]))
    best["use"] = "empirical" if best["rejected"] else "fit"
    best["candidates"] = [{"family": c["family"], "aic": c["aic"], "ks_pvalue": c["ks_pvalue"],
                           "rejected": c["rejected"]} for c in cands]
    return best


def sample_fit(fit: dict[str, Any], n: int, rng: Any) -> Any:
    """Draw ``n`` values from a fit made by :func:`fit_duration` (negative draws clip to 0).

    Args:
        fit: The fit.
        n: How many values.
        rng: A ``numpy.random.Generator``.
    """
    import numpy as np
    from scipy import stats

    dist = getattr(stats, fit["scipy"])
    vals = dist.rvs(*fit["params"].values(), size=n, random_state=rng)
    return np.clip(np.asarray(vals, dtype=float), 0.0, None)


def fisher_failure(fail_a: int, n_a: int, fail_b: int, n_b: int) -> dict[str, Any]:
    """Fisher's exact test (two-sided) of failure rates, with effect sizes.

    Args:
        fail_a: Failures in group a (the context).
        n_a: Tasks in group a.
        fail_b: Failures in group b (all other contexts).
        n_b: Tasks in group b.

    Returns:
        ``p``, ``rate_a``, ``rate_b``, ``risk_difference`` (a - b) and ``odds_ratio`` (with
        the Haldane-Anscombe correction of 0.5 per cell, so it is finite).
    """
    from scipy import stats

    table = [[fail_a, n_a - fail_a], [fail_b, n_b - fail_b]]
    res = stats.fisher_exact(table, alternative="two-sided")
    ra, rb = fail_a / n_a, fail_b / n_b
    odds = ((fail_a + 0.5) * (n_b - fail_b + 0.5)) / ((n_a - fail_a + 0.5) * (fail_b + 0.5))
    return {"test": "fisher-exact", "p": float(res.pvalue), "rate_a": ra, "rate_b": rb,
            "risk_difference": ra - rb, "odds_ratio": float(odds)}


def mann_whitney(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """Mann-Whitney U test (two-sided) of two samples, with the rank-biserial correlation.

    The rank-biserial correlation ``2U/(n_a n_b) - 1`` is +1 when every value of ``a`` is
    larger than every value of ``b`` and -1 when every one is smaller.
    """
    import numpy as np
    from scipy import stats

    xa, xb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    med_a, med_b = float(np.median(xa)), float(np.median(xb))
    if np.all(xa == xa[0]) and np.all(xb == xa[0]):
        p, u = 1.0, xa.size * xb.size / 2.0
    else:
        res = stats.mannwhitneyu(xa, xb, alternative="two-sided")
        p, u = float(res.pvalue), float(res.statistic)
    return {"test": "mann-whitney-u", "p": p, "U": u, "median_a": med_a, "median_b": med_b,
            "rank_biserial": 2.0 * u / (xa.size * xb.size) - 1.0,
            "median_ratio": med_a / med_b if med_b > 0 else None}


def adjust(pvalues: Sequence[float], method: str = "bh") -> list[float]:
    """Adjust p-values for multiple testing.

    Args:
        pvalues: The raw p-values.
        method: ``bh`` (Benjamini-Hochberg, false discovery rate) or ``holm``
            (Holm-Bonferroni, family-wise error rate).

    Returns:
        The adjusted p-values (q-values for ``bh``), in the order given, capped at 1.
    """
    m = len(pvalues)
    if m == 0:
        return []
    order = sorted(range(m), key=lambda i: pvalues[i])
    out = [1.0] * m
    if method == "holm":
        running = 0.0
        for rank, i in enumerate(order):
            running = max(running, min(1.0, (m - rank) * pvalues[i]))
            out[i] = running
        return out
    if method == "bh":
        running = 1.0
        for rank in range(m - 1, -1, -1):
            i = order[rank]
            running = min(running, pvalues[i] * m / (rank + 1))
            out[i] = min(1.0, running)
        return out
    from roll_cli.core.errors import SpecError

    raise SpecError(f"unknown multiple-testing correction {method!r} (use 'bh' or 'holm')")
