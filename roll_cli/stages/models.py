"""``roll models``: the model registry, in MLflow's spirit -- each learning problem's
versions with their metrics and lineage, the evaluations that scored them, and pins.

A *pin* names the version of a learning problem that plans use: a plain reference to
the problem (a ``learned:`` spec, ``--learned FILE``) serves the pinned version when
there is one, else the newest (:func:`roll_cli.learning.functions.resolve_version`).
Rolling back is pinning an older version. See docs/models.md.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from typing import TYPE_CHECKING, Any

from roll_cli.core.errors import RollError, StoreError

if TYPE_CHECKING:
    from roll_cli.store import ExperienceStore
    from roll_cli.store.model_store import ModelInfo

#: The metrics a version is listed with, in this order (those it has).
METRICS = ("n_train", "mae", "rmse", "accuracy")


@dataclass(frozen=True, slots=True)
class VersionLine:
    """One model version as ``roll models list`` shows it."""

    version: int
    created_at: datetime
    metrics: dict[str, Any]
    code_hash: str | None
    spec_hash: str

    def to_json(self) -> dict[str, Any]:
        """Plain data."""
        return {"version": self.version, "trained_at": self.created_at.isoformat(), "metrics": _metrics(self.metrics),
                "spec_hash": self.spec_hash, "code_hash": self.code_hash}


@dataclass(frozen=True, slots=True)
class ProblemLine:
    """A learning problem in the registry: its versions (newest first; only the newest
    ``limit`` and the pinned one when limited), the newest and the pinned version."""

    name: str
    function: str | None
    newest: int
    pinned: int | None
    pinned_at: datetime | None
    versions: tuple[VersionLine, ...]
    total: int

    @property
    def omitted(self) -> int:
        """Versions left out by the limit."""
        return self.total - len(self.versions)

    def to_json(self) -> dict[str, Any]:
        """Plain data."""
        return {"name": self.name, "function": self.function, "newest": self.newest, "pinned": self.pinned,
                "pinned_at": None if self.pinned_at is None else self.pinned_at.isoformat(),
                "versions_total": self.total, "versions_omitted": self.omitted,
                "versions": [v.to_json() for v in self.versions]}


@dataclass(frozen=True, slots=True)
class EvaluationLine:
    """An evaluation that scored a model version: its id, name, run, when, the label
    the version had in it, the rows scored, the MAE/RMSE of the version's predictions
    there, and whether it ran on held-out runs only."""

    id: int
    name: str
    run_id: int | None
    created_at: datetime
    label: str
    n: int
    mae: float | None
    rmse: float | None
    held_out: bool | None

    def to_json(self) -> dict[str, Any]:
        """Plain data."""
        return {"id": self.id, "name": self.name, "run_id": self.run_id, "created_at": self.created_at.isoformat(),
                "label": self.label, "n": self.n, "mae": self.mae, "rmse": self.rmse, "held_out": self.held_out}


@dataclass(frozen=True, slots=True)
class ModelDetail:
    """What ``roll models show NAME[@VERSION]`` shows."""

    name: str
    version: int
    chosen: str  # pinned, newest, explicit
    newest: int
    pinned: int | None
    created_at: datetime
    spec_hash: str
    code_hash: str | None
    metrics: dict[str, Any]
    meta: dict[str, Any]
    n_trained_on: int
    training_runs: tuple[int, ...]
    trained_on_missing: int
    evaluations: tuple[EvaluationLine, ...] = field(default_factory=tuple)

    def parameters(self) -> dict[str, Any]:
        """The learner and what it learns: function, parameters, features, target, learner
        and its parameters, kind, output."""
        m = self.meta
        return {k: m.get(k) for k in ("function", "params", "features", "target", "learner", "learner_params",
                                      "kind", "output", "classes") if k in m and (k != "classes" or m[k])}

    def lineage(self) -> dict[str, Any]:
        """Where it came from: its spec and code hashes, the abstraction and its version,
        the abstraction chain's versions, the spec file, the training rows and runs."""
        m = self.meta
        return {"spec_hash": self.spec_hash, "code_hash": self.code_hash, "experience": m.get("experience"),
                "experience_hash": m.get("experience_hash"), "lineage": list(m.get("lineage") or ()),
                "spec_file": m.get("spec_file"), "dropped_rows": m.get("dropped_rows"),
                "trained_on_experiences": self.n_trained_on, "trained_on_missing": self.trained_on_missing,
                "training_runs": list(self.training_runs)}

    def to_json(self) -> dict[str, Any]:
        """Plain data."""
        return {"name": self.name, "version": self.version, "chosen": self.chosen, "newest": self.newest,
                "pinned": self.pinned, "trained_at": self.created_at.isoformat(), "metrics": _metrics(self.metrics),
                "parameters": self.parameters(), "lineage": self.lineage(),
                "evaluations": [e.to_json() for e in self.evaluations]}


@contextmanager
def _opened(url: str, *, write: bool = False, lock_timeout: float | None = None) -> Iterator[ExperienceStore]:
    """The existing store (never created): for reading only, unless ``write``."""
    from roll_cli.store import open_store

    store = open_store(url, create=False, readonly=not write, lock_timeout=lock_timeout)
    try:
        yield store
    finally:
        store.close()


def list_models(url: str, *, limit: int | None = 10, name: str | None = None,
                lock_timeout: float | None = None) -> list[ProblemLine]:
    """Every learning problem in the store (or ``name`` only), by name, with its newest
    ``limit`` versions (``None``: all) and always its pinned one.

    Raises:
        RollError: ``limit`` < 1; ``name`` has no model.
    """
    if limit is not None and limit < 1:
        raise RollError(f"--limit must be 1 or more, not {limit}")
    with _opened(url, lock_timeout=lock_timeout) as s:
        infos = s.model_infos(name)
        pins = s.pins()
    if name is not None and not infos:
        raise RollError(f"no model {name!r} in store {url}")
    by: dict[str, list[ModelInfo]] = {}
    for i in infos:  # by name, newest first
        by.setdefault(i.name, []).append(i)
    out = []
    for n, versions in by.items():
        pin = pins.get(n)
        pinned = None if pin is None else pin[0]
        shown = [v for k, v in enumerate(versions) if limit is None or k < limit or v.version == pinned]
        out.append(ProblemLine(
            name=n, function=versions[0].meta.get("function"), newest=versions[0].version, pinned=pinned,
            pinned_at=None if pin is None else pin[1], total=len(versions),
            versions=tuple(VersionLine(v.version, v.created_at, v.metrics, v.code_hash, v.spec_hash) for v in shown)))
    return out


def parse_model_ref(ref: str) -> tuple[str, int | str | None]:
    """``NAME``, ``NAME@VERSION``, ``NAME@pinned`` or ``NAME@newest`` -> (name, selector).

    Raises:
        RollError: an empty name or a bad alias.
    """
    from roll_cli.learning.functions import parse_selector

    name, at, alias = ref.partition("@")
    if not name.strip():
        raise RollError(f"not a model reference: {ref[:60]!r} (NAME, NAME@VERSION, NAME@pinned or NAME@newest)")
    return name, parse_selector(alias if at else None, what=f"model {name!r}: alias")


def show_model(url: str, ref: str, *, lock_timeout: float | None = None) -> ModelDetail:
    """One model version: ``NAME`` (the pinned version if there is one, else the newest),
    ``NAME@VERSION``, ``NAME@pinned``, ``NAME@newest``; with its training runs (from
    the experiences it was trained on) and the evaluations that scored it.

    Raises:
        RollError: no such model or version, ``@pinned`` without a pin.
    """
    name, selector = parse_model_ref(ref)
    with _opened(url, lock_timeout=lock_timeout) as s:
        infos = s.model_infos(name)
        if not infos:
            raise RollError(f"no model {name!r} in store {url}")
        newest = infos[0].version
        pinned = s.pinned_version(name)
        if isinstance(selector, int):
            version, chosen = selector, "explicit"
        elif selector == "pinned" or (selector is None and pinned is not None):
            if pinned is None:
                raise RollError(f"model {name!r} has no pinned version ({name}@pinned); "
                                f"pin one with roll models pin {name} VERSION")
            version, chosen = pinned, "pinned"
        else:
            version, chosen = newest, "newest"
        try:
            row = s.model(name, version)
        except StoreError:
            known = [i.version for i in infos]
            raise RollError(f"model {name!r} has no version {version} (stored: {_versions(known)})") from None
        runs, missing = s.runs_of_experiences(row.trained_on)
        evals = _evaluations_of(s, name, version)
    return ModelDetail(name=name, version=version, chosen=chosen, newest=newest, pinned=pinned,
                       created_at=row.created_at, spec_hash=row.spec_hash, code_hash=row.meta.get("code_hash"),
                       metrics=dict(row.metrics), meta=dict(row.meta), n_trained_on=len(row.trained_on),
                       training_runs=tuple(r.id for r in runs), trained_on_missing=missing,
                       evaluations=tuple(evals))


def _evaluations_of(s: ExperienceStore, name: str, version: int) -> list[EvaluationLine]:
    """The stored evaluations whose ``meta["models"]`` scored (name, version), oldest
    first, with the version's MAE and RMSE over each one's rows."""
    out = []
    for e in s.evaluations():
        scored = e.meta.get("models") if isinstance(e.meta, dict) else None
        for label, m in (scored or {}).items():
            if not (isinstance(m, dict) and m.get("problem") == name and m.get("version") == version):
                continue
            errs = [float(r[label]) - float(r["actual"]) for r in e.rows
                    if isinstance(r, dict) and _number(r.get(label)) and _number(r.get("actual"))]
            n = len(errs)
            held = e.meta.get("held_out")
            out.append(EvaluationLine(
                id=e.id, name=e.name, run_id=e.run_id, created_at=e.created_at, label=str(label), n=n,
                mae=sum(abs(x) for x in errs) / n if n else None,
                rmse=math.sqrt(sum(x * x for x in errs) / n) if n else None,
                held_out=held if isinstance(held, bool) else None))
    out.sort(key=lambda x: x.id)
    return out


def pin(url: str, name: str, version: int, *, lock_timeout: float | None = None) -> dict[str, Any]:
    """Pin ``version`` of model ``name``; what was pinned before (``previous``).

    Raises:
        RollError: no store, no such model or version (nothing written).
    """
    with _opened(url, write=True, lock_timeout=lock_timeout) as s:
        before = s.pinned_version(name)
        try:
            s.pin_model(name, version)
        except StoreError as exc:
            raise RollError(exc.message) from None
        newest = s.model_infos(name)[0].version
    return {"name": name, "pinned": int(version), "previous": before, "newest": newest}


def unpin(url: str, name: str, *, lock_timeout: float | None = None) -> dict[str, Any]:
    """Remove the pin of ``name``: its plans use the newest version again.

    Raises:
        RollError: no store; no model ``name``, or it is not pinned (nothing written).
    """
    with _opened(url, write=True, lock_timeout=lock_timeout) as s:
        before = s.pinned_version(name)
        if before is None:
            if not s.model_infos(name):
                raise RollError(f"no model {name!r} in store {url}")
            raise RollError(f"model {name!r} is not pinned")
        s.unpin_model(name)
    return {"name": name, "unpinned": before}


def run_models(url: str, run_id: int, *, lock_timeout: float | None = None) -> list[dict[str, Any]] | None:
    """The learned models run ``run_id`` used (``runs.models``; ``None``: none recorded)."""
    with _opened(url, lock_timeout=lock_timeout) as s:
        return s.run_models(run_id)


def _versions(known: list[int]) -> str:
    if not known:
        return "none"
    known = sorted(known)
    return f"{known[0]}-{known[-1]}" if len(known) > 3 else ", ".join(map(str, known))


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """The listed metrics (training rows as an int) and any others, JSON-safe."""
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        if k in ("n_train", "folds") and _number(v):
            out[k] = int(v)
        elif _number(v):
            out[k] = float(v)
        else:
            out[k] = v
    return out
