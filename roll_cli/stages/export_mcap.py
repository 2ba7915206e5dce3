"""``roll store export --run ID -f mcap``: one stored run as an MCAP file to open in Foxglove.

Every message is JSON (message encoding ``json``) on a channel whose schema is a JSON Schema
(schema encoding ``jsonschema``), stamped with the simulated time it happened at (seconds of
simulated time as nanoseconds; log time and publish time are the same). The channels:

* ``/robot/pose`` (``foxglove.PoseInFrame``, frame ``world``): the robot's pose at every
  control tick when the run was recorded with ``--record-all`` (its ``robot`` fluent), else
  the stored ``robot-path`` trace (2 Hz); no channel for a run with neither.
* ``/tasks`` (``foxglove.Log``): each task's begin and end, with its path (the task tree).
* ``/activations/<automaton>`` (``roll.Activation``): each activation's begin and end, an
  automaton per channel (one lane each in Foxglove's State Transitions panel).
* ``/data/<automaton>/<datum>`` (``roll.Datum``): every value an automaton recorded, by name
  (the built-in ``robot-path`` trace is ``/robot/pose`` instead).
* ``/fluents/<fluent>`` (``roll.Fluent``), with ``all_fluents``: every fluent at every tick of
  a ``--record-all`` run.

The run itself is the file's metadata record ``roll.run``. The Foxglove schemas are copies of
their required fields (``foxglove.Log``, ``foxglove.PoseInFrame``), written here as JSON
Schema, so Foxglove's panels recognise the channels by schema name; no Foxglove package is
needed to write or read the file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from roll_cli.core.enums import DataEvent, TaskStatus
from roll_cli.core.errors import RollError, StoreError
from roll_cli.core.geometry import Pose
from roll_cli.core.outputs import OutputError, OutputPolicy
from roll_cli.core.values import ValueKind, strict_json
from roll_cli.stages.record_all import RECORD_ALL

if TYPE_CHECKING:
    from roll_cli.core.records import Datum, TaskRecord
    from roll_cli.store import ExperienceStore, RunRow
    from roll_cli.store.rows import StoredExperience

#: The built-in automaton of the driven-path trace (``roll_cli/stages/builtin/robot_path.yaml``).
ROBOT_PATH = "robot-path"
#: The fluent holding the robot's pose.
ROBOT_FLUENT = "robot"
#: The frame every pose is in: the world's floor plan.
FRAME = "world"
#: The MCAP writer's ``library`` field starts with this; ``--force`` replaces only such files.
LIBRARY = "roll"

POSE_TOPIC = "/robot/pose"
TASKS_TOPIC = "/tasks"


# -- the schemas ----------------------------------------------------------------------------

_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
         "required": ["sec", "nsec"]}
_VEC3 = {"title": "foxglove.Vector3", "type": "object",
         "properties": {k: {"type": "number"} for k in ("x", "y", "z")}, "required": ["x", "y", "z"]}
_QUAT = {"title": "foxglove.Quaternion", "type": "object",
         "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")}, "required": ["x", "y", "z", "w"]}

#: foxglove.PoseInFrame (https://docs.foxglove.dev/docs/visualization/message-schemas/pose-in-frame).
POSE_IN_FRAME: dict[str, Any] = {
    "title": "foxglove.PoseInFrame", "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of pose"},
        "frame_id": {"type": "string", "description": "Frame of reference for pose position and orientation"},
        "pose": {"title": "foxglove.Pose", "type": "object", "description": "Pose in 3D space",
                 "properties": {"position": _VEC3, "orientation": _QUAT}, "required": ["position", "orientation"]},
    },
    "required": ["timestamp", "frame_id", "pose"],
}

#: foxglove.LogLevel values.
LOG_INFO, LOG_WARNING, LOG_ERROR = 2, 3, 4
#: foxglove.Log (https://docs.foxglove.dev/docs/visualization/message-schemas/log).
LOG: dict[str, Any] = {
    "title": "foxglove.Log", "description": "A log message", "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of log message"},
        "level": {"title": "foxglove.LogLevel", "description": "Log level",
                  "oneOf": [{"title": t, "const": i} for i, t in
                            enumerate(("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name (here: the task's path)"},
        "file": {"type": "string", "description": "Filename (here: the plan file)"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file (0: not known)"},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}

_TIME_S = {"type": "number", "description": "simulated seconds"}
_OPT_TIME_S = {"type": ["number", "null"], "description": "simulated seconds (null: cut off)"}
ACTIVATION: dict[str, Any] = {
    "title": "roll.Activation", "description": "One activation of an experience automaton, at its begin or end",
    "type": "object",
    "properties": {
        "automaton": {"type": "string"}, "experience_id": {"type": "integer"},
        "parent_id": {"type": ["integer", "null"]}, "occurrence": {"type": "integer"},
        "task_id": {"type": ["integer", "null"]}, "task_path": {"type": ["string", "null"]},
        "event": {"enum": ["begin", "end"]}, "active": {"type": "boolean"},
        "t_begin": _TIME_S, "t_end": _OPT_TIME_S, "duration": _OPT_TIME_S,
        "outcome": {"enum": [str(s) for s in TaskStatus]}, "failure_class": {"type": ["string", "null"]},
    },
    "required": ["automaton", "experience_id", "event", "active", "t_begin", "outcome"],
}

#: The JSON Schema of a stored value of each kind (:class:`roll_cli.core.values.ValueKind`):
#: non-finite numbers are the strings "inf", "-inf", "nan" (:func:`roll_cli.core.values.strict_json`).
_NUMBER = {"anyOf": [{"type": "number"}, {"enum": ["inf", "-inf", "nan"]}]}
_VALUE_SCHEMA: dict[str, dict[str, Any]] = {
    ValueKind.NULL: {"type": "null"},
    ValueKind.BOOL: {"type": "boolean"},
    ValueKind.NUM: _NUMBER,
    ValueKind.STR: {"type": "string"},
    ValueKind.POSE: {"type": "object", "title": "roll.Pose", "properties": {k: _NUMBER for k in ("x", "y", "z", "yaw")},
                     "required": ["x", "y", "z", "yaw"]},
    ValueKind.JSON: {},
}


def _value_schema(kinds: Iterable[str]) -> dict[str, Any]:
    ks = sorted(set(kinds))
    if ValueKind.JSON in ks:
        return {}
    if len(ks) == 1:
        return _VALUE_SCHEMA[ks[0]]
    return {"anyOf": [_VALUE_SCHEMA[k] for k in ks]}


def datum_schema(kinds: Iterable[str]) -> dict[str, Any]:
    """``roll.Datum``: one value an automaton recorded, its value typed by the stored kinds."""
    return {"title": "roll.Datum", "description": "One value an experience automaton recorded", "type": "object",
            "properties": {"automaton": {"type": "string"}, "experience_id": {"type": "integer"},
                           "name": {"type": "string"}, "event": {"enum": [str(e) for e in DataEvent]},
                           "seq": {"type": ["integer", "null"]}, "t": _TIME_S, "value": _value_schema(kinds)},
            "required": ["automaton", "experience_id", "name", "event", "t", "value"]}


def fluent_schema(kinds: Iterable[str]) -> dict[str, Any]:
    """``roll.Fluent``: one fluent's value at one control tick (``--record-all``)."""
    return {"title": "roll.Fluent", "description": "A fluent's value at a control tick", "type": "object",
            "properties": {"name": {"type": "string"}, "tick": {"type": ["integer", "null"]}, "t": _TIME_S,
                           "value": _value_schema(kinds)},
            "required": ["name", "t", "value"]}


# -- what is exported -----------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class McapExport:
    """What ``roll store export -f mcap`` wrote: the file, the run, and each channel's message count."""

    out: Path
    run_id: int
    channels: dict[str, int]
    pose_source: str | None  # "record-all" (every tick), "robot-path" (the 2 Hz trace) or None
    start_ns: int | None
    end_ns: int | None

    @property
    def messages(self) -> int:
        """All messages written."""
        return sum(self.channels.values())

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"out": str(self.out), "run": self.run_id, "format": "mcap", "messages": self.messages,
                "channels": dict(self.channels), "pose_source": self.pose_source,
                "start_ns": self.start_ns, "end_ns": self.end_ns}


@dataclass(slots=True)
class _Channel:
    topic: str
    schema: dict[str, Any]
    metadata: dict[str, str] = field(default_factory=dict)


@dataclass(slots=True)
class _Messages:
    """The run's messages, gathered per channel, then written in time order."""

    channels: list[_Channel] = field(default_factory=list)
    # (log time ns, channel index, order of gathering, payload)
    items: list[tuple[int, int, int, dict[str, Any]]] = field(default_factory=list)
    _by_topic: dict[str, int] = field(default_factory=dict)

    def channel(self, topic: str, schema: dict[str, Any], **metadata: str) -> int:
        """The index of the channel of ``topic`` (registered the first time it is asked for)."""
        i = self._by_topic.get(topic)
        if i is None:
            i = self._by_topic[topic] = len(self.channels)
            self.channels.append(_Channel(topic, schema, dict(metadata)))
        return i

    def add(self, channel: int, t: float, payload: dict[str, Any], order: int | None = None) -> None:
        """A message at simulated time ``t``; ``order`` breaks ties within the channel
        (default: the order added)."""
        self.items.append((_ns(t), channel, len(self.items) if order is None else order, payload))


def _ns(t: float) -> int:
    """Simulated seconds as integer nanoseconds (MCAP's log and publish time)."""
    if not isinstance(t, int | float) or not math.isfinite(t) or t < 0:
        raise StoreError(f"not a simulated time: {t!r} (a stored time must be a finite number of seconds >= 0)")
    return round(t * 1e9)


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _pose_msg(t: float, p: Pose) -> dict[str, Any]:
    half = p.yaw / 2.0
    return {"timestamp": _stamp(_ns(t)), "frame_id": FRAME,
            "pose": {"position": {"x": p.x, "y": p.y, "z": p.z},
                     "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}}}


def _plain(v: Any) -> Any:
    """A read value as JSON data (a pose as ``{x, y, z, yaw}``; everything else is plain already)."""
    return v.to_json() if isinstance(v, Pose) else v


def _kind(v: Any) -> str:
    """The stored kind of a read value (:func:`roll_cli.core.values.encode_value`, without
    encoding it; a non-finite number is a number here: its schema allows the tags)."""
    if v is None:
        return ValueKind.NULL
    if isinstance(v, bool):
        return ValueKind.BOOL
    if isinstance(v, int | float):
        return ValueKind.NUM
    if isinstance(v, str):
        return ValueKind.STR
    if isinstance(v, Pose):
        return ValueKind.POSE
    return ValueKind.JSON


def gather(s: ExperienceStore, run: RunRow, *, all_fluents: bool = False) -> tuple[_Messages, str | None]:
    """Read one run's tasks, activations and data from the store as MCAP messages.

    Returns the messages and where the robot pose came from. Reads: the run's task tree
    and every activation of the run with its data, whatever spec version recorded it (one
    read, :meth:`~roll_cli.store.ExperienceStore.run_experiences`; see
    :func:`_run_experiences`).

    Raises:
        RollError: ``all_fluents`` for a run not recorded with ``--record-all``.
    """
    msgs = _Messages()
    tasks = s.tasks(run.id)
    paths = {t.id: t.path for t in tasks}
    _tasks(msgs, tasks, run.plan_file or "")
    exps = _run_experiences(s, run.id)
    record_all = [e for e in exps if e.automaton == RECORD_ALL]
    if all_fluents and not record_all:
        raise RollError(f"run {run.id} was not recorded with --record-all, so it has no fluents to export: "
                        "drop --all-fluents (or record with: roll run PLAN --record-all)")
    for e in exps:
        _activation(msgs, e, paths.get(e.task_id) if e.task_id is not None else None)
    pose_source: str | None = None
    if record_all:
        pose_source = RECORD_ALL
        _poses(msgs, (d for e in record_all for d in e.data if d.name == ROBOT_FLUENT), "record-all: every control tick")
        if all_fluents:
            _fluents(msgs, [d for e in record_all for d in e.data])
    trace = [d for e in exps if e.automaton == ROBOT_PATH for d in e.data if d.name == ROBOT_PATH]
    if pose_source is None and trace:
        pose_source = ROBOT_PATH
        _poses(msgs, trace, "robot-path trace (2 Hz)")
    _data(msgs, [e for e in exps if e.automaton not in (RECORD_ALL, ROBOT_PATH)])
    return msgs, pose_source


def _run_experiences(s: ExperienceStore, run_id: int) -> list[StoredExperience]:
    """Every activation of a run with its data, by id, whatever spec version recorded it
    (the run's version of an automaton need not be its newest, which ``experiences``
    reads by default)."""
    return s.run_experiences(run_id)


def _tasks(msgs: _Messages, tasks: list[TaskRecord], plan_file: str) -> None:
    """Each task's begin and end on ``/tasks``. Events at the same simulated time keep the
    tree's order: a task begins before its children and ends after them."""
    ch = msgs.channel(TASKS_TOPIC, LOG, source="tasks")
    for order, t, begin in _tree_events(tasks):
        what = (str(t.kind) if t.name == str(t.kind) else f"{t.kind} {t.name}") + (f" [{t.label}]" if t.label else "")
        if begin:
            msgs.add(ch, t.t_begin, {"timestamp": _stamp(_ns(t.t_begin)), "level": LOG_INFO,
                                     "message": f"begin {t.path} ({what})", "name": t.path, "file": plan_file,
                                     "line": 0}, order)
            continue
        assert t.t_end is not None
        level = {TaskStatus.FAILED: LOG_ERROR, TaskStatus.CANCELLED: LOG_WARNING}.get(t.status, LOG_INFO)
        why = " ".join(x for x in (t.failure_class, t.failure_message) if x)
        msgs.add(ch, t.t_end, {"timestamp": _stamp(_ns(t.t_end)), "level": level,
                               "message": f"end {t.path} ({what}): {t.status}" + (f": {why}" if why else ""),
                               "name": t.path, "file": plan_file, "line": 0}, order)


def _tree_events(tasks: list[TaskRecord]) -> Iterator[tuple[int, TaskRecord, bool]]:
    """(position, task, is_begin) in depth-first order of the task tree (children by id);
    a cut-off task (no end time) has no end event. Iterative: deep trees do not recurse."""
    kids: dict[int | None, list[TaskRecord]] = {}
    ids = {t.id for t in tasks}
    for t in tasks:  # a parent missing from the rows (never expected) makes its child a root
        kids.setdefault(t.parent_id if t.parent_id in ids else None, []).append(t)
    stack: list[tuple[TaskRecord, bool]] = [(t, True) for t in reversed(kids.get(None, []))]
    n = 0
    while stack:
        t, begin = stack.pop()
        yield n, t, begin
        n += 1
        if begin:
            if t.t_end is not None:
                stack.append((t, False))
            stack.extend((c, True) for c in reversed(kids.get(t.id, [])))


def _activation(msgs: _Messages, e: StoredExperience, task_path: str | None) -> None:
    ch = msgs.channel(f"/activations/{e.automaton}", ACTIVATION, automaton=e.automaton)
    body = {"automaton": e.automaton, "experience_id": e.id, "parent_id": e.parent_id, "occurrence": e.occurrence,
            "task_id": e.task_id, "task_path": task_path, "t_begin": e.t_begin, "t_end": e.t_end,
            "duration": e.duration, "outcome": str(e.outcome), "failure_class": e.failure_class}
    msgs.add(ch, e.t_begin, {**body, "event": "begin", "active": True})
    if e.t_end is not None:
        msgs.add(ch, e.t_end, {**body, "event": "end", "active": False})


def _poses(msgs: _Messages, data: Iterable[Datum], source: str) -> None:
    ch = msgs.channel(POSE_TOPIC, POSE_IN_FRAME, source=source, frame_id=FRAME)
    for d in data:
        if isinstance(d.value, Pose):
            msgs.add(ch, d.t, _pose_msg(d.t, d.value))


def _data(msgs: _Messages, exps: list[StoredExperience]) -> None:
    """A channel per automaton and datum name, its value's schema from the kinds stored under it."""
    kinds: dict[tuple[str, str], set[str]] = {}
    for e in exps:
        for d in e.data:
            kinds.setdefault((e.automaton, d.name), set()).add(_kind(d.value))
    chans = {k: msgs.channel(f"/data/{k[0]}/{k[1]}", datum_schema(ks), automaton=k[0], datum=k[1],
                             kinds=",".join(sorted(ks)))
             for k, ks in kinds.items()}
    for e in exps:
        for d in e.data:
            msgs.add(chans[(e.automaton, d.name)], d.t,
                     {"automaton": e.automaton, "experience_id": e.id, "name": d.name, "event": str(d.event),
                      "seq": d.seq, "t": d.t, "value": _plain(d.value)})


def _fluents(msgs: _Messages, data: list[Datum]) -> None:
    """A channel per fluent of a ``--record-all`` run."""
    kinds: dict[str, set[str]] = {}
    for d in data:
        kinds.setdefault(d.name, set()).add(_kind(d.value))
    chans = {n: msgs.channel(f"/fluents/{n}", fluent_schema(ks), fluent=n, kinds=",".join(sorted(ks)))
             for n, ks in kinds.items()}
    for d in data:
        msgs.add(chans[d.name], d.t, {"name": d.name, "tick": d.seq, "t": d.t, "value": _plain(d.value)})


# -- writing --------------------------------------------------------------------------------

def write_mcap(stream: IO[bytes], msgs: _Messages, run: RunRow, *, pose_source: str | None,
               library: str) -> dict[str, int]:
    """Write the gathered messages in log-time order (ties: channel, then the order read)
    and the run's metadata; returns the number of messages per topic."""
    from mcap.writer import Writer

    writer = Writer(stream)
    writer.start(profile="", library=library)
    schema_ids: dict[str, int] = {}
    channel_ids: list[int] = []
    for c in msgs.channels:
        text = json.dumps(c.schema, sort_keys=True)
        sid = schema_ids.get(text)
        if sid is None:  # channels of equal schemas share one schema record
            sid = schema_ids[text] = writer.register_schema(name=str(c.schema["title"]), encoding="jsonschema",
                                                            data=text.encode())
        channel_ids.append(writer.register_channel(topic=c.topic, message_encoding="json", schema_id=sid,
                                                   metadata=c.metadata))
    counts = [0] * len(channel_ids)
    msgs.items.sort(key=lambda m: (m[0], m[1], m[2]))
    for ns, ci, _order, payload in msgs.items:
        writer.add_message(channel_id=channel_ids[ci], log_time=ns, publish_time=ns, sequence=counts[ci],
                           data=_json(payload))
        counts[ci] += 1
    writer.add_metadata("roll.run", _run_metadata(run, pose_source))
    writer.finish()
    return {c.topic: counts[ci] for ci, c in enumerate(msgs.channels)}


def _json(payload: dict[str, Any]) -> bytes:
    """A message as compact JSON: the C encoder for plain data (poses were made dicts when
    gathered); :func:`roll_cli.core.values.strict_json` when a number is not finite (tags)
    or a value is not plain."""
    try:
        return json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
    except (ValueError, TypeError):
        return strict_json(payload).encode()


def _run_metadata(run: RunRow, pose_source: str | None) -> dict[str, str]:
    def text(v: Any) -> str:
        return v if isinstance(v, str) else strict_json(v)

    meta = {k: text(v) for k, v in run.to_json().items() if v is not None}
    meta["pose_source"] = pose_source or "none"
    meta["time"] = "simulated: log and publish times are nanoseconds of simulated time since the run began"
    return meta


def _is_roll_mcap(path: Path) -> bool:
    """Whether ``path`` is an MCAP file this command wrote (its header's library names roll)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            header = make_reader(fh).get_header()
    except Exception:  # unreadable, truncated, not MCAP (the reader raises struct.error, McapError, ...): not ours
        return False
    return header.library.split(" ", 1)[0] == LIBRARY


def export_run(s: ExperienceStore, run_id: int, out: str | Path, policy: OutputPolicy, *,
               all_fluents: bool = False) -> McapExport:
    """Export stored run ``run_id`` of the open store ``s`` to the MCAP file ``out``.

    The file is written by the rule of :mod:`roll_cli.core.outputs` (a temporary file in the
    same directory, renamed into place; never over the store or an existing file without
    ``policy.force``); with ``force`` only an MCAP file roll wrote is replaced.

    Raises:
        StoreError: No such run.
        RollError: The run is incomplete (cut off, e.g. killed, or still running: it has no
            tasks or activations stored; an empty file would look like a run that did
            nothing); ``all_fluents`` for a run without ``--record-all``.
        OutputError: ``out`` may not be written.
    """
    from roll_cli import __version__
    from roll_cli.core.outputs import atomic_open, check_output

    path = check_output(out, policy, what="MCAP file")
    if path.exists() and not _is_roll_mcap(path):
        raise OutputError(f"refusing to overwrite {path}: it is not an MCAP file roll wrote "
                          "(--force replaces only those; choose another file)")
    run = s.run(int(run_id))  # StoreError "no run N" before anything is written
    if run.incomplete:  # nothing to export: a run's tasks and activations are committed when it finishes
        raise RollError(f"run {run.id} is incomplete (status {run.status}: it was cut off, or is still running); "
                        "the store commits a run's tasks and activations only when it finishes, so it has "
                        "nothing to export")
    msgs, pose_source = gather(s, run, all_fluents=all_fluents)
    with atomic_open(path, policy, mode="wb", what="MCAP file", checked=True) as fh:
        counts = write_mcap(fh, msgs, run, pose_source=pose_source, library=f"{LIBRARY} {__version__}")
    first, last = (msgs.items[0][0], msgs.items[-1][0]) if msgs.items else (None, None)
    return McapExport(path, run.id, counts, pose_source, first, last)

