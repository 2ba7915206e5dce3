"""Compile a small, safe, Python-like expression language into closures.

Why our own compiler rather than simpleeval or CEL (decided in docs/decisions.md):
expressions sit on the hot path (every tick, every event), and a tree of Python closures
built once evaluates in about a microsecond, several times faster than walking the AST
on each call. It also lets us check names statically at load time (unknown fluents,
locals, functions) with the spec's file and line. Python's parser is only used to parse;
nothing is ever given to ``eval`` or ``exec``.

The language: literals (numbers, strings, ``true``/``false``/``null`` and Python's
spellings), lists, tuples, dicts, arithmetic ``+ - * / // % **`` (``%`` of numbers only: no
text formatting), comparisons (chained),
``and or not``, ``in``, ``a if c else b``, subscripts ``x[0]`` ``d["k"]``, the fields of
poses and mappings ``p.x`` (no names starting with ``_``), bare names (variables the
context resolves), and calls of registered functions by name. There are no loops,
comprehensions, lambdas or attribute calls, so evaluation time is bounded by the size of
the expression; sizes of results and exponents are bounded too: every operator checks the
size of its result before computing it (``bit_length(a) * b`` for an integer power), and a
float power that overflows is an error. Shifts are not in the language. A constant part
that folds to inf or nan is refused at load time.

Length: a little over the ~500 lines of the rule, on purpose: the whitelist of the
language is the set of ``c_<node>`` methods of one compiler class, each next to the size
and type checks it applies, and it is read (and reviewed for safety) as one piece. The
functions of the language are elsewhere (:mod:`roll_cli.expr.stdlib`).
"""

from __future__ import annotations

import ast
import math
import operator
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from roll_cli.core.errors import EvaluationError, ExpressionError
from roll_cli.core.geometry import Pose

#: Longest accepted expression source, in characters.
MAX_SOURCE = 2000
#: Most AST nodes in one expression.
MAX_NODES = 400
#: Largest absolute exponent of ``**``.
MAX_EXPONENT = 1000
#: Largest string or list a ``*`` or ``+`` may build (counted through nested lists).
MAX_SEQ = 100_000
#: Most bits of an integer product (``x * x`` in a loop would otherwise grow without end).
MAX_INT_BITS = 4096

Evaluator = Callable[[Any], Any]

_CONSTANT_NAMES = {"true": True, "false": False, "null": None, "none": None,
                   "True": True, "False": False, "None": None, "pi": math.pi}


@dataclass(frozen=True, slots=True)
class Function:
    """A function expressions may call.

    Attributes:
        fn: The implementation. With ``needs_ctx`` it receives the evaluation context
            first, then the arguments.
        min_args: Fewest positional arguments.
        max_args: Most positional arguments (``None``: any number).
        needs_ctx: Pass the evaluation context as the first argument.
        check: Optional static check, called at compile time with the literal argument
            values (``None`` for non-literal ones); returns an error message or ``None``.
        doc: One line of documentation.
    """

    fn: Callable[..., Any]
    min_args: int = 0
    max_args: int | None = None
    needs_ctx: bool = False
    check: Callable[[list[Any]], str | None] | None = None
    doc: str = ""


@dataclass(frozen=True, slots=True)
class ExprEnv:
    """What an expression may refer to.

    Attributes:
        functions: Callable functions by name.
        names: Static check of bare names: a set of known names, or a callable returning
            an error message (or ``None``) for a name; ``None`` accepts every name.
        lookup: How a bare name is read at run time, from the context: ``ctx[name]`` by
            default.
    """

    functions: Mapping[str, Function] = field(default_factory=dict)
    names: frozenset[str] | Callable[[str], str | None] | None = None
    lookup: Callable[[Any, str], Any] | None = None

    def extend(self, functions: Mapping[str, Function] | None = None, **changes: Any) -> ExprEnv:
        """A copy with more functions and other fields changed."""
        fns = dict(self.functions)
        fns.update(functions or {})
        return ExprEnv(functions=fns, names=changes.get("names", self.names),
                       lookup=changes.get("lookup", self.lookup))


@dataclass(frozen=True, slots=True)
class Compiled:
    """A compiled expression: call it with a context to evaluate.

    Attributes:
        source: The source text.
        names: The bare names it reads.
        calls: The function names it calls, with their literal first arguments
            (``("fluent", "robot")``); used for static checks and dependency analysis.
    """

    source: str
    fn: Evaluator
    names: frozenset[str]
    calls: tuple[tuple[str, Any], ...]
    file: str | None = None
    line: int | None = None

    def __call__(self, ctx: Any = None) -> Any:
        try:
            return self.fn(ctx)
        except EvaluationError:
            raise
        except (ArithmeticError, TypeError, ValueError, KeyError, IndexError, AttributeError,
                RecursionError) as exc:
            raise EvaluationError(f"in expression {self.source!r}: {type(exc).__name__}: {exc}",
                                  file=self.file, line=self.line) from None


def _nonfinite_message(value: float) -> str:
    return f"the constant value is {value!r}, not a finite number"


def _default_lookup(ctx: Any, name: str) -> Any:
    return ctx[name]


def _bounded_pow(a: Any, b: Any) -> Any:
    """``a ** b`` with the size of the result bounded before it is computed: an integer
    power has at most ``bit_length(a) * b`` bits; a float power that overflows, or one
    that would be complex, is an error with a clear message."""
    if isinstance(b, int | float) and abs(b) > MAX_EXPONENT:
        raise EvaluationError(f"exponent {b} is larger than {MAX_EXPONENT}")
    if isinstance(a, int) and isinstance(b, int) and b > 1 and abs(a) > 1 and a.bit_length() * b > MAX_INT_BITS:
        raise EvaluationError(f"integer power would have more than {MAX_INT_BITS} bits")
    if (isinstance(a, int | float) and isinstance(b, float) and a < 0 and math.isfinite(b)
            and not b.is_integer()):
        raise EvaluationError("a negative number to a fractional power is not a real number")
    try:
        return operator.pow(a, b)
    except OverflowError:
        raise EvaluationError("power is too large for a number") from None


_SIZED = (str, list, tuple, dict)
_CONTAINERS = (list, tuple, dict)


def size_of(value: Any, limit: int = MAX_SEQ) -> int:
    """How many items (list, tuple and dict entries, characters of text) ``value`` holds,
    counted through nested containers (shared ones as often as they are referenced, since
    copying and printing visit them that often). Stops counting once above ``limit``, so
    it costs at most ``limit`` steps."""
    total = 0
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, str):
            total += len(v)
            continue
        if isinstance(v, dict):
            total += len(v)
            if total > limit:
                return total
            stack.extend([x for x in v.values() if isinstance(x, _SIZED)])
            stack.extend([x for x in v if isinstance(x, str | tuple)])
        elif isinstance(v, list | tuple):
            total += len(v)
            if total > limit:
                return total
            stack.extend([x for x in v if isinstance(x, _SIZED)])
        if total > limit:
            return total
    return total


def check_size(value: Any) -> Any:
    """``value`` if its :func:`size_of` is at most :data:`MAX_SEQ`, else EvaluationError."""
    if size_of(value) > MAX_SEQ:
        raise EvaluationError(f"result would be larger than {MAX_SEQ} items")
    return value


def _big_ints(a: Any, b: Any) -> bool:
    return (isinstance(a, int) and isinstance(b, int)
            and a.bit_length() + b.bit_length() > MAX_INT_BITS)


def _bounded_mul(a: Any, b: Any) -> Any:
    if isinstance(a, str | list | tuple) or isinstance(b, str | list | tuple):
        seq, n = (a, b) if isinstance(a, str | list | tuple) else (b, a)
        if isinstance(n, int) and n > 0 and size_of(seq, MAX_SEQ // n + 1) * n > MAX_SEQ:
            raise EvaluationError(f"result would be longer than {MAX_SEQ}")
    elif _big_ints(a, b):
        raise EvaluationError(f"integer product would have more than {MAX_INT_BITS} bits")
    return operator.mul(a, b)


def _bounded_add(a: Any, b: Any) -> Any:
    if isinstance(a, str | list | tuple) and isinstance(b, str | list | tuple):
        if size_of(a) + size_of(b) > MAX_SEQ:
            raise EvaluationError(f"result would be longer than {MAX_SEQ}")
    return operator.add(a, b)


def _bounded_mod(a: Any, b: Any) -> Any:
    if isinstance(a, str | bytes):  # printf-style formatting: '%999999999d' % 1 is a GB
        raise EvaluationError("'%' formatting of text is not allowed")
    return operator.mod(a, b)


_BINOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: _bounded_add,
    ast.Sub: operator.sub,
    ast.Mult: _bounded_mul,
    ast.Div: operator.truediv,
    ast.FloorDiv: operator.floordiv,
    ast.Mod: _bounded_mod,
    ast.Pow: _bounded_pow,
}
_CMPOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Eq: operator.eq,
    ast.NotEq: operator.ne,
    ast.Lt: operator.lt,
    ast.LtE: operator.le,
    ast.Gt: operator.gt,
    ast.GtE: operator.ge,
    ast.In: lambda a, b: a in b,
    ast.NotIn: lambda a, b: a not in b,
}
_UNOPS: dict[type, Callable[[Any], Any]] = {
    ast.USub: operator.neg,
    ast.UAdd: operator.pos,
    ast.Not: operator.not_,
}


def _sized(value: Any) -> Any:
    """A list, tuple or dict literal's value, refused when nested containers make it too
    large (``[x, x]`` in a loop doubles each time). Flat literals cost one scan."""
    items = value.values() if isinstance(value, dict) else value
    if any(isinstance(x, _CONTAINERS) for x in items):
        check_size(value)
    return value


def _get_field(obj: Any, name: str) -> Any:
    if isinstance(obj, Pose):
        return getattr(obj, name)
    if isinstance(obj, Mapping):
        return obj[name]
    raise EvaluationError(f"cannot read field {name!r} of a {type(obj).__name__}")


class _Compiler:
    def __init__(self, env: ExprEnv, source: str, file: str | None, line: int | None) -> None:
        self.env = env
        self.source = source
        self.file = file
        self.line = line
        self.names: set[str] = set()
        self.calls: list[tuple[str, Any]] = []
        self.lookup = env.lookup or _default_lookup

    def error(self, msg: str) -> ExpressionError:
        return ExpressionError(f"in expression {self.source!r}: {msg}", file=self.file, line=self.line)

    def compile(self, node: ast.AST) -> tuple[Evaluator, bool]:
        """Return (evaluator, is_constant)."""
        method = getattr(self, "c_" + type(node).__name__, None)
        if method is None:
            raise self.error(f"{type(node).__name__} is not allowed in expressions")
        fn, const = method(node)
        if const:
            try:
                value = fn(None)
            except EvaluationError as exc:
                raise self.error(exc.message) from None
            except Exception as exc:  # constant folding surfaces errors at load time
                raise self.error(f"{type(exc).__name__}: {exc}") from None
            if isinstance(value, float) and not math.isfinite(value):
                raise self.error(_nonfinite_message(value))
            return (lambda _ctx, _v=value: _v), True
        return fn, False

    def c_Expression(self, node: ast.Expression) -> tuple[Evaluator, bool]:
        return self.compile(node.body)

    def c_Constant(self, node: ast.Constant) -> tuple[Evaluator, bool]:
        v = node.value
        if not isinstance(v, int | float | str | bool | type(None)):
            raise self.error(f"constant {v!r} is not allowed")
        if isinstance(v, str) and len(v) > MAX_SEQ:
            raise self.error("string constant too long")
        return (lambda _ctx: v), True

    def c_Name(self, node: ast.Name) -> tuple[Evaluator, bool]:
        name = node.id
        if name in _CONSTANT_NAMES:
            v = _CONSTANT_NAMES[name]
            return (lambda _ctx: v), True
        check = self.env.names
        if isinstance(check, frozenset | set):
            if name not in check:
                known = ", ".join(sorted(check)) or "none"
                raise self.error(f"unknown name {name!r} (known: {known})")
        elif check is not None:
            msg = check(name)
            if msg:
                raise self.error(msg)
        self.names.add(name)
        lookup = self.lookup

        def read(ctx: Any) -> Any:
            try:
                return lookup(ctx, name)
            except KeyError:
                raise EvaluationError(f"in expression {self.source!r}: {name!r} is not bound",
                                      file=self.file, line=self.line) from None

        return read, False

    def c_BinOp(self, node: ast.BinOp) -> tuple[Evaluator, bool]:
        op = _BINOPS.get(type(node.op))
        if op is None:
            raise self.error(f"operator {type(node.op).__name__} is not allowed")
        (left, lc), (right, rc) = self.compile(node.left), self.compile(node.right)
        return (lambda ctx: op(left(ctx), right(ctx))), lc and rc

    def c_UnaryOp(self, node: ast.UnaryOp) -> tuple[Evaluator, bool]:
        op = _UNOPS.get(type(node.op))
        if op is None:
            raise self.error(f"operator {type(node.op).__name__} is not allowed")
        operand, c = self.compile(node.operand)
        return (lambda ctx: op(operand(ctx))), c

    def c_BoolOp(self, node: ast.BoolOp) -> tuple[Evaluator, bool]:
        parts = [self.compile(v) for v in node.values]
        fns = [p[0] for p in parts]
        const = all(p[1] for p in parts)
        if isinstance(node.op, ast.And):
            def f_and(ctx: Any) -> Any:
                v = True
                for f in fns:
                    v = f(ctx)
                    if not v:
                        return v
                return v
            return f_and, const

        def f_or(ctx: Any) -> Any:
            v = False
            for f in fns:
                v = f(ctx)
                if v:
                    return v
            return v
        return f_or, const

    def c_Compare(self, node: ast.Compare) -> tuple[Evaluator, bool]:
        left, lc = self.compile(node.left)
        ops = []
        const = lc
        for op, comp in zip(node.ops, node.comparators, strict=True):
            f = _CMPOPS.get(type(op))
            if f is None:
                raise self.error(f"comparison {type(op).__name__} is not allowed")
            r, rc = self.compile(comp)
            const = const and rc
            ops.append((f, r))
        if len(ops) == 1:
            f0, r0 = ops[0]
            return (lambda ctx: f0(left(ctx), r0(ctx))), const

        def chain(ctx: Any) -> bool:
            a = left(ctx)
            for f, r in ops:
                b = r(ctx)
                if not f(a, b):
                    return False
                a = b
            return True
        return chain, const

    def c_IfExp(self, node: ast.IfExp) -> tuple[Evaluator, bool]:
        (test, tc), (body, bc), (orelse, oc) = (self.compile(node.test), self.compile(node.body),
                                                 self.compile(node.orelse))
        return (lambda ctx: body(ctx) if test(ctx) else orelse(ctx)), tc and bc and oc

    def c_List(self, node: ast.List) -> tuple[Evaluator, bool]:
        parts = [self.compile(e) for e in node.elts]
        fns = [p[0] for p in parts]
        return (lambda ctx: _sized([f(ctx) for f in fns])), all(p[1] for p in parts)

    def c_Tuple(self, node: ast.Tuple) -> tuple[Evaluator, bool]:
        parts = [self.compile(e) for e in node.elts]
        fns = [p[0] for p in parts]
        return (lambda ctx: _sized(tuple(f(ctx) for f in fns))), all(p[1] for p in parts)

    def c_Dict(self, node: ast.Dict) -> tuple[Evaluator, bool]:
        if any(k is None for k in node.keys):
            raise self.error("dict unpacking is not allowed")
        keys = [self.compile(k) for k in node.keys]  # type: ignore[arg-type]
        vals = [self.compile(v) for v in node.values]
        pairs = [(k[0], v[0]) for k, v in zip(keys, vals, strict=True)]
        const = all(k[1] for k in keys) and all(v[1] for v in vals)
        return (lambda ctx: _sized({k(ctx): v(ctx) for k, v in pairs})), const

    def c_Subscript(self, node: ast.Subscript) -> tuple[Evaluator, bool]:
        if isinstance(node.slice, ast.Slice):
            raise self.error("slices are not allowed")
        value, vc = self.compile(node.value)
        index, ic = self.compile(node.slice)
        return (lambda ctx: value(ctx)[index(ctx)]), vc and ic

    def c_Attribute(self, node: ast.Attribute) -> tuple[Evaluator, bool]:
        name = node.attr
        if name.startswith("_"):
            raise self.error(f"field {name!r} is not allowed")
        value, vc = self.compile(node.value)
        return (lambda ctx: _get_field(value(ctx), name)), vc

    def c_Call(self, node: ast.Call) -> tuple[Evaluator, bool]:
        if not isinstance(node.func, ast.Name):
            raise self.error("only functions called by name are allowed (no method calls)")
        fname = node.func.id
        spec = self.env.functions.get(fname)
        if spec is None:
            known = ", ".join(sorted(self.env.functions))
            raise self.error(f"unknown function {fname!r} (known: {known})")
        if node.keywords:
            raise self.error(f"{fname}() takes no keyword arguments")
        if any(isinstance(a, ast.Starred) for a in node.args):
            raise self.error("argument unpacking is not allowed")
        n = len(node.args)
        if n < spec.min_args or (spec.max_args is not None and n > spec.max_args):
            want = (str(spec.min_args) if spec.max_args == spec.min_args
                    else f"{spec.min_args} to {spec.max_args if spec.max_args is not None else 'any'}")
            raise self.error(f"{fname}() takes {want} argument(s), got {n}")
        literals = [a.value if isinstance(a, ast.Constant) else None for a in node.args]
        if spec.check is not None:
            msg = spec.check(literals)
            if msg:
                raise self.error(msg)
        self.calls.append((fname, literals[0] if literals else None))
        args = [self.compile(a)[0] for a in node.args]
        fn = spec.fn
        if spec.needs_ctx:
            if n == 1:
                a0 = args[0]
                return (lambda ctx: fn(ctx, a0(ctx))), False
            return (lambda ctx: fn(ctx, *[a(ctx) for a in args])), False
        if n == 1:
            a0 = args[0]
            return (lambda ctx: fn(a0(ctx))), False
        if n == 2:
            a0, a1 = args
            return (lambda ctx: fn(a0(ctx), a1(ctx))), False
        return (lambda ctx: fn(*[a(ctx) for a in args])), False


def compile_expr(source: Any, env: ExprEnv, *, file: str | None = None, line: int | None = None) -> Compiled:
    """Compile an expression once.

    Args:
        source: The expression text. Non-string YAML scalars (numbers, bools, null) are
            accepted as constants.
        env: The functions and names it may use.
        file: The spec file, for error messages.
        line: The line in ``file``, for error messages.

    Raises:
        ExpressionError: syntax errors, disallowed constructs, unknown names or
            functions, too large.
    """
    if source is None or isinstance(source, bool | int | float):
        if isinstance(source, float) and not math.isfinite(source):  # YAML's .inf and .nan
            raise ExpressionError(_nonfinite_message(source), file=file, line=line)
        v = source
        return Compiled(str(source), lambda _ctx: v, frozenset(), (), file, line)
    if not isinstance(source, str):
        raise ExpressionError(f"expected an expression (text), got {type(source).__name__}", file=file, line=line)
    if len(source) > MAX_SOURCE:
        raise ExpressionError(f"expression is longer than {MAX_SOURCE} characters", file=file, line=line)
    text = source.strip()
    if not text:
        raise ExpressionError("empty expression", file=file, line=line)
    try:
        with warnings.catch_warnings():  # "invalid decimal literal" etc. would go to stderr
            warnings.simplefilter("ignore")
            tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"in expression {source!r}: syntax error: {exc.msg}", file=file, line=line) from None
    except (RecursionError, MemoryError, ValueError):
        raise ExpressionError(f"expression {source[:60]!r}... is nested too deeply", file=file, line=line) from None
    count = sum(1 for _ in ast.walk(tree))
    if count > MAX_NODES:
        raise ExpressionError(f"expression has {count} parts, more than {MAX_NODES}", file=file, line=line)
    c = _Compiler(env, text, file, line)
    try:
        fn, _const = c.compile(tree)
    except RecursionError:
        raise ExpressionError("expression is nested too deeply", file=file, line=line) from None
    return Compiled(text, fn, frozenset(c.names), tuple(c.calls), file, line)
