"""Learning a probabilistic hierarchical hybrid automaton (PHHA) from experiences.

A PHHA (Kirsch & Beetz, section 3.4) is an HHA whose transition conditions are replaced
by probability distributions. Here every node of the experience automaton (the root and
its child modes, recursively, by path) gets:

* the transition probabilities between its child modes, with ``START`` and ``END``
  states: within each activation of the node its child activations are ordered by
  ``t_begin`` (ties by id), giving the sequence ``START -> c1 -> c2 -> ... -> END``;
* its outcome distribution (``succeeded``, ``cancelled``, ``failed:<class>``);
* its duration distribution: the empirical summary, a parametric fit with a
  goodness-of-fit figure, and the summary per outcome;
* for nodes with children, the residual time not spent in child modes and the outcome
  given whether a child failed, which the Monte Carlo simulation needs;
* the model's default chain for simulation (``chain``), chosen by a calibration check
  on held-out runs (:func:`roll_cli.behaviour.simulate.check_chains`).

The input is any tree of activations with the fields of
:class:`~roll_cli.core.records.Experience` plus ``children`` (the store's
``StoredExperience`` fits); this package never opens a store.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from roll_cli.behaviour import stats
from roll_cli.core.errors import LearningError, RollError, SpecError

START = "START"
END = "END"
FORMAT = "roll-phha/1"

#: Child outcomes after which the parent counts as "a child failed".
_FAILED = "failed"


class ActivationLike(Protocol):
    """What the learner reads of one activation (``StoredExperience`` has it all)."""

    automaton: str
    t_begin: float
    t_end: float | None
    outcome: Any
    failure_class: str | None
    data: Sequence[Any]
    children: Sequence[Any]


@dataclass(frozen=True)
class Activation:
    """A plain activation tree (for core ``Experience`` records and synthetic data).

    Attributes:
        automaton: The automaton path, e.g. ``place/grip``.
        t_begin: Simulated seconds at begin.
        t_end: Simulated seconds at end, ``None`` when cut off.
        outcome: ``succeeded``, ``failed`` or ``cancelled``.
        failure_class: The failure class, if any.
        data: The recorded :class:`~roll_cli.core.records.Datum` values.
        children: Child activations.
        id: An ordering key among siblings with equal ``t_begin``.
        run_id: The run, when known.
    """

    automaton: str
    t_begin: float
    t_end: float | None
    outcome: str
    failure_class: str | None = None
    data: tuple[Any, ...] = ()
    children: tuple[Activation, ...] = ()
    id: int = 0
    run_id: int | None = None


def activations_from_experiences(experiences: Iterable[Any], automaton: str,
                                 run_id: int | None = None) -> list[Activation]:
    """Build activation trees from core :class:`~roll_cli.core.records.Experience` records
    of one run (linked by ``key``/``parent_key``), rooted at ``automaton``."""
    exps = list(experiences)
    kids: dict[int | None, list[Any]] = defaultdict(list)
    for e in exps:
        kids[e.parent_key].append(e)

    def build(e: Any) -> Activation:
        return Activation(automaton=e.automaton, t_begin=e.t_begin, t_end=e.t_end, outcome=str(e.outcome),
                          failure_class=e.failure_class, data=tuple(e.data),
                          children=tuple(build(c) for c in kids.get(e.key, ())), id=e.key, run_id=run_id)

    return [build(e) for e in exps if e.automaton == automaton]


def outcome_category(outcome: Any, failure_class: str | None) -> str:
    """``succeeded``, ``cancelled``, ``failed:<class>`` (``failed`` without a class)."""
    o = str(outcome)
    if o == _FAILED:
        return f"failed:{failure_class}" if failure_class else "failed"
    return o


def is_failure(category: str) -> bool:
    """Whether an outcome category is a failure."""
    return category == _FAILED or category.startswith("failed:")


def _duration(a: Any) -> float | None:
    return None if a.t_end is None else float(a.t_end) - float(a.t_begin)


def _distribution(counter: Mapping[str, int]) -> dict[str, dict[str, float]]:
    total = sum(counter.values())
    return {k: {"n": int(v), "p": v / total} for k, v in sorted(counter.items(), key=lambda kv: (-kv[1], kv[0]))}


def duration_model(xs: Sequence[float], *, keep_samples: bool = True, fit: bool = True) -> dict[str, Any]:
    """Empirical summary, fitted family (unless ``fit`` is false) and (optionally) the
    samples of durations."""
    out = stats.summary(xs)
    out["fit"] = stats.fit_duration(xs) if fit else None
    if keep_samples:
        out["samples"] = [round(float(x), 6) for x in xs]
    return out


@dataclass
class _NodeAcc:
    path: str
    parent: str | None
    n: int = 0
    outcomes: Counter[str] = field(default_factory=Counter)
    durations: list[float] = field(default_factory=list)
    by_outcome: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    transitions: dict[str, Counter[str]] = field(default_factory=lambda: defaultdict(Counter))
    children: set[str] = field(default_factory=set)
    residuals: list[float] = field(default_factory=list)
    given_child: dict[str, Counter[str]] = field(default_factory=lambda: defaultdict(Counter))
    sequences: Counter[tuple[str, ...]] = field(default_factory=Counter)
    cut_off: int = 0


def learn_phha(roots: Sequence[ActivationLike], automaton: str, *, spec_hash: str | None = None,
               plan: str | None = None, conditions: Sequence[Any] = (),
               keep_samples: bool = True, fits: bool = True, check_chain: bool = True) -> dict[str, Any]:
    """Learn the PHHA of ``automaton`` from its root activations (with children).

    Args:
        roots: Activations of the root automaton, each with its descendants.
        automaton: The root automaton's path.
        spec_hash: The spec version the experiences come from (recorded in the model).
        plan: The plan filter used, if any (recorded in the model).
        conditions: :class:`~roll_cli.behaviour.spec.Condition` objects for conditional
            outcome and duration tables.
        keep_samples: Keep the empirical durations in the model (needed for empirical
            Monte Carlo sampling).
        fits: Fit parametric families to the durations (the chain check's fold models
            skip them).
        check_chain: Choose the model's default chain by a held-out calibration check
            (needs the samples; without them the default is ``markov``, unchecked).

    Returns:
        The model as plain JSON-able data (see docs/behaviour.md for the format).

    Raises:
        LearningError: there are no activations.
    """
    if not roots:
        raise LearningError(f"no experiences of automaton {automaton!r} to learn a behaviour model from")
    accs: dict[str, _NodeAcc] = {}
    by_path: dict[str, list[Any]] = defaultdict(list)

    def visit(a: Any, parent: str | None, parent_act: Any) -> None:
        acc = accs.get(a.automaton)
        if acc is None:
            acc = accs[a.automaton] = _NodeAcc(a.automaton, parent)
        by_path[a.automaton].append((a, parent_act))
        acc.n += 1
        cat = outcome_category(a.outcome, a.failure_class)
        acc.outcomes[cat] += 1
        d = _duration(a)
        if d is None:
            acc.cut_off += 1
        else:
            acc.durations.append(d)
            acc.by_outcome[cat].append(d)
        kids = sorted(a.children, key=lambda c: (float(c.t_begin), getattr(c, "id", 0)))
        prev = START
        child_failed = False
        child_time = 0.0
        for c in kids:
            acc.children.add(c.automaton)
            acc.transitions[prev][c.automaton] += 1
            prev = c.automaton
            child_failed = child_failed or str(c.outcome) == _FAILED
            cd = _duration(c)
            child_time += cd or 0.0
            visit(c, a.automaton, a)
        acc.transitions[prev][END] += 1
        acc.sequences[tuple(c.automaton for c in kids)] += 1  # () too: an activation without modes
        acc.given_child["child-failed" if child_failed else "no-child-failed"][cat] += 1
        if d is not None:
            acc.residuals.append(d - child_time)

    for r in roots:
        if r.automaton != automaton:
            raise LearningError(f"activation of {r.automaton!r} given as a root of {automaton!r}")
        visit(r, None, None)

    nodes: dict[str, Any] = {}
    for path, acc in accs.items():
        node: dict[str, Any] = {
            "path": path,
            "parent": acc.parent,
            "children": sorted(acc.children),
            "n": acc.n,
            "cut_off": acc.cut_off,
            "outcomes": _distribution(acc.outcomes),
            "failure_rate": sum(v for k, v in acc.outcomes.items() if is_failure(k)) / acc.n,
            "duration": duration_model(acc.durations, keep_samples=keep_samples, fit=fits),
            "duration_by_outcome": {k: duration_model(v, keep_samples=keep_samples, fit=fits)
                                    for k, v in sorted(acc.by_outcome.items())},
        }
        if acc.children:
            node["transitions"] = {src: _distribution(dst) for src, dst in sorted(acc.transitions.items(),
                                                                                 key=lambda kv: _state_key(kv[0]))}
            node["residual"] = {**stats.summary(acc.residuals),
                                **({"samples": [round(x, 6) for x in acc.residuals]} if keep_samples else {})}
            node["outcome_given_child"] = {k: _distribution(v) for k, v in sorted(acc.given_child.items())}
            if keep_samples:  # the observed mode sequences, for the `sequences` chain sampler
                total = sum(acc.sequences.values())
                node["sequences"] = [{"modes": list(seq), "n": n, "p": n / total}
                                     for seq, n in sorted(acc.sequences.items(), key=lambda kv: (-kv[1], kv[0]))]
        nodes[path] = node
    model: dict[str, Any] = {
        "format": FORMAT,
        "automaton": automaton,
        "spec_hash": spec_hash,
        "plan": plan,
        "activations": len(roots),
        "runs": len({getattr(r, "run_id", None) for r in roots} - {None}),
        "nodes": dict(sorted(nodes.items(), key=lambda kv: (kv[0].count("/"), kv[0]))),
        "conditions": [],
    }
    if check_chain:
        from roll_cli.behaviour.simulate import check_chains

        model["chain"] = (check_chains(roots, automaton) if keep_samples else
                          {"default": "markov", "checked": False, "reason": "learnt without samples"})
    for cond in conditions:
        if cond.node not in by_path:
            known = ", ".join(sorted(by_path))
            raise SpecError(f"condition on node {cond.node!r}: no such node in the experiences (known: {known})",
                            file=cond.file, line=cond.line)
        model["conditions"].append(conditional_table(cond, by_path[cond.node]))
    return model


def _state_key(s: str) -> tuple[int, str]:
    return (0 if s == START else 2 if s == END else 1, s)


def conditional_table(cond: Any, activations: Sequence[tuple[Any, Any]]) -> dict[str, Any]:
    """Outcome and duration of a node's activations, grouped by the value of an
    expression over their data (in bins when the condition gives them).

    Args:
        cond: A :class:`~roll_cli.behaviour.spec.Condition`.
        activations: ``(activation, parent activation or None)`` pairs of the node.
    """
    groups: dict[str, list[Any]] = defaultdict(list)
    errors = 0
    for a, parent in activations:
        try:
            v = cond.evaluate(a, parent)
        except RollError:  # a datum of the wrong type in one activation
            v, errors = None, errors + 1
        groups[cond.bin_of(v)].append(a)
    rows = []
    for label in cond.bin_order(groups):
        acts = groups[label]
        cats = Counter(outcome_category(a.outcome, a.failure_class) for a in acts)
        durs = [d for d in (_duration(a) for a in acts) if d is not None]
        n = len(acts)
        rows.append({
            "bin": label,
            "n": n,
            "outcomes": _distribution(cats),
            "success_rate": cats.get("succeeded", 0) / n,
            "failure_rate": sum(v for k, v in cats.items() if is_failure(k)) / n,
            "duration": stats.summary(durs),
        })
    return {"node": cond.node, "given": cond.given, "bins": list(cond.bins) if cond.bins else None,
            "evaluation_errors": errors, "rows": rows}


# ----------------------------------------------------------------------- rendering

def _fmt_p(p: float) -> str:
    return f"{p:.2f}" if p >= 0.005 else f"{p:.3f}"


def _mid(path: str) -> str:
    return "n_" + "".join(ch if ch.isalnum() else "_" for ch in path)


def fit_label(fit: Mapping[str, Any] | None) -> str:
    """A short text for a duration fit: ``lognormal (KS p 0.41)``, or for one its own KS
    test rejects ``weibull REJECTED (KS p 0.020): empirical``; ``""`` without a fit."""
    if not fit:
        return ""
    p = f"KS p {_fmt_p(float(fit['ks_pvalue']))}"
    if fit.get("rejected"):
        return f"{fit['family']} REJECTED ({p}): empirical"
    return f"{fit['family']} ({p})"


def to_mermaid(model: Mapping[str, Any]) -> str:
    """A Mermaid state diagram of the PHHA: composite states for nodes with children,
    edges labelled with transition probabilities, notes with outcome and duration."""
    nodes = model["nodes"]
    lines = ["stateDiagram-v2"]

    def label(path: str) -> str:
        nd = nodes[path]
        d = nd["duration"]
        mean = f"{d['mean']:.2f}s" if d.get("n") else "-"
        fit = fit_label(d.get("fit"))
        return (f"{path.rsplit('/', 1)[-1]} (n={nd['n']}, fail={nd['failure_rate']:.2f}, mean={mean}"
                + (f", {fit}" if fit else "") + ")")

    def emit(path: str, indent: str) -> None:
        nd = nodes[path]
        sid = _mid(path)
        lines.append(f'{indent}state "{label(path)}" as {sid}')
        if not nd.get("transitions"):
            return
        lines.append(f"{indent}state {sid} {{")
        inner = indent + "  "
        for c in nd["children"]:
            emit(c, inner)
        for src, dsts in nd["transitions"].items():
            s = "[*]" if src == START else _mid(src)
            for dst, v in dsts.items():
                t = "[*]" if dst == END else _mid(dst)
                lines.append(f"{inner}{s} --> {t} : {_fmt_p(v['p'])} ({v['n']})")
        lines.append(f"{indent}}}")

    root = model["automaton"]
    emit(root, "  ")
    lines.append(f"  [*] --> {_mid(root)}")
    lines.append(f"  {_mid(root)} --> [*]")
    return "\n".join(lines) + "\n"


def to_dot(model: Mapping[str, Any]) -> str:
    """A Graphviz DOT digraph of the PHHA (clusters for nodes with children)."""
    nodes = model["nodes"]
    out = ["digraph phha {", '  rankdir=LR; node [shape=box, style=rounded, fontname="Helvetica"];']

    def emit(path: str, indent: str) -> None:
        nd = nodes[path]
        d = nd["duration"]
        mean = f"{d['mean']:.2f} s" if d.get("n") else "-"
        fit = fit_label(d.get("fit"))
        text = (f"{path.rsplit('/', 1)[-1]}\\nn={nd['n']} fail={nd['failure_rate']:.2f}\\nmean {mean}"
                + (f"\\nfit {fit}" if fit else ""))
        if not nd.get("transitions"):
            out.append(f'{indent}{_mid(path)} [label="{text}"];')
            return
        out.append(f"{indent}subgraph cluster_{_mid(path)} {{")
        out.append(f'{indent}  label="{text}";')
        out.append(f'{indent}  {_mid(path)}_start [shape=circle, label="", width=0.2, style=filled, fillcolor=black];')
        out.append(f'{indent}  {_mid(path)}_end [shape=doublecircle, label="", width=0.15];')
        for c in nd["children"]:
            emit(c, indent + "  ")
        for src, dsts in nd["transitions"].items():
            s = f"{_mid(path)}_start" if src == START else _entry(nodes, src)
            for dst, v in dsts.items():
                t = f"{_mid(path)}_end" if dst == END else _entry(nodes, dst)
                out.append(f'{indent}  {s} -> {t} [label="{_fmt_p(v["p"])}"];')
        out.append(f"{indent}}}")

    emit(model["automaton"], "  ")
    out.append("}")
    return "\n".join(out) + "\n"


def _entry(nodes: Mapping[str, Any], path: str) -> str:
    """The DOT node an edge to/from a (possibly composite) mode attaches to."""
    return f"{_mid(path)}_start" if nodes[path].get("transitions") else _mid(path)


def check_model(model: Any, file: str = "<model>") -> dict[str, Any]:
    """Check that a loaded JSON document is a PHHA model of this format: every node has
    outcomes and a duration, every distribution sums to 1, transitions name known modes.

    Raises:
        SpecError: it is not.
    """
    if not isinstance(model, dict) or model.get("format") != FORMAT:
        raise SpecError(f"not a behaviour model (expected \"format\": \"{FORMAT}\")", file=file)
    nodes = model.get("nodes")
    root = model.get("automaton")
    if not isinstance(nodes, dict) or root not in nodes:
        raise SpecError("behaviour model has no node for its automaton", file=file)
    chain = model.get("chain")
    if chain is not None and (not isinstance(chain, dict) or chain.get("default") not in ("markov", "sequences")):
        raise SpecError("behaviour model: `chain` must be {\"default\": \"markov\" or \"sequences\", ...}", file=file)
    try:
        for path, nd in nodes.items():
            if not isinstance(nd, dict) or "outcomes" not in nd or not isinstance(nd.get("duration"), dict):
                raise SpecError(f"behaviour model node {path!r} lacks outcomes or duration", file=file)
            dists = [("outcomes", nd["outcomes"])]
            dists += [(f"transitions from {src!r}", d) for src, d in (nd.get("transitions") or {}).items()]
            dists += [(f"outcomes given {k!r}", d) for k, d in (nd.get("outcome_given_child") or {}).items()]
            for what, dist in dists:
                total = sum(float(v["p"]) for v in dist.values())
                if not math.isclose(total, 1.0, abs_tol=1e-6) or any(float(v["p"]) < 0 for v in dist.values()):
                    raise SpecError(f"node {path!r}: {what}: probabilities sum to {total}", file=file)
            for dsts in (nd.get("transitions") or {}).values():
                for dst in dsts:
                    if dst != END and dst not in nodes:
                        raise SpecError(f"node {path!r}: transition to unknown mode {dst!r}", file=file)
            seqs = nd.get("sequences")
            if seqs:
                total = sum(float(q["p"]) for q in seqs)
                if not math.isclose(total, 1.0, abs_tol=1e-6):
                    raise SpecError(f"node {path!r}: sequences: probabilities sum to {total}", file=file)
                for q in seqs:
                    for m in q["modes"]:
                        if m not in nodes:
                            raise SpecError(f"node {path!r}: sequence through unknown mode {m!r}", file=file)
            if nd.get("transitions") and START not in nd["transitions"]:
                raise SpecError(f"node {path!r}: transitions without a {START} state", file=file)
    except (TypeError, KeyError, ValueError, AttributeError) as exc:
        raise SpecError(f"malformed behaviour model: {type(exc).__name__}: {exc}", file=file) from None
    return model
