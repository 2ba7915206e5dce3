"""The error hierarchy. Every error a user can cause is a :class:`RollError` subclass;
the CLI turns those into a clear message and exit code 2 (:data:`USER_ERROR_EXIT`)."""

from __future__ import annotations

USER_ERROR_EXIT = 2


class RollError(Exception):
    """Base of all errors caused by input (specs, plans, worlds, stores, arguments).

    Args:
        message: What is wrong, in words a user can act on.
        file: The file the problem is in, when known.
        line: The 1-based line in ``file``, when known.
    """

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.file = file
        self.line = line

    def __str__(self) -> str:
        where = ""
        if self.file:
            where = f"{self.file}:{self.line}: " if self.line else f"{self.file}: "
        return f"{where}{self.message}"


class SpecError(RollError):
    """A spec, plan or world file is malformed, violates its schema or names unknown things."""


class ExpressionError(SpecError):
    """An expression does not compile, or names something that does not exist."""


class EvaluationError(RollError):
    """An expression failed while it was evaluated (bad types, bounds exceeded, ...)."""


class StoreError(RollError):
    """The experience store is unreachable, corrupt, foreign or of an unknown version."""


class LearningError(RollError):
    """A learning problem cannot be trained (too little data, bad learner, ...)."""

