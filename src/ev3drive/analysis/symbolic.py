"""Symbolic derivations of the handout's section 3 with sympy.

* The open-loop step response of ``G(s) C_OL(s)`` with a perturbed plant ``(Km, Tm)`` and a fixed
  controller ``(Km0, Tm0, To)``, in closed form, and its final value by the final value theorem.
* The relative-error transfer functions ``(1/T) dT/dKm`` and ``(1/T) dT/dTm`` of the open-loop
  system ``T_OL = G C_OL`` and of the closed loop ``T_CL = Kc G / (1 + Kc G)``, at the nominal
  point, with the proof that their ratio is the sensitivity ``S = 1 / (1 + Kc G)``.

Every derivation is returned as data (sympy expressions and their LaTeX) and can be turned into a
python-control transfer function or a NumPy function for numbers and plots.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import control
import numpy as np
import sympy as sp

from ev3drive.errors import ParameterError, check_positive

__all__ = [
    "SYMBOLS",
    "OpenLoopStep",
    "RelativeSensitivity",
    "SensitivityComparison",
    "plant_expr",
    "ol_controller_expr",
    "ol_transfer_expr",
    "cl_transfer_expr",
    "sensitivity_expr",
    "ol_step_response",
    "ol_step_numeric",
    "ol_relative_sensitivities",
    "cl_relative_sensitivities",
    "compare_sensitivities",
    "expr_to_tf",
    "canonical",
    "latex",
    "text",
]

s, t = sp.symbols("s t")
Km, Tm, Km0, Tm0, To, Kc = sp.symbols("K_m T_m K_m0 T_m0 T_o K_c", positive=True)

#: The symbols the derivations use, by the lab's names.
SYMBOLS: dict[str, sp.Symbol] = {
    "s": s, "t": t, "Km": Km, "Tm": Tm, "Km0": Km0, "Tm0": Tm0, "To": To, "Kc": Kc,
}


_PARAMS = ["Km", "Tm", "Km0", "Tm0", "To", "Kc"]


# sympy's polynomial code (behind cancel and factor) orders its generators by the name without
# its trailing digits, so K_m and K_m0 (and T_m and T_m0) tie, and the tie is broken by set
# iteration order, that is by the hash seed: the same factor comes out as (T_m0 - T_m) in one
# process and -(T_m - T_m0) in another. Stand-ins whose names do not tie fix the order.
_STANDINS = {sym: sp.Symbol(f"{sym.name}_", positive=True) for sym in (Km, Tm, Km0, Tm0, To, Kc)}
_BACK = {v: k for k, v in _STANDINS.items()}


def _factor(expr: sp.Expr) -> sp.Expr:
    """``sp.factor(sp.cancel(expr))`` with a generator order that does not depend on the seed."""
    return sp.factor(sp.cancel(sp.sympify(expr).xreplace(_STANDINS))).xreplace(_BACK)


def canonical(expr: sp.Expr) -> sp.Expr:
    """Return ``expr`` in a form that does not depend on the interpreter's hash seed.

    ``sp.apart`` and ``sp.inverse_laplace_transform`` build their terms through set iteration,
    so the same sum can come back as ``K (T_m0 - T_m)`` in one process and ``-K (T_m - T_m0)``
    in another. Each term is put over one numerator and denominator and factored, with the
    generators in a fixed order (see ``_factor``).
    """
    return sp.Add(*(_factor(term) for term in sp.Add.make_args(sp.sympify(expr))))


def latex(expr: sp.Expr) -> str:
    """LaTeX of ``expr`` with a fixed term order (the same text in every process)."""
    return sp.latex(expr, order="lex")


def text(expr: sp.Expr) -> str:
    """Plain text of ``expr`` with a fixed term order (the same text in every process)."""
    return sp.sstr(expr, order="lex")


def plant_expr(km: sp.Expr = Km, tm: sp.Expr = Tm) -> sp.Expr:
    """Return ``G(s) = Km / (s (Tm s + 1))`` (handout eq. 3) as a sympy expression."""
    return km / (s * (tm * s + 1))


def ol_controller_expr() -> sp.Expr:
    """Return ``C_OL(s) = s (Tm0 s + 1) / (Km0 (To s + 1)^2)`` (handout 3.1)."""
    return s * (Tm0 * s + 1) / (Km0 * (To * s + 1) ** 2)


def ol_transfer_expr() -> sp.Expr:
    """Return ``T_OL = G C_OL = Km (Tm0 s + 1) / (Km0 (Tm s + 1) (To s + 1)^2)``."""
    return _factor(plant_expr() * ol_controller_expr())


def cl_transfer_expr() -> sp.Expr:
    """Return ``T_CL = Kc G / (1 + Kc G) = Kc Km / (Tm s^2 + s + Kc Km)``."""
    loop = Kc * plant_expr()
    return _factor(loop / (1 + loop))


def sensitivity_expr() -> sp.Expr:
    """Return ``S = 1 / (1 + Kc G) = s (Tm s + 1) / (Tm s^2 + s + Kc Km)``."""
    return _factor(1 / (1 + Kc * plant_expr()))


@dataclass(frozen=True)
class OpenLoopStep:
    """The closed-form unit-step response of ``G C_OL`` with plant ``(Km, Tm)`` (handout 3.1).

    Attributes
    ----------
    laplace : sympy.Expr
        ``Y(s) = T_OL(s) / s``.
    partial_fractions : sympy.Expr
        ``Y(s)`` in partial fractions (valid for ``Tm != To``).
    time : sympy.Expr
        ``y(t)`` for ``t >= 0`` (inverse Laplace transform of the partial fractions).
    final_value : sympy.Expr
        ``lim_{s->0} s Y(s)``, which is ``Km / Km0``.
    latex : dict of str to str
        LaTeX of each of the above, keyed by ``"Y(s)"``, ``"partial fractions"``, ``"y(t)"``,
        ``"y(inf)"``.
    """

    laplace: sp.Expr
    partial_fractions: sp.Expr
    time: sp.Expr
    final_value: sp.Expr
    latex: dict[str, str]


def _inverse_laplace(expr: sp.Expr) -> sp.Expr:
    # Term by term after partial fractions: fast, and every term is a table entry.
    terms = sp.Add.make_args(sp.apart(expr, s))
    y = sp.Add(*(sp.inverse_laplace_transform(term, s, t) for term in terms))
    return y.subs(sp.Heaviside(t), 1)  # the response for t >= 0


@functools.cache
def ol_step_response() -> OpenLoopStep:
    """Derive the open-loop step response and its final value symbolically.

    Returns
    -------
    OpenLoopStep
        ``y(t) = (Km/Km0) [1 + a e^{-t/Tm} + (b + c t) e^{-t/To}]`` with ``a, b, c`` rational in
        ``Tm, Tm0, To``, and the final value ``Km/Km0`` from the final value theorem (valid
        because every pole of ``s Y(s)`` is in the open left half plane).
    """
    big_y = ol_transfer_expr() / s
    pf = canonical(sp.apart(big_y, s))
    y = canonical(_inverse_laplace(big_y))
    fv = canonical(sp.limit(s * big_y, s, 0))
    tex = {
        "Y(s)": latex(big_y),
        "partial fractions": latex(pf),
        "y(t)": latex(y),
        "y(inf)": latex(fv),
    }
    return OpenLoopStep(big_y, pf, y, fv, tex)


@functools.cache
def _ol_step_lambda() -> Callable[..., np.ndarray]:
    return sp.lambdify((t, Km, Tm, Km0, Tm0, To), ol_step_response().time, "numpy")


@functools.cache
def _ol_step_lambda_repeated() -> Callable[..., np.ndarray]:
    # Tm = To makes the generic partial fractions singular (a triple pole): derive that case too.
    big_y = ol_transfer_expr().subs(Tm, To) / s
    return sp.lambdify((t, Km, Km0, Tm0, To), _inverse_laplace(big_y), "numpy")


def ol_step_numeric(
    t_s: np.ndarray, km: float, tm_s: float, km0: float, tm0_s: float, to_s: float
) -> np.ndarray:
    """Evaluate the closed-form open-loop step response at times ``t_s`` (s).

    Parameters
    ----------
    t_s : ndarray
        Times, s (``t >= 0``).
    km, tm_s : float
        The (perturbed) plant, deg/(s %) and s.
    km0, tm0_s, to_s : float
        The controller's nominal plant and roll-off time constant, deg/(s %), s, s.

    Returns
    -------
    ndarray
        ``y(t)`` in deg per deg of step command.
    """
    for name, v in (("km", km), ("tm_s", tm_s), ("km0", km0), ("tm0_s", tm0_s), ("to_s", to_s)):
        check_positive(name, v)
    tt = np.asarray(t_s, dtype=float)
    if np.any(tt < 0):
        raise ParameterError("t_s", float(tt.min()), "times must be >= 0")
    if abs(tm_s - to_s) <= 1e-6 * to_s:
        out = _ol_step_lambda_repeated()(tt, km, km0, tm0_s, to_s)
    else:
        out = _ol_step_lambda()(tt, km, tm_s, km0, tm0_s, to_s)
    return np.broadcast_to(np.asarray(out, dtype=float), tt.shape).copy()


@dataclass(frozen=True)
class RelativeSensitivity:
    """A relative-error transfer function ``(1/T) dT/dp`` at the nominal point.

    Attributes
    ----------
    system : str
        ``"open-loop"`` or ``"closed-loop"``.
    parameter : str
        ``"Km"`` or ``"Tm"``.
    general : sympy.Expr
        ``(1/T) dT/dp`` as a function of ``s`` and all parameters.
    nominal : sympy.Expr
        The same at ``(Km, Tm) = (Km0, Tm0)``.
    latex : str
        LaTeX of the nominal expression, with its left-hand side.
    """

    system: str
    parameter: str
    general: sp.Expr
    nominal: sp.Expr
    latex: str

    def to_tf(self, values: Mapping[str, float]) -> control.TransferFunction:
        """Return the nominal expression as a python-control transfer function.

        Parameters
        ----------
        values : mapping of str to float
            Numbers for the free parameters by the lab's names (``Km0``, ``Tm0``, ``To``,
            ``Kc``); unknown names are refused.
        """
        return expr_to_tf(self.nominal, values)


def _relative(transfer: sp.Expr, param: sp.Symbol) -> sp.Expr:
    return _factor(sp.diff(transfer, param) / transfer)


def _nominal(expr: sp.Expr) -> sp.Expr:
    return _factor(expr.subs({Km: Km0, Tm: Tm0}))


def _make(system: str, transfer: sp.Expr, label: str) -> dict[str, RelativeSensitivity]:
    out = {}
    for pname, sym in (("Km", Km), ("Tm", Tm)):
        gen = _relative(transfer, sym)
        nom = _nominal(gen)
        lhs = (
            rf"\left.\frac{{1}}{{T_{{{label}}}}}\frac{{\partial T_{{{label}}}}}"
            rf"{{\partial {latex(sym)}}}\right|_{{(K_m, T_m) = (K_{{m0}}, T_{{m0}})}}"
        )
        out[pname] = RelativeSensitivity(system, pname, gen, nom, f"{lhs} = {latex(nom)}")
    return out


@functools.cache
def ol_relative_sensitivities() -> dict[str, RelativeSensitivity]:
    """Derive ``(1/T_OL) dT_OL/dKm`` and ``(1/T_OL) dT_OL/dTm`` at the nominal point.

    Returns
    -------
    dict
        ``{"Km": 1/Km0, "Tm": -s/(Tm0 s + 1)}`` as :class:`RelativeSensitivity`. The open loop
        passes every relative model error straight to the output: at DC a 1 % error in Km is a
        1 % error in the output.
    """
    return _make("open-loop", ol_transfer_expr(), "OL")


@functools.cache
def cl_relative_sensitivities() -> dict[str, RelativeSensitivity]:
    """Derive ``(1/T_CL) dT_CL/dKm`` and ``(1/T_CL) dT_CL/dTm`` at the nominal point.

    Returns
    -------
    dict
        ``{"Km": S0/Km0, "Tm": -s S0/(Tm0 s + 1)}`` with ``S0`` the nominal sensitivity: both
        vanish at DC (``S0(0) = 0`` because the loop has an integrator).
    """
    return _make("closed-loop", cl_transfer_expr(), "CL")


@dataclass(frozen=True)
class SensitivityComparison:
    """The ratio of closed-loop to open-loop relative sensitivities, per parameter.

    Attributes
    ----------
    ratio : dict of str to sympy.Expr
        Simplified ``CL / OL`` per parameter (``"Km"``, ``"Tm"``).
    nominal_sensitivity : sympy.Expr
        ``S0 = S(Km0, Tm0)``.
    equals_sensitivity : dict of str to bool
        Whether ``ratio - S0`` simplifies to exactly 0.
    latex : str
        The statement, in LaTeX.
    """

    ratio: dict[str, sp.Expr]
    nominal_sensitivity: sp.Expr
    equals_sensitivity: dict[str, bool]
    latex: str


@functools.cache
def compare_sensitivities() -> SensitivityComparison:
    """Prove symbolically that ``(rel. sens. of T_CL) / (rel. sens. of T_OL) = S``.

    Returns
    -------
    SensitivityComparison
        For both parameters the ratio and the check ``ratio == S0``. Because ``|S0(jw)| << 1``
        below the loop's crossover, feedback divides the output's sensitivity to plant errors by
        ``|S0|`` where the reference has its energy: the quantitative reason feedback is robust.
    """
    ol, cl = ol_relative_sensitivities(), cl_relative_sensitivities()
    s0 = _nominal(sensitivity_expr())
    ratio = {p: _factor(cl[p].nominal / ol[p].nominal) for p in ("Km", "Tm")}
    equal = {p: sp.simplify(ratio[p] - s0) == 0 for p in ratio}
    tex = (
        r"\frac{(1/T_{CL})\,\partial T_{CL}/\partial p}{(1/T_{OL})\,\partial T_{OL}/\partial p}"
        rf" = S_0(s) = {latex(s0)}, \quad p \in \{{K_m, T_m\}}"
    )
    return SensitivityComparison(ratio, s0, equal, tex)


def expr_to_tf(expr: sp.Expr, values: Mapping[str, float]) -> control.TransferFunction:
    """Turn a rational sympy expression in ``s`` into a python-control transfer function.

    Parameters
    ----------
    expr : sympy.Expr
        Rational in ``s`` with parameters among :data:`SYMBOLS`.
    values : mapping of str to float
        Numbers for every parameter left in ``expr``, by the lab's names (``Km0``, ``Kc``...).

    Returns
    -------
    control.TransferFunction
        Continuous-time, coefficients in descending powers of ``s``.
    """
    subs = {}
    for name, v in values.items():
        if name not in SYMBOLS or name in ("s", "t"):
            raise ParameterError(name, v, f"unknown symbol (known: {_PARAMS})")
        subs[SYMBOLS[name]] = check_positive(name, v)
    num, den = sp.fraction(sp.cancel(sp.together(expr.subs(subs))))
    free = (num.free_symbols | den.free_symbols) - {s}
    if free:
        raise ParameterError("values", dict(values), f"no number for {sorted(map(str, free))}")
    num_c = [float(c) for c in sp.Poly(num, s).all_coeffs()]
    den_c = [float(c) for c in sp.Poly(den, s).all_coeffs()]
    return control.tf(num_c, den_c)
