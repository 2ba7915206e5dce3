"""``roll init DIR``: a starter project for a user to edit.

It holds copies of the plans and specs that ship with roll, a copy of the shipped kitchen
(``worlds/kitchen.yaml``, its robot named ``b21``: the robot shipped with roll) and a short
README saying what to run. Every reference inside the copies (``imports:``, ``collect:``,
``source: {abstraction:}``, ``experience:``) resolves within the project, so the user's
edits are the ones that count.

Files are written by :mod:`roll_cli.core.outputs`: an existing file is refused (all are
checked before the first is written) unless ``force``; a directory that already holds
other files is fine.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from roll_cli.core.outputs import OutputError, OutputPolicy, check_outputs, write_text
from roll_cli.data import shipped, shipped_dir

#: The line of the shipped kitchen that names its robot, and what the copy says instead.
SHIPPED_URDF = "urdf: ../robots/b21.urdf"
PROJECT_URDF = "urdf: b21   # the B21 robot shipped with roll; or a path to your own URDF, relative to this file"
#: The comment put above the copy's ``name:``.
NAME_COMMENT = ("  # Runs record their world by this name: rename it when you change this world, so its runs\n"
                "  # are not taken for runs of roll's own kitchen (roll world show --run, roll evaluate).\n")

README = """\
# A roll project

Made by `roll init`. Everything here is yours to edit: the plans (`plans/`), the
experience, abstraction and learning specs (`specs/`, `specs/abstract/`, `specs/learn/`)
and a world (`worlds/kitchen.yaml`, a copy of roll's kitchen). Commands run from this
folder; the experience store is `data/roll.db` (or `--store`, or `ROLL_STORE`).

Collect experience, abstract it, learn from it, and evaluate what was learned:

```bash
roll collect --spec specs/navigation_time.yaml --plan plans/set_table.yaml --runs 3
roll collect --spec specs/navigation_time.yaml --plan plans/random_navigation.yaml --args '{n: 10}'
roll abstract --spec specs/abstract/navigation.yaml
roll learn --spec specs/learn/navigation_time.yaml
roll evaluate --model specs/learn/navigation_time.yaml --baseline programmed_navigation_time --plan plans/set_table.yaml
roll run plans/timed_tour.yaml --learned specs/learn/navigation_time.yaml
```

Other things to try:

```bash
roll spec validate plans/*.yaml specs/*.yaml specs/*/*.yaml worlds/kitchen.yaml
roll world show --world worlds/kitchen.yaml --out kitchen.png
roll store runs
```

Without `--world` a command uses roll's own kitchen; give `--world worlds/kitchen.yaml`
to use this copy once you change it (`--world kitchen_small` is roll's smaller kitchen). A
name without `/` or `.yaml` (`--world kitchen`, `--model navigation_time`, `urdf: b21`)
always means the file shipped with roll; a path means your file. `roll COMMAND -h` says
more.
"""


@dataclass(frozen=True, slots=True)
class Project:
    """What ``roll init`` wrote.

    Attributes:
        root: The project directory.
        files: The files written, in order.
    """

    root: Path
    files: tuple[Path, ...]

    def to_json(self) -> dict[str, object]:
        """Plain data for ``--json``."""
        return {"project": str(self.root), "files": [str(f.relative_to(self.root)) for f in self.files]}


def project_world() -> str:
    """The starter project's ``worlds/kitchen.yaml``: the shipped kitchen, its robot named
    by the shipped name ``b21`` (the copy does not sit beside ``robots/``)."""
    text = shipped("worlds", "kitchen.yaml").read_text(encoding="utf-8")
    if text.count(SHIPPED_URDF) != 1 or text.count("\n  name: ") != 1:  # pragma: no cover - the shipped file changed
        raise RuntimeError("the shipped kitchen does not name its robot as expected")
    text = text.replace(SHIPPED_URDF, PROJECT_URDF)
    return text.replace("\n  name: ", f"\n{NAME_COMMENT}  name: ", 1)


def starter_files() -> dict[Path, str]:
    """The starter project's files (paths relative to the project) and their text."""
    out: dict[Path, str] = {}
    for kind in ("plans", "specs"):
        base = shipped_dir(kind)  # type: ignore[arg-type]
        for f in sorted(base.rglob("*.yaml")):
            out[Path(kind) / f.relative_to(base)] = f.read_text(encoding="utf-8")
    out[Path("worlds/kitchen.yaml")] = project_world()
    out[Path("README.md")] = README
    return out


def init_project(root: str | Path, *, force: bool = False) -> Project:
    """Write a starter project into ``root`` (made if missing).

    Raises:
        OutputError: ``root`` is not a directory, or one of the files exists (without
            ``force``) or is a directory, FIFO or device; nothing is written then.
    """
    base = Path(root).expanduser()
    if base.exists() and not base.is_dir():
        raise OutputError(f"cannot make a project in {base}: it is not a directory")
    files = starter_files()
    policy = OutputPolicy(force)
    targets = check_outputs([base / rel for rel in files], policy, what="project file")
    written = [write_text(t, text, policy, what="project file", checked=True) for t, text in zip(targets, files.values(),
                                                                                                 strict=True)]
    return Project(base, tuple(written))
