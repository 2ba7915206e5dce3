"""The safe expression layer: compile once, evaluate many.

One implementation serves plans (conditions, arguments), automata (data, guards,
fluent anchors), abstractions (features) and learned functions (input conversion).
"""

from roll_cli.expr.compiler import (
    MAX_NODES,
    MAX_SOURCE,
    Compiled,
    ExprEnv,
    Function,
    compile_expr,
)
from roll_cli.expr.stdlib import STDLIB

__all__ = ["MAX_NODES", "MAX_SOURCE", "STDLIB", "Compiled", "ExprEnv", "Function", "compile_expr"]
