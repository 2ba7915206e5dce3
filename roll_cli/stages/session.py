"""Wiring shared by the stages: the world, the plan library and the functions plans call,
and the store a stage writes to (:func:`open_for_writing`, :class:`StoreSink`).

Everything is built per command and passed explicitly: there is no current world, run
or store anywhere.

This module is the bottom of the stages: it imports no other stage module, so every
stage may import it (the stage modules import each other without cycles).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.core.errors import RollError, SpecError
from roll_cli.core.outputs import OutputPolicy, missing_dirs, sqlite_files
from roll_cli.expr.compiler import Function

if TYPE_CHECKING:  # importing them at run time would slow `roll --help`
    from roll_cli.core.records import Experience, RunInfo, RunSummary
    from roll_cli.plan import PlanLibrary
    from roll_cli.store import ExperienceStore
    from roll_cli.world.base import World

#: An experience spec behind a recorder, as registered with the runs that use it:
#: (kind, name, content hash, text).
SpecRow = tuple[str, str, str, str]


@dataclass
class Session:
    """A world with its plan library and the functions plans may call.

    Attributes:
        world: The world (the pybullet kitchen unless a toy world was asked for).
        library: The loaded plan library.
        functions: World functions plus learned functions, by name.
        plan_file: The plan file the library was loaded from.
        learned: The learned functions among ``functions``, by name.
    """

    world: World
    library: PlanLibrary
    functions: dict[str, Function]
    plan_file: str
    learned: dict[str, Function] = field(default_factory=dict)

    def close(self) -> None:
        """Release the simulation."""
        self.world.close()


def open_world(world_file: str | None, *, gui: bool = False) -> World:
    """Build a world through the registry (:mod:`roll_cli.world.registry`): a registered
    name (``kitchen``, ``kitchen_small``, ``toy``, or a plug-in's), a kitchen layout file,
    or ``None`` for the default kitchen."""
    from roll_cli.world.registry import WorldRegistry

    return WorldRegistry().make(world_file, gui=gui)


def open_session(plan_file: str | Path, *, world_file: str | None = None, gui: bool = False,
                 learned: Mapping[str, Function] | None = None) -> Session:
    """Load the world and the plans, checking every plan against the world's primitives.

    Args:
        plan_file: The plan file (its imports are loaded too).
        world_file: A world layout file, ``toy``, or ``None`` for the default kitchen.
        gui: Open pybullet's GUI.
        learned: Learned functions (by name) the plans may call.
    """
    from roll_cli.plan import load_library
    from roll_cli.spec.files import regular_file

    regular_file(plan_file, what="plan file")  # before the world is built: never open a FIFO or a directory
    world = open_world(world_file, gui=gui)
    try:
        functions: dict[str, Function] = dict(world.functions())
        if learned:
            from roll_cli.learning import bind_fallbacks

            bind_fallbacks(learned, functions)  # programmed defaults come from the world
            functions.update(learned)
        library = load_library(plan_file, primitives=world.primitives(), functions=tuple(functions))
    except BaseException:
        world.close()
        raise
    return Session(world=world, library=library, functions=functions, plan_file=str(plan_file),
                   learned=dict(learned or {}))


def learning_specs_for(plan_file: str | Path | None, learned_specs: Sequence[str | Path] = ()) -> list[Path]:
    """The learning specs whose functions a run of ``plan_file`` gets: those given with
    ``--learned``, then those the plan files declare under ``learned:``
    (:func:`roll_cli.plan.declared_learning_specs`) -- except a declared one that is a
    given file, or provides the same function as one (``--learned`` overrides the plan's
    choice, e.g. the natural model instead of the plan's navigation-time model). Their
    ``@`` model aliases are dropped (:func:`learning_refs_for` keeps them).

    Raises:
        SpecError: a bad plan file or learning spec (missing, malformed, outside the
            allowed directories).
    """
    return [f for f, _alias in learning_refs_for(plan_file, learned_specs)]


def learning_refs_for(plan_file: str | Path | None,
                      learned_specs: Sequence[str | Path] = ()) -> list[tuple[Path, str | None]]:
    """:func:`learning_specs_for` with each spec's ``@`` model alias text (``FILE@pinned``,
    ``FILE@3`` given with ``--learned`` or under ``learned:``; ``None``: a plain reference,
    the pinned version if there is one, else the newest; see docs/models.md).

    Raises:
        SpecError: as :func:`learning_specs_for`.
    """
    from roll_cli.plan.parser import split_model_alias

    given: list[tuple[Path, str | None]] = []
    for f in learned_specs:
        ref, alias = split_model_alias(str(f))
        given.append((Path(ref), alias))
    if plan_file is None:
        return given
    from roll_cli.plan.parser import declared_learned
    from roll_cli.spec.files import real_path, regular_file

    regular_file(plan_file, what="plan file")
    declared = declared_learned(plan_file)
    if not declared:
        return given
    from roll_cli.learning import load_learning_spec

    given_files = {real_path(f) for f, _a in given}
    given_functions = {load_learning_spec(f).function for f, _a in given}
    out = list(given)
    for f, alias in declared:
        if real_path(f) in given_files or load_learning_spec(f).function in given_functions:
            continue
        out.append((f, alias))
    return out


def parse_args_yaml(text: str | None) -> dict[str, Any]:
    """Parse ``--args`` (a YAML mapping, e.g. ``'{n: 30}'``) safely."""
    if not text:
        return {}
    from roll_cli.spec.loader import load_yaml_text

    doc = load_yaml_text(text, file="--args")
    if not isinstance(doc, dict):
        raise SpecError("--args must be a YAML mapping, e.g. '{n: 30}'", file="--args")
    return dict(doc)



def output_policy(force: bool, store_url: str | None = None,
                  inputs: tuple[str | Path | None, ...] = ()) -> OutputPolicy:
    """The policy of a command that writes files (:mod:`roll_cli.core.outputs`): the
    store's SQLite file (and its side files) and the command's inputs are never written."""
    protected: tuple[Path, ...] = ()
    if store_url is not None:
        from roll_cli.store.engine import parse_target

        protected = sqlite_files(parse_target(store_url).path)
    return OutputPolicy(force, protected).protecting(*inputs)


def _sqlite_file(store_url: str) -> Path | None:
    """The file of a SQLite store given as a path or a ``sqlite:///`` URL."""
    if "://" not in store_url:
        return Path(store_url)
    if store_url.startswith("sqlite:///") and ":memory:" not in store_url:
        return Path(store_url[len("sqlite:///"):].split("?")[0])
    return None


@contextmanager
def open_for_writing(store_url: str, *, lock_timeout: float | None = None) -> Iterator[ExperienceStore]:
    """Open (creating if needed) the store a stage writes to.

    If the command fails (a user error, or a crash such as a world that cannot load)
    and the SQLite store file was created by this call and holds no data (no run,
    experience, abstract row, model or evaluation; spec registrations do not count), it
    is removed again — unless another process has
    it open (:func:`roll_cli.store.engine.remove_if_unused`): bad input leaves nothing
    behind, and a concurrent writer never loses its runs. The directories its creation
    made (``data/`` of the default store) go with it, when empty. An interrupt (Ctrl-C)
    keeps it.
    """
    from roll_cli.store import open_store

    path = _sqlite_file(store_url)
    existed = path is None or path.exists()
    # directories the store's creation makes (the default store's data/): removed with it
    made_dirs = [] if path is None else missing_dirs(path.parent)
    store = open_store(store_url, create=True, lock_timeout=lock_timeout)
    try:
        yield store
    except Exception:
        empty = False
        if not existed:
            try:
                st = store.stats()
                # spec registrations alone are not data (a failed learn registers its own)
                empty = not (st.runs or st.experiences or st.abstract_rows or st.models or st.evaluations)
            except RollError:
                empty = False  # cannot tell: keep the file
        store.close()
        if empty and path is not None:
            from roll_cli.store.engine import remove_if_unused

            if remove_if_unused(path):
                for d in made_dirs:  # deepest first; a directory something else wrote into stays
                    try:
                        d.rmdir()
                    except OSError:
                        break
        raise
    finally:
        store.close()


class StoreSink:
    """The :class:`~roll_cli.core.recording.ExperienceSink` of an open store: each run is
    committed on its own (:meth:`begin` commits a RUNNING row, :meth:`finish` the task
    tree, the experiences and the final status in one transaction), so a kill leaves
    earlier runs intact and the cut run incomplete.

    Args:
        store: The open store; the caller closes it.
        tick: The world's seconds per control tick, stored with each run's row
            (``runs.tick``); ``None``: not stored.
        rates: The effective interval rates of the runs' automata, by
            ``SPEC/AUTOMATON`` (:func:`roll_cli.stages.run.effective_rates`), stored with
            each run's row (``runs.sample_rates``).
    """

    def __init__(self, store: ExperienceStore, *, tick: float | None = None,
                 rates: Mapping[str, float] | None = None) -> None:
        self.store = store
        self.tick = tick
        self.rates = dict(rates) if rates is not None else None

    def register_specs(self, specs: Sequence[SpecRow]) -> dict[str, int]:
        """Register the specs behind the runs' recorders; content hash -> spec id."""
        register = self.store.register_spec
        return {h: register(kind, name, h, text) for kind, name, h, text in specs}

    def begin(self, info: RunInfo, started: datetime) -> int:
        """Commit the run's RUNNING row (with the tick and the rates); its id."""
        if self.tick is None and self.rates is None:
            return self.store.begin_run(info, started)
        return self.store.begin_run(info, started, tick=self.tick, sample_rates=self.rates)

    def finish(self, run_id: int, summary: RunSummary, experiences: Sequence[Experience],
               spec_ids: Mapping[str, int], ended: datetime) -> None:
        """Write the run's task tree, experiences and final status in one transaction."""
        self.store.finish_run(run_id, summary, experiences, spec_ids, ended)
