"""Enums for every status and kind; the one place that defines them."""

from __future__ import annotations

from enum import StrEnum

#: The one separator of hierarchical names: task paths (``/set-the-table/go-to/navigate``)
#: and automaton paths (``place/grip``).
SEP = "/"


class TaskStatus(StrEnum):
    """Life cycle of one task in the task tree."""

    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    #: Ended from outside: a ``pursue`` sibling finished first, or the run was aborted.
    CANCELLED = "cancelled"


class TaskKind(StrEnum):
    """What construct of the plan language a task executes."""

    PLAN = "plan"  # a call of a named plan
    PRIMITIVE = "primitive"  # a world action: navigate, grip, ...
    SEQ = "seq"
    PAR = "par"
    PURSUE = "pursue"
    TRY_IN_ORDER = "try-in-order"
    WITH_RETRY = "with-retry"
    IF = "if"
    LOOP = "loop"
    FOR_EACH = "for-each"
    LET = "let"  # bind local variables
    SET = "set"  # assign a variable
    WAIT_FOR = "wait-for"
    FAIL = "fail"
    CALL = "call"  # call a function (world or learned) and bind its value
    WAIT = "wait"  # wait a simulated duration


class RunStatus(StrEnum):
    """Outcome of one run of a plan. A run that is still RUNNING in the store and has no
    end time was cut off (crash or kill): it is incomplete, never complete."""

    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    ERROR = "error"


class DataEvent(StrEnum):
    """When an automaton datum was recorded."""

    BEGIN = "begin"
    END = "end"
    INTERVAL = "interval"


class AnchorKind(StrEnum):
    """What an experience automaton is anchored to (its invariant)."""

    PLAN_EXECUTION = "plan-execution"
    TASK_LABEL = "task-label"
    TASK_PATH = "task-path"
    FLUENT = "fluent"


class ActionStatus(StrEnum):
    """State of a world action (a running primitive)."""

    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


class FailureClass(StrEnum):
    """Built-in failure classes. Plans may ``fail`` with any other class name too, so the
    store keeps failure classes as text; these are the ones the world and runtime raise."""

    NAVIGATION_BLOCKED = "navigation-blocked"
    NAVIGATION_UNREACHABLE = "navigation-unreachable"
    NAVIGATION_TIMEOUT = "navigation-timeout"
    GRIP_OUT_OF_REACH = "grip-out-of-reach"
    GRIP_BAD_APPROACH = "grip-bad-approach"
    GRIP_TOO_HEAVY = "grip-too-heavy"
    HAND_BUSY = "hand-busy"
    NOT_HOLDING = "not-holding"
    OBJECT_NOT_FOUND = "object-not-found"
    OBJECT_NOT_VISIBLE = "object-not-visible"
    PLACE_UNREACHABLE = "place-unreachable"
    RESOURCE_BUSY = "resource-busy"
    BAD_ARGUMENT = "bad-argument"
    NO_MODEL = "no-model"
    EXPRESSION_ERROR = "expression-error"
    TIMEOUT = "timeout"
    TASK_LIMIT = "task-limit"
    RECURSION_LIMIT = "recursion-limit"
    INTERNAL_ERROR = "internal-error"
    USER = "user-failure"
