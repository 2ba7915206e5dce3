"""Adversarial expressions: compile and evaluate return quickly, in little memory, with a
RollError or a value, never another exception, a hang or a gigabyte."""

from __future__ import annotations

import time
import tracemalloc
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from roll_cli.core.errors import RollError
from roll_cli.expr import STDLIB, ExprEnv, compile_expr

ENV = ExprEnv(functions=STDLIB, names=None, lookup=lambda ctx, name: ctx[name])
CTX = {"x": 1, "s": "abc", "xs": [1, 2, 3], "d": {"a": 1}}
#: Each adversarial expression must finish within this (seconds) and this many bytes.
#: It detects a hang or a blow-up (unbounded ones took 7 s to forever), not speed: each
#: finishes in under 2 ms; the margin keeps a loaded CI machine from failing it.
TIME_LIMIT = 2.0
MEMORY_LIMIT = 16 * 1024 * 1024

ADVERSARIAL = [
    "__import__('os')", "__import__('os').system('true')", "().__class__.__bases__",
    "().__class__.__bases__[0].__subclasses__()", "x.__globals__", "x.__class__", "s.__len__",
    "open('/etc/passwd')", "getattr(x, 'y')", "eval('1')", "exec('1')", "__builtins__", "globals()",
    "compile('1', 'f', 'eval')", "lambda: 1", "(lambda f: f(f))(lambda f: f(f))", "[i for i in xs]",
    "{i: i for i in xs}", "(i for i in xs)", "{i for i in xs}", "[*xs]", "{**d}", "f'{x}'", "x := 1",
    "9**9**9", "9**999", "2**1000", "10.0**1000", "(-2)**1000.5", "2**-1001", "'a'*10**9",
    "'a'*100000*100000", "[1]*10**9", "[[1]*100000]*100000", "str([[1]*100000]*100000)",
    "len(str([[1]*100000]*100000))", "max([[1]*100000]*100000)", "[[1]*100000]*100000 == [[1]*100000]*100000",
    "[[1]*60000, [1]*60000]", "{'a': [1]*60000, 'b': [1]*60000}", "'%999999999d' % 1", "'%s' * 99999 % ()",
    "int('9'*5000)", "int(1e308)*int(1e308)*int(1e308)*int(1e308)*int(1e308)", "round(1e308, 10**9)",
    "int(float('inf'))", "sum(xs * 100000)", "xs[0:2]", "d.a", "d._a", "s.upper()", "x.real",
    "(" * 200 + "1" + ")" * 200, "-" * 1000 + "1", "not " * 500 + "x", "[" * 100 + "]" * 100,
    "1" + "+1" * 1000, "x" * 3000, "'" + "a" * 1990 + "'", "\x00", "1 if x else", "@", "\\", "yield 1",
    "await x", "import os", "x = 1", "del x", "assert x", "1; 2",
]


def _bounded(source: str) -> tuple[float, int, str]:
    """Compile and evaluate once: (seconds, peak bytes, what happened)."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        outcome = f"value {type(compile_expr(source, ENV)(CTX)).__name__}"
    except RollError as exc:
        outcome = f"{type(exc).__name__}: {exc.message[:60]}"
    finally:
        elapsed = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return elapsed, peak, outcome


@pytest.mark.timeout(60)
@pytest.mark.parametrize("source", ADVERSARIAL)
def test_adversarial_expression_is_bounded(source: str) -> None:
    elapsed, peak, outcome = _bounded(source)
    assert elapsed < TIME_LIMIT, (source, elapsed, outcome)
    assert peak < MEMORY_LIMIT, (source, peak, outcome)


@pytest.mark.parametrize("source", [
    "__import__('os')", "().__class__.__bases__", "x.__globals__", "open('/etc/passwd')", "getattr(x, 'y')",
    "lambda: 1", "[i for i in xs]", "9**9**9", "'a'*10**9", "str([[1]*100000]*100000)", "'%999999999d' % 1",
])
def test_escapes_and_bombs_are_refused(source: str) -> None:
    with pytest.raises(RollError):
        compile_expr(source, ENV)(CTX)


def test_growth_across_evaluations_is_bounded() -> None:
    """A plan's loop can feed a result back in (``set: {x: "[x, x]"}``): each step must
    stay bounded, so the doubling stops at the size limit instead of building 2**40."""
    double = compile_expr("[x, x]", ENV)
    square = compile_expr("x * x", ENV)
    text = compile_expr("str(x)", ENV)
    for expr, start in ((double, [1]), (square, 3)):
        v: Any = start
        with pytest.raises(RollError):
            for _ in range(64):
                v = expr({"x": v})
                text({"x": v})  # printing it stays bounded too


TOKENS = ["x", "s", "xs", "d", "1", "9", "0", "2.5", "'a'", "**", "*", "+", "-", "%", "/", "//", "(", ")",
          "[", "]", "{", "}", ",", ":", ".", "_", "__class__", "__import__", "if", "else", "and", "not", "in",
          "lambda", "for", "str", "len", "max", "int", "sum", "round", " ", "==", "<", "100000", "10**9"]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(TOKENS), min_size=1, max_size=40))
def test_random_token_soup_is_bounded(tokens: list[str]) -> None:
    elapsed, peak, _ = _bounded("".join(tokens))
    assert elapsed < TIME_LIMIT and peak < MEMORY_LIMIT
