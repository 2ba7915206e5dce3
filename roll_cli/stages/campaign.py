"""Collection campaigns: ``roll collect --runs N --jobs K --executor local|ray``, and
``roll collect --resume CAMPAIGN``.

A campaign is stored with its parameters (:meth:`~roll_cli.store.campaigns.CampaignPart.create_campaign`);
run ``i``'s seed is the campaign's seed plus ``i``, whichever worker runs it, so the
stored experiences do not depend on the executor or the number of workers.

Execution is at-least-once (a Ray task whose worker died is retried; a killed driver's
campaign is resumed), storage exactly-once: each worker begins run ``i`` with
:meth:`~roll_cli.store.campaigns.CampaignPart.begin_campaign_run`, which refuses an index
already complete and replaces a RUNNING row left by a dead attempt
(:class:`CampaignSink`). Before its chunk, a worker also skips the indices already
complete, so a retried chunk repeats only the runs that were cut off.

Executors (:class:`Fanout`, roll's one way of running tasks in parallel: campaigns,
``roll evaluate --runs`` and ``roll experiment figure7`` use it):

- ``local`` with ``jobs == 1``: in this process, exactly the path of ``roll collect``
  (:func:`roll_cli.stages.run.collect`), one run after the other.
- ``local`` with ``jobs > 1``: a process pool (``forkserver``, roll preloaded) here; each task is a
  chunk of indices, so a worker's start-up (world load, imports) is paid per chunk.
- ``ray``: the same chunks as Ray tasks, on the cluster at ``--ray-address`` /
  ``RAY_ADDRESS``, or on a local cluster started here with its folders under
  :func:`ray_temp_dir`. Ray is imported only then.

``--executor`` and ``--jobs`` are checked by :func:`check_executor`, the same one-line
errors for every command.

Stores: workers write their own runs (one transaction per run) to PostgreSQL, and to a
SQLite file on this machine (WAL). A SQLite store with a Ray cluster that has other
hosts is refused before anything is written: the file is not reachable from them.

Progress is read from the store (:meth:`~roll_cli.store.campaigns.CampaignPart.campaign`),
so it counts what is committed, whatever the executor.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.core.errors import RollError, StoreError
from roll_cli.core.records import Experience, RunInfo, RunSummary
from roll_cli.stages.session import SpecRow

if TYPE_CHECKING:
    from roll_cli.stages.run import CollectResult
    from roll_cli.store import ExperienceStore
    from roll_cli.store.campaigns import CampaignRow, CampaignRunRead

EXECUTORS = ("local", "ray")
#: The pip command ``--executor ray`` names when Ray is not installed.
RAY_PIP = "pip install 'roll-cli[ray]'"
#: How often the driver reads the campaign's counts from the store (seconds).
POLL = 0.25


@dataclass(frozen=True)
class CampaignParams:
    """What a worker needs to run a chunk of a campaign: plain data (pickled to workers).

    Paths are absolute (a worker's working directory is not the driver's).
    """

    specs: tuple[str, ...]
    plan_file: str
    plan_name: str | None
    world: str | None
    args: dict[str, Any]
    seed: int
    runs: int
    learned: tuple[str, ...] = ()
    trace: bool = True
    lock_timeout: float | None = None

    def files(self) -> dict[str, str]:
        """The campaign's input files (plan, specs, learning specs, a world file) by
        absolute path, each with the SHA-256 of its content; names of shipped files
        (a world name, ...) are not files and are left out."""
        import hashlib

        out: dict[str, str] = {}
        for f in (self.plan_file, *self.specs, *self.learned, *(() if self.world is None else (self.world,))):
            p = Path(f)
            if p.is_file() and f not in out:
                out[f] = hashlib.sha256(p.read_bytes()).hexdigest()
        return out

    def to_json(self) -> dict[str, Any]:
        """The campaign's stored parameters, with the content hashes of its files
        (``files``: what ``--resume`` checks)."""
        return {"specs": list(self.specs), "plan_file": self.plan_file, "plan": self.plan_name,
                "world": self.world, "args": self.args, "seed": self.seed, "runs": self.runs,
                "learned": list(self.learned), "trace": self.trace, "files": self.files()}

    @classmethod
    def of(cls, row: CampaignRow, lock_timeout: float | None = None) -> CampaignParams:
        """The parameters of a stored campaign (for ``--resume``)."""
        p = row.parameters
        return cls(specs=tuple(p.get("specs") or ()), plan_file=str(p["plan_file"]), plan_name=p.get("plan"),
                   world=p.get("world"), args=dict(p.get("args") or {}), seed=row.seed, runs=row.runs,
                   learned=tuple(p.get("learned") or ()), trace=bool(p.get("trace", True)),
                   lock_timeout=lock_timeout)


def unchanged_files(row: CampaignRow) -> list[str]:
    """Check that the files of a campaign to resume are those it was created with
    (``files``, their content hashes); warnings to print (a campaign created before
    roll recorded them cannot be checked).

    Raises:
        RollError: a file changed or is gone (resuming would mix runs of two versions).
    """
    import hashlib

    files = row.parameters.get("files")
    if not isinstance(files, dict):
        return [f"campaign {row.id} was created before roll recorded its files' content: "
                "its plan and specs cannot be checked for changes"]
    for f, h in files.items():
        p = Path(f)
        if not p.is_file():
            raise RollError(f"{f}: this file of campaign {row.id} is gone; --resume needs the files the campaign "
                            "was created with (start a new campaign)")
        if hashlib.sha256(p.read_bytes()).hexdigest() != h:
            raise RollError(f"{f}: changed since campaign {row.id} was created; --resume would mix runs of "
                            "two versions (restore the file, or start a new campaign)")
    return []


def absolute(path: str | Path) -> str:
    """A user's path as an absolute string (names of shipped files stay names)."""
    p = Path(path)
    return os.path.abspath(p) if p.exists() else str(path)


def worker_url(store_url: str) -> str:
    """The store URL as a worker elsewhere in the file system sees it: a SQLite file by
    its absolute path (``sqlite:///relative.db`` too), anything else as given."""
    from roll_cli.store.engine import parse_target

    path = parse_target(store_url).path
    if path is not None:
        return str(path)
    return store_url


class CampaignSink:
    """The experience sink of a campaign's chunk: run ``k`` of the chunk is index
    ``indices[k]``; a run whose index is already complete writes nothing (id 0), and
    a run whose RUNNING row another attempt replaced writes nothing either."""

    def __init__(self, store: ExperienceStore, campaign_id: int, indices: Sequence[int], *,
                 tick: float | None = None, rates: Mapping[str, float] | None = None) -> None:
        self.store = store
        self.campaign_id = campaign_id
        self._next = iter(list(indices))
        self.tick = tick
        self.rates = dict(rates) if rates is not None else None
        #: Indices this sink wrote nothing for (already complete, or superseded).
        self.skipped: list[int] = []
        self._index: dict[int, int] = {}

    def register_specs(self, specs: Sequence[SpecRow]) -> dict[str, int]:
        """Register the specs behind the runs' recorders; content hash -> spec id."""
        register = self.store.register_spec
        return {h: register(kind, name, h, text) for kind, name, h, text in specs}

    def begin(self, info: RunInfo, started: datetime) -> int:
        """Begin the chunk's next index; 0 if it is already complete."""
        index = next(self._next)
        run_id = self.store.begin_campaign_run(self.campaign_id, index, info, started, tick=self.tick,
                                               sample_rates=self.rates)
        if run_id is None:
            self.skipped.append(index)
            return 0
        self._index[run_id] = index
        return run_id

    def finish(self, run_id: int, summary: RunSummary, experiences: Sequence[Experience],
               spec_ids: Mapping[str, int], ended: datetime) -> None:
        """Commit the run, unless it is a repeat of a complete index or superseded."""
        if run_id == 0:
            return
        try:
            self.store.finish_run(run_id, summary, experiences, spec_ids, ended)
        except StoreError:
            if self.store.run_exists(run_id):
                raise
            self.skipped.append(self._index[run_id])  # another attempt replaced this one


@dataclass(frozen=True)
class ChunkResult:
    """What a worker returns for its chunk (pickled back to the driver).

    Attributes:
        stored: The indices this attempt stored.
        skipped: The indices it found complete (stored by an earlier attempt).
        result: The chunk's ``roll collect`` summary (its stored runs only).
    """

    stored: tuple[int, ...]
    skipped: tuple[int, ...]
    result: CollectResult


def run_chunk(params: CampaignParams, store_url: str, campaign_id: int, indices: Sequence[int],
              on_run: Callable[[Any], None] | None = None) -> ChunkResult:
    """Run the campaign's ``indices`` not complete yet, in this process (a worker's task)."""
    from roll_cli.core.values import to_plain
    from roll_cli.stages.run import collect
    from roll_cli.store import open_store

    with open_store(store_url, lock_timeout=params.lock_timeout) as store:
        complete = store.campaign_complete(campaign_id, indices)
    todo = [i for i in indices if i not in complete]
    sinks: list[CampaignSink] = []

    def make_sink(store: ExperienceStore, tick: float, rates: dict[str, float]) -> CampaignSink:
        sinks.append(CampaignSink(store, campaign_id, todo, tick=tick, rates=rates))
        return sinks[-1]

    res = collect(params.specs, params.plan_file, store_url, plan_name=params.plan_name, seeds=[params.seed + i for i in todo],
                  world_file=params.world, args=params.args, learned_specs=params.learned, trace=params.trace,
                  lock_timeout=params.lock_timeout, make_sink=make_sink, on_run=on_run)
    skipped = set(sinks[0].skipped) if sinks else set()
    # plain data back to the driver (a run's args are a read-only mapping, not picklable)
    res.runs[:] = [replace(r, info=replace(r.info, args=to_plain(dict(r.info.args)))) for r in res.runs
                   if r.run_id != 0]
    return ChunkResult(stored=tuple(i for i in todo if i not in skipped),
                       skipped=tuple(sorted({*skipped, *(set(indices) - set(todo))})), result=res)


#: The fewest runs a chunk holds (unless a worker's share is smaller): a chunk's
#: start-up (process, imports, world) costs several runs.
MIN_CHUNK = 10
#: The most runs a chunk holds: a big campaign is many chunks, for balance (a worker
#: that finishes early takes the next one) and so that a driver's memory and a
#: chunk's own bookkeeping stay small (D: the chunk bound).
MAX_CHUNK = 100
#: The most runs one campaign may ask for (``--runs``).
MAX_RUNS = 10_000_000


def chunks_of(indices: Iterable[int], jobs: int, n: int | None = None) -> Iterator[list[int]]:
    """Indices (``n`` of them: ``len(indices)`` unless given) in chunks for ``jobs``
    workers, made as they are taken: about two chunks per worker (for balance) but at
    least :data:`MIN_CHUNK` runs each (or one chunk per worker), and at most
    :data:`MAX_CHUNK`; each a worker's long-lived task (its first run pays the start-up)."""
    if n is None:
        n = len(indices)  # type: ignore[arg-type]
    if not n:
        return
    size = min(MAX_CHUNK, max(1, -(-n // (2 * jobs)), min(-(-n // jobs), MIN_CHUNK)))
    chunk: list[int] = []
    for i in indices:
        chunk.append(i)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def span_count(spans: Sequence[range]) -> int:
    """How many indices ``spans`` (:meth:`~roll_cli.store.campaigns.CampaignPart.campaign_missing`) hold."""
    return sum(len(r) for r in spans)


def check_runs(runs: int) -> None:
    """``--runs`` within 1..:data:`MAX_RUNS` (one line, before anything is written)."""
    if not 1 <= runs <= MAX_RUNS:
        raise RollError(f"--runs must be between 1 and {MAX_RUNS:,} (a bigger collection is several campaigns), "
                        f"not {runs:,}")


def ray_temp_dir() -> Path:
    """Where a local Ray cluster started by roll keeps its folders:
    ``$ROLL_RAY_TMPDIR``, else ``$TMPDIR/roll-ray-<uid>`` (short: Ray's socket paths
    must fit in 107 bytes). See :func:`ray_folder`."""
    env = os.environ.get("ROLL_RAY_TMPDIR")
    if env:
        return Path(env)
    import tempfile

    return Path(tempfile.gettempdir()) / f"roll-ray-{os.getuid()}"


def ray_folder() -> Path:
    """The folder given to Ray: ``ray`` inside :func:`ray_temp_dir`, which is created
    0700, or, if it exists, must be a folder of this user's (else a one-line
    :class:`RollError`); the default one is made 0700 again. Ray makes its own folder
    world-writable (``chmod 0777``, for clusters shared by several users): the private
    folder around it keeps other users out."""
    import stat

    base = ray_temp_dir()
    try:
        base.mkdir(parents=True, mode=0o700)
    except FileExistsError:
        pass
    st = base.lstat()
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
        raise RollError(f"{base}: Ray's folder must be a folder of this user's (uid {os.getuid()}), "
                        "not someone else's or a link: remove it, or set ROLL_RAY_TMPDIR")
    if st.st_mode & 0o077 and not os.environ.get("ROLL_RAY_TMPDIR"):
        base.chmod(0o700)  # roll's own folder, widened by an older roll's Ray
    return base / "ray"


def import_ray() -> Any:
    """``ray``, or a one-line :class:`RollError` naming the pip command."""
    try:
        import ray
    except ImportError:
        raise RollError(f"--executor ray needs Ray, which is not installed: {RAY_PIP}") from None
    return ray


@dataclass
class CampaignOutcome:
    """The driver's summary of a campaign execution: the campaign's counts after it,
    and the ``roll collect`` summary of the runs this execution stored."""

    campaign: CampaignRow
    result: CollectResult | None = None
    executed: int = 0
    #: The indices of the runs in ``result``.
    stored: set[int] = field(default_factory=set)

    def add(self, r: ChunkResult) -> None:
        """Fold in one chunk."""
        self.executed += len(r.stored)
        self.stored.update(r.stored)
        if self.result is None:
            self.result = r.result
        else:
            self.result.merge(r.result)

    def add_read(self, reads: Sequence[CampaignRunRead]) -> None:
        """Fold in runs read back from the store (:func:`_add_lost`)."""
        from roll_cli.stages.run import CollectResult, RunLine

        automata = set(self.result.automata) if self.result is not None and self.result.automata else None
        part = CollectResult()
        for read in reads:
            r = read.run
            mine = {a: c for a, c in read.counts.items()
                    if (a in automata if automata is not None else a != "robot-path")}
            info = RunInfo(plan=r.plan, plan_file=r.plan_file, world=r.world, seed=r.seed, args=dict(r.args),
                           command=r.command)
            line = {"run_id": r.id, "plan": r.plan, "status": str(r.status), "result": r.result,
                    "sim_time": round(float(r.sim_time or 0.0), 6), "task_count": read.task_count,
                    "tasks_per_primitive": dict(sorted(read.primitives.items())), "failure_class": r.failure_class,
                    "failure_message": r.failure_message,
                    "experiences": sum(c["activations"] for c in mine.values()),
                    "stored_by_automaton": {a: c["activations"] for a, c in sorted(read.counts.items())},
                    "learned_calls": [{k: m.get(k) for k in ("function", "model", "version", "calls")}
                                      for m in read.models],
                    "automaton_errors": []}  # not stored: the dead attempt's are lost
            part.runs.append(RunLine(r.id, info, r.status, r.listener_errors, line))
            for a, c in mine.items():
                into = part._counts.setdefault(a, {"activations": 0, "data": 0, "failures": 0})  # noqa: SLF001
                for k, v in c.items():
                    into[k] += v
            self.stored.add(read.index)
            self.executed += 1
        if self.result is None:
            self.result = part
        else:
            self.result.merge(part)

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` summary: ``roll collect``'s, plus the campaign."""
        from roll_cli.stages.run import CollectResult

        body = (self.result or CollectResult()).to_json()
        return {"campaign": self.campaign.to_json(), **body}


class Interrupted(Exception):  # noqa: N818 (a state, not an error)
    """Ctrl-C during a campaign, or a local worker process died (``reason``): pending
    tasks were cancelled; resume with the id."""

    def __init__(self, campaign_id: int, reason: str | None = None) -> None:
        super().__init__(f"campaign {campaign_id} interrupted")
        self.campaign_id = campaign_id
        #: ``None``: Ctrl-C; else what stopped it.
        self.reason = reason


def check_campaign(params: CampaignParams, store_url: str) -> None:
    """Check everything (as ``roll collect`` does before its first run; nothing is run
    and no campaign is created)."""
    from roll_cli.stages.run import collect

    check_runs(params.runs)
    collect(params.specs, params.plan_file, store_url, plan_name=params.plan_name, seeds=[], world_file=params.world,
            args=params.args, learned_specs=params.learned, trace=params.trace, lock_timeout=params.lock_timeout)


def start_campaign(params: CampaignParams, store_url: str, resume: int | None) -> tuple[int, list[range]]:
    """Create the campaign, or read the one to resume: (id, the indices to run as ranges)."""
    from roll_cli.store import open_store

    with open_store(store_url, lock_timeout=params.lock_timeout) as store:
        if resume is not None:
            return resume, store.campaign_missing(resume)
        cid = store.create_campaign(params.seed, params.runs, params.to_json())
    return cid, [range(params.runs)]


def campaign_params(store_url: str, campaign_id: int,
                    lock_timeout: float | None) -> tuple[CampaignParams, list[str]]:
    """The stored parameters of a campaign to resume, once its files are checked
    (:func:`unchanged_files`), and the warnings to print; ``RollError`` if there is no
    such campaign or a file changed."""
    from roll_cli.store import open_store

    with open_store(store_url, readonly=True, lock_timeout=lock_timeout) as store:
        try:
            row = store.campaign(campaign_id)
        except StoreError as exc:
            raise RollError(str(exc)) from None
    warnings = unchanged_files(row)
    return CampaignParams.of(row, lock_timeout), warnings


def campaign_row(store_url: str, campaign_id: int, lock_timeout: float | None) -> CampaignRow | None:
    """The campaign's counts now (``None`` if they cannot be read): what an interrupted
    campaign's ``--json`` reports."""
    from roll_cli.store import open_store

    try:
        with open_store(worker_url(store_url), readonly=True, lock_timeout=lock_timeout) as store:
            return store.campaign(campaign_id)
    except Exception:  # noqa: BLE001 (the report of an interruption must not fail on it)
        return None


def run_campaign(params: CampaignParams, store_url: str, *, jobs: int = 1, executor: str = "local",
                 ray_address: str | None = None, resume: int | None = None,
                 on_progress: Callable[[CampaignRow], None] | None = None,
                 on_start: Callable[[int, int], None] | None = None) -> CampaignOutcome:
    """Run a campaign (or the rest of one, ``resume``), with ``jobs`` workers.

    Everything is checked, and for a parallel campaign the executor connected (a SQLite
    store with Ray workers on another host is refused), before the campaign is created.
    ``on_start(campaign_id, n)`` is called then, with the number of runs to do;
    ``on_progress`` with the campaign's counts as they change.

    Raises:
        Interrupted: on Ctrl-C or a dead local worker, once pending work is cancelled
            and running workers are stopped (nothing commits after it).
    """
    from concurrent.futures.process import BrokenProcessPool

    from roll_cli.store.engine import parse_target

    check_executor(executor, jobs)
    url = worker_url(store_url)
    parallel = executor == "ray" or jobs > 1
    target = parse_target(url)
    if target.backend == "sqlite" and target.path is None:
        raise RollError("an in-memory store cannot hold a campaign (each open is a new database): "
                        "use a file or PostgreSQL store")
    check_campaign(params, url)
    started: list[int] = []
    try:
        if not parallel:
            return _run_here(params, url, resume, started, on_start, on_progress)
        with Fanout(executor, jobs, ray_address, backend=target.backend) as fan:
            return _run_on(fan, params, url, resume, started, on_start, on_progress)
    except KeyboardInterrupt:
        if not started:
            raise
        raise Interrupted(started[0]) from None
    except BrokenProcessPool:
        if not started:
            raise
        raise Interrupted(started[0], "a worker process died") from None


def _begin(params: CampaignParams, url: str, resume: int | None, started: list[int],
           on_start: Callable[[int, int], None] | None) -> tuple[CampaignOutcome, list[range]]:
    from roll_cli.store import open_store

    cid, spans = start_campaign(params, url, resume)
    started.append(cid)
    if on_start is not None:
        on_start(cid, span_count(spans))
    with open_store(url, readonly=True, lock_timeout=params.lock_timeout) as store:
        return CampaignOutcome(campaign=store.campaign(cid)), spans


def _finish(out: CampaignOutcome, url: str, lock_timeout: float | None) -> CampaignOutcome:
    from roll_cli.store import open_store

    with open_store(url, readonly=True, lock_timeout=lock_timeout) as store:
        out.campaign = store.campaign(out.campaign.id)
    return out


def _run_here(params: CampaignParams, url: str, resume: int | None, started: list[int],
              on_start: Callable[[int, int], None] | None,
              on_progress: Callable[[CampaignRow], None] | None) -> CampaignOutcome:
    """``jobs == 1``: the runs in this process, as one ``roll collect``.

    No other handle on the store stays open while its runs are written: opening a
    SQLite store reads the file's header through a descriptor of its own, and closing
    any descriptor of a file drops all of this process's POSIX locks on it, SQLite's
    included (another process could then checkpoint under our feet: "database disk
    image is malformed", found by the four-collector test). Progress is counted from
    the runs themselves."""
    out, spans = _begin(params, url, resume, started, on_start)
    if not spans:
        return out
    todo = [i for r in spans for i in r]
    out.add(run_chunk(params, url, out.campaign.id, todo, on_run=_counting(out.campaign, on_progress)))
    return _finish(out, url, params.lock_timeout)


def _run_on(fan: Fanout, params: CampaignParams, url: str, resume: int | None, started: list[int],
            on_start: Callable[[int, int], None] | None,
            on_progress: Callable[[CampaignRow], None] | None) -> CampaignOutcome:
    """The campaign's chunks on ``fan``'s workers (the executor is connected)."""
    from roll_cli.store import open_store

    out, spans = _begin(params, url, resume, started, on_start)
    if not spans:
        return out
    with open_store(url, readonly=True, lock_timeout=params.lock_timeout) as store:
        _run_parallel(params, url, out.campaign.id, spans, fan, out, store, on_progress)
        _add_lost(out, store, spans, out.campaign.done)
    return _finish(out, url, params.lock_timeout)


def _add_lost(out: CampaignOutcome, store: ExperienceStore, spans: Sequence[range], before: int) -> None:
    """Runs stored by a Ray attempt that died before returning its chunk (its retry
    skipped them as complete): read back from the store into the summary, so that it
    counts every run this execution stored. ``before``: the campaign's done count when
    this execution began; nothing is read unless some run is unaccounted for."""
    from itertools import chain, islice

    cid = out.campaign.id
    if store.campaign(cid).done <= before + out.executed:
        return
    it = chain.from_iterable(spans)
    while batch := list(islice(it, 500)):
        lost = sorted(store.campaign_complete(cid, batch) - out.stored)
        if lost:
            out.add_read(store.campaign_run_lines(cid, lost))


def _counting(first: CampaignRow, on_progress: Callable[[CampaignRow], None] | None) -> Callable[[Any], None] | None:
    """An ``on_run`` callback for runs made in this process: the campaign's counts,
    advanced by each run as it is stored (no store is opened for them)."""
    if on_progress is None:
        return None
    from roll_cli.core.enums import RunStatus

    state = {"done": first.done, "failed": first.failed}

    def on_run(result: Any) -> None:
        state["done"] += 1
        if result.summary.status in (RunStatus.FAILED, RunStatus.ERROR):
            state["failed"] += 1
        on_progress(replace(first, done=state["done"], failed=state["failed"], running=0))

    return on_run


def _run_parallel(params: CampaignParams, url: str, cid: int, spans: Sequence[range], fan: Fanout,
                  out: CampaignOutcome, store: ExperienceStore,
                  on_progress: Callable[[CampaignRow], None] | None) -> None:
    """The campaign's chunks on the pool or on Ray (:class:`Fanout`), made as they are
    taken; progress read from the store. On Ray, a chunk whose every attempt died leaves
    indices behind: one more pass over them once every chunk is done."""
    from itertools import chain

    passes = {"rest": fan.ray is not None}

    def calls(spans: Sequence[range]) -> Iterator[tuple[Any, ...]]:
        for c in chunks_of(chain.from_iterable(spans), fan.jobs, span_count(spans)):
            yield (params, url, cid, c)

    def more() -> Iterable[tuple[Any, ...]]:
        if not passes.pop("rest", False):
            return ()
        return calls(store.campaign_missing(cid))

    fan.run(run_chunk, calls(spans), on_result=lambda _k, r: out.add(r),
            on_poll=None if on_progress is None else lambda: on_progress(store.campaign(cid)), more=more)


def check_executor(executor: str, jobs: int) -> Any:
    """The one check of ``--executor`` and ``--jobs`` (``roll collect``, ``roll evaluate``,
    ``roll experiment figure7``): ``ray`` (the module) for ``--executor ray``, else
    ``None``; a one-line :class:`RollError` for anything else, before any work."""
    if executor not in EXECUTORS:
        raise RollError(f"--executor must be one of {', '.join(EXECUTORS)}, not {executor!r}")
    if jobs < 1:
        raise RollError("--jobs must be at least 1")
    return import_ray() if executor == "ray" else None


def check_shared_store(url: str) -> None:
    """Workers in other processes open the store themselves: an in-memory SQLite store
    (each open is a new database) is refused."""
    from roll_cli.store.engine import parse_target

    target = parse_target(url)
    if target.backend == "sqlite" and target.path is None:
        raise RollError("an in-memory store cannot be shared with workers (each open is a new database): "
                        "use a file or PostgreSQL store")


#: Modules the local pool's forkserver imports once, before it forks a worker.
PRELOAD = ("roll_cli.stages.campaign", "roll_cli.stages.run", "roll_cli.automata", "roll_cli.plan",
           "roll_cli.store")


class Fanout:
    """roll's one way of running tasks in parallel: ``local``, a ``forkserver`` process
    pool on this machine (roll preloaded, D104); ``ray``, Ray tasks on the cluster at
    ``address`` / ``RAY_ADDRESS`` or on a local one started here (:func:`connect_ray`).

    A context manager: entering connects to Ray (or does nothing for the pool, which is
    made by the first :meth:`run`); leaving shuts down what it started. Campaigns
    (:func:`run_campaign`), ``roll evaluate --runs`` and ``roll experiment figure7`` use
    it, so each task is a plain function of plain (picklable) arguments.

    While on Ray, stdout is stderr: Ray prints its notices (a worker died, ...) on the
    driver's stdout from its own threads, and ``--json`` output must stay JSON.
    """

    def __init__(self, executor: str, jobs: int, address: str | None = None, *, backend: str = "sqlite",
                 preload: Sequence[str] = ()) -> None:
        self.ray = check_executor(executor, jobs)
        self.jobs = jobs
        self.address = address
        self.backend = backend
        self.preload = (*PRELOAD, *preload)
        self._started = False
        self._stack: Any = None
        self._pool: Any = None

    def __enter__(self) -> Fanout:
        import contextlib
        import sys

        self._stack = contextlib.ExitStack()
        if self.ray is not None:
            self._stack.enter_context(contextlib.redirect_stdout(sys.stderr))
            try:
                self._started = connect_ray(self.ray, self.address, self.jobs, self.backend)
            except BaseException:
                self._stack.close()
                raise
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            if self._pool is not None:
                self._pool.shutdown()
            if self._started:
                self.ray.shutdown()
        finally:
            self._stack.close()

    def queue(self) -> Any:
        """A queue that tasks may ``put`` to and the driver drains (:meth:`drain`): a Ray
        queue (an actor) on Ray; ``None`` for the pool (tasks get no queue there)."""
        if self.ray is None:
            return None
        from ray.util.queue import Queue

        return Queue()

    def drain(self, queue: Any) -> list[Any]:
        """What tasks put to a :meth:`queue` since the last drain."""
        if queue is None:
            return []
        n = queue.qsize()
        return list(queue.get_nowait_batch(n)) if n else []

    def run(self, task: Callable[..., Any], calls: Iterable[tuple[Any, ...]], *,
            on_result: Callable[[int, Any], None], on_poll: Callable[[], None] | None = None,
            more: Callable[[], Iterable[tuple[Any, ...]]] | None = None, retries: int = 3,
            cpus: int = 1) -> None:
        """Run ``task(*call)`` for every call, at most ``jobs`` CPUs' worth at a time
        (a task takes ``cpus``: on Ray it reserves them, and ``jobs // cpus`` tasks are in
        flight; the pool runs ``jobs // cpus`` processes). Calls are taken from ``calls``
        only as a slot frees (none is queued that could not be recalled), so ``calls``
        may be made lazily. ``on_result(k, result)`` as call ``k`` finishes (in any
        order), ``on_poll`` about every :data:`POLL` seconds. Once every call is done,
        ``more()`` may give further calls (numbered on). On Ray a task whose worker died
        is retried ``retries`` times. On any exception (Ctrl-C too), no further call is
        started and the running ones are stopped (the pool's worker processes are
        terminated and waited for), then it is raised."""
        slots = max(1, self.jobs // cpus)
        if self.ray is not None:
            self._run_ray(task, calls, on_result, on_poll, more, retries, slots, cpus)
        else:
            self._run_pool(task, calls, on_result, on_poll, more, slots)

    @staticmethod
    def _feed(calls: Iterable[tuple[Any, ...]],
              more: Callable[[], Iterable[tuple[Any, ...]]] | None) -> Callable[[bool], tuple[Any, ...] | None]:
        """The next call, or ``None``: ``next(idle)`` with ``idle`` true once nothing is
        in flight (only then may ``more()`` give further calls)."""
        state = {"it": iter(calls)}

        def next_call(idle: bool) -> tuple[Any, ...] | None:
            while True:
                c = next(state["it"], None)
                if c is not None or not idle or more is None:
                    return c
                extra = iter(more())
                c = next(extra, None)
                if c is None:
                    return None
                state["it"] = extra
                return c

        return next_call

    def _run_pool(self, task: Callable[..., Any], calls: Iterable[tuple[Any, ...]],
                  on_result: Callable[[int, Any], None], on_poll: Callable[[], None] | None,
                  more: Callable[[], Iterable[tuple[Any, ...]]] | None, slots: int) -> None:
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

        if self._pool is None:
            ctx = multiprocessing.get_context("forkserver")  # workers fork from a server that imported roll once
            ctx.set_forkserver_preload(list(self.preload))
            self._pool = ProcessPoolExecutor(max_workers=slots, mp_context=ctx)
        pool = self._pool
        next_call = self._feed(calls, more)
        futs: dict[Future[Any], int] = {}
        n = 0
        try:
            while True:
                while len(futs) < slots:  # at most one task per worker: nothing queued behind them
                    c = next_call(not futs)
                    if c is None:
                        break
                    futs[pool.submit(task, *c)] = n
                    n += 1
                if not futs:
                    break
                done, _ = wait(futs, timeout=POLL, return_when=FIRST_COMPLETED)
                for f in done:
                    on_result(futs.pop(f), f.result())
                if on_poll is not None:
                    on_poll()
        except BaseException:
            self._pool = None
            _stop_pool(pool, futs)
            raise

    def _run_ray(self, task: Callable[..., Any], calls: Iterable[tuple[Any, ...]],
                 on_result: Callable[[int, Any], None], on_poll: Callable[[], None] | None,
                 more: Callable[[], Iterable[tuple[Any, ...]]] | None, retries: int, slots: int,
                 cpus: int) -> None:
        ray = self.ray
        remote = ray.remote(max_retries=retries, num_cpus=cpus)(task)
        next_call = self._feed(calls, more)
        n = 0
        pending: dict[Any, int] = {}
        try:
            while True:
                while len(pending) < slots:  # at most `jobs` CPUs' worth in flight
                    c = next_call(not pending)
                    if c is None:
                        break
                    pending[remote.remote(*c)] = n
                    n += 1
                if not pending:
                    break
                done, _ = ray.wait(list(pending), num_returns=1, timeout=POLL)
                for ref in done:
                    on_result(pending.pop(ref), ray.get(ref))
                if on_poll is not None:
                    on_poll()
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise


#: How long a terminated pool worker is given to exit before it is killed (seconds).
STOP_GRACE = 5.0


def _stop_pool(pool: Any, futs: Iterable[Any]) -> None:
    """Stop a process pool now: its tasks not started are cancelled, its worker
    processes (running tasks) terminated, and waited for, so that none commits a run
    after this returns. The processes are taken before ``shutdown()``, which drops the
    pool's table of them."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for f in futs:
        f.cancel()
    for p in procs:
        if p.is_alive():
            p.terminate()  # SIGTERM: a run's open transaction is never committed
    end = time.monotonic() + STOP_GRACE
    for p in procs:
        p.join(max(0.0, end - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(STOP_GRACE)
    pool.shutdown(wait=False, cancel_futures=True)


def connect_ray(ray: Any, address: str | None, jobs: int, backend: str) -> bool:
    """Connect to the cluster at ``address`` / ``RAY_ADDRESS``, or start a local one
    with ``jobs`` CPUs and its folders under :func:`ray_folder`; whether this call
    connected (and so disconnects). A SQLite store with a cluster that has a node on
    another host (an alive node whose address is not one of this machine's,
    :func:`local_addresses`) is refused: its workers would open a file of that name on
    their own file system."""
    address = address or os.environ.get("RAY_ADDRESS") or None
    if ray.is_initialized():
        started = False
    elif address:
        ray.init(address=address, logging_level="ERROR", log_to_driver=False)
        started = True
    else:
        ray.init(num_cpus=jobs, include_dashboard=False, _temp_dir=str(ray_folder()), logging_level="ERROR",
                 log_to_driver=False)
        started = True
    if backend == "sqlite":
        here = local_addresses(ray)
        elsewhere = sorted({str(n.get("NodeManagerAddress")) for n in ray.nodes()
                            if n.get("Alive") and str(n.get("NodeManagerAddress")) not in here})
        if elsewhere:
            if started:
                ray.shutdown()
            raise RollError(f"a SQLite store cannot be written by Ray workers on another host "
                            f"({', '.join(elsewhere)}; the file is on this machine only): use a PostgreSQL store")
    return started


def local_addresses(ray: Any = None) -> set[str]:
    """This machine's IP addresses: loopback, those its host name resolves to, every
    interface's IPv4 address (Linux), and the one Ray gives its local node. By hand:
    the standard library has no list of interfaces' addresses, and psutil is not a
    dependency of roll's."""
    import socket

    out = {"127.0.0.1", "::1", "localhost"}
    for name in {socket.gethostname(), socket.getfqdn()}:
        try:
            out.update(str(a[4][0]) for a in socket.getaddrinfo(name, None))
        except OSError:
            pass
    try:
        import fcntl
        import struct

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            for _, ifname in socket.if_nameindex():
                try:
                    packed = fcntl.ioctl(sock.fileno(), 0x8915,  # SIOCGIFADDR
                                         struct.pack("256s", ifname.encode()[:15]))
                except OSError:
                    continue
                out.add(socket.inet_ntoa(packed[20:24]))
    except (ImportError, OSError):
        pass
    if ray is not None:
        try:
            out.add(str(ray.util.get_node_ip_address()))
        except Exception:  # noqa: BLE001 (an older Ray: the other addresses stand)
            pass
    return out


def wait_until(pred: Callable[[], bool], timeout: float, step: float = 0.05) -> bool:
    """Poll ``pred`` until it holds or ``timeout`` seconds pass (tests and benchmarks)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return pred()
