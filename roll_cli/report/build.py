"""Writing a whole report: :func:`write_report`.

The report directory is a user's directory, so the rule of :mod:`roll_cli.core.outputs`
holds for it as a whole:

* ``DIR`` may be new or empty. A non-empty ``DIR`` must be a roll report (it has the
  manifest ``DIR/.roll-report.json`` naming the files roll wrote there); any other
  non-empty directory is refused, ``--force`` or not.
* An existing roll report is refused without ``--force``. With it, only the files its
  manifest names are replaced (or removed, when this report no longer has them); a file
  someone else put there is never touched, and one in the way of a page is a refusal.
* Every page is written first into a staging directory inside ``DIR``
  (``.roll-report-staging-*``). Only when all pages are written are the targets checked
  (all of them, before the first is moved), the manifest written, and each staged file
  flushed to disk and renamed into place. A page that fails or a refusal leaves ``DIR``
  as it was (and removes a ``DIR`` this call created).
* One report at a time writes into ``DIR``: each holds an exclusive ``fcntl.flock`` on
  ``DIR/.roll-report.lock`` for its whole write (the file stays, empty of meaning, so
  that no two processes ever lock different files of one name); a second, concurrent
  ``roll report`` into ``DIR`` refuses with one line. Each staging directory is locked
  too (its marker file), and a staging directory is removed as stale only when its lock
  is free: never one that another report is still writing.
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.core.outputs import (
    OutputError,
    OutputPolicy,
    check_output,
    fsync_path,
    missing_dirs,
    write_text,
)
from roll_cli.report.context import STATIC, ReportContext, check_rel

if TYPE_CHECKING:
    from roll_cli.report.pages import Page
    from roll_cli.store import ExperienceStore

#: The manifest of a report directory: what roll wrote there.
MANIFEST = ".roll-report.json"
#: Its format version.
MANIFEST_VERSION = 1
#: The prefix of the staging directory (and the marker file inside it).
STAGING_PREFIX = ".roll-report-staging-"
_STAGING_MARK = ".roll-staging"
#: The lock file a report holds for its whole write.
LOCK = ".roll-report.lock"
_LOCK_TEXT = b"roll report lock (held while a report is written here)\n"


@dataclass(frozen=True, slots=True)
class ReportResult:
    """What :func:`write_report` wrote.

    Attributes:
        out: The report directory.
        files: The files written, relative to ``out`` (POSIX), the manifest last.
        pages: The names of the pages written, in navigation order.
        skipped: Pages not in this report (not available, or not written yet).
        removed: Files of the previous report that this one no longer has (removed).
        seconds: Wall time of the whole report.
    """

    out: Path
    files: tuple[str, ...]
    pages: tuple[str, ...]
    skipped: tuple[str, ...] = ()
    removed: tuple[str, ...] = ()
    seconds: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def index(self) -> Path:
        """The report's front page."""
        return self.out / "index.html"

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"out": str(self.out), "index": str(self.index), "files": len(self.files),
                "pages": list(self.pages), "skipped": list(self.skipped), "removed": list(self.removed),
                "seconds": round(self.seconds, 3), "counts": dict(self.counts)}


def load_pages() -> list[tuple[str, Page]]:
    """The pages of :data:`roll_cli.report.pages.PAGE_MODULES` that exist (a module whose
    ``PAGE`` is ``None`` is not written yet), as ``(module name, page)``."""
    from roll_cli.report.pages import PAGE_MODULES

    out: list[tuple[str, Page]] = []
    for name in PAGE_MODULES:
        page = getattr(importlib.import_module(f"roll_cli.report.pages.{name}"), "PAGE", None)
        if page is not None:
            out.append((name, page))
    return out


def read_manifest(out: Path) -> set[str] | None:
    """The files a previous report wrote in ``out`` (``None``: no manifest).

    Raises:
        OutputError: The manifest is not a roll report's.
    """
    path = out / MANIFEST
    if not path.exists() and not path.is_symlink():
        return None
    if path.is_symlink() or not path.is_file():
        raise OutputError(f"refusing to write the report in {out}: {path} is not a roll report manifest")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        files = doc["files"] if isinstance(doc, dict) and doc.get("roll_report") == MANIFEST_VERSION else None
        if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
            raise ValueError("no file list")
        return {check_rel(f).as_posix() for f in files}
    except (OSError, ValueError, KeyError, OutputError) as exc:
        raise OutputError(f"refusing to write the report in {out}: {path} is not a roll report manifest "
                          f"({exc}); choose another directory") from None


def preflight(out: Path, policy: OutputPolicy) -> set[str]:
    """Check that a report may be written in ``out``; returns the files the previous
    report there wrote (empty for a new or empty directory).

    Raises:
        OutputError: ``out`` is not a directory; it is a non-empty directory that is not a
            roll report; it is a roll report and ``policy.force`` is false.
    """
    if out.is_symlink() and not out.exists():
        raise OutputError(f"refusing to write the report in {out}: it is a dangling symbolic link")
    if out.exists() and not out.is_dir():
        raise OutputError(f"refusing to write the report in {out}: it exists and is not a directory")
    for q in policy.protected:
        with contextlib.suppress(OSError):
            if out.exists() and q.exists() and os.path.samefile(out, q):
                raise OutputError(f"refusing to write the report in {out}: it is the store or an input")
    if not out.exists():
        return set()
    old = read_manifest(out)
    if old is None:
        others = [e for e in os.listdir(out) if not _stale_staging(out / e) and not _our_lock(out / e)]
        if others:
            raise OutputError(f"refusing to write the report in {out}: it is a non-empty directory that is not a "
                              "roll report (choose a new or empty directory; --force does not change this)")
        return set()
    if not policy.force:
        raise OutputError(f"refusing to overwrite the report in {out}: it exists "
                          "(give --force to replace the files roll wrote there)")
    return old


def _stale_staging(p: Path) -> bool:
    """A staging directory of a report (ours: it has our marker), live or left behind."""
    return p.name.startswith(STAGING_PREFIX) and p.is_dir() and not p.is_symlink() and (p / _STAGING_MARK).is_file()


def _our_lock(p: Path) -> bool:
    """The report lock file (ours: a regular file holding nothing but our text)."""
    try:
        return (p.name == LOCK and not p.is_symlink() and p.is_file() and p.stat().st_size <= len(_LOCK_TEXT)
                and p.read_bytes() in (b"", _LOCK_TEXT))
    except OSError:
        return False


def _try_flock(path: Path, *, create: bool) -> int | None:
    """An open descriptor of ``path`` with an exclusive lock, ``None`` when another
    process holds it (or it cannot be opened)."""
    flags = os.O_RDWR | os.O_NOFOLLOW | (os.O_CREAT if create else 0)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _lock_report_dir(out: Path) -> int:
    """Lock ``out`` for this report (see the module's rule); returns the lock's descriptor.

    Raises:
        OutputError: Another report holds the lock; the lock file is not ours.
    """
    path = out / LOCK
    if os.path.lexists(path) and not _our_lock(path):
        raise OutputError(f"refusing to write the report in {out}: {path} is not roll report's lock file")
    fd = _try_flock(path, create=True)
    if fd is None:
        raise OutputError(f"another roll report is writing {out}")
    if os.fstat(fd).st_size == 0:
        os.write(fd, _LOCK_TEXT)
    return fd


def _unlock(fd: int) -> None:
    with contextlib.suppress(OSError):
        fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)


def _remove_stale_staging(out: Path) -> None:
    """Remove the staging directories no report is writing (their lock is free)."""
    for e in os.listdir(out):
        p = out / e
        if not _stale_staging(p):
            continue
        fd = _try_flock(p / _STAGING_MARK, create=False)
        if fd is None:
            continue  # another report is writing it (or it cannot be opened): left alone
        try:
            shutil.rmtree(p, ignore_errors=True)
        finally:
            _unlock(fd)


def write_report(store: ExperienceStore, out: Path, *, policy: OutputPolicy,
                 figure7_dir: Path | None = None, run_limit: int | None = None) -> ReportResult:
    """Write the report of ``store`` into the directory ``out`` (see the module's rule).

    Args:
        store: The store, opened read-only.
        out: The report directory (new, empty, or a previous report with ``policy.force``).
        policy: ``force`` and the protected files (the store's).
        figure7_dir: An experiment's ``--out`` directory, for the Figure 7 page.
        run_limit: Write pages for the newest ``run_limit`` runs only (``None``: all).

    Raises:
        OutputError: A refusal (nothing is written).
    """
    t0 = time.perf_counter()
    out = Path(os.path.abspath(Path(out).expanduser()))
    preflight(out, policy)
    made = missing_dirs(out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        lock = _lock_report_dir(out)
    except BaseException:
        _remove_made(out, made)
        raise
    try:
        return _write_locked(store, out, policy, figure7_dir, run_limit, made, t0)
    finally:
        _unlock(lock)


def _remove_made(out: Path, made: list[Path]) -> None:
    """Remove the directories this call made (and its lock file in ``out``), if nothing
    else is in them."""
    if made:
        with contextlib.suppress(OSError):
            if sorted(os.listdir(out)) == [LOCK]:
                (out / LOCK).unlink()
    for d in made:
        with contextlib.suppress(OSError):
            d.rmdir()


def _write_locked(store: ExperienceStore, out: Path, policy: OutputPolicy, figure7_dir: Path | None,
                  run_limit: int | None, made: list[Path], t0: float) -> ReportResult:
    """:func:`write_report` with ``out`` locked."""
    try:
        old = preflight(out, policy)  # again, under the lock: another report may have finished meanwhile
        _remove_stale_staging(out)
        staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out))
    except BaseException:
        _remove_made(out, made)
        raise
    mark = staging / _STAGING_MARK
    mark.write_text("roll report staging directory\n", encoding="utf-8")
    mark_fd = _try_flock(mark, create=False)  # held while this report writes here
    try:
        ctx = ReportContext(store=store, out=out, policy=policy, figure7_dir=figure7_dir, nav=[], staging=staging)
        ctx.cache["run_limit"] = run_limit
        pages = load_pages()
        available = [(n, p) for n, p in pages if p.available(ctx)]
        ctx.nav.extend((f"{p.name}.html", p.title) for _n, p in available)
        _write_static(ctx)
        for _name, page in available:
            page.write(ctx)
        written = list(ctx.written)
        removed = _commit(ctx, written, old, policy)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        _remove_made(out, made)
        raise
    finally:
        if mark_fd is not None:
            _unlock(mark_fd)
    shutil.rmtree(staging, ignore_errors=True)
    skipped = tuple(n for n in _all_modules() if n not in {m for m, _p in available})
    counts = {k: int(v) for k, v in ctx.cache.get("counts", {}).items()}
    return ReportResult(out=out, files=(*written, MANIFEST), pages=tuple(n for n, _p in available), skipped=skipped,
                        removed=tuple(removed), seconds=time.perf_counter() - t0, counts=counts)


def _all_modules() -> tuple[str, ...]:
    from roll_cli.report.pages import PAGE_MODULES

    return tuple(PAGE_MODULES)


def _write_static(ctx: ReportContext) -> None:
    """The report's one copy of plotly.js (from the installed plotly package) and its CSS."""
    ctx.copy_asset("assets/plotly.min.js", plotly_js())
    ctx.copy_asset("assets/report.css", STATIC / "report.css")


def plotly_js() -> Path:
    """The installed plotly package's ``plotly.min.js``.

    Raises:
        OutputError: The plotly package has no bundled plotly.js.
    """
    import plotly

    p = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
    if not p.is_file():
        raise OutputError(f"the installed plotly package has no {p} (reinstall plotly)")
    return p


def _inside(path: Path, root: Path) -> bool:
    real, base = os.path.realpath(path), os.path.realpath(root)
    return real == base or real.startswith(base + os.sep)


def _commit(ctx: ReportContext, written: list[str], old: set[str], policy: OutputPolicy) -> list[str]:
    """Check every target, write the manifest, move the staged files into place, then
    remove the previous report's files this one no longer has. Returns those."""
    out = ctx.out
    owned = OutputPolicy(True, policy.protected)
    fresh = OutputPolicy(False, policy.protected)
    for rel in (*written, MANIFEST):
        target = out / rel
        if not _inside(target.parent if target.parent.exists() else out, out):
            raise OutputError(f"refusing to write {target}: it resolves outside the report directory {out}")
        if os.path.lexists(target):
            if rel != MANIFEST and rel not in old:
                raise OutputError(f"refusing to overwrite {target}: roll report did not write it "
                                  "(move it away; --force replaces only the report's own files)")
            if os.path.islink(target):
                raise OutputError(f"refusing to overwrite {target}: it is a symbolic link")
            check_output(target, owned, what="report file")
        else:
            check_output(target, fresh, what="report file")
    union = sorted(set(written) | old)
    write_text(out / MANIFEST, _manifest(ctx, union), owned, what="report manifest")
    for rel in written:
        src, target = ctx.staging / rel, out / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        fsync_path(src)
        if rel in old:
            os.replace(src, target)
        else:
            try:
                os.link(src, target)  # never replaces a file that appeared meanwhile
            except FileExistsError:
                raise OutputError(f"refusing to overwrite {target}: it appeared while the report was written") \
                    from None
            except OSError:
                if os.path.lexists(target):
                    raise
                os.replace(src, target)
    removed: list[str] = []
    now = set(written)
    for rel in sorted(old - now):
        target = out / rel
        if rel == MANIFEST or not _inside(target, out) or target.is_symlink() or not target.is_file():
            continue
        target.unlink()
        removed.append(rel)
        _prune_empty(target.parent, out)
    write_text(out / MANIFEST, _manifest(ctx, sorted(now)), owned, what="report manifest")
    return removed


def _prune_empty(d: Path, root: Path) -> None:
    while d != root and _inside(d, root):
        try:
            d.rmdir()
        except OSError:
            return
        d = d.parent


def _manifest(ctx: ReportContext, files: list[str]) -> str:
    return json.dumps({"roll_report": MANIFEST_VERSION, "generator": "roll report",
                       "written_at": ctx.generated_at, "store": ctx.store.url, "files": files}, indent=1) + "\n"


