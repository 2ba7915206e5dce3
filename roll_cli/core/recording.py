"""Recording versus writing: the split of OpenTelemetry's ``SpanProcessor`` and ``SpanExporter``.

A :class:`Recorder` is a plan listener that *records*: while a run executes it turns the
interpreter's events into :class:`~roll_cli.core.records.Experience` records (the
experience automata, the built-in robot path, ``--record-all``). It never writes
anything. After the run, the stage hands what every recorder recorded to one
:class:`ExperienceSink`, which *writes* it: the store's sink commits the run's task tree,
its experiences and its status in one transaction. Neither knows the other; the stage
wires them.

Both are protocols, so a third party's recorder (or a sink that writes elsewhere) needs
no base class from roll.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from datetime import datetime
from typing import Protocol, runtime_checkable

from roll_cli.core.records import Experience, RunInfo, RunSummary


@runtime_checkable
class Recorder(Protocol):
    """A plan listener that records experiences of one run at a time.

    Override points: all three methods. A recorder must not write anywhere; it keeps
    what it recorded until :meth:`reset`.
    """

    def reset(self) -> None:
        """Forget the previous run: ready for the next."""
        ...

    def experiences(self) -> Sequence[Experience]:
        """What the last (or current) run recorded, in begin order. Keys are unique
        within this recorder; the stage shifts them to be unique within the run."""
        ...

    def error_lines(self) -> tuple[str, ...]:
        """One line per distinct failure while recording the last run (a datum whose
        expression failed, ...), with how often it happened; empty when none."""
        ...


@runtime_checkable
class ExperienceSink(Protocol):
    """Where finished runs go: the store (:class:`roll_cli.stages.session.StoreSink`).

    Override points: all three methods. The stage calls :meth:`register_specs` once,
    after every check and before the first run, then :meth:`begin` and :meth:`finish`
    once per run.
    """

    def register_specs(self, specs: Sequence[tuple[str, str, str, str]]) -> Mapping[str, int]:
        """The (kind, name, content hash, text) of the specs behind the recorders are
        registered with the runs to come. Returns content hash -> spec id, passed back
        to :meth:`finish`."""
        ...

    def begin(self, info: RunInfo, started: datetime) -> int:
        """A run begins: made visible as running (a kill leaves it incomplete). Returns
        the run's id."""
        ...

    def finish(self, run_id: int, summary: RunSummary, experiences: Sequence[Experience],
               spec_ids: Mapping[str, int], ended: datetime) -> None:
        """A run ended: its task tree, experiences and status, written at once."""
        ...
