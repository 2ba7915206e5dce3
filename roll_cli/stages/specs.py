"""``roll spec validate``, ``roll spec show`` and ``roll world show``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roll_cli.core.errors import SpecError, StoreError
from roll_cli.spec import detect_kind, load_yaml


def validate_file(path: str | Path, learned: Sequence[str | Path] = (), *, plan: str | Path | None = None,
                  world: str | None = None) -> str:
    """Validate one file against its kind's JSON Schema, then load it fully (names,
    expressions, references), and return its kind.

    Plans are checked against the default kitchen's primitives and functions, plus the
    functions of the ``learned`` learning specs (plans may call them). Experience specs
    get the check ``roll collect`` runs before its first run
    (:func:`roll_cli.stages.run.check_experience_specs`), against ``world`` (default:
    the kitchen) and the plans of ``plan``; without ``plan`` the locals of automata
    anchored to plans are not checked (those anchored to primitives are).

    Raises:
        SpecError: naming the file, the line and what is wrong.
    """
    file = str(path)
    doc = load_yaml(path)
    kind = detect_kind(doc, file)
    # each kind's loader validates against its JSON Schema (with its own normalisation,
    # e.g. YAML 1.1 reads a bare `on:` key as true in with-retry) and then checks names
    if kind == "plan":
        from roll_cli.learning import load_learning_spec
        from roll_cli.plan import check_against_world, load_library

        learned_names = [load_learning_spec(f).function for f in learned]  # files first: before the world is built
        prims, fns, fluents = _kitchen_interface()
        names = [*fns, *learned_names]
        try:
            lib = load_library(path, primitives=prims, functions=tuple(names))
        except SpecError as exc:
            if "unknown function" in exc.message and not learned:
                exc.message += ("; if it is a learned function, name its learning spec with "
                                "--learned specs/learn/FILE.yaml")
            raise
        check_against_world(lib, functions=names, fluent_names=fluents, primitives=prims, world_name="kitchen")
    elif kind == "experience":
        _check_experience(path, learned, plan, world)
    elif kind == "world":
        from roll_cli.world.kitchen import load_layout

        load_layout(path)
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
    return kind


def _check_experience(path: str | Path, learned: Sequence[str | Path], plan: str | Path | None,
                      world: str | None) -> None:
    """``roll collect``'s check of an experience spec (the same function), against the
    plans of ``plan`` and ``world`` as collect would load them."""
    from roll_cli.stages.model import checked_learned_functions
    from roll_cli.stages.run import check_experience_specs
    from roll_cli.stages.session import open_session, open_world

    learned_fns = checked_learned_functions([Path(f) for f in learned])
    if plan is not None:
        session = open_session(plan, world_file=world, learned=learned_fns)
        try:
            check_experience_specs([path], world=session.world, functions=session.functions,
                                   library=session.library)
        finally:
            session.close()
        return
    w = open_world(world)
    try:
        check_experience_specs([path], world=w, functions={**dict(w.functions()), **learned_fns})
    finally:
        w.close()


def _kitchen_interface() -> tuple[Any, Any, Any]:
    """The default kitchen's primitives, functions and fluent names (it is built once,
    headless, to ask it)."""
    from roll_cli.world.kitchen import load_world

    world = load_world(None)
    try:
        return dict(world.primitives()), dict(world.functions()), world.fluent_names()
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
        world: The layout file drawn (the run's world with ``--run``).
        world_name: The layout's ``world.name`` (what runs record as their world).
        run: The run whose path is drawn, or ``None``.
        path_points: Points of the drawn path (0 without a run).
    """

    out: Path
    world: str
    world_name: str
    run: int | None = None
    path_points: int = 0

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"out": str(self.out), "world": self.world, "world_name": self.world_name, "run": self.run,
                "path_points": self.path_points}


def draw_world_map(world_file: str | None, out: str | Path, *, run_id: int | None = None,
                   store_url: str | None = None, force: bool = False,
                   lock_timeout: float | None = None) -> WorldMap:
    """Draw a world's top-down map, with the robot's driven path of a stored run.

    With ``run_id``, the run is looked up first and its world (``runs.world``, the
    layout's ``world.name``) is drawn: ``world_file`` when given (it must be that world),
    else the layout of that name under ``data/worlds/``. Nothing is written when the run
    or its world cannot be found.

    Raises:
        StoreError: No such run (or no readable store).
        SpecError: ``world_file`` is another world than the run's; the run's world is
            not a layout under ``data/worlds/`` (give it with ``world_file``), is defined
            by several files there, or is the toy world (no map).
    """
    from roll_cli.core.outputs import atomic_path, check_output
    from roll_cli.stages.session import output_policy
    from roll_cli.world.kitchen import load_layout
    from roll_cli.world.kitchen.render import render_map

    policy = output_policy(force, store_url, inputs=(world_file,))
    target = check_output(out, policy, what="map")
    if run_id is None:
        layout = load_layout(world_file)
        with atomic_path(target, policy.protecting(layout.file), what="map") as tmp:
            render_map(layout, tmp)
        return WorldMap(target, layout.file, layout.name)
    if store_url is None:
        raise StoreError("--run needs a store (--store or ROLL_STORE)")
    from roll_cli.store import open_store

    store = open_store(store_url, readonly=True, lock_timeout=lock_timeout)
    try:
        run = store.run(run_id)  # StoreError "no run N" before anything is drawn
        layout = _run_layout(run.id, run.world, world_file)
        path_xy = store.robot_path(run.id, "robot-path") or navigation_path(store, run.id, layout)
    finally:
        store.close()
    with atomic_path(target, policy.protecting(layout.file), what="map") as tmp:
        render_map(layout, tmp, path_xy=path_xy)
    return WorldMap(target, layout.file, layout.name, run.id, len(path_xy))


def _run_layout(run_id: int, world_name: str, world_file: str | None) -> Any:
    """The layout a stored run ran in (see :func:`draw_world_map`)."""
    from roll_cli.world.kitchen import load_layout
    from roll_cli.world.kitchen.layout import WORLDS_DIR, find_world_files

    if world_file is not None:
        layout = load_layout(world_file)
        if layout.name != world_name:
            raise SpecError(f"run {run_id} ran in world {world_name!r}, but this is world {layout.name!r}; "
                            "omit --world to draw the run's own world", file=layout.file)
        return layout
    if world_name == "toy":
        raise SpecError(f"run {run_id} ran in the toy world, which has no map")
    found = find_world_files(world_name)
    if not found:
        raise SpecError(f"run {run_id} ran in world {world_name!r}, which is not a layout under {WORLDS_DIR}/; "
                        "give its file with --world")
    if len(found) > 1:
        raise SpecError(f"run {run_id} ran in world {world_name!r}, which several files define "
                        f"({', '.join(map(str, found))}); choose one with --world")
    return load_layout(found[0])


def navigation_path(store: Any, run_id: int, layout: Any) -> list[tuple[float, float]]:
    """The robot's way through a stored run that has no ``robot-path`` trace (runs of
    ``roll collect``, or ``roll run --no-trace``): its start, then the pose each
    ``navigate`` task ended at, in order (straight segments between them)."""
    from roll_cli.core.enums import TaskKind
    from roll_cli.expr.stdlib import as_pose

    start = layout.robot.start
    pts = [(start.x, start.y)]
    for t in store.tasks(run_id):
        if t.kind is TaskKind.PRIMITIVE and t.name == "navigate" and t.result is not None:
            try:
                p = as_pose(t.result)
            except Exception:  # a result that is no pose (a failed navigation)
                continue
            pts.append((p.x, p.y))
    return pts
