"""The functions the evaluator knows, by MATLAB name (:data:`FUNCTIONS`)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ev3drive.io.matlab.tfalgebra import _fn_c2d, _fn_feedback, _fn_tf, _fn_tfdata
from ev3drive.io.matlab.values import (
    MAX_ELEMENTS,
    ExpressionError,
    TransferFunction,
    Value,
    _array,
    _checked,
    _describe,
    _numeric,
    _simplify,
    _vector,
)


def _elementwise(fn: Callable[[np.ndarray], np.ndarray], name: str,
                 domain: Callable[[np.ndarray], np.ndarray] | None = None,
                 why: str = "is complex: complex values are not supported") -> Callable:
    def call(args: list[Value], nargout: int) -> Value:
        if len(args) != 1:
            raise ExpressionError(f"{name} takes one argument")
        x = _numeric(args[0], name)
        if isinstance(x, TransferFunction):
            raise ExpressionError(f"{name} of a transfer function")
        a = _array(x)
        if domain is not None and not np.all(domain(a)):
            raise ExpressionError(f"{name}({_fmt_arg(x)}) {why}")
        with np.errstate(all="ignore"):
            return _checked(fn(a))
    return call


def _fmt_arg(x: Value) -> str:
    return f"{x:g}" if isinstance(x, float) else _describe(x)


def _sind(a: np.ndarray) -> np.ndarray:
    # as MATLAB: exact at whole multiples of 90 degrees (sind(180) is 0, not 1.2e-16)
    r = np.remainder(a, 360.0)
    out = np.sin(np.radians(r))
    for q, v in ((0.0, 0.0), (90.0, 1.0), (180.0, 0.0), (270.0, -1.0)):
        out = np.where(r == q, v, out)
    return out


def _cosd(a: np.ndarray) -> np.ndarray:
    return _sind(a + 90.0)


def _tand(a: np.ndarray) -> np.ndarray:
    return _sind(a) / _cosd(a)


def _round(a: np.ndarray) -> np.ndarray:
    return np.sign(a) * np.floor(np.abs(a) + 0.5)  # MATLAB rounds half away from zero


def _two(fn: Callable[[np.ndarray, np.ndarray], np.ndarray], name: str,
         nonzero_second: bool = False) -> Callable:
    def call(args: list[Value], nargout: int) -> Value:
        if len(args) != 2:
            raise ExpressionError(f"{name} takes two arguments")
        x, y = (_numeric(v, name) for v in args)
        if isinstance(x, TransferFunction) or isinstance(y, TransferFunction):
            raise ExpressionError(f"{name} of a transfer function")
        a, b = _array(x), _array(y)
        if a.shape != b.shape and a.shape != (1, 1) and b.shape != (1, 1):
            raise ExpressionError(f"sizes do not match for {name}")
        if nonzero_second and np.any(b == 0):
            raise ExpressionError(f"{name} by zero")
        with np.errstate(all="ignore"):
            return _checked(fn(a, b))
    return call


def _size_args(args: list[Value], name: str) -> tuple[int, int]:
    if not 1 <= len(args) <= 2:
        raise ExpressionError(f"{name} takes (n) or (n, m)")
    dims = []
    for v in args:
        v = _numeric(v, name)
        if isinstance(v, np.ndarray | TransferFunction) or not float(v).is_integer() or v < 0:
            raise ExpressionError(f"{name} needs whole sizes, not {_describe(v)}")
        dims.append(int(v))
    r, c = (dims[0], dims[0]) if len(dims) == 1 else (dims[0], dims[1])
    if r * c > MAX_ELEMENTS:
        raise ExpressionError(f"{name} of {r * c} elements (at most {MAX_ELEMENTS})")
    return r, c


def _fn_fill(name: str, fill: Callable[[int, int], np.ndarray]) -> Callable:
    def call(args: list[Value], nargout: int) -> Value:
        return _simplify(fill(*_size_args(args, name)))
    return call


def _fn_minmax(name: str) -> Callable:
    pick = np.minimum if name == "min" else np.maximum

    def call(args: list[Value], nargout: int) -> Value:
        if len(args) == 2:
            return _two(pick, name)(args, nargout)
        if len(args) != 1:
            raise ExpressionError(f"{name} takes one or two arguments")
        v = _vector(args[0], f"the argument of {name}")
        if v.size == 0:
            raise ExpressionError(f"{name} of an empty vector")
        return float(v.min() if name == "min" else v.max())
    return call


def _fn_count(name: str) -> Callable:
    def call(args: list[Value], nargout: int) -> Value:
        if len(args) != 1 or isinstance(args[0], TransferFunction):
            raise ExpressionError(f"{name} takes one array")
        a = _array(_numeric(args[0], name)) if not isinstance(args[0], str) else \
            np.zeros((1, len(args[0])))
        return float(a.size if name == "numel" else (max(a.shape) if a.size else 0))
    return call


def _nonnegative(a: np.ndarray) -> np.ndarray:
    return a >= 0


#: The functions the evaluator knows, by MATLAB name. Anything else is a call that is skipped
#: (a statement) or makes the assignment unknown (an expression).
FUNCTIONS: dict[str, Callable[[list[Value], int], Value]] = {
    "sqrt": _elementwise(np.sqrt, "sqrt", _nonnegative),
    "exp": _elementwise(np.exp, "exp"),
    "log": _elementwise(np.log, "log", lambda a: a > 0,
                        "is not finite or complex (log needs a positive number)"),
    "log10": _elementwise(np.log10, "log10", lambda a: a > 0,
                          "is not finite or complex (log10 needs a positive number)"),
    "log2": _elementwise(np.log2, "log2", lambda a: a > 0,
                         "is not finite or complex (log2 needs a positive number)"),
    "abs": _elementwise(np.abs, "abs"),
    "sin": _elementwise(np.sin, "sin"), "cos": _elementwise(np.cos, "cos"),
    "tan": _elementwise(np.tan, "tan"),
    "asin": _elementwise(np.arcsin, "asin", lambda a: np.abs(a) <= 1),
    "acos": _elementwise(np.arccos, "acos", lambda a: np.abs(a) <= 1),
    "atan": _elementwise(np.arctan, "atan"),
    "sinh": _elementwise(np.sinh, "sinh"), "cosh": _elementwise(np.cosh, "cosh"),
    "tanh": _elementwise(np.tanh, "tanh"),
    "sind": _elementwise(_sind, "sind"), "cosd": _elementwise(_cosd, "cosd"),
    "tand": _elementwise(_tand, "tand"),
    "deg2rad": _elementwise(np.radians, "deg2rad"), "rad2deg": _elementwise(np.degrees, "rad2deg"),
    "round": _elementwise(_round, "round"), "floor": _elementwise(np.floor, "floor"),
    "ceil": _elementwise(np.ceil, "ceil"), "fix": _elementwise(np.trunc, "fix"),
    "sign": _elementwise(np.sign, "sign"),
    "atan2": _two(np.arctan2, "atan2"), "hypot": _two(np.hypot, "hypot"),
    "mod": _two(lambda a, b: a - np.floor(a / b) * b, "mod", nonzero_second=True),
    "rem": _two(lambda a, b: a - np.trunc(a / b) * b, "rem", nonzero_second=True),
    "power": _two(np.power, "power"),
    "min": _fn_minmax("min"), "max": _fn_minmax("max"),
    "zeros": _fn_fill("zeros", lambda r, c: np.zeros((r, c))),
    "ones": _fn_fill("ones", lambda r, c: np.ones((r, c))),
    "eye": _fn_fill("eye", lambda r, c: np.eye(r, c)),
    "numel": _fn_count("numel"), "length": _fn_count("length"),
    "tf": _fn_tf, "c2d": _fn_c2d, "tfdata": _fn_tfdata, "feedback": _fn_feedback,
}
