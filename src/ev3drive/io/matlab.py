"""The lab's MATLAB scripts, read and never executed: a bounded evaluator of what they hold.

A lab script (``Robot_model_param.m`` and its later versions) sets the lab's parameters in its
first lines and then often goes on to plot, loop and call Simulink. :func:`read_matlab_script`
evaluates what such a script holds and skips the rest with a note each:

* assignments of numbers, row and column vectors and matrices (``initcond = [0; -0.05; 0; 0]``,
  ``K = [1 2; 3 4]``, ``t = 0:Ts:10``), with ``+ - * / \\ ^`` and their element-wise forms,
  transposes, indexing (``K(2)``), ``pi``, ``eps`` and the functions of :data:`FUNCTIONS`
  (``sqrt``, ``exp``, ``sind``, ``cosd``, ...);
* the transfer-function idioms ``tf([...], [...])``, ``s = tf('s'); C = (Tm0*s+1)/...``,
  ``c2d(C, Ts, 'tustin')`` and ``[num, den] = tfdata(Cd, 'v')``: they are evaluated and compared
  with the open-loop controller ev3drive builds itself from Km0, Tm0, To and Ts;
* plotting (``figure``, ``plot``, ``hold on``, ...), Simulink commands, other function calls,
  ``for``/``while``/``if``/``switch``/``try`` blocks and local functions are skipped with a note
  naming ``file:line``; ``clear``, ``clc``, ``close`` and ``format`` are skipped silently.

A script is refused (:class:`~ev3drive.errors.ParameterError` naming ``file:line``) only when a
value the run needs, one of the lab's names (:data:`~ev3drive.model.params.LAB_ALIASES`), is
malformed, cannot be evaluated, or is set only inside a skipped block.

The evaluator is bounded, so no file can make it crash or run long: an expression has at most
:data:`MAX_EXPR_CHARS` characters and :data:`MAX_DEPTH` levels of nesting, a value at most
:data:`MAX_ELEMENTS` elements, a transfer function at most order :data:`MAX_ORDER`; a result that
overflows a float (``10^400``, ``exp(1000)``) or is complex (``sqrt(-1)``, ``(-8)^(1/3)``,
``2i``) is refused. ``^`` is left-associative as in MATLAB (``9^9^9`` is ``(9^9)^9``).
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.model.controllers import tustin_open_loop_coeffs
from ev3drive.model.params import LAB_ALIASES, LabParams

__all__ = [
    "ExpressionError",
    "UnknownNameError",
    "UnsupportedCallError",
    "TransferFunction",
    "MatlabScript",
    "FUNCTIONS",
    "MAX_EXPR_CHARS",
    "MAX_DEPTH",
    "MAX_ELEMENTS",
    "MAX_ORDER",
    "evaluate",
    "safe_eval",
    "read_matlab_script",
]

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


# --------------------------------------------------------------------------------------------
# Tokens
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Tok:
    kind: str  # "num", "name", "str", "op", "end"
    text: str
    value: Any
    space: bool  # whitespace before the token (separates matrix elements)


# MATLAB's names and numbers are ASCII ('¹'.isdigit() and 'º'.isalpha() are true in Python)
_DIGITS = frozenset("0123456789")
_LETTERS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ")
_WORD_CHARS = _DIGITS | _LETTERS | {"_"}
_NUM = re.compile(r"(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eEdD][+-]?[0-9]+)?")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_OPS = (".^", ".*", "./", ".\\", ".'", "==", "~=", "<=", ">=", "&&", "||", "+", "-", "*", "/",
        "\\", "^", "(", ")", "[", "]", "{", "}", ",", ";", ":", "=", "<", ">", "&", "|", "~",
        "!", "@", ".")
_CLOSERS = (")", "]", "}", "'", ".'")


def _tokenize(text: str) -> list[_Tok]:
    toks: list[_Tok] = []
    i, n, space = 0, len(text), False
    while i < n:
        c = text[i]
        if c in " \t\r\n":
            space, i = True, i + 1
            continue
        prev = toks[-1] if toks else None
        if c == "'" and prev is not None and not space and (
                prev.kind in ("num", "name") or prev.text in _CLOSERS):
            toks.append(_Tok("op", "'", None, space))
            i += 1
        elif c in "'\"":
            j, buf = i + 1, []
            while True:
                if j >= n:
                    raise ExpressionError(f"unterminated text {text[i:i + 20]!r}")
                if text[j] == c:
                    if j + 1 < n and text[j + 1] == c:  # '' inside '...' is one quote
                        buf.append(c)
                        j += 2
                        continue
                    break
                buf.append(text[j])
                j += 1
            toks.append(_Tok("str", text[i:j + 1], "".join(buf), space))
            i = j + 1
        elif c in _DIGITS or (c == "." and i + 1 < n and text[i + 1] in _DIGITS):
            m = _NUM.match(text, i)
            assert m is not None  # a digit always starts a number
            lit, i = m.group(), m.end()
            if i < n and text[i] in "ij" and not (i + 1 < n and text[i + 1] in _WORD_CHARS):
                raise ExpressionError(f"{lit}{text[i]} is complex: complex numbers are not "
                                      "supported")
            if i < n and text[i] in _WORD_CHARS:
                raise ExpressionError(f"malformed number {text[m.start():i + 1]!r}")
            value = float(lit.replace("d", "e").replace("D", "e"))
            if not math.isfinite(value):
                raise ExpressionError(f"{lit} is too large (beyond {sys.float_info.max:.3g})")
            toks.append(_Tok("num", lit, value, space))
        elif c in _LETTERS:
            m = _NAME.match(text, i)
            assert m is not None
            toks.append(_Tok("name", m.group(), None, space))
            i = m.end()
        else:
            op = next((o for o in _OPS if text.startswith(o, i)), None)
            if op is None:
                raise ExpressionError(f"unexpected character {c!r}")
            toks.append(_Tok("op", op, None, space))
            i += len(op)
        space = False
    toks.append(_Tok("end", "", None, space))
    return toks


# --------------------------------------------------------------------------------------------
# Arithmetic on values
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# Transfer functions
# --------------------------------------------------------------------------------------------

def _trim(p: np.ndarray) -> np.ndarray:
    nz = np.flatnonzero(p)
    return p[nz[0]:] if nz.size else np.zeros(1)


def _make_tf(num: np.ndarray, den: np.ndarray, ts: float | None) -> TransferFunction:
    num, den = _trim(np.asarray(num, dtype=float)), _trim(np.asarray(den, dtype=float))
    if not np.any(den):
        raise ExpressionError("a transfer function with a zero denominator")
    if max(num.size, den.size) - 1 > MAX_ORDER:
        raise ExpressionError(f"a transfer function of order {max(num.size, den.size) - 1} "
                              f"(at most {MAX_ORDER})")
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise ExpressionError("a transfer function with coefficients that overflow")
    return TransferFunction(tuple(float(c) for c in num), tuple(float(c) for c in den), ts)


def _as_tf(v: Value, ts: float | None) -> TransferFunction:
    if isinstance(v, TransferFunction):
        return v
    v = _numeric(v, "tf")
    if isinstance(v, np.ndarray):
        raise ExpressionError(f"{_describe(v)} combined with a transfer function")
    return TransferFunction((float(v),), (1.0,), ts)


def _tf_binary(op: str, a: Value, b: Value) -> TransferFunction:
    ts = a.ts_s if isinstance(a, TransferFunction) else b.ts_s
    if op in ("^", ".^"):
        if not isinstance(a, TransferFunction) or isinstance(b, TransferFunction):
            raise ExpressionError("only a transfer function to a whole power is evaluated")
        n = _numeric(b, op)
        if isinstance(n, np.ndarray) or not float(n).is_integer() or abs(n) > MAX_ORDER:
            raise ExpressionError(f"a transfer function to the power {b!r} (whole powers up to "
                                  f"{MAX_ORDER} only)")
        out = TransferFunction((1.0,), (1.0,), a.ts_s)
        for _ in range(int(abs(n))):
            out = _tf_binary("*", out, a)
        return out if n >= 0 else _tf_binary("/", TransferFunction((1.0,), (1.0,), a.ts_s), out)
    x, y = _as_tf(a, ts), _as_tf(b, ts)
    if x.ts_s != y.ts_s:
        raise ExpressionError("a continuous and a discrete transfer function (or two sample "
                              "periods) combined")
    n1, d1, n2, d2 = (np.array(p) for p in (x.num, x.den, y.num, y.den))
    with np.errstate(all="ignore"):
        if op in ("+", "-"):
            right = np.polymul(n2, d1)
            num = np.polyadd(np.polymul(n1, d2), right if op == "+" else -right)
            return _make_tf(num, np.polymul(d1, d2), ts)
        if op in ("*", ".*"):
            return _make_tf(np.polymul(n1, n2), np.polymul(d1, d2), ts)
        if op in ("/", "./"):
            if not np.any(n2):
                raise ExpressionError("division by a zero transfer function")
            return _make_tf(np.polymul(n1, d2), np.polymul(d1, n2), ts)
    raise ExpressionError(f"{op!r} of transfer functions is not evaluated")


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


def _fn_tf(args: list[Value], nargout: int) -> Value:
    if args and isinstance(args[0], str):
        var = args[0]
        if var == "s" and len(args) == 1:
            return TransferFunction((1.0, 0.0), (1.0,), None)
        if var == "z" and len(args) == 2:
            return TransferFunction((1.0, 0.0), (1.0,), _positive_scalar(args[1], "Ts of tf"))
        raise ExpressionError("tf('s') or tf('z', Ts) are the text forms evaluated")
    if len(args) == 1:
        return _as_tf(args[0], None)
    if len(args) not in (2, 3):
        raise ExpressionError("tf takes (num, den) or (num, den, Ts)")
    ts = _positive_scalar(args[2], "Ts of tf") if len(args) == 3 else None
    return _make_tf(_vector(args[0], "the numerator of tf"),
                    _vector(args[1], "the denominator of tf"), ts)


def _fn_c2d(args: list[Value], nargout: int) -> Value:
    if len(args) not in (2, 3) or not isinstance(args[0], TransferFunction):
        raise ExpressionError("c2d takes (continuous tf, Ts) or (tf, Ts, method)")
    sys_, ts = args[0], _positive_scalar(args[1], "Ts of c2d")
    method = args[2] if len(args) == 3 else "zoh"  # MATLAB's default
    if sys_.ts_s is not None:
        raise ExpressionError("c2d of a transfer function that is already discrete")
    if not isinstance(method, str) or method not in _C2D_METHODS:
        raise UnsupportedCallError("c2d", f"c2d method {method!r} is not evaluated (known: "
                                   f"{sorted(_C2D_METHODS)})")
    if len(sys_.num) > len(sys_.den):
        raise ExpressionError(f"c2d of an improper transfer function {sys_}")
    from scipy.signal import cont2discrete  # only scripts that discretise pay for scipy

    with np.errstate(all="ignore"):
        num, den, _ = cont2discrete((np.array(sys_.num), np.array(sys_.den)), ts,
                                    method=_C2D_METHODS[method])
    num, den = np.atleast_1d(np.squeeze(num)), np.atleast_1d(den)
    return _make_tf(num / den[0], den / den[0], ts)


_C2D_METHODS = {"tustin": "bilinear", "zoh": "zoh", "foh": "foh"}


def _fn_tfdata(args: list[Value], nargout: int) -> Value:
    if not 1 <= len(args) <= 2 or not isinstance(args[0], TransferFunction):
        raise ExpressionError("tfdata takes (tf) or (tf, 'v')")
    t = args[0]
    n = max(len(t.num), len(t.den))
    # MATLAB pads both to one length: for a discrete tf they are then powers of z^-1 as well
    num = np.concatenate([np.zeros(n - len(t.num)), t.num])[None, :]
    den = np.concatenate([np.zeros(n - len(t.den)), t.den])[None, :]
    if nargout > 2:
        raise ExpressionError("tfdata returns two values (num, den) here")
    return (_simplify(num), _simplify(den)) if nargout == 2 else _simplify(num)


def _fn_feedback(args: list[Value], nargout: int) -> Value:
    if len(args) not in (1, 2):
        raise ExpressionError("feedback takes (G) or (G, H)")
    g = args[0]
    h = args[1] if len(args) == 2 else 1.0
    return _tf_binary("/", g, _tf_binary("+", 1.0, _tf_binary("*", g, h)))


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
_MULTI_OUTPUT = {"tfdata"}
_CONSTANTS: dict[str, Value] = {"pi": math.pi, "eps": sys.float_info.epsilon, "true": True,
                                "false": False}
_NOT_FINITE = {"Inf", "inf", "NaN", "nan", "NA"}
_IMAGINARY = {"i", "j", "1i", "1j"}


# --------------------------------------------------------------------------------------------
# Parser-evaluator
# --------------------------------------------------------------------------------------------

class _Parser:
    """Recursive descent over MATLAB's expression grammar, evaluating as it parses.

    Precedence, lowest first: ``:`` ranges; ``+ -``; ``* / \\ .* ./ .\\``; unary ``+ -``;
    ``^ .^`` (left-associative; the exponent may carry a sign, ``2^-1``); postfix transpose,
    calls and indexing. Comparisons and logical operators are refused.
    """

    def __init__(self, text: str, env: dict[str, Value]) -> None:
        self.toks = _tokenize(text)
        self.i = 0
        self.env = env
        self.depth = 0
        self.matrix = [False]  # inside [...] directly: whitespace separates elements

    def peek(self, k: int = 0) -> _Tok:
        return self.toks[min(self.i + k, len(self.toks) - 1)]

    def take(self) -> _Tok:
        t = self.toks[self.i]
        self.i = min(self.i + 1, len(self.toks) - 1)
        return t

    def is_op(self, *ops: str, k: int = 0) -> bool:
        t = self.peek(k)
        return t.kind == "op" and t.text in ops

    def expect(self, op: str) -> None:
        t = self.take()
        if t.kind != "op" or t.text != op:
            got = "the end of the expression" if t.kind == "end" else repr(t.text)
            raise ExpressionError(f"expected {op!r}, found {got}")

    def enter(self) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise ExpressionError(f"nested more than {MAX_DEPTH} levels deep")

    def parse(self, nargout: int = 1) -> Value:
        if nargout > 1:
            t = self.take()
            if t.kind != "name" or not self.is_op("(") or t.text not in _MULTI_OUTPUT:
                raise ExpressionError(f"only {sorted(_MULTI_OUTPUT)} return several values")
            value = self.call(t.text, nargout)
        else:
            value = self.expr()
        if self.peek().kind != "end":
            raise ExpressionError(f"unexpected {self.peek().text!r}")
        if isinstance(value, tuple) and nargout == 1:
            value = value[0]
        return value

    def expr(self) -> Value:
        self.enter()
        first = self.additive()
        if self.is_op(":"):
            self.take()
            second = self.additive()
            if self.is_op(":"):
                self.take()
                value = _range(first, second, self.additive())
            else:
                value = _range(first, 1.0, second)
        else:
            value = first
        self.depth -= 1
        return value

    def additive(self) -> Value:
        v = self.multiplicative()
        while True:
            t = self.peek()
            if t.kind == "op" and t.text in ("+", "-"):
                if self.matrix[-1] and t.space and not self.peek(1).space:
                    break  # [1 -2]: a new element with a sign
                self.take()
                v = _binary(t.text, v, self.multiplicative())
            elif t.kind == "op" and t.text in ("==", "~=", "<", ">", "<=", ">=", "&", "|",
                                                "&&", "||"):
                raise ExpressionError(f"comparisons and logical operators ({t.text!r}) are "
                                      "not evaluated")
            else:
                return v
        return v

    def multiplicative(self) -> Value:
        v = self.unary()
        while self.is_op("*", "/", ".*", "./", "\\", ".\\"):
            op = self.take().text
            v = _binary(op, v, self.unary())
        return v

    def unary(self) -> Value:
        if self.is_op("+", "-"):
            op = self.take().text
            self.enter()
            v = self.unary()
            self.depth -= 1
            return _negate(v) if op == "-" else _numeric(v, "+")
        if self.is_op("~", "!"):
            raise ExpressionError("logical not is not evaluated")
        return self.power()

    def power(self) -> Value:
        v = self.postfix()
        while self.is_op("^", ".^"):
            op = self.take().text
            v = _binary(op, v, self.exponent())
        return v

    def exponent(self) -> Value:
        if self.is_op("+", "-"):
            op = self.take().text
            self.enter()
            v = self.exponent()
            self.depth -= 1
            return _negate(v) if op == "-" else v
        return self.postfix()

    def postfix(self) -> Value:
        v = self.primary()
        while self.is_op("'", ".'"):
            self.take()
            v = _transpose(v)
        return v

    def primary(self) -> Value:
        t = self.take()
        if t.kind == "num":
            return t.value
        if t.kind == "str":
            return t.value
        if t.kind == "name":
            if self.is_op("(") and not (self.matrix[-1] and self.peek().space):
                return self.call(t.text, 1)
            return self.lookup(t.text)
        if t.kind == "op" and t.text == "(":
            self.matrix.append(False)
            v = self.expr()
            self.expect(")")
            self.matrix.pop()
            return v
        if t.kind == "op" and t.text == "[":
            return self.matrix_literal()
        if t.kind == "op" and t.text == "{":
            raise ExpressionError("cell arrays ({...}) are not evaluated")
        if t.kind == "op" and t.text == "@":
            raise ExpressionError("function handles (@) are not evaluated")
        if t.kind == "end":
            raise ExpressionError("incomplete expression")
        raise ExpressionError(f"unexpected {t.text!r}")

    def lookup(self, name: str) -> Value:
        if name in self.env:
            return self.env[name]
        if name in _CONSTANTS:
            return _CONSTANTS[name]
        if name in _NOT_FINITE:
            raise ExpressionError(f"{name} is not finite")
        if name in _IMAGINARY:
            raise ExpressionError(f"{name} is the imaginary unit here: complex values are not "
                                  "supported")
        if name in FUNCTIONS:
            raise ExpressionError(f"{name} needs arguments")
        raise UnknownNameError(name)

    def arguments(self) -> list[Value]:
        self.expect("(")
        self.enter()
        self.matrix.append(False)
        args: list[Value] = []
        if not self.is_op(")"):
            while True:
                args.append(self.expr())
                if self.is_op(","):
                    self.take()
                    continue
                break
        self.expect(")")
        self.matrix.pop()
        self.depth -= 1
        return args

    def call(self, name: str, nargout: int) -> Value:
        if name in self.env:  # indexing a variable
            return _index(name, self.env[name], self.arguments())
        if name not in FUNCTIONS:
            raise UnsupportedCallError(name)
        args = self.arguments()
        return FUNCTIONS[name](args, nargout)

    def matrix_literal(self) -> Value:
        self.enter()
        self.matrix.append(True)
        rows: list[list[Value]] = []
        row: list[Value] = []
        while True:
            t = self.peek()
            if t.kind == "op" and t.text == "]":
                self.take()
                break
            if t.kind == "end":
                raise ExpressionError("'[' is not closed")
            if t.kind == "op" and t.text == ";":
                self.take()
                rows.append(row)
                row = []
                continue
            if t.kind == "op" and t.text == ",":
                self.take()
                continue
            row.append(self.expr())
        rows.append(row)
        self.matrix.pop()
        self.depth -= 1
        return _concatenate(rows)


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


def evaluate(expr: str, names: dict[str, Value] | None = None, *, nargout: int = 1) -> Value:
    """Evaluate one MATLAB expression (never executed: parsed and computed here).

    Parameters
    ----------
    expr : str
        The expression, e.g. ``"Km0*[To*To 2*To 1]"``.
    names : dict, optional
        Values of the names it may use.
    nargout : int
        Number of values wanted (2 for ``tfdata``).

    Returns
    -------
    float, bool, str, ndarray (2-D) or TransferFunction
        A 1x1 result is a float; with ``nargout > 1`` a tuple.

    Raises
    ------
    ExpressionError
        Malformed, too long or too deep, overflowing, complex, or using an unknown name
        (:class:`UnknownNameError`) or function (:class:`UnsupportedCallError`).
    """
    text = expr.strip()
    if len(text) > MAX_EXPR_CHARS:
        raise ExpressionError(f"an expression of {len(text)} characters (at most "
                              f"{MAX_EXPR_CHARS})")
    if not text:
        raise ExpressionError("empty expression")
    return _Parser(text, dict(names or {})).parse(nargout)


def safe_eval(expr: str, names: dict[str, float] | None = None) -> float:
    """Evaluate an arithmetic expression to one finite real number, without ``eval``.

    Accepts what :func:`evaluate` accepts (``1/6``, ``2*Ts``, ``To^2``, ``sqrt(2)``, ``pi``)
    when the result is a single number.

    Raises
    ------
    ExpressionError
        (a ``ValueError``) for anything else, with the reason.
    """
    value = evaluate(expr, names)
    if isinstance(value, bool) or not isinstance(value, float):
        raise ExpressionError(f"{expr.strip()!r} is {_describe(value)}, not a number")
    return value


# --------------------------------------------------------------------------------------------
# Scripts
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MatlabScript:
    """What :func:`read_matlab_script` found in a script.

    Attributes
    ----------
    values : dict of str to float
        The lab's parameters, by their lab names (``Km``, ``Ts``, ...).
    lines : dict of str to int
        The line of the assignment each value comes from.
    notes : tuple of str
        One line per statement skipped or recognised, ``file:line: ...``.
    hints : dict of str to str
        For a lab name, the likely mix-up behind its value (``Km = Ke``).
    """

    values: dict[str, float]
    lines: dict[str, int]
    notes: tuple[str, ...]
    hints: dict[str, str] = field(default_factory=dict)


_HOUSEKEEPING = {"clear", "clc", "close", "format", "clearvars", "more", "warning", "beep",
                 "tic", "toc", "diary", "echo", "pause", "home"}
_PLOTTING = {"figure", "plot", "plot3", "hold", "grid", "xlabel", "ylabel", "zlabel", "title",
             "legend", "axis", "xlim", "ylim", "zlim", "clf", "cla", "subplot", "stairs", "stem",
             "bar", "scatter", "semilogx", "semilogy", "loglog", "text", "line", "drawnow",
             "print", "saveas", "colorbar", "sgtitle", "bode", "bodeplot", "step", "impulse",
             "nyquist", "nichols", "rlocus", "margin", "pzmap", "lsim", "sisotool",
             "rltool", "gcf", "gca", "set", "box", "shg"}
_SIMULINK = {"open_system", "sim", "set_param", "get_param", "load_system", "close_system",
             "save_system", "simset", "simulink", "slbuild", "find_system"}
_BLOCKS = {"for", "parfor", "while", "if", "switch", "try", "function"}
_BLOCK_END = re.compile(r"^end(?:for|while|if|switch|function|try|_try_catch)?$")
_BRANCHES = {"else", "elseif", "case", "otherwise", "catch", "break", "continue", "return"}
_WORD = re.compile(r"^([A-Za-z]\w*)", re.ASCII)
_MULTI = re.compile(r"^\[\s*((?:[A-Za-z]\w*|~)(?:\s*,?\s*(?:[A-Za-z]\w*|~))*)\s*\]$", re.ASCII)
_FOR_VAR = re.compile(r"^(?:par)?for\s*\(?\s*([A-Za-z]\w*)\s*=", re.ASCII)
#: Names that usually hold a motor's back-EMF or torque constant (V s/rad, N m/A).
_BACK_EMF = re.compile(r"^(?:k_?[ebtv]\w*|kemf\w*|kb\w*|emf\w*)$", re.IGNORECASE | re.ASCII)


def _short(stmt: str) -> str:
    """A statement as shown in a message (a 200k-term line is not printed whole)."""
    return stmt if len(stmt) <= 80 else stmt[:77] + "..."


def _scan(line: str) -> tuple[str, bool]:
    """Return ``line`` without its comment and whether it ends in ``...`` (continued)."""
    out: list[str] = []
    quote: str | None = None
    i = 0
    while i < len(line):
        ch = line[i]
        if quote:
            out.append(ch)
            if ch == quote:
                quote = None
            i += 1
            continue
        if ch == '"' or (ch == "'" and (not out or out[-1] in " \t=([{,;+-*/^:<>&|~!")):
            quote = ch
        elif ch == "%":
            break
        elif line.startswith("...", i):
            return "".join(out), True
        out.append(ch)
        i += 1
    return "".join(out), False


def _depths(text: str) -> tuple[int, int]:
    """Open ``[``/``{`` and ``(`` at the end of ``text`` (outside quotes)."""
    sq = par = 0
    quote: str | None = None
    prev = ""
    for ch in text:
        if quote:
            if ch == quote:
                quote = None
        elif ch == '"' or (ch == "'" and (not prev or prev in " \t=([{,;+-*/^:<>&|~!")):
            quote = ch
        elif ch in "[{":
            sq += 1
        elif ch in "]}":
            sq -= 1
        elif ch == "(":
            par += 1
        elif ch == ")":
            par -= 1
        prev = ch
    return sq, par


def _logical_lines(text: str) -> list[tuple[int, str]]:
    """Join continued lines (``...`` and open brackets) and drop comments and block comments."""
    out: list[tuple[int, str]] = []
    pending: tuple[int, str] | None = None
    in_block = False
    for no, raw in enumerate(text.splitlines(), 1):
        s = raw.strip()
        if in_block:
            in_block = s != "%}"
            continue
        if s == "%{":
            in_block = True
            continue
        code, continued = _scan(raw)
        start, buf = (pending[0], pending[1] + code) if pending else (no, code)
        if len(buf) > 2 * MAX_EXPR_CHARS:  # keep joining bounded; evaluation refuses it
            out.append((start, buf))
            pending = None
            continue
        sq, _ = _depths(buf)
        if continued:
            pending = (start, buf + " ")
        elif sq > 0:
            pending = (start, buf + ";")  # a newline inside brackets separates rows
        else:
            out.append((start, buf))
            pending = None
    if pending:
        out.append(pending)
    return out


def _statements(code: str) -> list[str]:
    """Split on ``;`` and ``,`` outside brackets and quotes (MATLAB statement separators)."""
    parts: list[str] = []
    cur: list[str] = []
    depth = 0
    quote: str | None = None
    for ch in code:
        if quote:
            if ch == quote:
                quote = None
        elif ch == '"' or (ch == "'" and (not cur or cur[-1] in " \t=([{,;+-*/^:<>&|~!")):
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth = max(depth - 1, 0)
        if ch in ";," and depth == 0 and quote is None:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts if p.strip()]


def _split_assignment(stmt: str) -> tuple[str, str] | None:
    """``(lhs, rhs)`` at the first ``=`` outside brackets and quotes that is not ``==``."""
    depth = 0
    quote: str | None = None
    prev = ""
    for i, ch in enumerate(stmt):
        if quote:
            if ch == quote:
                quote = None
        elif ch == '"' or (ch == "'" and (not prev or prev in " \t=([{,;+-*/^:<>&|~!")):
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        elif ch == "=" and depth == 0 and prev not in "=<>~!" and stmt[i + 1:i + 2] != "=":
            return stmt[:i].strip(), stmt[i + 1:].strip()
        prev = ch
    return None


@dataclass
class _Block:
    kind: str
    start: int
    var: str | None
    depth: int = 1
    assigned: dict[str, int] = field(default_factory=dict)


class _ScriptReader:
    def __init__(self, source: str) -> None:
        self.source = source
        self.env: dict[str, Value] = {}
        self.line_of: dict[str, int] = {}
        self.values: dict[str, float] = {}
        self.lines: dict[str, int] = {}
        self.hints: dict[str, str] = {}
        self.notes: list[tuple[int, str]] = []  # (line, note): sorted by line at the end
        self.unknown: dict[str, tuple[str, int]] = {}  # name -> (why it has no value, line)
        self.block: _Block | None = None
        self.tfs: list[tuple[str, int, TransferFunction]] = []
        self.tfdata: list[tuple[tuple[str, str], int, np.ndarray, np.ndarray, float]] = []

    def where(self, line: int, end: int | None = None) -> str:
        return f"{self.source}:{line}" + (f"-{end}" if end is not None and end != line else "")

    def note(self, line: int, text: str) -> None:
        self.notes.append((line, f"{self.where(line)}: {text}"))

    # -- statements ------------------------------------------------------------------------
    def statement(self, line: int, stmt: str) -> None:
        m = _WORD.match(stmt)
        word = m.group(1) if m else ""
        rest = stmt[len(word):].lstrip()
        is_assign = rest.startswith("=") and not rest.startswith("==")
        if self.block is not None:
            self.in_block(line, stmt, word, is_assign)
            return
        if word in _BLOCKS and not is_assign:
            fv = _FOR_VAR.match(stmt)
            self.block = _Block(word, line, fv.group(1) if fv else None)
            return
        if (_BLOCK_END.match(stmt) or word in _BRANCHES) and not is_assign:
            self.note(line, f"'{stmt}' outside a block; ignored")
            return
        parts = _split_assignment(stmt)
        if parts is not None:
            lhs, rhs = parts
            if _WORD.fullmatch(lhs):
                self.assign(line, stmt, lhs, rhs)
                return
            multi = _MULTI.match(lhs)
            if multi:
                names = [n for n in re.split(r"[\s,]+", multi.group(1)) if n]
                self.assign_many(line, stmt, names, rhs)
                return
            base = _WORD.match(lhs)
            if base and base.group(1) in LAB_ALIASES:
                raise ParameterError(self.where(line), _short(stmt), f"{base.group(1)} must be "
                                     f"a single number; '{lhs} = ...' makes it an array")
            if base:
                self.forget(base.group(1), f"{base.group(1)} is changed on line {line} by "
                            f"'{lhs} = ...', which is not evaluated", line)
            self.note(line, f"'{stmt}' assigns part of a variable ({lhs}); not evaluated, "
                      "skipped")
            return
        self.command(line, stmt, word, rest)

    def command(self, line: int, stmt: str, word: str, rest: str) -> None:
        if word in _HOUSEKEEPING:
            return
        if word in _PLOTTING:
            self.note(line, f"'{stmt}' is plotting; skipped")
        elif word.lower() in _SIMULINK:
            self.note(line, f"'{stmt}' is a Simulink command (ev3drive is the simulator); "
                      "skipped")
        elif word and (word in self.env or word in FUNCTIONS) and (
                rest == "" or rest.startswith("(")):
            self.note(line, f"'{stmt}' displays a value; skipped")
        elif word and (rest == "" or rest.startswith("(") or rest[0].isalpha() or rest[0] in "'\""):
            self.note(line, f"'{stmt}' calls {word}, which ev3drive does not run; skipped")
        else:
            self.note(line, f"'{stmt}' is not an assignment; ignored")

    def in_block(self, line: int, stmt: str, word: str, is_assign: bool) -> None:
        b = self.block
        assert b is not None
        if word in _BLOCKS and not is_assign:
            b.depth += 1
            return
        if _BLOCK_END.match(stmt):
            b.depth -= 1
            if b.depth == 0:
                self.close_block(line)
            return
        parts = _split_assignment(stmt)
        if parts is not None:
            lhs = parts[0]
            names = [lhs] if _WORD.fullmatch(lhs) else (
                re.split(r"[\s,]+", _MULTI.match(lhs).group(1)) if _MULTI.match(lhs) else [])
            for n in names:
                if n and n != "~":
                    b.assigned.setdefault(n, line)

    def close_block(self, end: int | None) -> None:
        b = self.block
        assert b is not None
        self.block = None
        what = {"for": "for loop", "parfor": "parfor loop", "while": "while loop",
                "if": "if block", "switch": "switch block", "try": "try block",
                "function": "function definition"}[b.kind]
        text = f"{self.where(b.start, end)}: {what}" + (f" over {b.var}" if b.var else "")
        text += (" skipped" if b.kind == "function" else
                 " skipped (ev3drive evaluates the script's assignments; it does not run loops "
                 "or branches)")
        if end is None and b.kind != "function":
            text += "; it is not closed by 'end'"
        kept = [n for n in b.assigned if n in self.env]
        only = [n for n in b.assigned if n not in self.env]
        if only:
            text += "; it assigns " + ", ".join(only)
        if kept:
            text += "; " + ", ".join(f"{n} keeps its value from line {self.line_of[n]}"
                                     for n in kept)
        self.notes.append((b.start, text))
        lines = (f"line {b.start}" if end == b.start else
                 f"lines {b.start}-{end}" if end is not None else f"line {b.start} on")
        inside = f"the {what} at {lines}, which ev3drive does not run"
        for n in only:
            if n != b.var:
                self.unknown[n] = (f"{n} is assigned only inside {inside}", b.assigned[n])
        if b.var and b.var not in self.env:
            self.unknown[b.var] = (f"{b.var} is the variable of {inside}", b.start)

    def forget(self, name: str, why: str, line: int) -> None:
        self.env.pop(name, None)
        self.unknown[name] = (why, line)

    def explain(self, exc: ExpressionError) -> str:
        if isinstance(exc, UnknownNameError) and exc.name in self.unknown:
            return self.unknown[exc.name][0]
        return str(exc)

    def assign(self, line: int, stmt: str, name: str, rhs: str) -> None:
        where = self.where(line)
        is_lab = name in LAB_ALIASES
        try:
            value = evaluate(rhs, self.env)
        except ExpressionError as exc:
            reason = self.explain(exc)
            if is_lab:
                raise ParameterError(where, _short(stmt), f"{name} cannot be evaluated: {reason}"
                                     ) from None
            self.forget(name, f"{name} (line {line}) is not evaluated: {reason}", line)
            self.note(line, f"'{name}' is not evaluated ({reason}); ignored")
            return
        self.env[name] = value
        self.line_of[name] = line
        self.unknown.pop(name, None)
        if is_lab:
            if isinstance(value, bool) or not isinstance(value, float):
                raise ParameterError(where, _short(stmt), f"{name} must be a number, not "
                                     f"{_describe(value)}")
            self.values[name] = value
            self.lines[name] = line
            self.check_mixup(line, name, rhs)
        elif isinstance(value, TransferFunction):
            self.tfs.append((name, line, value))
        else:
            self.note(line, f"'{name}' is not a lab parameter ev3drive uses; ignored")

    def assign_many(self, line: int, stmt: str, names: list[str], rhs: str) -> None:
        targets = [n for n in names if n != "~"]
        lab = [n for n in targets if n in LAB_ALIASES]
        if lab:
            raise ParameterError(self.where(line), _short(stmt),
                                 f"{lab[0]} must be a single number assigned on its own")
        try:
            values = evaluate(rhs, self.env, nargout=len(names))
        except ExpressionError as exc:
            reason = self.explain(exc)
            for n in targets:
                self.forget(n, f"{n} (line {line}) is not evaluated: {reason}", line)
            self.note(line, f"'{stmt}' is not evaluated ({reason}); ignored")
            return
        for n, v in zip(names, values, strict=True):
            if n != "~":
                self.env[n] = v
                self.line_of[n] = line
                self.unknown.pop(n, None)
        m = re.match(r"^tfdata\s*\(\s*([A-Za-z]\w*)", rhs)
        tf = self.env.get(m.group(1)) if m else None
        if len(names) == 2 and isinstance(tf, TransferFunction) and tf.ts_s is not None:
            self.tfdata.append(((names[0], names[1]), line, _array(values[0]).ravel(),
                                _array(values[1]).ravel(), tf.ts_s))
        else:
            self.note(line, f"{', '.join(targets)} are not lab parameters ev3drive uses; "
                      "ignored")

    def check_mixup(self, line: int, name: str, rhs: str) -> None:
        src = rhs.strip()
        if name in ("Km", "Km0") and _WORD.fullmatch(src) and _BACK_EMF.match(src):
            at = f" (line {self.line_of[src]})" if src in self.line_of else ""
            self.hints[name] = (f"{name} = {src} copies {src}{at}, which looks like a back-EMF "
                                "or torque constant (V s/rad, N m/A), not the gain of "
                                "G(s) = Km/(s(Tm s+1)) in deg/(s %)")
            self.note(line, f"{self.hints[name]}: check its units")

    # -- the end -----------------------------------------------------------------------------
    def finish(self) -> MatlabScript:
        if self.block is not None:
            self.close_block(None)
        for name in LAB_ALIASES:
            if name not in self.values and name in self.unknown:
                why, line = self.unknown[name]
                raise ParameterError(self.where(line), name, f"the run needs {name}: {why}; "
                                     "assign it outside the block")
        self.controller_notes()
        notes = tuple(n for _, n in sorted(self.notes, key=lambda item: item[0]))
        return MatlabScript(dict(self.values), dict(self.lines), notes, dict(self.hints))

    def controller_notes(self) -> None:
        lab = LabParams()
        km0 = self.values.get("Km0", lab.km0)
        tm0 = self.values.get("Tm0", lab.tm0_s)
        to = self.values.get("To", lab.to_s)
        ts = self.values.get("Ts", lab.ts_s)
        col_s = TransferFunction((tm0, 1.0, 0.0), (km0 * to * to, 2 * km0 * to, km0), None)
        col_z = None
        if all(math.isfinite(v) and v > 0 for v in (km0, tm0, to, ts)):
            with np.errstate(all="ignore"):
                num_z, den_z = tustin_open_loop_coeffs(km0, tm0, to, ts)
            col_z = TransferFunction(tuple(num_z.tolist()), tuple(den_z.tolist()), ts)
        how = ("ev3drive's open-loop controller C_OL is computed by ev3drive itself from "
               "Km0, Tm0, To and Ts")
        for name, line, tf in self.tfs:
            if tf.num == (1.0, 0.0) and tf.den == (1.0,):
                self.note(line, f"{name} = tf('{tf.variable}'), the transform variable of "
                          "the transfer functions built from it")
            elif _same_tf(tf, col_s) or (col_z is not None and _same_tf(tf, col_z)):
                self.note(line, f"{name} is C_OL({tf.variable}) of the lab's Km0, Tm0, To"
                          + (", Ts" if tf.ts_s is not None else "")
                          + f" (checked equal); {how}; skipped")
            else:
                self.note(line, f"{name} = {tf} is a transfer function ev3drive does not use "
                          f"(it is not the lab's C_OL: {how}); skipped")
        for (a, b), line, num, den, tts in self.tfdata:
            tf = TransferFunction(tuple(num.tolist()), tuple(den.tolist()), tts)
            if col_z is not None and _same_tf(tf, col_z):
                self.note(line, f"{a}, {b} are the coefficients of C_OL(z) (checked equal); "
                          f"{how}; skipped")
            else:
                self.note(line, f"{a} = {_fmt_vec(num)}, {b} = {_fmt_vec(den)} are not the "
                          f"coefficients of the lab's C_OL(z) ({how}); ev3drive does not use "
                          "them: to run them, give a TOML file with a controllers.left and a "
                          f"controllers.right table holding num = {_fmt_vec(num)}, den = "
                          f"{_fmt_vec(den)} and input = \"reference\"")


def _same_tf(a: TransferFunction, b: TransferFunction, rtol: float = 1e-9) -> bool:
    """Whether two transfer functions are equal as rational functions (``n1 d2 = n2 d1``)."""
    if a.ts_s != b.ts_s and not (a.ts_s and b.ts_s and math.isclose(a.ts_s, b.ts_s,
                                                                      rel_tol=1e-12)):
        return False
    left = np.polymul(a.num, b.den)
    right = np.polymul(b.num, a.den)
    n = max(left.size, right.size)
    left = np.concatenate([np.zeros(n - left.size), left])
    right = np.concatenate([np.zeros(n - right.size), right])
    scale = max(float(np.max(np.abs(left))), float(np.max(np.abs(right))), 1e-300)
    return bool(np.max(np.abs(left - right)) <= rtol * scale)


def read_matlab_script(text: str, source: str = "Robot_model_param.m") -> MatlabScript:
    """Read the lab's parameters from a MATLAB script without running it.

    Parameters
    ----------
    text : str
        The script.
    source : str
        Its name, used in notes and errors (``source:LINE``).

    Returns
    -------
    MatlabScript
        The lab's values with their lines, the notes and the likely mix-ups.

    Raises
    ------
    ParameterError
        Named ``source:LINE``, when a lab parameter's assignment is malformed, cannot be
        evaluated (an unknown name, an unsupported call, an overflow, a complex value) or is
        not a number, or when a lab parameter is set only inside a skipped block.
    """
    reader = _ScriptReader(source)
    for line, code in _logical_lines(text):
        for stmt in _statements(code):
            reader.statement(line, stmt)
    return reader.finish()
