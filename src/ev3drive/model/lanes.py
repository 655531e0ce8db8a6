"""Four robots per vector register: the numba type the plant's equations also run on.

The RK4 step of :mod:`ev3drive.model.plant` is bound by its count of floating-point operations
(``benchmarks/bench_rk4.py``), and numba neither has a vector type nor vectorises the step. This
module adds :data:`f4`, four doubles held in one LLVM ``<4 x double>`` (one AVX register), with
``+ - * /``, negation and comparisons (giving :data:`m4`, four booleans), and a few generic
functions that take a float or an ``F4`` alike: :func:`fabs`, :func:`sqrt`, :func:`copysign`
and :func:`select` (``a if cond else b``, lane by lane). The plant's right-hand side is written
with them once, so the same source compiles for one robot (floats) and for four robots (``F4``)
and gives the same bits in every lane as the scalar code: each lane runs the same instructions
with the same floating-point licences (:data:`FASTMATH`). A batch of
:mod:`ev3drive.sim.engine` runs the lab robot's loop on four runs at once with it.

:func:`pack4`, :func:`pack_lanes` and :func:`lane_of` move values between four scalars and
one ``F4``.
"""

from __future__ import annotations

import math
import operator
from typing import Any

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import (
    intrinsic,
    lower_builtin,
    models,
    overload,
    register_model,
    type_callable,
)

__all__ = ["FASTMATH", "LANES", "copysign", "f4", "fabs", "lane_of", "m4", "pack4",
           "pack_lanes", "select", "sqrt"]

#: Floating-point licences of the plant's arithmetic (scalar and ``F4`` alike): fused
#: multiply-add, reassociation, reciprocal multiplication. Not ``nsz``: with it LLVM may treat
#: the sign of a zero differently in the vector code than in the scalar code, and four lanes
#: then differ from four single runs in the last bits (measured: 2.3e-13 after 10 s); not
#: ``nnan``/``ninf``, so that a diverging run is still seen as non-finite.
FASTMATH = frozenset({"contract", "reassoc", "arcp"})
_FLAGS = tuple(sorted(FASTMATH))
#: Robots per ``F4``.
LANES = 4
_VT = ir.VectorType(ir.DoubleType(), LANES)
_MT = ir.VectorType(ir.IntType(1), LANES)
_I32 = ir.IntType(32)


class F4Type(types.Type):
    """Four doubles in one vector register (one per robot)."""

    def __init__(self) -> None:
        super().__init__(name="F4")


class M4Type(types.Type):
    """Four booleans: the result of comparing ``F4`` values."""

    def __init__(self) -> None:
        super().__init__(name="M4")


#: The numba type of four doubles, and of four booleans.
f4 = F4Type()
m4 = M4Type()


@register_model(F4Type)
class _F4Model(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):  # noqa: ANN001, ANN204
        super().__init__(dmm, fe_type, _VT)


@register_model(M4Type)
class _M4Model(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):  # noqa: ANN001, ANN204
        super().__init__(dmm, fe_type, _MT)


_SCALAR = (types.Float, types.Integer)


def _splat(context, builder, ty, v):  # noqa: ANN001, ANN202
    """``v`` as a vector: an ``F4`` as it is, a scalar in every lane."""
    if ty == f4:
        return v
    x = context.cast(builder, v, ty, types.float64)
    vec = ir.Constant(_VT, ir.Undefined)
    for i in range(LANES):
        vec = builder.insert_element(vec, x, ir.Constant(_I32, i))
    return vec


def _mixed(a, b) -> bool:  # noqa: ANN001
    """Whether ``a op b`` is an ``F4`` operation (an ``F4`` with an ``F4`` or a scalar)."""
    return (a == f4 and (b == f4 or isinstance(b, _SCALAR))) or (
        b == f4 and isinstance(a, _SCALAR))


def _register(op, result, emit) -> None:  # noqa: ANN001
    @type_callable(op)
    def _typer(context):  # noqa: ANN001, ANN202
        def typer(a, b):  # noqa: ANN001, ANN202
            return result if _mixed(a, b) else None
        return typer

    for ta, tb in ((f4, f4), (f4, types.Float), (types.Float, f4), (f4, types.Integer),
                   (types.Integer, f4)):
        @lower_builtin(op, ta, tb)
        def _impl(context, builder, sig, args):  # noqa: ANN001, ANN202
            a = _splat(context, builder, sig.args[0], args[0])
            b = _splat(context, builder, sig.args[1], args[1])
            return emit(builder, a, b)


for _op, _name in ((operator.add, "fadd"), (operator.sub, "fsub"), (operator.mul, "fmul"),
                   (operator.truediv, "fdiv")):
    _register(_op, f4, lambda b, x, y, n=_name: getattr(b, n)(x, y, flags=_FLAGS))
for _op, _cmp in ((operator.le, "<="), (operator.ge, ">="), (operator.lt, "<"),
                  (operator.gt, ">")):
    _register(_op, m4, lambda b, x, y, c=_cmp: b.fcmp_ordered(c, x, y, flags=_FLAGS))


@type_callable(operator.neg)
def _neg_typer(context):  # noqa: ANN001, ANN202
    def typer(a):  # noqa: ANN001, ANN202
        return f4 if a == f4 else None
    return typer


@lower_builtin(operator.neg, f4)
def _neg(context, builder, sig, args):  # noqa: ANN001, ANN202
    return builder.fneg(args[0], flags=_FLAGS)


def _math_call(builder, name: str, ty, args: list) -> ir.Value:  # noqa: ANN001
    """A call of LLVM's ``llvm.NAME`` on doubles or on ``<4 x double>`` (as ``ty``), with the
    licences of :data:`FASTMATH` (numba adds a function's licences to scalar calls only)."""
    lt = _VT if ty == f4 else ir.DoubleType()
    suffix = "v4f64" if ty == f4 else "f64"
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(lt, [lt] * len(args)),
                                        f"llvm.{name}.{suffix}")
    return builder.call(fn, args, fastmath=_FLAGS)


def _unary(name: str):  # noqa: ANN202
    def typing(typingctx, a):  # noqa: ANN001, ANN202
        if a != f4 and a != types.float64:
            return None
        return a(a), lambda context, builder, sig, args: _math_call(builder, name, a, [args[0]])
    return typing


_sqrt = intrinsic(_unary("sqrt"))
_fabs = intrinsic(_unary("fabs"))


@intrinsic
def _copysign(typingctx, a, b):  # noqa: ANN001, ANN201
    if a == f4 and b == f4:
        ty = f4
    elif a == types.float64 and b == types.float64:
        ty = types.float64
    else:
        return None
    return ty(a, b), lambda context, builder, sig, args: _math_call(builder, "copysign", ty,
                                                                    list(args))


@intrinsic
def _select(typingctx, cond, a, b):  # noqa: ANN001, ANN201
    if cond == m4 and _mixed(a, b):
        def vec(context, builder, sig, args):  # noqa: ANN001, ANN202
            return builder.select(args[0], _splat(context, builder, sig.args[1], args[1]),
                                  _splat(context, builder, sig.args[2], args[2]))
        return f4(cond, a, b), vec
    if isinstance(cond, types.Boolean) and isinstance(a, _SCALAR) and isinstance(b, _SCALAR):
        def scal(context, builder, sig, args):  # noqa: ANN001, ANN202
            x = context.cast(builder, args[1], sig.args[1], types.float64)
            y = context.cast(builder, args[2], sig.args[2], types.float64)
            return builder.select(args[0], x, y)
        return types.float64(cond, a, b), scal
    return None


@intrinsic
def _pack4(typingctx, a, b, c, d):  # noqa: ANN001, ANN201
    if not all(isinstance(t, _SCALAR) for t in (a, b, c, d)):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        vec = ir.Constant(_VT, ir.Undefined)
        for i, (x, ty) in enumerate(zip(args, sig.args, strict=True)):
            x = context.cast(builder, x, ty, types.float64)
            vec = builder.insert_element(vec, x, ir.Constant(_I32, i))
        return vec
    return f4(a, b, c, d), codegen


def _float_tuple(t) -> bool:  # noqa: ANN001
    return isinstance(t, types.UniTuple) and t.dtype == types.float64


@intrinsic
def _pack_lanes(typingctx, a, b, c, d):  # noqa: ANN001, ANN201
    if not all(_float_tuple(t) and t.count == a.count for t in (a, b, c, d)):
        return None
    out = types.UniTuple(f4, a.count)

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        items = []
        for j in range(a.count):
            vec = ir.Constant(_VT, ir.Undefined)
            for i, t in enumerate(args):
                vec = builder.insert_element(vec, builder.extract_value(t, j),
                                             ir.Constant(_I32, i))
            items.append(vec)
        return context.make_tuple(builder, out, items)
    return out(a, b, c, d), codegen


@intrinsic
def _lane_of(typingctx, s, i):  # noqa: ANN001, ANN201
    if not isinstance(i, types.Integer):
        return None
    if _float_tuple(s):
        return s(s, i), lambda context, builder, sig, args: args[0]
    if not (isinstance(s, types.UniTuple) and s.dtype == f4):
        return None
    out = types.UniTuple(types.float64, s.count)

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        k = builder.trunc(args[1], _I32) if args[1].type.width > 32 else args[1]
        items = [builder.extract_element(builder.extract_value(args[0], j), k)
                 for j in range(s.count)]
        return context.make_tuple(builder, out, items)
    return out(s, i), codegen


# --- the public functions: plain Python (floats, or numpy arrays for lanes) and, in compiled
# code, the intrinsics above (so that a loop rebuilt as plain Python runs, bench_sim.py)


def sqrt(x: Any) -> Any:
    """Square root of a float, or lane by lane of an ``F4`` (``llvm.sqrt``)."""
    return math.sqrt(x) if isinstance(x, float) else np.sqrt(x)


def fabs(x: Any) -> Any:
    """Absolute value of a float, or lane by lane of an ``F4`` (``llvm.fabs``)."""
    return abs(x) if isinstance(x, float) else np.abs(x)


def copysign(a: Any, b: Any) -> Any:
    """``copysign(a, b)`` of floats, or lane by lane of two ``F4`` (``llvm.copysign``)."""
    return math.copysign(a, b) if isinstance(a, float) else np.copysign(a, b)


def select(cond: Any, a: Any, b: Any) -> Any:
    """``a if cond else b`` on a boolean, or lane by lane on an ``M4`` (``a``, ``b``: ``F4``
    or scalars, a scalar standing for every lane). Both ``a`` and ``b`` are computed."""
    if isinstance(cond, (bool, np.bool_)):
        return a if cond else b
    return np.where(cond, a, b)


def pack4(a: float, b: float, c: float, d: float) -> Any:
    """An ``F4`` of four floats (lanes 0 to 3; a numpy array in plain Python)."""
    return np.array([a, b, c, d], dtype=float)


def pack_lanes(a: tuple, b: tuple, c: tuple, d: tuple) -> tuple:
    """The tuple of ``F4`` whose entry ``j`` holds entry ``j`` of four float tuples."""
    return tuple(np.array(x, dtype=float) for x in zip(a, b, c, d, strict=True))


def lane_of(s: tuple, i: int) -> tuple:
    """Lane ``i`` of a tuple of ``F4`` as a float tuple (a float tuple is its own lane 0)."""
    if all(isinstance(x, float) for x in s):
        return s
    return tuple(float(x[i]) for x in s)


# Each public function is, in compiled code, its intrinsic (the intrinsic's typing decides
# which argument types it takes). ``inline="always"``: no call in the hot loop.
@overload(sqrt)
def _ov_sqrt(x):  # noqa: ANN001, ANN202
    return lambda x: _sqrt(x)


@overload(fabs)
def _ov_fabs(x):  # noqa: ANN001, ANN202
    return lambda x: _fabs(x)


@overload(copysign)
def _ov_copysign(a, b):  # noqa: ANN001, ANN202
    return lambda a, b: _copysign(a, b)


@overload(select)
def _ov_select(cond, a, b):  # noqa: ANN001, ANN202
    return lambda cond, a, b: _select(cond, a, b)


@overload(pack4)
def _ov_pack4(a, b, c, d):  # noqa: ANN001, ANN202
    return lambda a, b, c, d: _pack4(a, b, c, d)


@overload(pack_lanes)
def _ov_pack_lanes(a, b, c, d):  # noqa: ANN001, ANN202
    return lambda a, b, c, d: _pack_lanes(a, b, c, d)


@overload(lane_of)
def _ov_lane_of(s, i):  # noqa: ANN001, ANN202
    return lambda s, i: _lane_of(s, i)
