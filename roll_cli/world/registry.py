"""Worlds found by name: the entry-point group ``roll.worlds``, like Gymnasium's register/make.

A package registers a world in its ``pyproject.toml``::

    [project.entry-points."roll.worlds"]
    gridbot = "roll_grid_world:make_world"

and ``roll run --world gridbot`` builds it. roll registers ``kitchen``, ``kitchen_small``
and ``toy`` the same way (:mod:`roll_cli.world.builtin`). The factory protocol is
:class:`roll_cli.world.base.WorldFactory`: ``factory(layout, gui=gui) -> World``.

How ``--world`` resolves (the rules of D36, unchanged):

* omitted: :data:`DEFAULT_WORLD` (the shipped kitchen);
* a name (no ``/``, ``\\`` or ``.``): the registered world of that name, else a shipped
  layout that gives itself that name (``kitchen-small``, which runs record), found by
  the :data:`LAYOUT_WORLD` factory's ``layouts_named``; else one error listing the names;
* anything else: a path to the user's world file, which is a layout of
  :data:`LAYOUT_WORLD` (the kitchen).

A :class:`WorldRegistry` reads the entry points when first asked and caches them and the
factories it loaded; there is no module-level registry. Nothing here imports a world
implementation: the stages reach worlds only through this module (import-linter checks).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

from roll_cli.core.errors import RollError, SpecError
from roll_cli.data import is_name
from roll_cli.world.base import MapSource, World, WorldError, WorldFactory, WorldInfo

#: The entry-point group worlds are registered in.
GROUP = "roll.worlds"
#: The world built when ``--world`` is omitted.
DEFAULT_WORLD = "kitchen"
#: The world a world *file* (``--world PATH``) is a layout of.
LAYOUT_WORLD = "kitchen"
#: The distribution that ships roll's own worlds.
ROLL_DISTRIBUTION = "roll-cli"

_WORLD_MEMBERS = ("name", "dt", "time", "reset", "fluent", "fluent_names", "primitives", "start", "step",
                  "functions", "close")


@dataclass(frozen=True, slots=True)
class WorldEntry:
    """A registered world.

    Attributes:
        name: The name ``--world`` takes.
        value: The entry point's ``"module:attr"``.
        distribution: The installed distribution that registers it (``None`` if unknown).
        doc: One line saying what it is (its factory's ``info.doc``, else the first line
            of its docstring).
    """

    name: str
    value: str
    distribution: str | None
    doc: str = ""

    @property
    def source(self) -> str:
        """Where it comes from: ``module:attr (distribution)``."""
        return f"{self.value} ({self.distribution})" if self.distribution else self.value


class WorldRegistry:
    """The worlds registered under :data:`GROUP`, read on first use and cached here.

    Args:
        points: The entry points to use instead of the installed ones (for tests).
    """

    def __init__(self, points: Iterable[EntryPoint] | None = None) -> None:
        self._given = None if points is None else tuple(points)
        self._points: dict[str, list[EntryPoint]] | None = None
        self._factories: dict[str, WorldFactory] = {}

    # ------------------------------------------------------------------ entries
    def _all(self) -> dict[str, list[EntryPoint]]:
        if self._points is None:
            found = self._given if self._given is not None else tuple(entry_points(group=GROUP))
            points: dict[str, list[EntryPoint]] = {}
            for ep in found:
                same = points.setdefault(ep.name, [])
                if all(p.value != ep.value for p in same):  # one package seen twice on sys.path
                    same.append(ep)
            self._points = points
        return self._points

    def names(self) -> list[str]:
        """The registered world names, sorted."""
        return sorted(self._all())

    def _point(self, name: str) -> EntryPoint:
        points = self._all().get(name)
        if not points:
            raise self._unknown(name)
        if len(points) > 1:
            raise WorldError(f"world {name!r} is registered more than once ("
                             + "; ".join(_source(p) for p in points) + "); uninstall one of them")
        return points[0]

    def entry_point(self, name: str) -> tuple[str, str | None]:
        """The ``module:attr`` and distribution of ``name``'s entry point (the first, if
        several packages register the name), without loading it.

        Raises:
            SpecError: no world of that name is registered.
        """
        points = self._all().get(name)
        if not points:
            raise self._unknown(name)
        return points[0].value, _dist(points[0])

    def spec(self, name: str) -> WorldEntry:
        """The registered world ``name`` (its factory is loaded, for its doc).

        Raises:
            SpecError: no world of that name is registered.
            WorldError: its entry point does not load or names no factory.
        """
        ep = self._point(name)
        return WorldEntry(name, ep.value, _dist(ep), _doc(self.factory(name)))

    def factory(self, name: str) -> WorldFactory:
        """The factory of the registered world ``name``, loaded once.

        Raises:
            SpecError: no world of that name is registered.
            WorldError: its entry point does not load or is not callable.
        """
        if name not in self._factories:
            ep = self._point(name)
            try:
                obj = ep.load()
            except Exception as exc:  # a broken plug-in: one line naming it
                raise WorldError(f"world {name!r}: entry point {_source(ep)} does not load: "
                                 f"{type(exc).__name__}: {exc}") from None
            if not callable(obj):
                raise WorldError(f"world {name!r}: entry point {_source(ep)} is a {type(obj).__name__}, "
                                 "not a factory (a callable factory(layout, gui=...) -> World)")
            self._factories[name] = obj
        return self._factories[name]

    def info(self, name: str) -> WorldInfo | None:
        """The interface the factory of ``name`` declares, or ``None`` (it must be built
        to be asked)."""
        info = getattr(self.factory(name), "info", None)
        return info if isinstance(info, WorldInfo) else None

    # ------------------------------------------------------------------ resolving
    def resolve(self, world: str | None) -> tuple[str, Path | None]:
        """The registered world and layout file ``--world`` names (see the module doc).

        Raises:
            SpecError: a name that is neither registered nor a shipped layout's name.
        """
        if world is None:
            return DEFAULT_WORLD, None
        if not is_name(world):
            return LAYOUT_WORLD, Path(world)
        if world in self._all():
            return world, None
        found = self.layouts_named(world) if LAYOUT_WORLD in self._all() else []
        if len(found) == 1:
            return LAYOUT_WORLD, found[0]
        raise self._unknown(world)

    def layouts_named(self, name: str) -> list[Path]:
        """The shipped layout files of :data:`LAYOUT_WORLD` that give themselves ``name``
        (how a stored run's world is found again); ``[]`` if it offers no layouts."""
        hook = getattr(self.factory(LAYOUT_WORLD), "layouts_named", None)
        return list(hook(name)) if hook is not None else []

    def has_layouts(self, name: str) -> bool:
        """Whether the registered world ``name`` is built from layout files."""
        return getattr(self.factory(name), "layouts_named", None) is not None

    def _unknown(self, name: str) -> SpecError:
        from roll_cli.spec.files import quote

        points = self._all()
        ours = sorted(n for n, ps in points.items() if any(_dist(p) == ROLL_DISTRIBUTION for p in ps))
        others = sorted(n for n in points if n not in ours)
        also = (f" or is registered by another package ({', '.join(others)})" if others
                else " and no installed package registers it")
        return SpecError(f"--world {quote(name)}: no world of that name ships with roll (shipped: "
                         f"{', '.join(ours) or 'none'}){also}; give a path to a world file, e.g. ./{name}.yaml")

    # ------------------------------------------------------------------ building
    def make(self, world: str | None, *, gui: bool = False) -> World:
        """Build the world ``--world`` names (a registered name, a layout file, or
        ``None``: :data:`DEFAULT_WORLD`).

        Raises:
            SpecError: an unknown name, or the world's input is wrong (with its file and line).
            WorldError: the factory does not load, raises, or returns no World.
        """
        name, layout = self.resolve(world)
        factory = self.factory(name)
        source = _source(self._point(name))
        try:
            built = factory(layout, gui=gui)
        except RollError:
            raise
        except Exception as exc:  # a broken plug-in: one line naming it
            raise WorldError(f"world {name!r}: factory {source} raised {type(exc).__name__}: {exc}") from None
        missing = [m for m in _WORLD_MEMBERS if not hasattr(built, m)]
        if missing:
            raise WorldError(f"world {name!r}: factory {source} returned a {type(built).__name__}, not a World "
                             f"(it has no {', '.join(missing)})")
        return built

    def map_of(self, world: str | None) -> MapSource:
        """The world ``--world`` names, to draw top-down (``roll world show``).

        Raises:
            SpecError: an unknown name; the world cannot be drawn; its file is wrong.
        """
        name, layout = self.resolve(world)
        hook = getattr(self.factory(name), "map_of", None)
        if hook is None:
            raise SpecError(f"world {name!r} cannot be drawn: its factory ({_source(self._point(name))}) "
                            "offers no map")
        return hook(layout)

    def check_file(self, path: str | Path) -> None:
        """Validate a world file (a layout of :data:`LAYOUT_WORLD`) without building it.

        Raises:
            SpecError: what is wrong, with the file and line.
        """
        hook = getattr(self.factory(LAYOUT_WORLD), "check_file", None)
        if hook is None:
            raise SpecError(f"world {LAYOUT_WORLD!r} has no world files", file=str(path))
        hook(Path(path))


def _dist(ep: EntryPoint) -> str | None:
    dist = getattr(ep, "dist", None)
    return None if dist is None else dist.name


def _source(ep: EntryPoint) -> str:
    dist = _dist(ep)
    return f"{ep.value} ({dist})" if dist else ep.value


def _doc(factory: object) -> str:
    info = getattr(factory, "info", None)
    if isinstance(info, WorldInfo) and info.doc:
        return info.doc
    doc = getattr(factory, "__doc__", None) or ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


__all__ = ["DEFAULT_WORLD", "GROUP", "LAYOUT_WORLD", "WorldEntry", "WorldRegistry"]
