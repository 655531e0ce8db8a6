"""The values an expression computes, their bounds, and the errors that refuse one."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ev3drive.errors import Ev3DriveError

#: Longest expression evaluated, characters (a lab line is under 100; a 200k-term sum is not).
MAX_EXPR_CHARS = 4000
#: Deepest nesting of parentheses, brackets and signs.
MAX_DEPTH = 40
#: Most elements of one value (matrix, vector, range).
MAX_ELEMENTS = 10_000
#: Highest order of a transfer function.
MAX_ORDER = 20


class ExpressionError(Ev3DriveError):
    """An expression that cannot be evaluated: malformed, unbounded, complex or unsupported."""


class UnknownNameError(ExpressionError):
    """An expression uses a name that has no value."""

    def __init__(self, name: str) -> None:
        self.name = name
        super().__init__(f"unknown name {name!r}")


class UnsupportedCallError(ExpressionError):
    """An expression calls a function ev3drive does not evaluate."""

    def __init__(self, func: str, why: str = "") -> None:
        self.func = func
        super().__init__(why or f"calls {func}, which ev3drive does not evaluate")


@dataclass(frozen=True)
class TransferFunction:
    """A rational transfer function, MATLAB's ``tf`` object.

    Attributes
    ----------
    num, den : tuple of float
        Coefficients in descending powers of ``s`` (continuous) or ``z`` (discrete), as MATLAB
        stores them; ``den`` has a non-zero leading coefficient.
    ts_s : float or None
        Sample period of a discrete transfer function, s; None for a continuous one.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    ts_s: float | None = None

    @property
    def variable(self) -> str:
        """``"s"`` or ``"z"``."""
        return "s" if self.ts_s is None else "z"

    def __str__(self) -> str:
        return (f"tf({_fmt_vec(self.num)}, {_fmt_vec(self.den)}"
                + (f", {self.ts_s:g})" if self.ts_s is not None else ")"))


Value = Any  # float | bool | str | np.ndarray (2-D) | TransferFunction


def _fmt_vec(v: Sequence[float]) -> str:
    return "[" + " ".join(f"{x:.10g}" for x in v) + "]"


def _describe(v: Value) -> str:
    if isinstance(v, bool):
        return "a logical (true/false)"
    if isinstance(v, str):
        return f"text {v!r}"
    if isinstance(v, TransferFunction):
        return f"a transfer function {v}"
    if isinstance(v, np.ndarray):
        return f"a {v.shape[0]}x{v.shape[1]} matrix"
    return f"the number {v!r}"



def _finite(v: float, what: str = "the result") -> float:
    if not math.isfinite(v):
        raise ExpressionError(f"{what} overflows (beyond {sys.float_info.max:.3g})")
    return v


def _array(v: Value) -> np.ndarray:
    if isinstance(v, np.ndarray):
        return v
    return np.array([[float(v)]])


def _simplify(a: np.ndarray) -> Value:
    if a.shape == (1, 1):
        return float(a[0, 0])
    return a


def _checked(a: np.ndarray) -> Value:
    if a.size > MAX_ELEMENTS:
        raise ExpressionError(f"a value of {a.size} elements (at most {MAX_ELEMENTS})")
    if not np.all(np.isfinite(a)):
        raise ExpressionError(f"the result overflows (beyond {sys.float_info.max:.3g}) or is "
                              "undefined")
    return _simplify(a)


def _numeric(v: Value, op: str) -> Value:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, str):
        raise ExpressionError(f"text {v!r} in arithmetic ({op!r})")
    return v


def _vector(v: Value, what: str) -> np.ndarray:
    v = _numeric(v, what)
    if isinstance(v, TransferFunction):
        raise ExpressionError(f"{what} must be numbers, not {_describe(v)}")
    a = _array(v)
    if min(a.shape) > 1:
        raise ExpressionError(f"{what} must be a vector, not {_describe(v)}")
    return a.ravel()


def _positive_scalar(v: Value, what: str) -> float:
    v = _numeric(v, what)
    if isinstance(v, np.ndarray | TransferFunction) or not v > 0:
        raise ExpressionError(f"{what} must be a positive number, not {_describe(v)}")
    return float(v)
