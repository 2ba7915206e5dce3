"""Pure functions every expression may call: math, geometry on poses, aggregates."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from roll_cli.core.errors import EvaluationError
from roll_cli.core.geometry import Pose, bearing, wrap_angle
from roll_cli.core.geometry import distance as _distance
from roll_cli.expr.compiler import MAX_SEQ, Function, size_of


def as_pose(v: Any) -> Pose:
    """Coerce a pose-like value (Pose, dict with x/y[/z/yaw], [x, y(, yaw)]) to a Pose."""
    if isinstance(v, Pose):
        return v
    if isinstance(v, Mapping):
        if "pose" in v:
            return as_pose(v["pose"])
        return Pose(float(v["x"]), float(v["y"]), float(v.get("z", 0.0)), float(v.get("yaw", 0.0)))
    if isinstance(v, Sequence) and not isinstance(v, str) and len(v) in (2, 3, 4):
        vals = [float(a) for a in v]
        if len(vals) == 2:
            return Pose(vals[0], vals[1])
        if len(vals) == 3:
            return Pose(vals[0], vals[1], 0.0, vals[2])
        return Pose(*vals)
    raise EvaluationError(f"not a pose: {v!r}")


def _angle(a: Any, b: Any) -> float:
    """Direction from pose a to pose b relative to a's heading (radians, wrapped)."""
    pa, pb = as_pose(a), as_pose(b)
    return wrap_angle(bearing(pa, pb) - pa.yaw)


def _heading_change(a: Any, b: Any) -> float:
    pa, pb = as_pose(a), as_pose(b)
    return abs(wrap_angle(pb.yaw - pa.yaw))


def _nums(xs: Any) -> list[float]:
    if not isinstance(xs, Sequence) or isinstance(xs, str):
        raise EvaluationError(f"expected a list of numbers, got {type(xs).__name__}")
    if len(xs) > MAX_SEQ:
        raise EvaluationError("list too long")
    return [float(x) for x in xs]


def _mean(xs: Any) -> float | None:
    v = _nums(xs)
    return sum(v) / len(v) if v else None


def _integral(xs: Any, ts: Any) -> float:
    """Trapezoidal integral of samples ``xs`` over times ``ts``."""
    v, t = _nums(xs), _nums(ts)
    if len(v) != len(t):
        raise EvaluationError("integral(values, times) needs lists of equal length")
    return sum((t[i + 1] - t[i]) * (v[i] + v[i + 1]) / 2 for i in range(len(v) - 1))


def _count(xs: Any, value: Any = True) -> int:
    if not isinstance(xs, Sequence) or isinstance(xs, str):
        raise EvaluationError("count() needs a list")
    return sum(1 for x in xs if x == value)


def _fn(f: Any, lo: int, hi: int | None, doc: str) -> Function:
    return Function(fn=f, min_args=lo, max_args=hi, doc=doc)


def _round(x: Any, n: Any = 0) -> float:
    return round(float(x), int(n))


def _min(*a: Any) -> Any:
    return min(a[0]) if len(a) == 1 else min(a)


def _max(*a: Any) -> Any:
    return max(a[0]) if len(a) == 1 else max(a)


def _len(x: Any) -> int:
    return len(x)


def _str(x: Any) -> str:
    if isinstance(x, list | tuple | dict) and size_of(x) > MAX_SEQ:  # before str() builds it
        raise EvaluationError("string too long")
    s = str(x)
    if len(s) > MAX_SEQ:
        raise EvaluationError("string too long")
    return s


STDLIB: dict[str, Function] = {
    "abs": _fn(abs, 1, 1, "absolute value"),
    "min": _fn(_min, 1, None, "smallest of the arguments, or of one list"),
    "max": _fn(_max, 1, None, "largest of the arguments, or of one list"),
    "round": _fn(_round, 1, 2, "round(x, digits=0)"),
    "floor": _fn(math.floor, 1, 1, "round down"),
    "ceil": _fn(math.ceil, 1, 1, "round up"),
    "sqrt": _fn(math.sqrt, 1, 1, "square root"),
    "sin": _fn(math.sin, 1, 1, "sine"),
    "cos": _fn(math.cos, 1, 1, "cosine"),
    "atan2": _fn(math.atan2, 2, 2, "atan2(y, x)"),
    "hypot": _fn(math.hypot, 2, 2, "hypot(dx, dy)"),
    "int": _fn(int, 1, 1, "to integer"),
    "float": _fn(float, 1, 1, "to number"),
    "bool": _fn(bool, 1, 1, "to truth value"),
    "str": _fn(_str, 1, 1, "to text"),
    "len": _fn(_len, 1, 1, "length of a list or text"),
    "sum": _fn(lambda xs: sum(_nums(xs)), 1, 1, "sum of a list"),
    "mean": _fn(_mean, 1, 1, "mean of a list (null if empty)"),
    "integral": _fn(_integral, 2, 2, "integral(values, times), trapezoidal"),
    "count": _fn(_count, 1, 2, "count(list, value=true): how many items equal value"),
    "pose": _fn(as_pose, 1, 1, "the pose of a pose-like value"),
    "make_pose": _fn(lambda x, y, yaw=0.0: Pose(float(x), float(y), 0.0, float(yaw)), 2, 3,
                     "make_pose(x, y, yaw=0)"),
    "distance": _fn(lambda a, b: _distance(as_pose(a), as_pose(b)), 2, 2, "planar distance of two poses"),
    "angle": _fn(_angle, 2, 2, "bearing of b seen from a, relative to a's heading"),
    "heading_change": _fn(_heading_change, 2, 2, "absolute yaw change from pose a to pose b"),
    "wrap_angle": _fn(wrap_angle, 1, 1, "wrap to [-pi, pi)"),
}
