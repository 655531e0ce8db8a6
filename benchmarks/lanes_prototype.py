"""What SIMD lanes would give the batch: the plant's RK4 step on four robots per vector register.

A measurement for the next step of issue 16 (the 10,000-run batch), not library code. The
batch is bound by the number of scalar floating-point operations of each RK4 step
(``bench_rk4.py``; ``benchmarks/README.md``), and numba has no vector type and does not
vectorise the step. This script adds one, ``F4`` (four doubles, LLVM ``<4 x double>``, with
``+ - * /``, square root, absolute value, copysign, comparisons and a select), writes the lab
robot's right-hand side on it (a copy of :func:`ev3drive.model.plant.robot_rhs` for the
plain variant, with the backlash torque in select form; ``rk4_step`` and ``axpy`` are
``model/plant.py``'s own bodies compiled on it) and times it against the library's
scalar :func:`~ev3drive.model.plant.rk4_step` on the same four robots, compiled here with the
same floating-point licences (``LANES_FASTMATH``, default the library's own, ``_FAST`` of
``model/plant.py``). It prints the largest difference of the four states after 10 s and
whether they are equal bit for bit.

Usage::

    .venv/bin/python benchmarks/lanes_prototype.py                          # plant.py's licences
    LANES_FASTMATH=contract,reassoc,arcp .venv/bin/python benchmarks/lanes_prototype.py

(about 30 s each).
"""

from __future__ import annotations

import operator
import os
import re
import time
import types as pytypes
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

import numpy as np  # noqa: E402
from llvmlite import ir  # noqa: E402
from numba import njit, types  # noqa: E402
from numba.core import cgutils  # noqa: E402
from numba.core.registry import CPUDispatcher  # noqa: E402
from numba.extending import (  # noqa: E402
    intrinsic,
    lower_builtin,
    models,
    register_model,
    type_callable,
)

from ev3drive.model import plant as P  # noqa: E402
from ev3drive.sim.config import SimConfig, pack_params  # noqa: E402

#: The licences of both sides (comma-separated LLVM fast-math flags; empty: none).
FLAGS = tuple(f for f in os.environ.get("LANES_FASTMATH", ",".join(sorted(P._FAST))).split(",")
              if f)
FAST = set(FLAGS)
LANES = 4
VT = ir.VectorType(ir.DoubleType(), LANES)
MT = ir.VectorType(ir.IntType(1), LANES)
I32 = ir.IntType(32)


class F4Type(types.Type):
    """Four doubles in one vector register."""

    def __init__(self) -> None:
        super().__init__(name="F4")


class M4Type(types.Type):
    """Four booleans, the result of comparing two F4."""

    def __init__(self) -> None:
        super().__init__(name="M4")


f4 = F4Type()
m4 = M4Type()


@register_model(F4Type)
class _F4Model(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):  # noqa: ANN001, ANN204
        super().__init__(dmm, fe_type, VT)


@register_model(M4Type)
class _M4Model(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):  # noqa: ANN001, ANN204
        super().__init__(dmm, fe_type, MT)


def _vec(context, builder, ty, v):  # noqa: ANN001, ANN202
    """``v`` as a vector: an F4 as it is, a scalar in every lane."""
    if ty == f4:
        return v
    x = context.cast(builder, v, ty, types.float64)
    vec = ir.Constant(VT, ir.Undefined)
    for i in range(LANES):
        vec = builder.insert_element(vec, x, ir.Constant(I32, i))
    return vec


_SCALAR = (types.Float, types.Integer)


def _f4_operands(a, b) -> bool:  # noqa: ANN001
    return (a == f4 and (b == f4 or isinstance(b, _SCALAR))) or (
        b == f4 and isinstance(a, _SCALAR))


def _register(op, result, emit) -> None:  # noqa: ANN001
    @type_callable(op)
    def _typer(context):  # noqa: ANN001, ANN202
        def typer(a, b):  # noqa: ANN001, ANN202
            return result if _f4_operands(a, b) else None
        return typer

    for ta, tb in ((f4, f4), (f4, types.Float), (types.Float, f4), (f4, types.Integer),
                   (types.Integer, f4)):
        @lower_builtin(op, ta, tb)
        def _impl(context, builder, sig, args):  # noqa: ANN001, ANN202
            a = _vec(context, builder, sig.args[0], args[0])
            b = _vec(context, builder, sig.args[1], args[1])
            return emit(builder, a, b)


for _op, _name in ((operator.add, "fadd"), (operator.sub, "fsub"), (operator.mul, "fmul"),
                   (operator.truediv, "fdiv")):
    _register(_op, f4, lambda b, x, y, n=_name: getattr(b, n)(x, y, flags=FLAGS))
for _op, _cmp in ((operator.le, "<="), (operator.ge, ">="), (operator.lt, "<"),
                  (operator.gt, ">")):
    _register(_op, m4, lambda b, x, y, c=_cmp: b.fcmp_ordered(c, x, y))


@type_callable(operator.neg)
def _neg_typer(context):  # noqa: ANN001, ANN202
    def typer(a):  # noqa: ANN001, ANN202
        return f4 if a == f4 else None
    return typer


@lower_builtin(operator.neg, f4)
def _neg(context, builder, sig, args):  # noqa: ANN001, ANN202
    return builder.fneg(args[0], flags=FLAGS)


def _call(builder, name: str, args: list) -> ir.Value:  # noqa: ANN001
    fn = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(VT, [VT] * len(args)), f"{name}.v4f64")
    return builder.call(fn, args)


@intrinsic
def vsqrt(typingctx, a):  # noqa: ANN001, ANN201
    """Lane by lane square root (``llvm.sqrt``)."""
    return f4(f4), lambda context, builder, sig, args: _call(builder, "llvm.sqrt", [args[0]])


@intrinsic
def vabs(typingctx, a):  # noqa: ANN001, ANN201
    """Lane by lane absolute value (``llvm.fabs``)."""
    return f4(f4), lambda context, builder, sig, args: _call(builder, "llvm.fabs", [args[0]])


@intrinsic
def vcopysign(typingctx, a, b):  # noqa: ANN001, ANN201
    """Lane by lane ``copysign(a, b)`` (``llvm.copysign``)."""
    return f4(f4, f4), lambda context, builder, sig, args: _call(builder, "llvm.copysign",
                                                                 list(args))


@intrinsic
def where4(typingctx, m, a, b):  # noqa: ANN001, ANN201
    """Lane by lane ``a if m else b`` (``a``, ``b``: F4 or scalars)."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        return builder.select(args[0], _vec(context, builder, signature.args[1], args[1]),
                              _vec(context, builder, signature.args[2], args[2]))
    return f4(m4, a, b), codegen


@intrinsic
def pack4(typingctx, a, b, c, d):  # noqa: ANN001, ANN201
    """An F4 of four floats."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        vec = ir.Constant(VT, ir.Undefined)
        for i, x in enumerate(args):
            vec = builder.insert_element(vec, x, ir.Constant(I32, i))
        return vec
    return f4(types.float64, types.float64, types.float64, types.float64), codegen


@intrinsic
def lane(typingctx, v, i):  # noqa: ANN001, ANN201
    """Lane ``i`` of an F4."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        return builder.extract_element(args[0], builder.trunc(args[1], I32))
    return types.float64(f4, i), codegen


# --- the lab robot's right-hand side on F4 (model/plant.py's robot_rhs, plain variant) -------

@njit(fastmath=FAST)
def _gear4(m, thm, thw, wm, ww):  # noqa: ANN001, ANN202
    d = thm - thw
    ad = vabs(d)
    a = ad - m[P.Q_BL_LO]
    full = vcopysign(m[P.Q_K] * (ad - m[P.Q_HALF]), d) + m[P.Q_C] * (wm - ww)
    blend = (vcopysign(m[P.Q_K] * (0.5 * a * a * m[P.Q_BL_INV2EPS]), d)
             + m[P.Q_C] * (a * m[P.Q_BL_INV2EPS]) * (wm - ww))
    return where4(ad <= m[P.Q_BL_LO], 0.0,
                  where4(a >= 2.0 * m[P.Q_BL_EPS], full, blend))


@njit(fastmath=FAST)
def _motor4(m, v_app, i, wm, tg):  # noqa: ANN001, ANN202
    di = (v_app - m[P.Q_R] * i - m[P.Q_KE] * wm) * m[P.Q_INV_L]
    dw = (m[P.Q_KT_J] * i - m[P.Q_BV_J] * wm
          - m[P.Q_TC_J] * wm / vsqrt(wm * wm + m[P.Q_WS2])
          - m[P.Q_INV_J] * tg)
    return di, dw


@njit(fastmath=FAST)
def _rhs4(s, duty_l, duty_r, tq_l, tq_r, q):  # noqa: ANN001, ANN202
    v_bus = q[P.Q_VOC] - q[P.Q_RB] * (duty_l * s[0] + duty_r * s[3])
    ql, qr = q[0:17], q[17:34]
    tg_l = _gear4(ql, s[1], s[6], s[2], s[8])
    tg_r = _gear4(qr, s[4], s[7], s[5], s[9])
    di_l, dw_l = _motor4(ql, duty_l * v_bus, s[0], s[2], tg_l)
    di_r, dw_r = _motor4(qr, duty_r * v_bus, s[3], s[5], tg_r)
    ww2 = q[P.Q_WWS2]
    f_l = tg_l - q[P.Q_ROLL] * s[8] / vsqrt(s[8] * s[8] + ww2) + tq_l
    f_r = tg_r - q[P.Q_ROLL] * s[9] / vsqrt(s[9] * s[9] + ww2) + tq_r
    yaw_rate = q[P.Q_PSI] * (s[9] - s[8])
    v = q[P.Q_V] * (s[8] + s[9])
    return (di_l, s[2], dw_l, di_r, s[5], dw_r, s[8], s[9],
            q[P.Q_MD] * f_l + q[P.Q_MO] * f_r, q[P.Q_MO] * f_l + q[P.Q_MD] * f_r,
            v * s[12], v * s[13], -s[13] * yaw_rate, s[12] * yaw_rate)


def _with_licences(func: CPUDispatcher, memo: dict[int, CPUDispatcher],
                   swaps: dict[str, CPUDispatcher] | None = None) -> CPUDispatcher:
    """``func`` of model/plant.py compiled afresh with :data:`FAST` (its own body, not a copy),
    its callees too, those named in ``swaps`` replaced by the given functions."""
    if id(func) in memo:
        return memo[id(func)]
    orig = func.py_func
    glb = dict(orig.__globals__)
    new = pytypes.FunctionType(orig.__code__, glb, orig.__name__, orig.__defaults__,
                               orig.__closure__)
    memo[id(func)] = disp = njit(fastmath=FAST, error_model="numpy")(new)
    for name, value in list(glb.items()):
        if swaps and name in swaps:
            glb[name] = swaps[name]
        elif isinstance(value, CPUDispatcher):
            glb[name] = _with_licences(value, memo, swaps)
    return disp


#: The library's scalar step, and its own body on F4 with the right-hand side above
#: (``axpy`` is generic: the same body compiles on F4).
_rk4_scalar = _with_licences(P.rk4_step, {})
_rk4_step4 = _with_licences(P.rk4_step, {}, {"robot_rhs": _rhs4})


def _duties(k: int, robot: int) -> tuple[float, float]:
    d = 0.3 + 0.1 * ((k >> 6) & 1) + 0.001 * robot  # a square wave of duty, a step per robot
    return d, d * 0.9


_duties_jit = njit(_duties)

# the coefficient tuple with each entry in all four lanes (a literal tuple of Q_SIZE entries)
_src = ("def _splat_q_py(q):\n    return ("
        + "".join(f"pack4(q[{j}], q[{j}], q[{j}], q[{j}]), " for j in range(P.Q_SIZE)) + ")\n")
exec(_src, globals())  # noqa: S102  (generated: numba needs a tuple of literal length)
_splat_q = njit(_splat_q_py)  # noqa: F821


@njit
def run_lanes(q1, n, h):  # noqa: ANN001, ANN201
    """Four robots (duties differing by 0.001) for ``n`` steps on F4; states (14, 4)."""
    q = _splat_q(q1)
    z = pack4(0.0, 0.0, 0.0, 0.0)
    s = (z, z, z, z, z, z, z, z, z, z, z, z, pack4(1.0, 1.0, 1.0, 1.0), z)
    for k in range(n):
        a0, b0 = _duties_jit(k, 0)
        a1, b1 = _duties_jit(k, 1)
        a2, b2 = _duties_jit(k, 2)
        a3, b3 = _duties_jit(k, 3)
        s = _rk4_step4(h, s, pack4(a0, a1, a2, a3), pack4(b0, b1, b2, b3), 0.0, 0.0, q)
    out = np.empty((14, 4))
    for c in range(14):
        for r in range(4):
            out[c, r] = lane(s[c], r)
    return out


@njit
def run_scalar(q, n, h):  # noqa: ANN001, ANN201
    """The same four robots one after the other with the library's scalar step."""
    out = np.empty((14, 4))
    for r in range(4):
        s = P.INITIAL_STATE
        for k in range(n):
            dl, dr = _duties_jit(k, r)
            s = _rk4_scalar(h, s, dl, dr, 0.0, 0.0, q)
        for c in range(14):
            out[c, r] = s[c]
    return out


def main() -> None:
    """Print the agreement of the two and their time per step and robot, best of 3."""
    p = pack_params(SimConfig.lab_run("closed-loop"))
    q = P.derive_coeffs(p)
    h = 0.005 / 4  # the default sub-step
    n = 8000  # 10 s
    a, b = run_scalar(q, n, h), run_lanes(np.array(q), n, h)
    print(f"licences: {', '.join(FLAGS) or 'none'}")
    print(f"four robots, 10 s: largest difference {np.abs(a - b).max():.3g}, "
          f"bit for bit equal: {np.array_equal(a, b)}")
    n = 25 * 8000
    best = [np.inf, np.inf]
    for _ in range(3):
        for i, f in enumerate((lambda: run_scalar(q, n, h), lambda: run_lanes(np.array(q), n, h))):
            t = time.process_time()
            f()
            best[i] = min(best[i], time.process_time() - t)
    scalar, lanes = (t / n / 4 * 1e9 for t in best)
    print(f"CPU per RK4 step and robot: scalar {scalar:.1f} ns, 4 lanes {lanes:.1f} ns "
          f"({scalar / lanes:.2f}x)")
    asm = run_lanes.inspect_asm(run_lanes.signatures[0])
    ops = Counter(re.findall(r"\t(v(?:sqrt|div)pd)\b", asm))
    print("packed square roots and divisions in the lanes' machine code:", dict(ops))


if __name__ == "__main__":
    main()
