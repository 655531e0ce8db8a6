"""MATLAB's operators on numbers and matrices: ``+ - * / \\ ^``, their element-wise forms,
transposes, ranges, brackets and indexing."""

from __future__ import annotations

import math
import sys

import numpy as np

from ev3drive.io.matlab.tfalgebra import _tf_binary
from ev3drive.io.matlab.values import (
    MAX_ELEMENTS,
    ExpressionError,
    TransferFunction,
    Value,
    _array,
    _checked,
    _describe,
    _finite,
    _numeric,
    _simplify,
)


def _pow(a: float, b: float) -> float:
    if a == 0.0 and b < 0.0:
        raise ExpressionError("division by zero (0 to a negative power)")
    if a < 0.0 and not float(b).is_integer():
        raise ExpressionError(f"({a:g})^({b:g}) is complex: complex values are not supported")
    try:
        return _finite(math.pow(a, b), f"{a:g}^{b:g}")
    except OverflowError:
        raise ExpressionError(f"{a:g}^{b:g} overflows (beyond {sys.float_info.max:.3g})"
                              ) from None


def _scalar_op(op: str, a: float, b: float) -> float:
    if op == "+":
        return _finite(a + b)
    if op == "-":
        return _finite(a - b)
    if op in ("*", ".*"):
        return _finite(a * b)
    if op in ("/", "./", "\\", ".\\"):
        if op in ("\\", ".\\"):
            a, b = b, a
        if b == 0.0:
            raise ExpressionError("division by zero")
        return _finite(a / b)
    return _pow(a, b)


def _binary(op: str, a: Value, b: Value) -> Value:
    if isinstance(a, TransferFunction) or isinstance(b, TransferFunction):
        return _tf_binary(op, a, b)
    a, b = _numeric(a, op), _numeric(b, op)
    if not isinstance(a, np.ndarray) and not isinstance(b, np.ndarray):
        return _scalar_op(op, a, b)
    x, y = _array(a), _array(b)
    scalar = x.shape == (1, 1) or y.shape == (1, 1)
    with np.errstate(all="ignore"):
        if op in ("+", "-", ".*", "./", ".\\", ".^") or (op == "*" and scalar) or (
                op == "/" and y.shape == (1, 1)) or (op == "\\" and x.shape == (1, 1)):
            if not scalar and x.shape != y.shape:
                raise ExpressionError(f"sizes {x.shape[0]}x{x.shape[1]} and "
                                      f"{y.shape[0]}x{y.shape[1]} do not match for {op!r}")
            if op in ("/", "./") and np.any(y == 0):
                raise ExpressionError("division by zero")
            if op in ("\\", ".\\") and np.any(x == 0):
                raise ExpressionError("division by zero")
            if op == ".^":
                base, ex = np.broadcast_arrays(x, y)
                if np.any((base < 0) & (ex != np.round(ex))):
                    raise ExpressionError("a negative number to a fractional power is complex: "
                                          "complex values are not supported")
                if np.any((base == 0) & (ex < 0)):
                    raise ExpressionError("division by zero (0 to a negative power)")
                return _checked(np.power(x, y))
            fn = {"+": np.add, "-": np.subtract, "*": np.multiply, ".*": np.multiply,
                  "/": np.divide, "./": np.divide}.get(op)
            if fn is None:  # left division
                return _checked(np.divide(y, x))
            return _checked(fn(x, y))
        if op == "*":
            if x.shape[1] != y.shape[0]:
                raise ExpressionError(f"inner sizes do not match for '*': "
                                      f"{x.shape[0]}x{x.shape[1]} times {y.shape[0]}x{y.shape[1]}")
            if x.shape[0] * y.shape[1] > MAX_ELEMENTS:
                raise ExpressionError(f"a product of {x.shape[0] * y.shape[1]} elements "
                                      f"(at most {MAX_ELEMENTS})")
            return _checked(x @ y)
    raise ExpressionError(f"{op!r} of matrices (matrix division or power) is not evaluated")


def _negate(v: Value) -> Value:
    if isinstance(v, TransferFunction):
        return TransferFunction(tuple(-c for c in v.num), v.den, v.ts_s)
    v = _numeric(v, "-")
    return -v


def _transpose(v: Value) -> Value:
    if isinstance(v, np.ndarray):
        return v.T.copy()
    if isinstance(v, TransferFunction | str):
        raise ExpressionError(f"transpose of {_describe(v)}")
    return v


def _range(a: Value, step: Value, b: Value) -> Value:
    vals = [_numeric(v, ":") for v in (a, step, b)]
    if any(isinstance(v, np.ndarray | TransferFunction) for v in vals):
        raise ExpressionError("a range a:step:b needs numbers")
    lo, st, hi = (float(v) for v in vals)
    if st == 0 or (hi - lo) / st < 0:
        return np.zeros((1, 0))
    n = math.floor((hi - lo) / st * (1 + 1e-12) + 1e-10) + 1
    if n > MAX_ELEMENTS:
        raise ExpressionError(f"a range of {n} elements (at most {MAX_ELEMENTS})")
    return _simplify((lo + st * np.arange(n))[None, :])


def _concatenate(rows: list[list[Value]]) -> Value:
    blocks = []
    for row in rows:
        parts = []
        for v in row:
            v = _numeric(v, "[...]")
            if isinstance(v, TransferFunction):
                raise ExpressionError("transfer functions in brackets are not evaluated")
            a = _array(v)
            if a.size:
                parts.append(a)
        if not parts:
            continue
        if len({p.shape[0] for p in parts}) > 1:
            raise ExpressionError("elements of a row have different numbers of rows")
        blocks.append(np.hstack(parts))
    if not blocks:
        return np.zeros((0, 0))
    if len({b.shape[1] for b in blocks}) > 1:
        raise ExpressionError("rows of different lengths in [...]")
    return _checked(np.vstack(blocks))


def _index(name: str, v: Value, idx: list[Value]) -> Value:
    if isinstance(v, TransferFunction | str) or not 1 <= len(idx) <= 2:
        raise ExpressionError(f"indexing {name} ({_describe(v)}) is not evaluated")
    a = _array(_numeric(v, "()"))
    ks = []
    for k in idx:
        k = _numeric(k, "()")
        if isinstance(k, np.ndarray | TransferFunction) or not float(k).is_integer() or k < 1:
            raise ExpressionError(f"index of {name} must be a whole number >= 1")
        ks.append(int(k))
    try:
        if len(ks) == 1:
            return float(a.ravel(order="F")[ks[0] - 1])  # MATLAB counts down the columns
        return float(a[ks[0] - 1, ks[1] - 1])
    except IndexError:
        raise ExpressionError(f"index {tuple(ks)} beyond the size of {name} "
                              f"({a.shape[0]}x{a.shape[1]})") from None
