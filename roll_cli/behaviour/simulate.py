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

* ``markov`` (default): the first-order transition probabilities, the PHHA proper;
* ``sequences``: a whole sequence of modes is drawn from the sequences observed
  (weighted by how often each occurred), then each mode is simulated. A first-order
  chain lets the number of visits of a mode vary geometrically; a plan that always runs
  the same 19 steps is then predicted with a far too wide spread. Drawing observed
  sequences keeps the plan's structure and still varies durations and outcomes.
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


@dataclass
class _Sim:
    nodes: Mapping[str, Any]
    rand: Any  # random.Random: fast uniform draws
    rng: Any  # numpy Generator: batched draws from fitted families
    sampler: str
    chain: str = "markov"
    truncated: int = 0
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
        if self.sampler == "fitted" and dm.get("fit"):
            return self._fitted(nd["path"], category, dm["fit"])
        xs = dm.get("samples")
        if not xs:
            xs = nd["duration"].get("samples")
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
             node: str | None = None, chain: str = "markov") -> dict[str, Any]:
    """Sample ``runs`` activations of the model's root (or of ``node``).

    Args:
        model: A model made by :func:`~roll_cli.behaviour.model.learn_phha` (or loaded
            from its JSON).
        runs: How many activations to sample.
        seed: Seed of the generators (Python's ``random`` for the chain and bootstrap
            draws, ``numpy`` for draws from fitted families).
        sampler: ``empirical`` or ``fitted`` (see the module docstring).
        node: Simulate this node instead of the root.
        chain: ``markov`` or ``sequences`` (see the module docstring); ``sequences``
            needs a model learnt with its samples kept (a composite node without
            sequences is a SpecError).

    Returns:
        ``{"node", "runs", "seed", "sampler", "duration": summary, "failure_rate",
        "outcomes", "truncated", "durations"}`` (``durations``: the sampled values).

    Raises:
        SpecError: unknown sampler or node; LearningError: runs < 1 or nothing to sample.
    """
    import numpy as np

    if sampler not in SAMPLERS:
        raise SpecError(f"unknown sampler {sampler!r} (use {' or '.join(SAMPLERS)})")
    if chain not in CHAINS:
        raise SpecError(f"unknown chain {chain!r} (use {' or '.join(CHAINS)})")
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
        "duration": stats.summary(durs),
        "failure_rate": fails / runs,
        "outcomes": {k: v / runs for k, v in sorted(cats.items(), key=lambda kv: -kv[1])},
        "truncated": sim.truncated,
        "durations": durs,
    }


def calibration(predicted: Mapping[str, Any], observed_durations: Sequence[float],
                observed_categories: Sequence[str]) -> dict[str, Any]:
    """Compare a simulation with observed activations.

    Args:
        predicted: The result of :func:`simulate`.
        observed_durations: Durations of the observed activations (ended ones).
        observed_categories: Outcome categories of all observed activations.

    Returns:
        Predicted and observed mean, quantiles and failure rate, their differences, the
        share of observed durations inside the predicted 5-95 % interval (``coverage_90``,
        0.9 when calibrated) and a two-sample Kolmogorov-Smirnov test.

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
    ks = sst.ks_2samp(predicted["durations"], observed_durations)
    return {
        "predicted": {"mean": pred["mean"], "sd": pred["sd"], "quantiles": pred["quantiles"],
                      "failure_rate": predicted["failure_rate"], "n": predicted["runs"]},
        "observed": {"mean": obs["mean"], "sd": obs["sd"], "quantiles": obs["quantiles"], "failure_rate": fr_obs,
                     "n": len(observed_categories), "n_ended": len(observed_durations)},
        "mean_error": pred["mean"] - obs["mean"],
        "mean_relative_error": (pred["mean"] - obs["mean"]) / obs["mean"] if obs["mean"] else None,
        "quantile_error": {q: pred["quantiles"][q] - obs["quantiles"][q] for q in pred["quantiles"]},
        "failure_rate_error": predicted["failure_rate"] - fr_obs,
        "coverage_90": coverage,
        "ks_statistic": float(ks.statistic),
        "ks_pvalue": float(ks.pvalue),
    }
