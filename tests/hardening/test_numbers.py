"""Numbers that grow without bound or are not finite (issue 12, items 4 and 11).

Every arithmetic operator bounds the size of its result before computing it, at run time
and in constant folding. A non-finite number is a load-time error as a constant, an
automaton error as a datum at run time, and everywhere else JSON spells it "inf", "-inf"
or "nan": every JSON roll writes parses with a strict parser.
"""

from __future__ import annotations

import json
import math
import sqlite3
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from roll_cli.core.errors import ExpressionError, RollError
from roll_cli.expr import STDLIB, ExprEnv, compile_expr
from roll_cli.expr.compiler import MAX_INT_BITS, MAX_SEQ, size_of

from .helpers import PLAN, assert_user_error, invoke, make_project, roll_proc

ENV = ExprEnv(functions=STDLIB, names=None, lookup=lambda ctx, name: ctx[name])
#: Each step of a tower must take less than this (seconds). Bounded steps take well under
#: a millisecond; unbounded ones took 14 s (five levels of ``**64``) to forever.
STEP_LIMIT = 0.05


def _strict_loads(text: str) -> Any:
    """``json.loads`` that refuses NaN, Infinity and -Infinity, as strict parsers do."""
    def refuse(token: str) -> Any:
        raise ValueError(f"not strict JSON: {token}")
    return json.loads(text, parse_constant=refuse)


def _timed(source: str, ctx: Any) -> tuple[float, Any]:
    """Compile and evaluate: (seconds, value or the RollError raised)."""
    t0 = time.perf_counter()
    try:
        out: Any = compile_expr(source, ENV)(ctx)
    except RollError as exc:
        out = exc
    return time.perf_counter() - t0, out


def _assert_bounded(value: Any) -> None:
    if isinstance(value, int) and not isinstance(value, bool):
        assert value.bit_length() <= MAX_INT_BITS, value.bit_length()
    if isinstance(value, str | list | tuple | dict):
        assert size_of(value) <= MAX_SEQ


# -- item 4: sizes are bounded before they are computed ----------------------------------------


def test_power_tower_stops_before_it_grows() -> None:
    """``((((x**64)**64)**64)**64)**64`` took 14 s and 134 MB: each level is now refused as
    soon as its result would pass MAX_INT_BITS, at run time and folded as a constant."""
    for depth in range(1, 7):
        run_time = "(" * (depth - 1) + "x" + "**64)" * (depth - 1) + "**64"
        folded = run_time.replace("x", "2")
        for source in (run_time, folded):
            elapsed, out = _timed(source, {"x": 2})
            assert elapsed < STEP_LIMIT, (source, elapsed)
            if depth >= 3:  # 2**(64**3) has 262144 bits
                assert isinstance(out, RollError), (source, type(out))
            if not isinstance(out, RollError):
                _assert_bounded(out)
    with pytest.raises(ExpressionError, match="more than 4096 bits"):
        compile_expr("(((((2**64)**64)**64)**64)**64)", ENV)


def test_power_fed_back_is_bounded() -> None:
    """A plan loop can feed a power back in (``set: {x: "x ** 64"}``)."""
    step = compile_expr("x ** 64", ENV)
    v: Any = 2
    with pytest.raises(RollError, match="bits"):
        for _ in range(10):
            t0 = time.perf_counter()
            v = step({"x": v})
            assert time.perf_counter() - t0 < STEP_LIMIT
            _assert_bounded(v)


@pytest.mark.parametrize("source", ["10.0**1000", "1e200**2", "2.5**1000", "(2**1000)**1.5", "0.1**-1000"])
def test_float_power_overflow_is_one_clear_error(source: str) -> None:
    with pytest.raises(ExpressionError) as err:
        compile_expr(source, ENV)
    assert err.value.message.endswith("power is too large for a number"), err.value.message
    with pytest.raises(RollError, match="power is too large for a number"):
        compile_expr(source.replace("1000", "n"), ENV)({"n": 1000})


@pytest.mark.parametrize("source", ["(-2)**0.5", "(-8)**(1/3)", "(-1.5)**2.5"])
def test_negative_base_fractional_power_is_refused(source: str) -> None:
    """Python would give a complex number, which no datum or JSON can hold."""
    with pytest.raises(ExpressionError, match="not a real number"):
        compile_expr(source, ENV)


BASES = ["2", "3", "-3", "x", "2.5", "1e300", "'ab'", "[1]", "[[1, 2], 3]", "(1, 2)", "10**9"]
OPERANDS = ["0", "1", "2", "3", "63", "64", "65", "999", "1000", "1001", "10**5", "10**9", "-1", "0.5", "2.5",
            "1e300", "x"]
OPS = ["**", "*", "<<", "rep"]


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(BASES), st.lists(st.tuples(st.sampled_from(OPS), st.sampled_from(OPERANDS)),
                                        min_size=1, max_size=8))
def test_random_towers_are_bounded_at_every_step(base: str, steps: list[tuple[str, str]]) -> None:
    """Random towers of ``**``, ``*``, ``<<`` and repetition (``n * seq``), as one folded or
    run-time expression and fed back step by step: each step under 50 ms, with a value of
    bounded size or a RollError. ``<<`` is not in the language: always refused at load time."""
    source = base
    fed: Any = 2
    for op, operand in steps:
        source = f"{operand} * ({source})" if op == "rep" else f"({source}) {op} {operand}"
        step = f"{operand} * x" if op == "rep" else f"x {op} {operand}"
        for text, ctx in ((source, {"x": 7}), (step, {"x": fed})):
            elapsed, out = _timed(text, ctx)
            assert elapsed < STEP_LIMIT, (text, elapsed)
            if op == "<<":
                assert isinstance(out, ExpressionError), (text, out)
            elif not isinstance(out, RollError):
                _assert_bounded(out)
        if not isinstance(out, RollError):
            fed = out


# -- item 11: non-finite numbers ---------------------------------------------------------------


@pytest.mark.parametrize("source", ["1e308*1e308", "-1e308*1e308", "1e999", "1e999 - 1e999", "0 * 1e999",
                                    "1e308 * 10 > 0", "[1, 1e308 * 10]", ".inf", ".nan", "-.inf"])
def test_nonfinite_constant_is_a_load_time_error(tmp_path: Path, source: str) -> None:
    """A datum whose constant folds to inf or nan: ``spec validate`` and ``collect`` refuse
    it with the spec's file and line, and nothing is stored."""
    p = make_project(tmp_path)
    value = source if source.startswith(("-.", ".")) else json.dumps(source)
    p.spec.write_text("automata:\n  - automaton: navigation\n    invariant: {plan-execution: navigate}\n"
                      f"    begin:\n      big: {value}\n")
    msg = assert_user_error(invoke(["spec", "validate", str(p.spec)]), f"{p.spec}:5")
    assert "not a finite number" in msg, msg
    assert_user_error(invoke(["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy",
                              "--store", str(p.db)]), f"{p.spec}:5")
    assert not p.db.exists()


def test_huge_constant_power_in_a_spec_fails_fast(tmp_path: Path) -> None:
    """``spec validate`` of a datum ``((((2**64)**64)**64)**64)**64`` ran 58 s and died with
    MemoryError; it is now refused at once."""
    p = make_project(tmp_path)
    p.spec.write_text("automata:\n  - automaton: navigation\n    invariant: {plan-execution: navigate}\n"
                      "    begin:\n      big: '((((2**64)**64)**64)**64)**64'\n")
    t0 = time.perf_counter()
    try:
        res = roll_proc(["spec", "validate", str(p.spec)], timeout=20)
    except subprocess.TimeoutExpired:
        pytest.fail("spec validate of a power tower still running after 20 s")
    assert res.returncode == 2, res.stderr
    assert time.perf_counter() - t0 < 10
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{p.spec}:5" in lines[0] and "bits" in lines[0], res.stderr


RUNTIME_SPEC = """\
automata:
  - automaton: navigation
    invariant: {plan-execution: navigate}
    begin:
      inf: float('inf')
      nan: float('nan')
      over: "1e308 * (10 + pose(fluent('robot')).x * 0)"
      badpose: make_pose(float('nan'), 1)
      start: pose(fluent("robot"))
      nested: "[float('inf'), -float('inf'), 1]"
    end:
      outcome: status()
"""

#: A plan whose variables and result are non-finite: they reach the store as task locals
#: and results, not as data.
NONFINITE_PLAN = PLAN.replace("      - return: i\n", "      - let: {big: 'n * 1e308 * 10', nn: 'n * 1e308 * 10 - n * 1e308 * 10'}\n"
                                                   "      - return: '[big, -big, nn, i]'\n")


def _rows(db: Path, sql: str) -> list[tuple[Any, ...]]:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        return c.execute(sql).fetchall()


def test_nonfinite_at_run_time_is_an_automaton_error_and_json_stays_strict(tmp_path: Path) -> None:
    """At run time a non-finite datum (or a pose with a nan coordinate)
    is recorded as null with an automaton error (D7), never as ``Infinity``; non-finite
    plan variables and results are stored as "inf"/"-inf"/"nan"; every JSON is strict."""
    p = make_project(tmp_path)
    p.spec.write_text(RUNTIME_SPEC)
    p.plan.write_text(NONFINITE_PLAN)
    res = roll_proc(["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--store",
                     str(p.db), "--json"], timeout=120)
    assert res.returncode == 0, res.stderr
    out = _strict_loads(res.stdout)
    errors = "\n".join(out["automaton_errors"])
    for name in ("inf", "nan", "over", "badpose"):
        assert f"{name} at begin" in errors, (name, errors)
    assert "not a finite number" in errors
    values = {n: (k, num, text) for n, k, num, text in
              _rows(p.db, "select name, kind, num, text from data_values where event = 'begin'")}
    for name in ("inf", "nan", "over", "badpose"):
        assert values[name] == ("null", None, None), (name, values[name])
    assert values["start"][0] == "pose"
    assert _strict_loads(values["nested"][2]) == ["inf", "-inf", 1]
    texts = [t for row in _rows(p.db, "select args, result, locals from tasks") for t in row if t is not None]
    texts += [t for (t,) in _rows(p.db, "select text from data_values where text is not null")]
    texts += [t for row in _rows(p.db, "select result, listener_errors from runs") for t in row if t is not None]
    for t in texts:
        if t and t[0] in "[{\"":
            _strict_loads(t)
    results = [_strict_loads(r) for (r,) in _rows(p.db, "select result from tasks where result is not null")]
    assert ["inf", "-inf", "nan", 3] in results, results


def test_integer_datum_too_large_for_a_float_is_an_automaton_error(tmp_path: Path) -> None:
    """``int(1e308) * int(1e308)`` (2047 bits, under MAX_INT_BITS) crashed the store write
    with an OverflowError traceback; it is an automaton error like a non-finite number."""
    p = make_project(tmp_path)
    p.spec.write_text(RUNTIME_SPEC.replace("      inf: float('inf')\n", "      huge: int(1e308) * int(1e308)\n"))
    res = roll_proc(["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--store",
                     str(p.db), "--json"], timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "huge at begin" in "\n".join(_strict_loads(res.stdout)["automaton_errors"])
    assert set(_rows(p.db, "select kind, num, text from data_values where name = 'huge'")) == {("null", None, None)}


def test_strict_json_convention() -> None:
    from roll_cli.core.geometry import Pose
    from roll_cli.core.values import strict_json

    data = {"a": [math.inf, -math.inf, math.nan, 1.5, (2, "inf")], "p": Pose(1.0, 2.0, 0.0, math.nan), 3: None}
    text = strict_json(data)
    assert _strict_loads(text) == {"a": ["inf", "-inf", "nan", 1.5, [2, "inf"]],
                                   "p": {"x": 1.0, "y": 2.0, "z": 0.0, "yaw": "nan"}, "3": None}
    assert strict_json({"b": 1, "a": math.inf}, indent=2, sort_keys=True) == '{\n  "a": "inf",\n  "b": 1\n}'


def test_store_encoding_round_trips_nonfinite_values() -> None:
    """Values that reach the store by another path than a datum: stored as strict JSON,
    read back as the floats they were."""
    from roll_cli.core.geometry import Pose
    from roll_cli.core.values import decode_value, encode_value

    for v in (math.inf, -math.inf):
        kind, num, text = encode_value(v)
        assert _strict_loads(text or "") in ("inf", "-inf")
        assert decode_value(kind, num, text) == v
    kind, num, text = encode_value(math.nan)
    assert math.isnan(decode_value(kind, num, text))
    kind, num, text = encode_value(Pose(1.0, math.inf, 0.0, math.nan))
    _strict_loads(text or "")
    back = decode_value(kind, num, text)
    assert isinstance(back, Pose) and back.y == math.inf and math.isnan(back.yaw)
    kind, num, text = encode_value(2**2000)  # beyond floats: kept exactly, as a JSON number
    assert decode_value(kind, num, text) == 2**2000
    assert decode_value("json", None, "Infinity") == math.inf  # what older stores hold still reads


def test_print_json_is_strict(capsys: pytest.CaptureFixture[str]) -> None:
    from roll_cli.cli.common import print_json

    print_json({"v": [math.inf, math.nan]})
    assert _strict_loads(capsys.readouterr().out) == {"v": ["inf", "nan"]}
