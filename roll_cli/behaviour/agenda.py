"""The learning agenda: tasks that behave differently in one context of the program.

The paper's robot "detects that the manipulation task fails strikingly often" in one
context and "puts it on the agenda of problems that have to be learned", collecting
experience only in that context. Here:

* a task is a ``plan`` or ``primitive`` task of a stored run that succeeded or failed
  (cancelled and cut-off tasks say nothing about the task itself);
* its *context* is the path of its enclosing plan tasks (``/clean-floor/go-to`` for a
  ``navigate`` inside ``go-to`` inside ``clean-floor``; ``/`` for a root task);
* each (task name, context) group with at least ``min_count`` tasks is compared with
  the same task name in all other contexts (also at least ``min_count``): Fisher's exact
  test on the failure counts and the Mann-Whitney U test on the durations of the
  succeeded tasks (a failure often ends a task early; that is the failure test's
  business), both two-sided;
* all p-values together are adjusted (Benjamini-Hochberg by default, or Holm);
* a group with an adjusted p-value at or below ``alpha`` is a finding. Its direction is
  ``worse`` when the strongest test's effect is positive (fails more often, takes longer
  in this context) and ``better`` otherwise. Findings are ranked problems (``worse``)
  first, then by their smallest adjusted p-value, then by the size of the effect;
* each finding comes with an experience spec that records exactly that context; the
  specs' names (and their automata's) are unique within one agenda.

Identical runs (same plan, plan file, world, seed and arguments: the simulation is
deterministic, so they are copies of one run) are one sample, not several: the stage
keeps the first of each such group (:func:`distinct_runs`) and reports the others.
"""

from __future__ import annotations

import functools
import json
import re
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from roll_cli.behaviour import stats
from roll_cli.core.enums import TaskKind, TaskStatus
from roll_cli.plan.paths import compile_task_path

NAMED_KINDS = (TaskKind.PLAN, TaskKind.PRIMITIVE)
_IDENT = re.compile(r"[^A-Za-z0-9_-]+")


@dataclass
class TaskObs:
    """One observed task.

    Attributes:
        run_id: Its run.
        name: Plan or primitive name.
        kind: ``plan`` or ``primitive``.
        context: Path of the enclosing plan tasks.
        path: The full task path.
        failed: Whether it failed.
        failure_class: Its failure class.
        duration: Simulated seconds.
        args: Argument names.
    """

    run_id: int
    name: str
    kind: str
    context: str
    path: str
    failed: bool
    failure_class: str | None
    duration: float
    args: tuple[str, ...] = ()


def observations(runs: Iterable[tuple[int, Sequence[Any]]]) -> list[TaskObs]:
    """The named, ended tasks of runs, with their contexts.

    Args:
        runs: ``(run_id, task records)`` pairs (:class:`~roll_cli.core.records.TaskRecord`).
    """
    out: list[TaskObs] = []
    for run_id, tasks in runs:
        contexts = plan_contexts(tasks)
        for t in tasks:
            if t.kind not in NAMED_KINDS or t.t_end is None:
                continue
            if t.status not in (TaskStatus.SUCCEEDED, TaskStatus.FAILED):
                continue
            out.append(TaskObs(run_id=run_id, name=t.name, kind=str(t.kind), context=contexts.get(t.parent_id, "") or "/",
                               path=t.path, failed=t.status == TaskStatus.FAILED, failure_class=t.failure_class,
                               duration=float(t.t_end - t.t_begin), args=tuple(sorted(t.args or {}))))
    return out


def plan_contexts(tasks: Sequence[Any]) -> dict[int | None, str]:
    """For each task id, the path of the plan tasks at and above it (``""`` above the root).

    The context of a task is the entry of its parent.
    """
    by_id = {t.id: t for t in tasks}
    out: dict[int | None, str] = {None: ""}
    for t in sorted(tasks, key=lambda t: t.id):
        chain: list[Any] = []
        cur: Any = t
        while cur is not None and cur.id not in out:
            chain.append(cur)
            cur = by_id.get(cur.parent_id) if cur.parent_id is not None else None
        base = out[cur.id] if cur is not None else ""
        for c in reversed(chain):
            if c.kind == TaskKind.PLAN:
                base = f"{base}/{c.name}"
            out[c.id] = base
    return out


@dataclass
class Finding:
    """One (task, context) group that behaves differently from the task elsewhere."""

    task: str
    kind: str
    context: str
    evidence: dict[str, Any]
    tests: list[dict[str, Any]]
    strength: float
    effect: float
    spec_name: str = ""
    spec_text: str = ""
    anchor: str = ""
    rank: int = 0
    significant: bool = True
    #: ``worse`` (fails more often / takes longer here than elsewhere) or ``better``.
    direction: str = "worse"

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"rank": self.rank, "task": self.task, "kind": self.kind, "context": self.context,
                "direction": self.direction, "adjusted_p": self.strength, "effect": self.effect, "evidence": self.evidence, "tests": self.tests,
                "anchor": self.anchor, "spec_name": self.spec_name, "spec": self.spec_text}


def run_identity(run: Any) -> tuple[str, str, str, int, str]:
    """What makes two runs the same sample: plan, plan file, world, seed and arguments."""
    args = json.dumps(run.args or {}, sort_keys=True, default=str)
    return (str(run.plan), str(run.plan_file or ""), str(run.world), int(run.seed), args)


def distinct_runs(runs: Sequence[Any]) -> tuple[list[Any], dict[int, list[int]]]:
    """Keep one run (the lowest id) of each group of identical runs (:func:`run_identity`).

    Args:
        runs: Run rows (``id``, ``plan``, ``plan_file``, ``world``, ``seed``, ``args``).

    Returns:
        ``(kept runs in id order, {kept run id: [ids of its copies]})`` (only groups with copies).
    """
    first: dict[tuple[str, str, str, int, str], Any] = {}
    copies: dict[int, list[int]] = {}
    for r in sorted(runs, key=lambda r: r.id):
        key = run_identity(r)
        if key in first:
            copies.setdefault(first[key].id, []).append(r.id)
        else:
            first[key] = r
    return sorted(first.values(), key=lambda r: r.id), copies


@dataclass
class Agenda:
    """The result of :func:`analyse`."""

    findings: list[Finding]
    tested: int
    groups: int
    tasks: int
    runs: int
    correction: str
    alpha: float
    min_count: int
    candidates: list[Finding] = field(default_factory=list)
    #: Spec files written (by the stage, for ``--out``).
    written: list[str] = field(default_factory=list)
    #: Identical runs counted once (by the stage): ``{kept run id: [ids of its copies]}``.
    identical_runs: dict[int, list[int]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"runs": self.runs, "tasks": self.tasks, "groups": self.groups, "tests": self.tested,
                "correction": self.correction, "alpha": self.alpha, "min_count": self.min_count,
                "identical_runs": [{"kept": k, "copies": v} for k, v in sorted(self.identical_runs.items())],
                "runs_not_counted": sum(len(v) for v in self.identical_runs.values()),
                "findings": [f.to_json() for f in self.findings], "written": self.written}


def _describe(xs: Sequence[TaskObs]) -> dict[str, Any]:
    import numpy as np

    fails = sum(1 for x in xs if x.failed)
    classes: dict[str, int] = defaultdict(int)
    for x in xs:
        if x.failed:
            classes[x.failure_class or "failed"] += 1
    ok = [x.duration for x in xs if not x.failed]
    return {"n": len(xs), "failures": fails, "failure_rate": fails / len(xs),
            "failure_classes": dict(sorted(classes.items(), key=lambda kv: -kv[1])),
            "succeeded": len(ok),
            "median_duration": float(np.median(ok)) if ok else None,
            "mean_duration": float(np.mean(ok)) if ok else None,
            "runs": len({x.run_id for x in xs})}


def analyse(obs: Sequence[TaskObs], *, min_count: int = 5, alpha: float = 0.05,
            correction: str = "bh") -> Agenda:
    """Find the (task, context) groups that fail more or less often, or take longer or
    shorter, than the same task in the other contexts.

    Args:
        obs: Task observations (:func:`observations`).
        min_count: Fewest tasks in the context and in the other contexts for a test.
        alpha: Level of the adjusted p-value for a finding.
        correction: ``bh`` (Benjamini-Hochberg) or ``holm``.

    Returns:
        The agenda: findings (with their specs), ranked strongest first.
    """
    by_name: dict[str, list[TaskObs]] = defaultdict(list)
    for o in obs:
        by_name[o.name].append(o)
    cands: list[Finding] = []
    pvals: list[float] = []
    slots: list[tuple[int, int]] = []
    n_groups = 0
    for name, xs in sorted(by_name.items()):
        by_ctx: dict[str, list[TaskObs]] = defaultdict(list)
        for x in xs:
            by_ctx[x.context].append(x)
        n_groups += len(by_ctx)
        if len(by_ctx) < 2:
            continue
        for ctx, inside in sorted(by_ctx.items()):
            others = [x for x in xs if x.context != ctx]
            if len(inside) < min_count or len(others) < min_count:
                continue
            a, b = _describe(inside), _describe(others)
            tests = []
            if a["failures"] + b["failures"] > 0 and (a["failures"] < a["n"] or b["failures"] < b["n"]):
                f = stats.fisher_failure(a["failures"], a["n"], b["failures"], b["n"])
                tests.append({"measure": "failure_rate", **f})
            ok_in = [x.duration for x in inside if not x.failed]
            ok_out = [x.duration for x in others if not x.failed]
            if len(ok_in) >= min(min_count, 2) and len(ok_out) >= min(min_count, 2):
                mw = stats.mann_whitney(ok_in, ok_out)
                tests.append({"measure": "duration", **mw})
            if not tests:
                continue
            finding = Finding(task=name, kind=inside[0].kind, context=ctx,
                              evidence={"context": a, "other_contexts": b,
                                        "other_context_paths": sorted({x.context for x in others}),
                                        "task_paths": sorted({x.path for x in inside})},
                              tests=tests, strength=1.0, effect=0.0)
            for j, t in enumerate(tests):
                pvals.append(t["p"])
                slots.append((len(cands), j))
            cands.append(finding)
    adjusted = stats.adjust(pvals, correction)
    for (i, j), q in zip(slots, adjusted, strict=True):
        cands[i].tests[j]["adjusted_p"] = q
        cands[i].tests[j]["correction"] = correction
    for f in cands:
        best = min(f.tests, key=lambda t: (t["adjusted_p"], -abs(_effect(t))))
        f.strength = best["adjusted_p"]
        f.effect = _effect(best)
        f.evidence["strongest"] = best["measure"]
        f.significant = f.strength <= alpha
        f.direction = "worse" if f.effect > 0 else "better"
    # problems first (a context where the task fails more often or takes longer), then
    # by strength: adjusted p, size of the effect, number of tasks
    cands.sort(key=lambda f: (not f.significant, f.direction != "worse", f.strength, -abs(f.effect),
                              -f.evidence["context"]["n"], f.task, f.context))
    for i, f in enumerate(cands, 1):
        f.rank = i
    paths_by_name: dict[str, set[str]] = defaultdict(set)
    ctx_of_path: dict[tuple[str, str], str] = {}
    for o in obs:
        paths_by_name[o.name].add(o.path)
        ctx_of_path[(o.name, o.path)] = o.context
    findings = [f for f in cands if f.significant]
    for f, name in zip(findings, spec_names(findings), strict=True):
        others = {p for p in paths_by_name[f.task] if ctx_of_path[(f.task, p)] != f.context}
        args = _common_args([o for o in obs if o.name == f.task and o.context == f.context])
        f.anchor, f.spec_name, f.spec_text = skeleton(f, others, args, name=name)
    return Agenda(findings=findings, tested=len(pvals), groups=n_groups, tasks=len(obs),
                  runs=len({o.run_id for o in obs}), correction=correction, alpha=alpha, min_count=min_count,
                  candidates=cands)


def _effect(test: Mapping[str, Any]) -> float:
    if test["measure"] == "failure_rate":
        return float(test["risk_difference"])
    return float(test["rank_biserial"])


def _common_args(xs: Sequence[TaskObs]) -> list[str]:
    if not xs:
        return []
    common = set(xs[0].args)
    for x in xs[1:]:
        common &= set(x.args)
    return sorted(common)


# ------------------------------------------------------------------ spec skeletons

def glob_match(pattern: str, path: str) -> bool:
    """Whether a task-path glob matches a path: the automata's own matcher
    (:func:`roll_cli.plan.paths.compile_task_path`, the semantics of docs/automata.md).

    Raises:
        ValueError: a pattern an experience spec would reject (empty, ``//``, ``**``
            inside a segment).
    """
    return _compiled(pattern).match(path) is not None


#: Patterns compiled once: :func:`anchor_pattern` tries each candidate on many paths.
_compiled = functools.lru_cache(maxsize=1024)(compile_task_path)


def anchor_pattern(context: str, task: str, inside: Iterable[str], outside: Iterable[str]) -> list[str]:
    """Task-path globs that match every path of ``inside`` and none of ``outside``.

    Tried in order: the context's plans joined by ``**`` (``/clean-floor/**/go-to/**/navigate``,
    robust to changes of control structure), then per-position wildcards over the
    observed paths, then each observed path literally (one pattern per path).
    """
    ins, outs = sorted(set(inside)), sorted(set(outside))
    plans = [p for p in context.strip("/").split("/") if p]
    first = "/" + "/".join([*[f"{p}/**" for p in plans], task]) if plans else f"/{task}"
    if plans and all(glob_match(first, p) for p in ins) and not any(glob_match(first, p) for p in outs):
        return [first]
    if not plans and all(p == f"/{task}" for p in ins) and not any(glob_match(first, p) for p in outs):
        return [first]
    split = [p.strip("/").split("/") for p in ins]
    if len({len(s) for s in split}) == 1:
        cols = list(zip(*split, strict=True))
        pat = "/" + "/".join(c[0] if len(set(c)) == 1 else "*" for c in cols)
        if not any(glob_match(pat, p) for p in outs):
            return [pat]
    return ins


def spec_names(findings: Sequence[Finding]) -> list[str]:
    """Unique spec names for findings, in their order: ``<task>-in-<context's last plan>``,
    with more of the context where two would clash (``navigate-in-set-the-table-go-to``
    and ``navigate-in-clean-floor-go-to``), and the rank appended if they still do."""
    def name(f: Finding, depth: int) -> str:
        plans = [p for p in f.context.strip("/").split("/") if p]
        return _ident(f"{f.task}-in-{'-'.join(plans[-depth:]) if plans else 'root'}")

    depth = [1] * len(findings)
    names = [name(f, 1) for f in findings]
    while True:
        seen: dict[str, list[int]] = defaultdict(list)
        for i, n in enumerate(names):
            seen[n].append(i)
        clash = [i for ix in seen.values() if len(ix) > 1 for i in ix]
        grown = False
        for i in clash:
            if depth[i] < findings[i].context.count("/"):
                depth[i] += 1
                names[i] = name(findings[i], depth[i])
                grown = True
        if not grown:
            break
    counts: dict[str, int] = defaultdict(int)
    for n in names:
        counts[n] += 1
    return [_ident(f"{n[:55]}-{f.rank}") if counts[n] > 1 else n for n, f in zip(names, findings, strict=True)]


def _ident(text: str) -> str:
    s = _IDENT.sub("-", text).strip("-") or "task"
    if not re.match(r"[A-Za-z_]", s):
        s = "t-" + s
    return s[:60]


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f} s"


def _q(text: str) -> str:
    """A YAML double-quoted scalar."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def skeleton(f: Finding, outside_paths: Iterable[str], args: Sequence[str], *,
             name: str | None = None) -> tuple[str, str, str]:
    """An experience spec (YAML text) recording the task of a finding in its context only.

    Each automaton records the time at begin and end, the outcome and failure class,
    the robot's pose at begin and end, and the task's arguments (``local(arg)`` at
    begin, for the arguments every task of the group had).

    Args:
        f: The finding.
        outside_paths: The task's observed paths in other contexts (never to match).
        args: The arguments to record.
        name: The spec's name (default ``<task>-in-<context's last plan>``;
            :func:`spec_names` makes them unique within one agenda).

    Returns:
        ``(anchor pattern(s) as text, spec name, YAML text)``.
    """
    inside = f.evidence["task_paths"]
    patterns = anchor_pattern(f.context, f.task, inside, outside_paths)
    ctx_name = f.context.strip("/").rsplit("/", 1)[-1] or "root"
    base = name or _ident(f"{f.task}-in-{ctx_name}")
    ev = f.evidence["context"]
    test = f.evidence["strongest"]
    lines = [
        f"# Learning agenda, rank {f.rank}: {f.kind} {f.task!r} in context {f.context}",
        f"# {ev['failures']}/{ev['n']} failed here vs {f.evidence['other_contexts']['failures']}/"
        f"{f.evidence['other_contexts']['n']} elsewhere; median duration (succeeded) {_s(ev['median_duration'])} vs "
        f"{_s(f.evidence['other_contexts']['median_duration'])}; strongest: {test}, adjusted p = {f.strength:.3g}.",
        "# Generated by `roll agenda`: edit the data to what the learning problem needs.",
        f"name: {base}",
        "automata:",
    ]
    for i, pat in enumerate(patterns):
        name = base if len(patterns) == 1 else f"{base}-{i + 1}"
        lines += [
            f"  - automaton: {name}",
            f"    invariant: {{task-path: {_q(pat)}}}",
            "    begin:",
            '      time: fluent("timestep")',
            '      robot: pose(fluent("robot"))',
        ]
        for a in args:
            if a in ("time", "robot"):
                continue
            if a.isidentifier():
                lines.append(f'      {a}: local("{a}")')
        lines += [
            "    end:",
            '      time: fluent("timestep")',
            '      robot: pose(fluent("robot"))',
            "      outcome: status()",
            "      failure: failure()",
            "      duration: duration()",
        ]
    return "\n".join(patterns), base, "\n".join(lines) + "\n"
