"""``roll spec validate``, ``roll spec show``, ``roll world show`` and ``roll world list``.

Worlds are reached only through :mod:`roll_cli.world.registry` (import-linter checks
that no stage imports a world implementation).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.core.errors import RollError, SpecError, StoreError
from roll_cli.spec import detect_kind, load_yaml

if TYPE_CHECKING:
    from roll_cli.automata import PlanSites
    from roll_cli.expr.compiler import Function
    from roll_cli.store import ExperienceStore
    from roll_cli.world.base import MapSource, PrimitiveSpec, World
    from roll_cli.world.registry import WorldRegistry


@dataclass(frozen=True, slots=True)
class FileCheck:
    """The result of ``roll spec validate`` for one file.

    Attributes:
        file: The file as named.
        kind: Its kind (``plan``, ``experience``, ...), told from its top-level key --
            also when it is invalid; ``None`` when no top-level key tells it.
        error: What is wrong, or ``None``.
        warnings: What is valid but will not be given, each ``file:line: message`` (an
            experience spec's interval rate the world's tick caps, a task path no plan
            produces; see :func:`roll_cli.stages.run.check_experience_specs`).
    """

    file: str
    kind: str | None
    error: RollError | None = None
    warnings: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """Whether the file is valid."""
        return self.error is None

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        out: dict[str, Any] = {"file": self.file, "kind": self.kind, "ok": self.ok,
                               "warnings": list(self.warnings)}
        if self.error is not None:
            out.update(error=str(self.error), line=self.error.line)
        return out


def check_file(path: str | Path, learned: Sequence[str | Path] = (), *, plan: str | Path | None = None,
               world: str | None = None) -> FileCheck:
    """:func:`validate_file`, its error returned instead of raised, with the file's kind
    (from its top-level key, read from the text when the YAML does not parse)."""
    file = str(path)
    try:
        doc = load_yaml(path)
    except RollError as exc:
        return FileCheck(file, _kind_from_text(path), exc)
    try:
        kind = detect_kind(doc, file)
    except RollError as exc:
        return FileCheck(file, None, exc)
    warnings: list[str] = []
    try:
        _validate_kind(path, kind, learned, plan, world, warnings)
    except RollError as exc:
        return FileCheck(file, kind, exc)
    return FileCheck(file, kind, warnings=tuple(dict.fromkeys(warnings)))


def validate_file(path: str | Path, learned: Sequence[str | Path] = (), *, plan: str | Path | None = None,
                  world: str | None = None) -> str:
    """Validate one file against its kind's JSON Schema, then load it fully (names,
    expressions, references), and return its kind.

    Plans are checked against the primitives and functions of ``world`` (default: the
    kitchen; any registered world or a kitchen layout file), plus the
    functions of the ``learned`` learning specs and of those the plan files declare under
    ``learned:`` (plans may call them). Experience specs get the check ``roll collect``
    runs before its first run (:func:`roll_cli.stages.run.check_experience_specs`),
    against ``world`` (default: the kitchen) and the plans of ``plan``; without ``plan``
    the locals of automata anchored to plans are not checked (those anchored to
    primitives are), and task-path anchors are held to the shipped plans instead
    (warnings, see :class:`FileCheck`).

    Raises:
        SpecError: naming the file, the line and what is wrong.
    """
    checked = check_file(path, learned, plan=plan, world=world)
    if checked.error is not None:
        raise checked.error
    assert checked.kind is not None
    return checked.kind


_TOP_KEY = re.compile(r"^([A-Za-z][A-Za-z-]*)[ \t]*:", re.MULTILINE)


def _kind_from_text(path: str | Path) -> str | None:
    """The kind of a file whose YAML does not load, from the first top-level key (a key
    at column 0) that names a kind; ``None`` when it cannot be read or none does. One
    regular-expression scan: linear in the file's size."""
    from roll_cli.spec import SCHEMA_KINDS
    from roll_cli.spec.files import read_text
    from roll_cli.spec.loader import MAX_FILE_BYTES

    try:
        text = read_text(path, limit=MAX_FILE_BYTES)
    except RollError:
        return None
    kinds = {key: kind for kind, key in SCHEMA_KINDS.items()} | {"automaton": "experience"}
    for m in _TOP_KEY.finditer(text):
        if m.group(1) in kinds:
            return kinds[m.group(1)]
    return None


def _validate_kind(path: str | Path, kind: str, learned: Sequence[str | Path], plan: str | Path | None,
                   world: str | None, warnings: list[str]) -> None:
    """The checks of one kind (see :func:`validate_file`)."""
    # each kind's loader validates against its JSON Schema (with its own normalisation,
    # e.g. YAML 1.1 reads a bare `on:` key as true in with-retry) and then checks names
    if kind == "plan":
        from roll_cli.learning import load_learning_spec
        from roll_cli.plan import check_against_world, load_library
        from roll_cli.stages.session import learning_specs_for

        specs = learning_specs_for(path, learned)  # given and declared: files first, before the world is built
        learned_names = [load_learning_spec(f).function for f in specs]
        prims, fns, fluents, world_name = _world_interface(world)
        names = [*fns, *learned_names]
        try:
            lib = load_library(path, primitives=prims, functions=tuple(names))
        except SpecError as exc:
            if "unknown function" in exc.message and not specs:
                exc.message += ("; if it is a learned function, declare its learning spec in the plan file "
                                "(learned: [../specs/learn/FILE.yaml]) or give it with --learned")
            raise
        check_against_world(lib, functions=names, fluent_names=fluents, primitives=prims, world_name=world_name)
    elif kind == "experience":
        _check_experience(path, learned, plan, world, warnings)
    elif kind == "world":
        from roll_cli.world.registry import WorldRegistry

        WorldRegistry().check_file(path)
    elif kind == "abstraction":
        from roll_cli.abstraction import check_abstraction

        check_abstraction(path)
    elif kind == "learning":
        from roll_cli.stages.learn import check_learning_spec

        check_learning_spec(path)
    elif kind == "behaviour":
        from roll_cli.behaviour import learned_specs_of, load_behaviour_spec
        from roll_cli.stages.model import checked_learned_functions

        load_behaviour_spec(path, checked_learned_functions(learned_specs_of(path)))


def _check_experience(path: str | Path, learned: Sequence[str | Path], plan: str | Path | None,
                      world: str | None, warnings: list[str]) -> None:
    """``roll collect``'s check of an experience spec (the same function), against the
    plans of ``plan`` and ``world`` as collect would load them; without ``plan``, its
    anchors are held to the shipped plans (:func:`shipped_plan_sites`). Its warnings
    go to ``warnings``."""
    from roll_cli.stages.model import checked_learned_functions
    from roll_cli.stages.run import check_experience_specs
    from roll_cli.stages.session import learning_specs_for, open_session, open_world

    learned_fns = checked_learned_functions(learning_specs_for(plan, learned))
    if plan is not None:
        session = open_session(plan, world_file=world, learned=learned_fns)
        try:
            check_experience_specs([path], world=session.world, functions=session.functions,
                                   library=session.library, warnings=warnings)
        finally:
            session.close()
        return
    w = open_world(world)
    try:
        check_experience_specs([path], world=w, functions={**dict(w.functions()), **learned_fns},
                               warnings=warnings, sites=shipped_plan_sites(w))
    finally:
        w.close()


def shipped_plan_sites(world: World) -> PlanSites | None:
    """The tasks the shipped plans (``roll_cli/data/plans``) can begin in ``world``, for
    the warnings of an experience spec validated without ``--plan``; a shipped plan file
    that does not load against this world (another world's primitives) is left out, and
    ``None`` if none loads."""
    from roll_cli.automata import plan_sites
    from roll_cli.data import shipped_dir
    from roll_cli.learning import load_learning_spec
    from roll_cli.plan import load_library
    from roll_cli.stages.session import learning_specs_for

    plans: dict[str, Any] = {}
    for f in sorted(Path(shipped_dir("plans")).glob("*.yaml")):
        try:
            learned = [load_learning_spec(x).function for x in learning_specs_for(f, ())]
            lib = load_library(f, primitives=world.primitives(), functions=(*world.functions(), *learned))
        except RollError:
            continue
        plans.update(lib.plans)
    return plan_sites(plans, "any shipped plan") if plans else None


def _world_interface(world_file: str | None) -> tuple[dict[str, PrimitiveSpec], dict[str, Function],
                                                    frozenset[str], str]:
    """The primitives, functions, fluent names and name of the world ``--world`` names
    (default: the kitchen); it is built once, headless, to ask it."""
    from roll_cli.world.registry import WorldRegistry

    world = WorldRegistry().make(world_file)
    try:
        return dict(world.primitives()), dict(world.functions()), world.fluent_names(), world.name
    finally:
        world.close()


def show_spec(path: str | Path, fmt: str = "tree") -> Any:
    """An experience spec's automaton tree as a rich Tree (``tree``), Mermaid text
    (``mermaid``), or plain data (``json``: file, name, content hash, automata)."""
    from roll_cli.automata import load_experience_spec, render_tree, to_mermaid

    doc = load_yaml(path)
    kind = detect_kind(doc, str(path))
    if kind != "experience":
        raise SpecError(f"'roll spec show' shows experience specs; this is a {kind} spec", file=str(path))
    spec = load_experience_spec(path)
    if fmt == "json":
        return {"file": spec.file, "name": spec.name, "content_hash": spec.content_hash,
                "automata": [a.to_json() for a in spec.automata]}
    return to_mermaid(spec) if fmt == "mermaid" else render_tree(spec)


@dataclass(frozen=True, slots=True)
class WorldMap:
    """What ``roll world show`` drew.

    Attributes:
        out: The PNG written.
        world: The layout file drawn (the run's world with ``--run``), or ``toy``.
        world_name: The layout's ``world.name`` (what runs record as their world).
        run: The run drawn, or ``None``.
        path_points: Points of the drawn driven path (the run's ``robot-path`` trace;
            0 without a run or a trace).
        end_poses: Navigation end poses drawn as markers, for a run without a trace
            (they are not a driven path: no line joins them); 0 otherwise.
    """

    out: Path
    world: str
    world_name: str
    run: int | None = None
    path_points: int = 0
    end_poses: int = 0

    @property
    def shows(self) -> str | None:
        """What of the run the map shows: ``driven-path``, ``navigation-end-poses``
        (no trace was recorded), or ``None`` (no run, or nothing to show)."""
        if self.path_points:
            return "driven-path"
        return "navigation-end-poses" if self.end_poses else None

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"out": str(self.out), "world": self.world, "world_name": self.world_name, "run": self.run,
                "shows": self.shows, "path_points": self.path_points, "end_poses": self.end_poses}


def draw_world_map(world_file: str | None, out: str | Path, *, run_id: int | None = None,
                   store_url: str | None = None, force: bool = False,
                   lock_timeout: float | None = None) -> WorldMap:
    """Draw a world's top-down map (a kitchen layout, or ``toy``), with a stored run.

    A run is shown by its driven path (its ``robot-path`` trace, recorded by ``roll run``
    and ``roll collect`` unless ``--no-trace``) as a line; a run without a trace by the
    poses its ``navigate`` tasks ended at, as numbered markers with no line between them
    (the robot drove around the furniture, not straight between them); the legend says
    which.

    With ``run_id``, the run is looked up first and its world (``runs.world``, the
    layout's ``world.name``) is drawn: ``world_file`` when given (it must be that world),
    else the layout of that name under ``data/worlds/`` (or the toy world). Nothing is
    written when the run or its world cannot be found.

    Raises:
        StoreError: No such run (or no readable store).
        SpecError: ``world_file`` is another world than the run's; the run's world is
            not a layout under ``data/worlds/`` (give it with ``world_file``) or is
            defined by several files there.
    """
    from roll_cli.core.outputs import atomic_path, check_output
    from roll_cli.stages.session import output_policy

    policy = output_policy(force, store_url, inputs=(None if world_file == "toy" else world_file,))
    target = check_output(out, policy, what="map")
    if run_id is None:
        drawing = _drawing(world_file)
        with atomic_path(target, policy.protecting(*drawing.inputs), what="map") as tmp:
            drawing.render(tmp, None, None)
        return WorldMap(target, drawing.file, drawing.name)
    if store_url is None:
        raise StoreError("--run needs a store (--store or ROLL_STORE)")
    from roll_cli.store import open_store

    store = open_store(store_url, readonly=True, lock_timeout=lock_timeout)
    try:
        run = store.run(run_id)  # StoreError "no run N" before anything is drawn
        drawing = _run_drawing(run.id, run.world, world_file)
        path_xy = store.pose_track(run.id, ["robot-path"])  # the built-in automaton's datum
        ends = [] if path_xy else navigation_end_poses(store, run.id)
    finally:
        store.close()
    with atomic_path(target, policy.protecting(*drawing.inputs), what="map") as tmp:
        drawing.render(tmp, path_xy or None, ends or None)
    return WorldMap(target, drawing.file, drawing.name, run.id, len(path_xy), len(ends))


def _drawing(world_file: str | None) -> MapSource:
    """The world ``--world`` names, to draw (its factory's ``map_of``, through the registry)."""
    from roll_cli.world.registry import WorldRegistry

    return WorldRegistry().map_of(world_file)


def _run_drawing(run_id: int, world_name: str, world_file: str | None) -> MapSource:
    """The world a stored run ran in (see :func:`draw_world_map`): a registered world
    without layout files by its name (``toy``), else the shipped layout of that name."""
    from roll_cli.data import shipped_dir
    from roll_cli.world.registry import WorldRegistry

    if world_file is not None:
        drawing = _drawing(world_file)
        if drawing.name != world_name:
            raise SpecError(f"run {run_id} ran in world {world_name!r}, but this is world {drawing.name!r}; "
                            "omit --world to draw the run's own world",
                            file=drawing.inputs[0] if drawing.inputs else None)
        return drawing
    registry = WorldRegistry()
    if world_name in registry.names() and not registry.has_layouts(world_name):
        return _drawing(world_name)
    found = registry.layouts_named(world_name)
    if not found:
        raise SpecError(f"run {run_id} ran in world {world_name!r}, which is not a layout under "
                        f"{shipped_dir('worlds')}/; "
                        "give its file with --world")
    if len(found) > 1:
        raise SpecError(f"run {run_id} ran in world {world_name!r}, which several files define "
                        f"({', '.join(map(str, found))}); choose one with --world")
    return _drawing(str(found[0]))


def navigation_end_poses(store: ExperienceStore, run_id: int) -> list[tuple[float, float]]:
    """The (x, y) each ``navigate`` task of a stored run ended at, in order: what is
    known of a run's way without a ``robot-path`` trace (not the path driven)."""
    from roll_cli.core.enums import TaskKind
    from roll_cli.expr.stdlib import as_pose

    pts: list[tuple[float, float]] = []
    for t in store.tasks(run_id):
        if t.kind is TaskKind.PRIMITIVE and t.name == "navigate" and t.result is not None:
            try:
                p = as_pose(t.result)
            except Exception:  # a result that is no pose (a failed navigation)
                continue
            pts.append((p.x, p.y))
    return pts


@dataclass(frozen=True, slots=True)
class WorldListing:
    """One row of ``roll world list``: a registered world and what it offers.

    Attributes:
        name: The name ``--world`` takes.
        entry_point: The entry point's ``module:attr``.
        distribution: The distribution that registers it (``None`` if unknown).
        doc: One line saying what it is.
        fluents: Fluent name -> declared type (``None`` when the factory declares no
            types and the world was built to ask it).
        primitives: The primitives' names.
        declared: Whether fluents and primitives are the factory's static declaration
            (``info``; held to the built world by ``check_world``) rather than read from a
            world built to ask it.
        error: Why the world could not be listed (its entry point does not load, its
            factory raises), or ``None``.
    """

    name: str
    entry_point: str
    distribution: str | None
    doc: str = ""
    fluents: dict[str, str | None] = field(default_factory=dict)
    primitives: tuple[str, ...] = ()
    declared: bool = False
    error: str | None = None

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"name": self.name, "entry_point": self.entry_point, "distribution": self.distribution,
                "doc": self.doc, "fluents": dict(self.fluents), "primitives": list(self.primitives),
                "declared": self.declared, "error": self.error}


def list_worlds(registry: WorldRegistry | None = None) -> list[WorldListing]:
    """The registered worlds, sorted by name, each with its fluents and primitives: the
    factory's static declaration (``info``) when it has one, else read from the world,
    built headless and closed again. A world that cannot be loaded or built is a row
    with its error, never an exception."""
    from roll_cli.world.registry import WorldRegistry

    reg = registry if registry is not None else WorldRegistry()
    rows: list[WorldListing] = []
    for name in reg.names():
        ep, dist = reg.entry_point(name)
        try:
            entry = reg.spec(name)
            info = reg.info(name)
            if info is not None:
                rows.append(WorldListing(name, ep, dist, entry.doc, dict(info.fluents), tuple(info.primitives),
                                         declared=True))
                continue
            world = reg.make(name)
            try:
                fluents: dict[str, str | None] = dict.fromkeys(sorted(world.fluent_names()))
                prims = tuple(world.primitives())
            finally:
                world.close()
            rows.append(WorldListing(name, ep, dist, entry.doc, fluents, prims))
        except RollError as exc:
            rows.append(WorldListing(name, ep, dist, error=str(exc)))
        except Exception as exc:  # a plug-in's world that breaks when asked: its row says how
            rows.append(WorldListing(name, ep, dist, error=f"world {name!r}: {type(exc).__name__}: {exc}"))
    return rows
