"""Transfer-function algebra: building, combining and comparing MATLAB's ``tf`` objects, and
the functions ``tf``, ``c2d``, ``tfdata`` and ``feedback``."""

from __future__ import annotations

import math

import numpy as np

from ev3drive.io.matlab.values import (
    MAX_ORDER,
    ExpressionError,
    TransferFunction,
    UnsupportedCallError,
    Value,
    _describe,
    _numeric,
    _positive_scalar,
    _simplify,
    _vector,
)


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
