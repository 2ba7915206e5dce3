"""``roll model``: learn a PHHA from stored experiences, simulate it, calibrate it.

The stage opens the store, reads the experience trees (and run plans for ``--plan``)
and hands them to :mod:`roll_cli.behaviour`; see docs/behaviour.md.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.core.errors import LearningError, SpecError, StoreError
from roll_cli.data import shipped_dir
from roll_cli.expr import Function

if TYPE_CHECKING:
    from roll_cli.behaviour import Activation
    from roll_cli.store import ExperienceStore

#: Where ``--compare`` looks for the spec that recorded the automaton (by content hash)
#: when no ``--spec`` is given: the specs shipped with roll (never the working directory).
SPEC_DIRS: tuple[str, ...] = (str(shipped_dir("specs")),)


@dataclass
class ModelResult:
    """The outcome of ``roll model``."""

    model: dict[str, Any]
    out: Path | None = None
    mermaid: str = ""
    png: Path | None = None
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``: the model, plus where it was written."""
        return {**self.model, "written": {"json": str(self.out) if self.out else None,
                                          "png": str(self.png) if self.png else None},
                "mermaid": self.mermaid, "notes": self.notes}


class _DotFailed(Exception):
    """Graphviz could not draw the model (its message)."""


def _known_automata(store: ExperienceStore) -> list[str]:
    return sorted(store.stats().by_automaton)


def learn_model(automaton: str | None, store_url: str, *, plan: str | None = None,
                model_spec: str | Path | None = None, out: str | Path | None = None,
                spec_hash: str | None = None, keep_samples: bool = True, force: bool = False,
                lock_timeout: float | None = None) -> ModelResult:
    """Learn the PHHA of ``automaton`` from the store (and write it to ``out``).

    Args:
        automaton: The root automaton's path (default: the model spec's ``automaton``).
        store_url: The experience store.
        plan: Only activations of runs of this plan (its name, or its plan file).
        model_spec: A ``behaviour-model:`` spec with conditional tables.
        out: JSON file to write; a Mermaid file (``.mmd``) is written next to it, and
            a PNG when Graphviz's ``dot`` is installed.
        spec_hash: The spec version (default: the newest activation's).
        keep_samples: Keep empirical samples (needed for empirical simulation).
        force: Replace existing output files (never the store or the model spec).

    Raises:
        SpecError, StoreError, LearningError: bad spec, unusable store, unknown automaton,
            no experiences.
    """
    from roll_cli.core.outputs import atomic_open, atomic_path, check_outputs
    from roll_cli.stages.session import output_policy

    policy = output_policy(force, store_url, inputs=(model_spec,))
    dot = shutil.which("dot")
    if out is not None:  # every file this writes is checked before anything is learned or written
        out_path = Path(out)
        check_outputs([out_path, out_path.with_suffix(".mmd")] + ([out_path.with_suffix(".png")] if dot else []),
                      policy, what="model file")
    from roll_cli.behaviour import learn_phha, learned_specs_of, load_behaviour_spec, to_dot, to_mermaid
    from roll_cli.store import open_store

    learned = learned_specs_of(model_spec) if model_spec else []
    spec = load_behaviour_spec(model_spec, checked_learned_functions(learned)) if model_spec else None
    automaton = automaton or (spec.automaton if spec else None)
    if not automaton:
        raise SpecError("give --automaton (or a model spec with `automaton:`)")
    plan = plan or (spec.plan if spec else None)
    if spec:
        for c in spec.conditions:
            if c.node != automaton and not c.node.startswith(automaton + "/"):
                raise SpecError(f"condition node {c.node!r} is not {automaton!r} or one of its modes",
                                file=spec.file, line=c.line)
    with open_store(store_url, readonly=True, lock_timeout=lock_timeout) as store:
        if learned:  # the conditions call the newest models of these problems, from this store
            from roll_cli.stages.learn import learned_functions_on_store

            spec = load_behaviour_spec(model_spec, learned_functions_on_store(store, learned))  # type: ignore[arg-type]
        roots = store.experiences(automaton, spec_hash=spec_hash, with_children=True)
        if not roots:
            known = _known_automata(store)
            if not known:
                raise StoreError(f"store {store.url} holds no experiences (run `roll collect` first)")
            raise LearningError(f"no experiences of automaton {automaton!r} in the store (known: {', '.join(known)})")
        if plan:
            plans: dict[int, tuple[str, str | None]] = {}
            for rid in {r.run_id for r in roots}:
                row = store.run(rid)
                plans[rid] = (row.plan, row.plan_file)
            roots = [r for r in roots if plan in (plans[r.run_id][0], plans[r.run_id][1])
                     or (plans[r.run_id][1] or "").endswith(str(plan))]
            if not roots:
                seen = sorted({p for p, _ in plans.values()})
                raise LearningError(f"no experiences of {automaton!r} from runs of plan {plan!r} "
                                    f"(plans with such experiences: {', '.join(seen)})")
        model = learn_phha(roots, automaton, spec_hash=roots[0].spec_hash, plan=plan,
                           conditions=spec.conditions if spec else (), keep_samples=keep_samples)
    result = ModelResult(model=model, mermaid=to_mermaid(model))
    if out is not None:
        path = Path(out)
        from roll_cli.core.values import strict_json

        with atomic_open(path, policy, what="model file") as fh:
            fh.write(strict_json(model, indent=1) + "\n")
        with atomic_open(path.with_suffix(".mmd"), policy, what="model file") as fh:
            fh.write(result.mermaid)
        result.out = path
        if dot is None:
            result.notes.append("Graphviz `dot` is not installed: no PNG (the Mermaid diagram is written)")
        else:
            png = path.with_suffix(".png")
            try:
                with atomic_path(png, policy, what="model file") as tmp:
                    proc = subprocess.run([dot, "-Tpng", "-o", str(tmp)], input=to_dot(model), text=True,
                                          capture_output=True, timeout=60, check=False)
                    if proc.returncode != 0:
                        raise _DotFailed(proc.stderr.strip()[:200])
                result.png = png
            except _DotFailed as exc:  # no PNG (and no temporary file) is left
                result.notes.append(f"dot failed: {exc}")
    return result


#: The largest model JSON file ``roll model simulate`` reads (bytes).
MAX_MODEL_FILE_BYTES = 64 * 1024 * 1024


def load_model(file: str | Path) -> dict[str, Any]:
    """Read a model JSON file written by ``roll model --out``.

    Raises:
        SpecError: missing file, not JSON, not a behaviour model.
    """
    from roll_cli.behaviour import check_model
    from roll_cli.spec.files import read_text

    try:  # a regular file (never a FIFO or device), checked before it is opened
        doc = json.loads(read_text(file, limit=MAX_MODEL_FILE_BYTES, what="model file"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SpecError(f"not a JSON model file: {exc}", file=str(file)) from None
    return check_model(doc, str(file))


def simulate_model(file: str | Path, runs: int, *, seed: int = 0, sampler: str = "empirical", chain: str = "auto",
                   node: str | None = None) -> dict[str, Any]:
    """``roll model simulate``: Monte Carlo prediction of duration and failure rate."""
    from roll_cli.behaviour import simulate

    model = load_model(file)
    res = simulate(model, runs, seed=seed, sampler=sampler, node=node, chain=chain)
    res["model"] = str(file)
    res["automaton"] = model["automaton"]
    return res


def checked_learned_functions(learned: Sequence[Path]) -> dict[str, Function]:
    """Placeholders of the learned functions of ``learned`` (checked without a store), so
    that a behaviour spec's conditions compile before the store is opened."""
    if not learned:
        return {}
    from roll_cli.stages.learn import check_learning_spec

    out: dict[str, Function] = {}
    for f in learned:
        p = check_learning_spec(f)
        n = len(p.spec.params)
        out[p.function] = Function(fn=lambda *_a: None, min_args=n, max_args=n, doc=f"learned: {p.name}")
    return out


def find_spec_by_hash(content_hash: str, dirs: tuple[str, ...] = SPEC_DIRS) -> Path | None:
    """The experience spec file (YAML under ``dirs``) whose text has this sha256."""
    for d in dirs:
        base = Path(d)
        if not base.is_dir():
            continue
        for f in sorted([*base.rglob("*.yaml"), *base.rglob("*.yml")]):
            try:
                if hashlib.sha256(f.read_text(encoding="utf-8").encode("utf-8")).hexdigest() == content_hash:
                    return f
            except (OSError, UnicodeDecodeError):
                continue
    return None


def compare(file: str | Path, plan_file: str | Path, runs: int, store_url: str, *, seed: int = 0,
            sim_runs: int = 10_000, sampler: str = "empirical", chain: str = "auto",
            world_file: str | None = None,
            spec_file: str | Path | None = None, plan_name: str | None = None,
            args: dict[str, Any] | None = None, lock_timeout: float | None = None) -> dict[str, Any]:
    """``roll model simulate --compare``: run the real plan ``runs`` times with the spec
    that recorded the automaton and compare the model's prediction with what happened.

    The spec is ``spec_file``, or the shipped spec whose content hash is the model's
    ``spec_hash``. The comparison runs are stored like any collected runs.

    Raises:
        SpecError: no spec found, or it does not define the automaton.
    """
    from roll_cli.behaviour import activations_from_experiences, calibration, outcome_category, simulate
    from roll_cli.stages.run import RunResult, collect

    model = load_model(file)
    automaton = model["automaton"]
    if spec_file is None:
        h = model.get("spec_hash")
        found = find_spec_by_hash(h) if h else None
        if found is None:
            raise SpecError(f"no spec shipped with roll has the content hash {h} of the spec that "
                            f"recorded {automaton!r}; give it with --spec FILE")
        spec_file = found
    pred = simulate(model, sim_runs, seed=seed, sampler=sampler, chain=chain)  # bad sampler or model: before any run
    observed: list[Activation] = []

    def observe(r: RunResult) -> None:  # as each run ends: the summary keeps no experiences
        observed.extend(activations_from_experiences(r.experiences, automaton, r.run_id))

    res = collect([spec_file], plan_file, store_url, plan_name=plan_name, runs=runs, seed=seed,
                  world_file=world_file, args=args, lock_timeout=lock_timeout, on_run=observe)
    if not observed:
        raise LearningError(f"the {runs} run(s) of {plan_file} recorded no {automaton!r} activation "
                            f"(spec {spec_file})")
    durs = [a.t_end - a.t_begin for a in observed if a.t_end is not None]
    cal = calibration(pred, durs, [outcome_category(a.outcome, a.failure_class) for a in observed])
    spec_hash = next(iter(res.spec_hashes.values()), None)
    return {"model": str(file), "automaton": automaton, "plan": str(plan_file), "runs": [r.run_id for r in res.runs],
            "spec": str(spec_file), "spec_hash_matches": spec_hash == model.get("spec_hash"),
            "sampler": sampler, "chain": pred["chain"], "chain_reason": pred["chain_reason"],
            "fit_fallbacks": pred["fit_fallbacks"], "simulated": sim_runs, **cal}
