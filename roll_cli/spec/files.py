"""The files roll reads: what kind of file they must be, where they may be, and what an
error about them may show.

Three rules, each in one function here:

* :func:`regular_file` -- every file roll reads is a regular file after its symlinks are
  followed, checked with ``os.stat`` before it is opened (a FIFO, a device such as
  ``/dev/zero`` or a directory is refused, never opened). :func:`read_text` reads one
  (opened non-blocking and checked again with ``fstat``, so a file swapped for a FIFO
  between the two cannot hang a read either).
* :func:`scope_of` -- the directories that the files a spec or plan references
  (``imports:``, ``collect:``, ``source: {abstraction:}``, ``experience:``, ``learned:``,
  ``urdf:``) must resolve into, symlinks followed: see :func:`allowed_roots`.
* :func:`redact` and :func:`quote` -- an error message never shows the content of a
  file the user did not name on the command line, and a value it shows from a file the
  user did name is cut to one short line.
"""

from __future__ import annotations

import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roll_cli.core.errors import SpecError
from roll_cli.data import shipped_root

#: roll's packaged data (the worlds, robot, plans and specs that ship with it:
#: ``roll_cli/data`` of the installed package, :func:`roll_cli.data.shipped_root`). The
#: shipped files reference each other inside it, and a user's files may reference them.
PACKAGE_DIR = shipped_root()
#: The longest value an error message quotes (characters, the quotes included).
QUOTE_LIMIT = 60


def _kind_of(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _where(path: str | Path, what: str, file: str | None, shown: str | None = None) -> tuple[str, str]:
    """(file of the error, the subject of its message)."""
    if file is None:
        return str(path), what
    return file, f"{what} {quote(str(path)) if shown is None else shown}"


def regular_file(path: str | Path, *, what: str = "file", file: str | None = None,
                 line: int | None = None, shown: str | None = None) -> Path:
    """Check that ``path`` names a regular file (symlinks followed) without opening it.

    Args:
        path: The file.
        what: What the file is, for the message ("plan file", "robot description").
        file: The file whose reference this is (the error then names it and ``line``);
            ``None`` for a file named on the command line (the error names ``path``).
        line: The line of the reference in ``file``.
        shown: How the message names a referenced file (default: ``path``, quoted).

    Returns:
        ``path`` as a :class:`Path`.

    Raises:
        SpecError: no such file (or a dangling symlink, or a symlink loop), not
            accessible, or a directory, FIFO, device or socket.
    """
    p = Path(path)
    efile, subject = _where(path, what, file, shown)
    prefix = f"{subject} " if file is not None else ""
    try:
        st = os.stat(p)
    except FileNotFoundError:
        dangling = os.path.islink(p)
        raise SpecError(f"{prefix}{'is a dangling symlink' if dangling else f'no such {what}'}"
                        if file is None else f"{subject} {'is a dangling symlink' if dangling else 'does not exist'}",
                        file=efile, line=line) from None
    except PermissionError:
        raise SpecError(f"{prefix}cannot be read (permission denied)".lstrip(), file=efile, line=line) from None
    except NotADirectoryError:
        raise SpecError(f"{prefix}no such file (a part of the path is not a directory)".lstrip(), file=efile,
                        line=line) from None
    except OSError as exc:  # a symlink loop (ELOOP), a name too long, ...
        raise SpecError(f"{prefix}cannot be read ({exc.strerror or type(exc).__name__})".lstrip(), file=efile,
                        line=line) from None
    if not stat.S_ISREG(st.st_mode):
        raise SpecError(f"{prefix}is {_kind_of(st.st_mode)}, not a regular file".lstrip(), file=efile, line=line)
    return p


def read_bytes(path: str | Path, *, limit: int, what: str = "file", file: str | None = None,
               line: int | None = None) -> bytes:
    """Read a regular file of at most ``limit`` bytes (see :func:`regular_file`).

    Raises:
        SpecError: not a regular file, larger than ``limit``, unreadable.
    """
    p = regular_file(path, what=what, file=file, line=line)
    efile, subject = _where(path, what, file)
    prefix = f"{subject} " if file is not None else ""
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise SpecError(f"{prefix}cannot be read ({exc.strerror or type(exc).__name__})".lstrip(), file=efile,
                        line=line) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):  # swapped since the check
            raise SpecError(f"{prefix}is {_kind_of(st.st_mode)}, not a regular file".lstrip(), file=efile, line=line)
        if st.st_size > limit:
            raise SpecError(f"{prefix}is larger than {limit} bytes".lstrip(), file=efile, line=line)
        with os.fdopen(fd, "rb", closefd=True) as f:
            fd = -1
            data = f.read(limit + 1)
    except OSError as exc:
        raise SpecError(f"{prefix}cannot be read ({exc.strerror or type(exc).__name__})".lstrip(), file=efile,
                        line=line) from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > limit:  # grew since fstat
        raise SpecError(f"{prefix}is larger than {limit} bytes".lstrip(), file=efile, line=line)
    return data


def read_text(path: str | Path, *, limit: int, what: str = "file", file: str | None = None,
              line: int | None = None) -> str:
    """Read a regular UTF-8 text file of at most ``limit`` bytes (see :func:`read_bytes`)."""
    data = read_bytes(path, limit=limit, what=what, file=file, line=line)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        efile, subject = _where(path, what, file)
        raise SpecError(f"{subject + ' ' if file is not None else ''}is not UTF-8 text", file=efile,
                        line=line) from None


# -- where referenced files may be ------------------------------------------------------


def real_path(path: str | Path) -> Path:
    """``path`` absolute with every symlink followed (``os.path.realpath``: a symlink loop
    or a dangling link does not raise; the file's own check then refuses it)."""
    return Path(os.path.realpath(path))


@dataclass(frozen=True, slots=True)
class Scope:
    """Where the files referenced from a file the user named may be.

    Attributes:
        named: The file the user named (resolved).
        roots: The directories references must resolve into (resolved).
    """

    named: Path
    roots: tuple[Path, ...]

    def is_named(self, file: str | Path | None) -> bool:
        """Whether ``file`` is the file the user named."""
        if file is None:
            return False
        try:
            return real_path(file) == self.named
        except (OSError, RuntimeError, ValueError):
            return False


#: Top-level folders of roll's project layout (``roll init``), and the spec folders that
#: sit inside ``specs/``.
LAYOUT_FOLDERS = ("plans", "specs", "worlds", "robots")
SPEC_SUBFOLDERS = frozenset({"abstract", "learn"})


def layout_roots(named: str | Path) -> tuple[Path, ...]:
    """The folders of the user's project that a file may reach by roll's layout.

    A file in ``abstract/`` or ``learn/`` may reach the folder holding them (its
    ``specs/``: ``collect: ../navigation_time.yaml``). A file in a project's ``plans/``,
    ``specs/`` (or below) or ``worlds/`` may reach that project's ``plans/``, ``specs/``,
    ``worlds/`` and ``robots/`` — and nothing else of the project's folder, so a
    ``~/plans/p.yaml`` can never import ``~/.ssh``.
    """
    d = real_path(named).parent
    out: list[Path] = []
    if d.name in SPEC_SUBFOLDERS:
        d = d.parent
        out.append(d)
    if d.name in LAYOUT_FOLDERS:
        out.extend(d.parent / f for f in LAYOUT_FOLDERS)
    return tuple(out)


def allowed_roots(named: str | Path, *, base: str | Path | None = None) -> tuple[Path, ...]:
    """The directories that references found in ``named`` (a file the user named on the
    command line) and, transitively, in the files it references may resolve into.

    They are (a) the directory of ``named``; (b) the folders of its project that roll's
    layout connects it to (:func:`layout_roots`: ``proj/specs`` for
    ``proj/specs/learn/x.yaml``, and ``proj/{plans,specs,worlds,robots}``); (c) roll's
    shipped data, :data:`PACKAGE_DIR`. All are resolved (symlinks followed). The working
    directory plays no part (``base``, a directory a caller found ``named`` under, is used
    like (a)).
    """
    real = real_path(named)
    roots = [real.parent, *layout_roots(real)]
    if base is not None:
        b = real_path(base)
        if real.is_relative_to(b):
            roots.append(b)
    roots.append(PACKAGE_DIR)
    out: list[Path] = []
    for r in roots:  # drop a root inside another
        if not any(r.is_relative_to(o) for o in out):
            out = [o for o in out if not o.is_relative_to(r)] + [r]
    return tuple(out)


def scope_of(named: str | Path, *, base: str | Path | None = None) -> Scope:
    """The :class:`Scope` of a file the user named (see :func:`allowed_roots`)."""
    return Scope(real_path(named), allowed_roots(named, base=base))


def inside(path: str | Path, scope: Scope, *, what: str, ref: str, file: str, line: int | None) -> Path:
    """``path`` resolved (symlinks followed), checked to lie inside one of the scope's roots.

    Args:
        path: The referenced file (relative paths are relative to the working directory).
        scope: The scope of the file the user named.
        what: What is referenced, for the message ("import", "collect spec").
        ref: The reference as written (quoted, shortened, only when ``file`` is named).
        file: The file holding the reference.
        line: Its line.

    Raises:
        SpecError: "FILE:LINE: WHAT outside ROOT: ..." when it resolves elsewhere.
    """
    real = real_path(path)
    if any(real.is_relative_to(r) for r in scope.roots):
        return real
    raise SpecError(f"{what} outside {scope.roots[0]}: {_shown(ref, scope, file)} resolves to a file outside "
                    f"the allowed directories ({', '.join(map(str, scope.roots))})", file=file, line=line)


def reference(ref: Any, scope: Scope, *, relative_to: str | Path, what: str, file: str, line: int | None,
              suffixes: tuple[str, ...] | None = (".yaml", ".yml")) -> Path:
    """Resolve a file reference written in ``file``: relative to ``relative_to`` (a
    directory), symlinks followed, inside the scope's roots, a regular file.

    Returns:
        The resolved path.

    Raises:
        SpecError: a wrong suffix, outside the roots, missing or not a regular file.
    """
    text = str(ref)
    if suffixes is not None and not text.endswith(suffixes):  # never read (and quote) other files
        raise SpecError(f"{what} {_shown(text, scope, file)} must be a {suffixes[0]} file", file=file, line=line)
    real = inside(Path(relative_to) / text, scope, what=what, ref=text, file=file, line=line)
    regular_file(real, what=what, file=file, line=line, shown=_shown(text, scope, file))
    return real


# -- what an error may show -------------------------------------------------------------


def quote(value: Any, limit: int = QUOTE_LIMIT) -> str:
    """``repr(value)`` on one line, cut to ``limit`` characters with an ellipsis."""
    try:
        text = repr(value) if not isinstance(value, (dict, list)) or _small(value) else _brief(value)
    except Exception:  # a repr that fails or recurses
        text = f"<{type(value).__name__}>"
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    return text if len(text) <= limit else text[:limit - 1] + "…"


def _small(value: Any) -> bool:
    return len(value) <= 8 and all(not isinstance(v, (dict, list)) for v in
                                   (value.values() if isinstance(value, dict) else value))


def _brief(value: Any) -> str:
    """A mapping or list with many or nested items, without walking all of it."""
    kind = "mapping" if isinstance(value, dict) else "list"
    return f"<a {kind} of {len(value)} item(s)>"


_QUOTED = re.compile(r"'(?:[^'\\\n]|\\.)*'|\"(?:[^\"\\\n]|\\.)*\"")


def redact(message: str) -> str:
    """``message`` with every quoted value replaced by ``'…'`` (for a file the user did
    not name: its content is never shown)."""
    return _QUOTED.sub("'…'", message)


def _shown(ref: str, scope: Scope, file: str | None) -> str:
    return quote(ref) if scope.is_named(file) else "'…'"
