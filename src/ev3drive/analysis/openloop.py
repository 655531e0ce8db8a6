"""Open-loop analysis (handout 3.1) and the relative sensitivities as transfer functions.

* :func:`ol_step_family`: step responses of ``G C_OL`` for a grid of perturbed plants with the
  controller fixed: the sympy closed form, python-control's continuous simulation, and the
  sampled-data realisation (Tustin controller on the ZOH plant), with the final value ``Km/Km0``.
* :func:`relative_sensitivity_tfs`: the symbolic relative-error transfer functions of ``T_OL`` and
  ``T_CL`` turned into python-control systems for given numbers;
  :func:`relative_sensitivity_response`: the same expressions evaluated on ``s = j w`` without
  building the systems (sympy's ``cancel`` for every new gain takes about 100 ms; the compiled
  expressions take well under a millisecond), for a display that follows a moving gain.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import control
import numpy as np
import sympy as sp

from ev3drive.analysis.symbolic import (
    SYMBOLS,
    cl_relative_sensitivities,
    compare_sensitivities,
    expr_to_tf,
    ol_relative_sensitivities,
    ol_step_numeric,
)
from ev3drive.design.openloop import OpenLoopDesign, design_open_loop
from ev3drive.display import Item, PlotMixin, Summary, ms, num, span
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.motor import motor_tf, motor_tf_zoh

__all__ = [
    "StepCase",
    "OpenLoopStepFamily",
    "RelativeSensitivityTFs",
    "ol_step_family",
    "relative_sensitivity_tfs",
    "relative_sensitivity_response",
    "relative_sensitivity_latex",
]


@dataclass(frozen=True, repr=False)
class StepCase(Summary):
    """The open-loop step response for one perturbed plant.

    Attributes
    ----------
    km, tm_s : float
    closed_form : ndarray
        The sympy-derived ``y(t)`` on :attr:`OpenLoopStepFamily.t_s`.
    simulated : ndarray
        python-control's step response of ``G C_OL`` (continuous) on the same times.
    t_sampled_s, sampled : ndarray
        The sampled-data realisation: Tustin ``C_OL(z)`` driving the ZOH plant.
    final_value : float
        ``Km / Km0`` by the final value theorem.
    """

    km: float
    tm_s: float
    closed_form: np.ndarray
    simulated: np.ndarray
    t_sampled_s: np.ndarray
    sampled: np.ndarray
    final_value: float

    @property
    def max_abs_diff(self) -> float:
        """``max |closed form - simulation|`` (continuous)."""
        return float(np.max(np.abs(self.closed_form - self.simulated)))

    def _summary_items(self) -> list[Item]:
        return [Item("Km", f"{self.km:.4g}"), Item("Tm", f"{self.tm_s:.4g} s"),
                Item("y(inf)", f"{self.final_value:.4g}"),
                Item("max |closed form - simulation|", num(self.max_abs_diff, 2))]


@dataclass(frozen=True, repr=False)
class OpenLoopStepFamily(Summary, PlotMixin):
    """Step responses of ``G C_OL`` for a grid of plant perturbations, controller fixed.

    ``.plot()`` draws the closed forms with the sampled-data responses and the final values.
    """

    design: OpenLoopDesign
    t_s: np.ndarray
    cases: tuple[StepCase, ...]

    def _summary_items(self) -> list[Item]:
        d, cs = self.design, self.cases
        return [Item("C_OL from", f"Km0 {d.km0:.4g}, Tm0 {d.tm0_s:.4g} s, To {d.to_s:.4g} s"),
                Item("plants", f"{len(cs)} with Km {span([c.km for c in cs])}, Tm "
                               f"{span([c.tm_s for c in cs], 's')}", False),
                Item("y(inf) = Km/Km0", span([c.final_value for c in cs], fmt=lambda v:
                                             f"{v:.4g}"))]

    def _detail_items(self) -> list[Item]:
        return [Item(f"Km {c.km:.4g}, Tm {c.tm_s:.4g} s", f"y(inf) {c.final_value:.4g}")
                for c in self.cases] + [Item("sampled at Ts", ms(self.design.ts_s))]

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready summary (final values, agreement, end values)."""
        return {"controller": self.design.to_dict(), "cases": [
            {"km": c.km, "tm_s": c.tm_s, "final_value_fvt": c.final_value,
             "final_value_sim": float(c.simulated[-1]),
             "final_value_sampled": float(c.sampled[-1]),
             "max_abs_diff_closed_form_vs_sim": c.max_abs_diff} for c in self.cases]}


def ol_step_family(
    km0: float, tm0_s: float, to_s: float, ts_s: float, km_values: Sequence[float],
    tm_values: Sequence[float], t_end_s: float | None = None, n_t: int = 2001,
) -> OpenLoopStepFamily:
    """Step responses of the open-loop scheme with perturbed plants and the nominal controller.

    Parameters
    ----------
    km0, tm0_s, to_s, ts_s : float
        The controller (nominal plant, roll-off, sampling period).
    km_values, tm_values : sequence of float
        The plant grid (every pair is simulated).
    t_end_s : float, optional
        Horizon; by default ten times the slowest time constant.
    n_t : int
        Number of time points of the continuous responses.
    """
    design = design_open_loop(km0, tm0_s, to_s, ts_s)
    if not km_values or not tm_values:
        raise ParameterError("km_values/tm_values", (km_values, tm_values), "must be non-empty")
    t_end = t_end_s or 10.0 * max(max(tm_values), to_s)
    check_positive("t_end_s", t_end)
    t = np.linspace(0.0, t_end, n_t)
    n_d = int(round(t_end / ts_s)) + 1
    cases = []
    for km in km_values:
        for tm in tm_values:
            sim = control.step_response(motor_tf(km, tm) * design.controller, T=t).outputs
            sd = control.step_response(motor_tf_zoh(km, tm, ts_s) * design.discrete,
                                       T=np.arange(n_d) * ts_s)
            cases.append(StepCase(
                float(km), float(tm), ol_step_numeric(t, km, tm, km0, tm0_s, to_s),
                np.asarray(sim, dtype=float), np.asarray(sd.time), np.asarray(sd.outputs),
                float(km / km0),
            ))
    return OpenLoopStepFamily(design, t, tuple(cases))


@dataclass(frozen=True, repr=False)
class RelativeSensitivityTFs(Summary, PlotMixin):
    """The relative-error transfer functions at the nominal point as python-control systems.

    Attributes
    ----------
    ol_km, ol_tm, cl_km, cl_tm : control.TransferFunction
        ``(1/T) dT/dKm`` and ``(1/T) dT/dTm`` of ``T_OL`` and ``T_CL``.
    sensitivity : control.TransferFunction
        The nominal ``S0``; ``cl_* = S0 * ol_*`` (proved in :mod:`ev3drive.symbolic`).
    latex : dict of str to str
        The formulas.
    """

    ol_km: control.TransferFunction
    ol_tm: control.TransferFunction
    cl_km: control.TransferFunction
    cl_tm: control.TransferFunction
    sensitivity: control.TransferFunction
    latex: dict[str, str]

    def _summary_items(self) -> list[Item]:
        return [Item("open loop", "ol_km, ol_tm", False), Item("closed loop", "cl_km, cl_tm",
                                                              False),
                Item("nominal S0", "cl = S0 ol", False)]

    def _detail_items(self) -> list[Item]:
        return [Item(k, v) for k, v in self.latex.items()]


def relative_sensitivity_tfs(
    km0: float, tm0_s: float, to_s: float, kc: float
) -> RelativeSensitivityTFs:
    """Turn the symbolic relative sensitivities into transfer functions for given numbers."""
    vals = {"Km0": km0, "Tm0": tm0_s, "To": to_s, "Kc": kc}
    ol, cl, cmp = ol_relative_sensitivities(), cl_relative_sensitivities(), compare_sensitivities()

    def tf(e: sp.Expr) -> control.TransferFunction:
        return expr_to_tf(e, {k: v for k, v in vals.items() if SYMBOLS[k] in e.free_symbols})

    latex = relative_sensitivity_latex()
    return RelativeSensitivityTFs(
        tf(ol["Km"].nominal), tf(ol["Tm"].nominal), tf(cl["Km"].nominal), tf(cl["Tm"].nominal),
        tf(cmp.nominal_sensitivity), latex,
    )


@functools.cache
def relative_sensitivity_latex() -> dict[str, str]:
    """The formulas of the relative sensitivities (``ol_Km``, ``ol_Tm``, ``cl_Km``, ``cl_Tm``,
    ``ratio``), as LaTeX; they hold for any numbers."""
    ol, cl, cmp = ol_relative_sensitivities(), cl_relative_sensitivities(), compare_sensitivities()
    latex = {f"ol_{p}": ol[p].latex for p in ol} | {f"cl_{p}": cl[p].latex for p in cl}
    latex["ratio"] = cmp.latex
    return latex


_RESPONSE_KEYS = ("ol_km", "ol_tm", "cl_km", "cl_tm", "sensitivity")


@functools.cache
def _relative_sensitivity_lambdas() -> dict[str, Callable[..., np.ndarray]]:
    ol, cl, cmp = ol_relative_sensitivities(), cl_relative_sensitivities(), compare_sensitivities()
    exprs = (ol["Km"].nominal, ol["Tm"].nominal, cl["Km"].nominal, cl["Tm"].nominal,
             cmp.nominal_sensitivity)
    args = tuple(SYMBOLS[k] for k in ("s", "Km0", "Tm0", "To", "Kc"))
    return {k: sp.lambdify(args, e, "numpy") for k, e in zip(_RESPONSE_KEYS, exprs, strict=True)}


def relative_sensitivity_response(km0: float, tm0_s: float, to_s: float, kc: float,
                                  w_rad_s: np.ndarray) -> dict[str, np.ndarray]:
    """The relative sensitivities of :func:`relative_sensitivity_tfs` on ``s = j w``.

    The same symbolic expressions, compiled once with :func:`sympy.lambdify` and evaluated
    numerically, so a new ``Kc`` costs no symbolic work.

    Parameters
    ----------
    km0, tm0_s, to_s, kc : float
        The nominal point, the open-loop roll-off and the feedback gain.
    w_rad_s : ndarray
        Frequencies, rad/s.

    Returns
    -------
    dict of str to ndarray
        Complex responses ``ol_km``, ``ol_tm``, ``cl_km``, ``cl_tm`` (``(1/T) dT/dp``, multiply
        by ``p`` for ``(p/T) dT/dp``) and ``sensitivity`` (the nominal ``S0``).
    """
    for name, v in (("km0", km0), ("tm0_s", tm0_s), ("to_s", to_s), ("kc", kc)):
        check_positive(name, v)
    s = 1j * np.asarray(w_rad_s, dtype=float)
    out = {}
    for k, f in _relative_sensitivity_lambdas().items():
        with np.errstate(divide="ignore", invalid="ignore"):
            out[k] = np.broadcast_to(np.asarray(f(s, km0, tm0_s, to_s, kc), dtype=complex),
                                     s.shape).copy()
    return out
