"""The plan language: AST, parser, instrumented interpreter, listener protocol.

Public API::

    library = load_library(path, primitives=world.primitives(), functions=world.functions().keys())
    summary = Interpreter(library, world, listeners=[...]).run("plan-name", {"arg": 1}, seed=0)
"""

from roll_cli.plan.ast import PlanDef
from roll_cli.plan.builtins import BUILTIN_FUNCTIONS
from roll_cli.plan.interpreter import (
    MAX_PLAN_DEPTH,
    RECURSION_LIMIT,
    TASK_LIMIT,
    Interpreter,
    check_against_world,
)
from roll_cli.plan.listener import PlanListener
from roll_cli.plan.parser import PlanLibrary, declared_learning_specs, load_library

__all__ = [
    "BUILTIN_FUNCTIONS",
    "MAX_PLAN_DEPTH",
    "RECURSION_LIMIT",
    "TASK_LIMIT",
    "Interpreter",
    "PlanDef",
    "PlanLibrary",
    "PlanListener",
    "check_against_world",
    "declared_learning_specs",
    "load_library",
]
