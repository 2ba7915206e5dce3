"""Writing a user's output files without ever losing one of their files.

One rule for every command that writes a file (``store export --out``, ``world show --out``,
``model --out``, ``agenda --out``, ``experiment figure7 --out``, and any new one):

1. It never writes to a *protected* file — the store, its ``-wal``/``-shm``/``-journal``
   files, the command's input files — nor to anything that resolves to one of them
   (symlinks followed, hard links found with :func:`os.path.samefile`). ``--force`` does
   not change that.
2. It refuses an existing file unless ``--force`` is given, and never writes over a
   directory, a FIFO or a device.
3. It writes to a temporary file in the target directory, flushes it to disk and renames
   it into place: a write that fails part-way leaves the old file (or none) and no
   temporary file. Without ``--force`` the rename cannot replace a file that appeared
   meanwhile (it is a hard link, which fails if the name exists).

A command checks *all* its targets with :func:`check_outputs` before it writes the first
one, so a refusal writes nothing.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from roll_cli.core.errors import RollError

#: The files SQLite keeps beside a database file.
SQLITE_SIDE_SUFFIXES = ("", "-wal", "-shm", "-journal")


class OutputError(RollError):
    """An output file that must not be written (exit 2, nothing written)."""


def sqlite_files(db: str | Path | None) -> tuple[Path, ...]:
    """A SQLite database file and its side files (empty for ``None``)."""
    if db is None:
        return ()
    p = Path(db).expanduser()
    return tuple(Path(f"{p}{s}") for s in SQLITE_SIDE_SUFFIXES)


@dataclass(frozen=True, slots=True)
class OutputPolicy:
    """How a command may write its outputs.

    Attributes:
        force: Replace existing (regular) files.
        protected: Files never written, whatever ``force`` says: the store and its side
            files, the command's inputs.
    """

    force: bool = False
    protected: tuple[Path, ...] = ()

    def protecting(self, *paths: str | Path | None) -> OutputPolicy:
        """This policy with more protected files (``None`` is skipped)."""
        more = tuple(Path(p).expanduser() for p in paths if p is not None)
        return OutputPolicy(self.force, self.protected + more)


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet), or is a loop: compare where they resolve to
        return os.path.realpath(a) == os.path.realpath(b)


def check_output(path: str | Path, policy: OutputPolicy, *, what: str = "output file") -> Path:
    """Check that ``path`` may be written under ``policy``; returns it (``~`` expanded).

    Raises:
        OutputError: It is (or resolves to) a protected file, a directory, a FIFO or a
            device, or it exists and ``policy.force`` is false.
    """
    p = Path(path).expanduser()
    for q in policy.protected:
        if _same(p, q):
            raise OutputError(f"refusing to write the {what} {p}: it is {_describe(q, policy)} "
                              "(choose another file; --force does not change this)")
    try:
        st = os.stat(p)  # follows symlinks
    except FileNotFoundError:
        if os.path.islink(p):
            raise OutputError(f"refusing to write the {what} {p}: it is a dangling symbolic link") from None
        st = None
    except OSError as exc:
        raise OutputError(f"cannot write the {what} {p}: {exc.strerror or exc}") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise OutputError(f"refusing to write the {what} {p}: it is a directory")
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(f"refusing to write the {what} {p}: it is not a regular file")
        if not policy.force:
            raise OutputError(f"refusing to overwrite {p}: it exists (give --force to replace it)")
    parent = p.parent if str(p.parent) else Path(".")
    for anc in (parent, *parent.parents):
        if anc.exists():
            if not anc.is_dir():
                raise OutputError(f"cannot write the {what} {p}: {anc} is not a directory")
            break
    return p


def check_outputs(paths: Iterable[str | Path], policy: OutputPolicy, *, what: str = "output file") -> list[Path]:
    """:func:`check_output` for each of several files (all are checked before any is written)."""
    return [check_output(p, policy, what=what) for p in paths]


def _describe(q: Path, policy: OutputPolicy) -> str:
    name = str(q)
    for suffix in SQLITE_SIDE_SUFFIXES[1:]:
        if name.endswith(suffix):
            return f"a side file of the store {name[: -len(suffix)]}"
    return f"the store or an input of this command ({q})"


def _umask() -> int:
    old = os.umask(0o022)
    os.umask(old)
    return old


@contextlib.contextmanager
def atomic_path(path: str | Path, policy: OutputPolicy, *, what: str = "output file",
                checked: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` for a writer that takes a file name
    (``savefig``, ``write_table``); on a clean exit it is renamed into place.

    The temporary name keeps the target's suffix, so writers that infer the format from
    it still do. On an error the temporary file is removed and the target is untouched.

    Args:
        checked: The target was already checked with :func:`check_outputs`.
    """
    target = Path(path).expanduser() if checked else check_output(path, policy, what=what)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=f".tmp{target.suffix}")
    tmp = Path(tmp_name)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        os.close(fd)
        yield tmp
        fsync_path(tmp)
        _commit(tmp, target, policy, what)
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_open(path: str | Path, policy: OutputPolicy, *, mode: str = "w", encoding: str | None = "utf-8",
                newline: str | None = None, what: str = "output file", checked: bool = False) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` for writing; on a clean exit it is flushed to
    disk and renamed into place (see :func:`atomic_path`)."""
    if "b" in mode:
        encoding = None
    with atomic_path(path, policy, what=what, checked=checked) as tmp, \
            open(tmp, mode, encoding=encoding, newline=newline) as fh:
        yield fh
        fh.flush()


def write_text(path: str | Path, text: str, policy: OutputPolicy, *, what: str = "output file",
               checked: bool = False) -> Path:
    """Write ``text`` to ``path`` by the rule above; returns the path written."""
    with atomic_open(path, policy, what=what, checked=checked) as fh:
        fh.write(text)
    return Path(path).expanduser()


def fsync_path(p: Path) -> None:
    """Flush a written file to disk (before it is renamed into place)."""
    fd = os.open(p, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def missing_dirs(directory: Path) -> list[Path]:
    """``directory`` and those of its ancestors that do not exist, deepest first (what a
    command that makes them must remove again if it fails)."""
    out: list[Path] = []
    for d in (directory, *directory.parents):
        if d.exists():
            break
        out.append(d)
    return out


def _commit(tmp: Path, target: Path, policy: OutputPolicy, what: str) -> None:
    # Checked again right before the rename: the target may have changed while we wrote.
    check_output(target, policy, what=what)
    if policy.force:
        os.replace(tmp, target)
    else:
        try:
            os.link(tmp, target)  # fails if the name exists: never replaces a file that appeared meanwhile
        except FileExistsError:
            raise OutputError(f"refusing to overwrite {target}: it exists (give --force to replace it)") from None
        except OSError as exc:
            if exc.errno not in (errno.EPERM, errno.EXDEV, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK):
                raise
            if os.path.lexists(target):  # a file system without hard links: check, then rename
                raise OutputError(f"refusing to overwrite {target}: it exists (give --force to replace it)") from None
            os.replace(tmp, target)
    with contextlib.suppress(OSError):
        dfd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
