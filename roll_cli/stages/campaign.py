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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.core.errors import RollError, StoreError
from roll_cli.core.records import Experience, RunInfo, RunSummary
from roll_cli.stages.session import SpecRow

if TYPE_CHECKING:
    from roll_cli.stages.run import CollectResult
    from roll_cli.store import ExperienceStore
    from roll_cli.store.campaigns import CampaignRow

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

    def to_json(self) -> dict[str, Any]:
        """The campaign's stored parameters."""
        return {"specs": list(self.specs), "plan_file": self.plan_file, "plan": self.plan_name,
                "world": self.world, "args": self.args, "seed": self.seed, "runs": self.runs,
                "learned": list(self.learned), "trace": self.trace}

    @classmethod
    def of(cls, row: CampaignRow, lock_timeout: float | None = None) -> CampaignParams:
        """The parameters of a stored campaign (for ``--resume``)."""
        p = row.parameters
        return cls(specs=tuple(p.get("specs") or ()), plan_file=str(p["plan_file"]), plan_name=p.get("plan"),
                   world=p.get("world"), args=dict(p.get("args") or {}), seed=row.seed, runs=row.runs,
                   learned=tuple(p.get("learned") or ()), trace=bool(p.get("trace", True)),
                   lock_timeout=lock_timeout)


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
        missing = set(store.campaign_missing(campaign_id))
    todo = [i for i in indices if i in missing]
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


def chunks_of(indices: Sequence[int], jobs: int) -> list[list[int]]:
    """Indices in chunks for ``jobs`` workers: about two chunks per worker (for balance)
    but at least :data:`MIN_CHUNK` runs each (or one chunk per worker), each a worker's
    long-lived task (its first run pays the start-up)."""
    if not indices:
        return []
    n = len(indices)
    size = max(1, -(-n // (2 * jobs)), min(-(-n // jobs), MIN_CHUNK))
    return [list(indices[k:k + size]) for k in range(0, len(indices), size)]


def ray_temp_dir() -> Path:
    """Where a local Ray cluster started by roll keeps its folders:
    ``$ROLL_RAY_TMPDIR``, else ``$TMPDIR/roll-ray-<uid>`` (short: Ray's socket paths
    must fit in 107 bytes)."""
    env = os.environ.get("ROLL_RAY_TMPDIR")
    if env:
        return Path(env)
    import tempfile

    return Path(tempfile.gettempdir()) / f"roll-ray-{os.getuid()}"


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

    def add(self, r: ChunkResult) -> None:
        """Fold in one chunk."""
        self.executed += len(r.stored)
        if self.result is None:
            self.result = r.result
        else:
            self.result.merge(r.result)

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


def prepare(params: CampaignParams, store_url: str, resume: int | None) -> tuple[int, list[int]]:
    """Check everything (as ``roll collect`` does before its first run; nothing is run)
    and create the campaign, or read the one to resume: (id, indices to run)."""
    from roll_cli.stages.run import collect
    from roll_cli.store import open_store

    collect(params.specs, params.plan_file, store_url, plan_name=params.plan_name, seeds=[], world_file=params.world,
            args=params.args, learned_specs=params.learned, trace=params.trace, lock_timeout=params.lock_timeout)
    with open_store(store_url, lock_timeout=params.lock_timeout) as store:
        if resume is not None:
            return resume, store.campaign_missing(resume)
        cid = store.create_campaign(params.seed, params.runs, params.to_json())
    return cid, list(range(params.runs))


def campaign_params(store_url: str, campaign_id: int, lock_timeout: float | None) -> CampaignParams:
    """The stored parameters of a campaign to resume (``RollError`` if there is none)."""
    from roll_cli.store import open_store

    with open_store(store_url, readonly=True, lock_timeout=lock_timeout) as store:
        try:
            row = store.campaign(campaign_id)
        except StoreError as exc:
            raise RollError(str(exc)) from None
    return CampaignParams.of(row, lock_timeout)


def run_campaign(params: CampaignParams, store_url: str, *, jobs: int = 1, executor: str = "local",
                 ray_address: str | None = None, resume: int | None = None,
                 on_progress: Callable[[CampaignRow], None] | None = None,
                 on_start: Callable[[int, int], None] | None = None) -> CampaignOutcome:
    """Run a campaign (or the rest of one, ``resume``), with ``jobs`` workers.

    ``on_start(campaign_id, n)`` is called once everything is checked, with the number of
    runs to do; ``on_progress`` with the campaign's counts as they change.

    Raises:
        Interrupted: on Ctrl-C, once pending work is cancelled.
    """
    from concurrent.futures.process import BrokenProcessPool

    from roll_cli.store import open_store

    check_executor(executor, jobs)
    from roll_cli.store.engine import parse_target

    url = worker_url(store_url)
    parallel = executor == "ray" or jobs > 1
    target = parse_target(url)
    if target.backend == "sqlite" and target.path is None:
        raise RollError("an in-memory store cannot hold a campaign (each open is a new database): "
                        "use a file or PostgreSQL store")
    cid, todo = prepare(params, url, resume)
    if on_start is not None:
        on_start(cid, len(todo))
    with open_store(url, readonly=True, lock_timeout=params.lock_timeout) as store:
        out = CampaignOutcome(campaign=store.campaign(cid))
    if not todo:
        return out
    try:
        if not parallel:
            # In this process, no other handle on the store stays open while its runs are
            # written: opening a SQLite store reads the file's header through a descriptor of
            # its own, and closing any descriptor of a file drops all of this process's
            # POSIX locks on it, SQLite's included (another process could then checkpoint
            # under our feet: "database disk image is malformed", found by the
            # four-collector test). Progress is counted from the runs themselves.
            out.add(run_chunk(params, url, cid, todo, on_run=_counting(out.campaign, on_progress)))
        else:
            with open_store(url, readonly=True, lock_timeout=params.lock_timeout) as store:
                _run_parallel(params, url, cid, todo, jobs, executor, ray_address, out, store, on_progress)
    except KeyboardInterrupt:
        raise Interrupted(cid) from None
    except BrokenProcessPool:
        raise Interrupted(cid, "a worker process died") from None
    with open_store(url, readonly=True, lock_timeout=params.lock_timeout) as store:
        out.campaign = store.campaign(cid)
    return out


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


def _run_parallel(params: CampaignParams, url: str, cid: int, todo: list[int], jobs: int, executor: str,
                  address: str | None, out: CampaignOutcome, store: ExperienceStore,
                  on_progress: Callable[[CampaignRow], None] | None) -> None:
    """The campaign's chunks on the pool or on Ray (:class:`Fanout`); progress read from
    the store. On Ray, a chunk whose every attempt died leaves indices behind: one more
    pass over them once every chunk is done."""
    passes = {"rest": executor == "ray"}

    def more() -> list[tuple[Any, ...]]:
        if not passes.pop("rest", False):
            return []
        rest = store.campaign_missing(cid)
        return [(params, url, cid, rest)] if rest else []

    with Fanout(executor, jobs, address, backend=store.backend) as fan:
        fan.run(run_chunk, [(params, url, cid, c) for c in chunks_of(todo, jobs)],
                on_result=lambda _k, r: out.add(r),
                on_poll=None if on_progress is None else lambda: on_progress(store.campaign(cid)),
                more=more)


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

    def run(self, task: Callable[..., Any], calls: Sequence[tuple[Any, ...]], *,
            on_result: Callable[[int, Any], None], on_poll: Callable[[], None] | None = None,
            more: Callable[[], Sequence[tuple[Any, ...]]] | None = None, retries: int = 3,
            cpus: int = 1) -> None:
        """Run ``task(*call)`` for every call, at most ``jobs`` CPUs' worth at a time
        (a task takes ``cpus``: on Ray it reserves them, and ``jobs // cpus`` tasks are in
        flight; the pool runs ``jobs // cpus`` processes);
        ``on_result(k, result)`` as call ``k`` finishes (in any order), ``on_poll`` about
        every :data:`POLL` seconds. Once every call is done, ``more()`` may give further
        calls (numbered on). On Ray a task whose worker died is retried ``retries``
        times. On any exception (Ctrl-C too), pending tasks are cancelled and running
        ones stopped, then it is raised."""
        slots = max(1, self.jobs // cpus)
        if self.ray is not None:
            self._run_ray(task, calls, on_result, on_poll, more, retries, slots, cpus)
        else:
            self._run_pool(task, calls, on_result, on_poll, more, slots)

    def _run_pool(self, task: Callable[..., Any], calls: Sequence[tuple[Any, ...]],
                  on_result: Callable[[int, Any], None], on_poll: Callable[[], None] | None,
                  more: Callable[[], Sequence[tuple[Any, ...]]] | None, slots: int) -> None:
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        if self._pool is None:
            ctx = multiprocessing.get_context("forkserver")  # workers fork from a server that imported roll once
            ctx.set_forkserver_preload(list(self.preload))
            self._pool = ProcessPoolExecutor(max_workers=slots, mp_context=ctx)
        pool = self._pool
        try:
            batch, n = list(calls), 0
            while batch:
                futs = {pool.submit(task, *c): n + k for k, c in enumerate(batch)}
                n += len(batch)
                pending = set(futs)
                while pending:
                    done, pending = wait(pending, timeout=POLL, return_when=FIRST_COMPLETED)
                    for f in done:
                        on_result(futs[f], f.result())
                    if on_poll is not None:
                        on_poll()
                batch = list(more()) if more is not None else []
        except BaseException:
            self._pool = None
            pool.shutdown(wait=False, cancel_futures=True)
            for p in list((getattr(pool, "_processes", None) or {}).values()):  # running tasks too
                p.terminate()
            raise

    def _run_ray(self, task: Callable[..., Any], calls: Sequence[tuple[Any, ...]],
                 on_result: Callable[[int, Any], None], on_poll: Callable[[], None] | None,
                 more: Callable[[], Sequence[tuple[Any, ...]]] | None, retries: int, slots: int,
                 cpus: int) -> None:
        ray = self.ray
        remote = ray.remote(max_retries=retries, num_cpus=cpus)(task)
        queue = list(enumerate(calls))
        n = len(queue)
        pending: dict[Any, int] = {}
        try:
            while True:
                while queue and len(pending) < slots:  # at most `jobs` CPUs' worth in flight
                    k, c = queue.pop(0)
                    pending[remote.remote(*c)] = k
                if not pending:
                    extra = list(more()) if more is not None else []
                    if not extra:
                        break
                    queue = list(enumerate(extra, start=n))
                    n += len(extra)
                    continue
                done, _ = ray.wait(list(pending), num_returns=1, timeout=POLL)
                for ref in done:
                    on_result(pending.pop(ref), ray.get(ref))
                if on_poll is not None:
                    on_poll()
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise

def connect_ray(ray: Any, address: str | None, jobs: int, backend: str) -> bool:
    """Connect to the cluster at ``address`` / ``RAY_ADDRESS``, or start a local one
    with ``jobs`` CPUs and its folders under :func:`ray_temp_dir`; whether this call
    connected (and so disconnects). A SQLite store with a cluster of several nodes is
    refused."""
    address = address or os.environ.get("RAY_ADDRESS") or None
    if ray.is_initialized():
        started = False
    elif address:
        ray.init(address=address, logging_level="ERROR", log_to_driver=False)
        started = True
    else:
        tmp = ray_temp_dir()
        tmp.mkdir(parents=True, exist_ok=True, mode=0o700)
        ray.init(num_cpus=jobs, include_dashboard=False, _temp_dir=str(tmp), logging_level="ERROR",
                 log_to_driver=False)
        started = True
    if backend == "sqlite":
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        if len(nodes) > 1:
            if started:
                ray.shutdown()
            raise RollError(f"a SQLite store cannot be written by a Ray cluster of {len(nodes)} nodes "
                             "(the file is on this machine only): use a PostgreSQL store")
    return started


def wait_until(pred: Callable[[], bool], timeout: float, step: float = 0.05) -> bool:
    """Poll ``pred`` until it holds or ``timeout`` seconds pass (tests and benchmarks)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return pred()
