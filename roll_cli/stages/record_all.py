"""``roll run --record-all``: the XAVIER approach, for comparison.

Logs every fluent at every control tick into the same store, as one experience of a
built-in pseudo-automaton ``record-all`` whose interval data are all fluents. It is the
baseline against which the benchmarks weigh what context-specific automata store for the
same learning problem (the paper's argument in its related-work section).
"""

from __future__ import annotations

import hashlib
import json

from roll_cli.core.enums import DataEvent, TaskStatus
from roll_cli.core.records import Datum, Experience, RunInfo, Tick
from roll_cli.plan.listener import PlanListener

RECORD_ALL = "record-all"
RECORD_ALL_TEXT = json.dumps({"builtin": RECORD_ALL, "records": "every fluent at every control tick"})
RECORD_ALL_HASH = hashlib.sha256(RECORD_ALL_TEXT.encode()).hexdigest()
#: The built-in spec's (kind, name, content hash, text), registered with its runs.
SPEC_ROW = ("builtin", RECORD_ALL, RECORD_ALL_HASH, RECORD_ALL_TEXT)


class RecordAllListener(PlanListener):
    """Samples every fluent at every tick; one Experience per run. A
    :class:`~roll_cli.core.recording.Recorder`: it records, the stage's sink writes."""

    def __init__(self) -> None:
        self._data: list[Datum] = []
        self._names: tuple[str, ...] = ()
        self._t_end = 0.0

    def reset(self) -> None:
        """Forget the previous run."""
        self._data = []
        self._t_end = 0.0

    def on_run_begin(self, run: RunInfo) -> None:
        """Start a new trace."""
        self.reset()

    def on_tick(self, event: Tick) -> None:
        """Record all fluents."""
        if not self._names:
            self._names = tuple(sorted(event.fluents.fluent_names()))
        seq = event.index
        t = event.time
        append = self._data.append
        for name in self._names:
            append(Datum(name, DataEvent.INTERVAL, t, event.fluents.fluent(name), seq))
        self._t_end = t

    def experiences(self) -> list[Experience]:
        """The run's single trace experience."""
        return [Experience(key=1, automaton=RECORD_ALL, spec_hash=RECORD_ALL_HASH, parent_key=None, occurrence=0,
                           task_id=1, t_begin=0.0, t_end=self._t_end, outcome=TaskStatus.SUCCEEDED,
                           data=tuple(self._data))]

    def error_lines(self) -> tuple[str, ...]:
        """Always empty: sampling has no per-datum failures (a fluent that raises detaches
        the listener, and the interpreter reports that with the run)."""
        return ()
