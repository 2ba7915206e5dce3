"""Monte Carlo sampling of a learned PHHA, and its calibration against real runs.

One simulated activation of a node:

* a node without child modes draws its outcome category from its outcome distribution,
  then its duration from the durations observed with that outcome (``empirical``,
  a bootstrap) or from the fitted family of that outcome (``fitted``, falling back to
  the empirical draw when no fit exists);
* a node with child modes walks its transition chain from ``START`` until ``END``,
  simulating each visited child recursively; its duration is the sum of the children's
  durations plus a residual drawn from the observed residuals (time of the node not
  spent in child modes; negative for overlapping children); its outcome is drawn from
  the outcomes observed given whether a child failed.

The chain of a node with child modes is walked in one of two ways (``chain``):

* ``markov``: the first-order transition probabilities, the PHHA proper;
* ``sequences``: a whole sequence of modes is drawn from the sequences observed
  (weighted by how often each occurred), then each mode is simulated. A first-order
  chain lets the number of visits of a mode vary geometrically; a plan that always runs
  the same 19 steps is then predicted with a far too wide spread. Drawing observed
  sequences keeps the plan's structure and still varies durations and outcomes.

The default, ``auto``, is the chain the model chose when it was learnt
(:func:`check_chains`: leave-one-run-out, the chain with the lower mean CRPS on the
held-out activations' durations); a model learnt without that check uses ``markov``.

A fit rejected by its own Kolmogorov-Smirnov test (``use: "empirical"``) is never
sampled from: the ``fitted`` sampler draws from the observed durations there.
"""

from __future__ import annotations

import bisect
import itertools
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from roll_cli.behaviour import stats
from roll_cli.behaviour.model import END, START, is_failure
from roll_cli.core.errors import LearningError, SpecError

#: A chain that has not reached END after this many steps is cut (a model learnt from
#: a cyclic behaviour may loop long, never forever).
MAX_STEPS = 10_000
SAMPLERS = ("empirical", "fitted")
CHAINS = ("markov", "sequences")
#: ``auto``: the chain recorded in the model by :func:`check_chains`.
AUTO = "auto"
#: Fewest ended observed activations for a calibration test (KS); below, it is refused.
MIN_CALIBRATION_N = 5
#: Folds and simulated activations per fold and chain of :func:`check_chains`.
CHECK_FOLDS = 10
CHECK_SIMULATIONS = 1000


@dataclass
class _Sim:
    nodes: Mapping[str, Any]
    rand: Any  # random.Random: fast uniform draws
    rng: Any  # numpy Generator: batched draws from fitted families
    sampler: str
    chain: str = "markov"
    truncated: int = 0
    #: ``(node, outcome)`` whose fit was rejected, sampled empirically instead (``fitted``).
    fallbacks: set[tuple[str, str]] = field(default_factory=set)
    _cum: dict[int, tuple[list[str], list[float]]] = field(default_factory=dict)
    _buf: dict[tuple[str, str], list[float]] = field(default_factory=dict)

    def choice(self, dist: Mapping[str, Any]) -> str:
        got = self._cum.get(id(dist))
        if got is None:
            keys = list(dist)
            cum = list(itertools.accumulate(float(dist[k]["p"]) for k in keys))
            got = self._cum[id(dist)] = (keys, cum)
        keys, cum = got
        i = bisect.bisect_right(cum, self.rand.random() * cum[-1])
        return keys[min(i, len(keys) - 1)]

    def _fitted(self, path: str, category: str, fit: Mapping[str, Any]) -> float:
        buf = self._buf.get((path, category))
        if not buf:
            buf = self._buf[(path, category)] = list(stats.sample_fit(dict(fit), 1024, self.rng))
        return float(buf.pop())

    def duration(self, nd: Mapping[str, Any], category: str) -> float:
        dm = (nd.get("duration_by_outcome") or {}).get(category) or nd["duration"]
        fit = dm.get("fit")
        xs = dm.get("samples") or nd["duration"].get("samples")
        if self.sampler == "fitted" and fit:
            if fit.get("use", "fit") == "fit" or not xs:  # a rejected fit only where nothing else is left
                return self._fitted(nd["path"], category, fit)
            self.fallbacks.add((nd["path"], category))
        if not xs:
            if dm.get("fit"):
                return self._fitted(nd["path"], category, dm["fit"])
            if "mean" in dm:
                return float(dm["mean"])
            raise LearningError(f"node {nd['path']!r} has no duration data to sample from")
        return float(xs[int(self.rand.random() * len(xs))])

    def run(self, path: str, depth: int = 0) -> tuple[float, str]:
        if depth > 64:
            raise LearningError(f"behaviour model nests deeper than 64 levels at {path!r}")
        nd = self.nodes[path]
        trans = nd.get("transitions")
        if not trans:
            cat = self.choice(nd["outcomes"])
            return self.duration(nd, cat), cat
        seqs = nd.get("sequences") if self.chain == "sequences" else None
        if seqs:
            return self._run_sequence(nd, seqs, depth)
        state, total, child_failed, steps = START, 0.0, False, 0
        while True:
            nxt = self.choice(trans[state])
            if nxt == END:
                break
            steps += 1
            if steps > MAX_STEPS:
                self.truncated += 1
                break
            d, cat = self.run(nxt, depth + 1)
            total += d
            child_failed = child_failed or is_failure(cat)
            state = nxt
            if state not in trans:  # a mode never seen with a successor: the chain ends
                break
        return self._finish(nd, total, child_failed)

    def _run_sequence(self, nd: Mapping[str, Any], seqs: Sequence[Mapping[str, Any]], depth: int) -> tuple[float, str]:
        key = id(seqs)
        got = self._cum.get(key)
        if got is None:
            got = self._cum[key] = ([str(i) for i in range(len(seqs))],
                                    list(itertools.accumulate(float(q["p"]) for q in seqs)))
        names, cum = got
        i = bisect.bisect_right(cum, self.rand.random() * cum[-1])
        total, child_failed = 0.0, False
        for mode in seqs[int(names[min(i, len(names) - 1)])]["modes"]:
            d, cat = self.run(mode, depth + 1)
            total += d
            child_failed = child_failed or is_failure(cat)
        return self._finish(nd, total, child_failed)

    def _finish(self, nd: Mapping[str, Any], total: float, child_failed: bool) -> tuple[float, str]:
        """Add a residual to the children's time and draw the node's outcome."""
        res = nd.get("residual") or {}
        rs = res.get("samples")
        if rs:
            total += float(rs[int(self.rand.random() * len(rs))])
        elif "mean" in res:
            total += float(res["mean"])
        given = (nd.get("outcome_given_child") or {}).get("child-failed" if child_failed else "no-child-failed")
        cat = self.choice(given or nd["outcomes"])
        return max(total, 0.0), cat


def simulate(model: Mapping[str, Any], runs: int, *, seed: int = 0, sampler: str = "empirical",
             node: str | None = None, chain: str = AUTO) -> dict[str, Any]:
    """Sample ``runs`` activations of the model's root (or of ``node``).

    Args:
        model: A model made by :func:`~roll_cli.behaviour.model.learn_phha` (or loaded
            from its JSON).
        runs: How many activations to sample.
        seed: Seed of the generators (Python's ``random`` for the chain and bootstrap
            draws, ``numpy`` for draws from fitted families).
        sampler: ``empirical`` or ``fitted`` (see the module docstring).
        node: Simulate this node instead of the root.
        chain: ``markov``, ``sequences`` or ``auto`` (see the module docstring);
            ``sequences`` needs a model learnt with its samples kept (a composite node
            without sequences is a SpecError).

    Returns:
        ``{"node", "runs", "seed", "sampler", "chain", "chain_reason", "duration":
        summary, "failure_rate", "outcomes", "truncated", "fit_fallbacks",
        "durations"}`` (``durations``: the sampled values; ``fit_fallbacks``: the
        ``node (outcome)`` whose rejected fit the ``fitted`` sampler replaced by the
        observed durations).

    Raises:
        SpecError: unknown sampler or node; LearningError: runs < 1 or nothing to sample.
    """
    import numpy as np

    if sampler not in SAMPLERS:
        raise SpecError(f"unknown sampler {sampler!r} (use {' or '.join(SAMPLERS)})")
    if chain not in (*CHAINS, AUTO):
        raise SpecError(f"unknown chain {chain!r} (use {', '.join(CHAINS)} or {AUTO})")
    chain, reason = _resolve_chain(model, chain)
    if runs < 1:
        raise LearningError("--runs must be at least 1")
    path = node or model["automaton"]
    if path not in model["nodes"]:
        raise SpecError(f"the model has no node {path!r} (nodes: {', '.join(model['nodes'])})")
    if chain == "sequences":
        lacking = [p for p, nd in model["nodes"].items()
                   if nd.get("transitions") and not nd.get("sequences") and (p == path or p.startswith(path + "/"))]
        if lacking:
            raise SpecError(f"--chain sequences: the model keeps no observed sequences for {', '.join(lacking)} "
                            "(learnt before they were kept, or without samples); learn it again with `roll model`")
    sim = _Sim(model["nodes"], random.Random(seed), np.random.default_rng(seed), sampler, chain)
    durs: list[float] = []
    cats: dict[str, int] = {}
    for _ in range(runs):
        d, c = sim.run(path)
        durs.append(d)
        cats[c] = cats.get(c, 0) + 1
    fails = sum(v for k, v in cats.items() if is_failure(k))
    return {
        "node": path,
        "runs": runs,
        "seed": seed,
        "sampler": sampler,
        "chain": chain,
        "chain_reason": reason,
        "duration": stats.summary(durs),
        "failure_rate": fails / runs,
        "outcomes": {k: v / runs for k, v in sorted(cats.items(), key=lambda kv: -kv[1])},
        "truncated": sim.truncated,
        "fit_fallbacks": [f"{p} ({c})" for p, c in sorted(sim.fallbacks)],
        "durations": durs,
    }


def _resolve_chain(model: Mapping[str, Any], chain: str) -> tuple[str, str]:
    """The chain to walk and why (``auto``: the one the model's check chose)."""
    if chain != AUTO:
        return chain, "given"
    rec = model.get("chain")
    if isinstance(rec, Mapping) and rec.get("default") in CHAINS:
        return str(rec["default"]), str(rec.get("reason") or "the model's chain check")
    return "markov", "the model records no chain check (learnt before it existed): markov; learn it again"


def calibration(predicted: Mapping[str, Any], observed_durations: Sequence[float],
                observed_categories: Sequence[str]) -> dict[str, Any]:
    """Compare a simulation with observed activations.

    Args:
        predicted: The result of :func:`simulate`.
        observed_durations: Durations of the observed activations (ended ones).
        observed_categories: Outcome categories of all observed activations.

    Returns:
        Predicted and observed mean, sd, quantiles and failure rate, their differences,
        ``sd_ratio`` (predicted / observed sd), the share of observed durations inside
        the predicted 5-95 % interval (``coverage_90``, 0.9 when calibrated, over
        ``calibration_n`` ended activations) and a two-sample Kolmogorov-Smirnov test.
        With fewer than :data:`MIN_CALIBRATION_N` ended activations the KS test is
        refused (``ks_statistic``/``ks_pvalue`` null), ``calibration_tested`` is false
        and ``calibration_warning`` says why: two runs inside a wide interval say
        nothing about its width.

    Raises:
        LearningError: nothing was observed.
    """
    from scipy import stats as sst

    if not observed_durations:
        raise LearningError("the comparison runs produced no ended activation of the automaton")
    obs = stats.summary(observed_durations)
    pred = predicted["duration"]
    fr_obs = sum(1 for c in observed_categories if is_failure(c)) / max(len(observed_categories), 1)
    lo, hi = pred["quantiles"]["0.05"], pred["quantiles"]["0.95"]
    coverage = sum(1 for x in observed_durations if lo <= x <= hi) / len(observed_durations)
    n = len(observed_durations)
    tested = n >= MIN_CALIBRATION_N
    ks = sst.ks_2samp(predicted["durations"], observed_durations) if tested else None
    return {
        "predicted": {"mean": pred["mean"], "sd": pred["sd"], "quantiles": pred["quantiles"],
                      "failure_rate": predicted["failure_rate"], "n": predicted["runs"]},
        "observed": {"mean": obs["mean"], "sd": obs["sd"], "quantiles": obs["quantiles"], "failure_rate": fr_obs,
                     "n": len(observed_categories), "n_ended": len(observed_durations)},
        "mean_error": pred["mean"] - obs["mean"],
        "mean_relative_error": (pred["mean"] - obs["mean"]) / obs["mean"] if obs["mean"] else None,
        "quantile_error": {q: pred["quantiles"][q] - obs["quantiles"][q] for q in pred["quantiles"]},
        "failure_rate_error": predicted["failure_rate"] - fr_obs,
        "sd_ratio": pred["sd"] / obs["sd"] if obs["sd"] else None,
        "coverage_90": coverage,
        "calibration_n": n,
        "calibration_tested": tested,
        "calibration_warning": None if tested else (
            f"n = {n}: too few runs to test calibration (at least {MIN_CALIBRATION_N} ended activations; "
            f"KS not computed, the coverage of {n} says little)"),
        "ks_statistic": float(ks.statistic) if ks is not None else None,
        "ks_pvalue": float(ks.pvalue) if ks is not None else None,
    }


def crps(samples: Sequence[float], ys: Sequence[float]) -> list[float]:
    """The continuous ranked probability score of each observation in ``ys`` under the
    empirical distribution of ``samples`` (``E|X - y| - E|X - X'| / 2``; lower is better,
    in the unit of the values; a proper score, meaningful for a single observation)."""
    import numpy as np

    x = np.sort(np.asarray(samples, dtype=float))
    m = x.size
    spread = 2.0 * float(np.sum((2 * np.arange(m) - m + 1) * x)) / (m * m)
    y = np.asarray(ys, dtype=float)
    # E|X - y| from the sorted samples: below y they sum to c[k], above to total - c[k]
    c = np.concatenate(([0.0], np.cumsum(x)))
    k = np.searchsorted(x, y, side="right")
    mean_abs = (k * y - c[k] + (c[m] - c[k]) - (m - k) * y) / m
    return [float(v) - 0.5 * spread for v in mean_abs]


def check_chains(roots: Sequence[Any], automaton: str, *, folds: int = CHECK_FOLDS,
                 simulations: int = CHECK_SIMULATIONS, seed: int = 0) -> dict[str, Any]:
    """Choose the default chain of a model by a calibration check on held-out runs.

    The held-out units are runs (activations when the roots come from one run or carry
    no run id), split into at most ``folds`` folds. For each fold a model is learnt from
    the other folds (without fits) and both chains simulate ``simulations`` activations
    of the root; each held-out ended activation scores its duration by :func:`crps`
    and by whether it falls inside the predicted 5-95 % interval. The chain with the
    lower mean CRPS is the default (``markov`` on a tie: the PHHA proper).

    Returns:
        ``{"default", "checked", "reason", "method", "units", "folds", "n", "crps":
        {chain: mean}, "coverage_90": {chain: share}}``; ``checked`` false (and
        ``default`` ``markov``) when no node has child modes (both chains are the same)
        (``default`` ``sequences``) when there is only one activation.
    """
    from roll_cli.behaviour.model import learn_phha

    def unchecked(default: str, reason: str) -> dict[str, Any]:
        return {"default": default, "checked": False, "reason": reason}

    if not any(a.children for a in roots):
        return unchecked("markov", "no node with child modes: both chains are the same")
    run_ids = {getattr(a, "run_id", None) for a in roots}
    by_run = None not in run_ids and len(run_ids) >= 2
    keys = sorted(run_ids) if by_run else list(range(len(roots)))
    if len(keys) < 2:
        return unchecked("sequences", "one activation: no held-out check is possible; sequences replays it "
                                      "(the first-order chain would invent mode orders never seen)")
    k = min(folds, len(keys))
    fold_of = {key: i % k for i, key in enumerate(keys)}
    units = [getattr(a, "run_id", None) if by_run else j for j, a in enumerate(roots)]
    scores: dict[str, list[float]] = {c: [] for c in CHAINS}
    inside: dict[str, list[bool]] = {c: [] for c in CHAINS}
    for f in range(k):
        train = [a for a, u in zip(roots, units, strict=True) if fold_of[u] != f]
        held = [a for a, u in zip(roots, units, strict=True) if fold_of[u] == f and a.t_end is not None]
        if not held:
            continue
        model = learn_phha(train, automaton, fits=False, check_chain=False)
        try:
            sims = {c: simulate(model, simulations, seed=seed + f, chain=c) for c in CHAINS}
        except LearningError:  # a fold whose training part has no duration to sample
            continue
        ys = [float(a.t_end) - float(a.t_begin) for a in held]
        for c, sim in sims.items():
            q = sim["duration"]["quantiles"]
            scores[c].extend(crps(sim["durations"], ys))
            inside[c].extend(q["0.05"] <= y <= q["0.95"] for y in ys)
    n = min(len(v) for v in scores.values())
    if n == 0:
        return unchecked("sequences", "no held-out activation could be scored")
    mean = {c: sum(v) / len(v) for c, v in scores.items()}
    best = min(CHAINS, key=lambda c: (mean[c], c != "markov"))
    what = "runs" if by_run else "activations"
    return {"default": best, "checked": True,
            "reason": f"held-out check: mean CRPS {mean[best]:.3g} s ({best}) vs "
                      + ", ".join(f"{mean[c]:.3g} s ({c})" for c in CHAINS if c != best)
                      + f" over {n} activations of {len(keys)} {what} in {k} folds",
            "method": "leave-fold-out CRPS of the root duration", "units": what, "folds": k, "n": n,
            "crps": mean, "coverage_90": {c: sum(v) / len(v) for c, v in inside.items() if v}}
