"""The handout's section 3 as bundles of results: what ``design``, ``analyze`` and ``workshop``
compute and then print, write or put in the report.

Each function returns plain data (a JSON-ready dict) and the objects the plotting layer draws, so
the CLI commands and the workshop share one computation.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from ev3drive.analysis import symbolic as sy
from ev3drive.analysis.locus import root_locus
from ev3drive.analysis.openloop import ol_step_family, relative_sensitivity_tfs
from ev3drive.design.openloop import design_open_loop
from ev3drive.design.proportional import (
    FeasibleInterval,
    FeedbackDesign,
    design_feedback,
    feasible_kc_interval,
)
from ev3drive.display import Item, Summary, num
from ev3drive.model.loop import analyze_feedback
from ev3drive.model.params import FeedbackSpecs, ModelRanges

__all__ = ["Derivation", "DesignBundle", "design_bundle", "open_loop_derivation",
           "closed_loop_derivation"]


@dataclass(frozen=True, eq=False, repr=False)
class Derivation(Summary):
    """Formulas (name -> expression and LaTeX), numbers, and the objects to plot.

    ``figures`` holds keyword arguments of :func:`ev3drive.plots.design.write_analysis_figures`.
    """

    which: str
    formulas: dict[str, dict[str, str]]
    data: dict[str, Any]
    figures: dict[str, Any] = field(default_factory=dict)

    def _summary_items(self) -> list[Item]:
        names = list(self.formulas)
        shown = ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "")
        return [Item("which", self.which, False), Item("formulas", shown),
                Item("figures", ", ".join(self.figures) or "none")]

    def _detail_items(self) -> list[Item]:
        return [Item(k, v["expr"]) for k, v in self.formulas.items()]


def _formulas(rows: list[tuple[str, Any, str | None]]) -> dict[str, dict[str, str]]:
    # Text and LaTeX through symbolic's printers (fixed term order, canonical expressions), so
    # results.json has the same bytes under every PYTHONHASHSEED; ``None`` means "print expr".
    return {name: {"expr": sy.text(expr), "latex": sy.latex(expr) if tex is None else tex}
            for name, expr, tex in rows}


def open_loop_derivation(box: ModelRanges, to_s: float, ts_s: float, kc: float) -> Derivation:
    """Handout 3.1: C_OL, T_OL, the closed-form step response, FVT, relative sensitivities, and
    the family of step responses over the box corners and nominal point."""
    ol = design_open_loop(box.km0, box.tm0_s, to_s, ts_s)
    step = sy.ol_step_response()
    rel = sy.ol_relative_sensitivities()
    formulas = _formulas([
        ("C_OL(s)", sy.ol_controller_expr(), None),
        ("T_OL(s) = G C_OL", sy.ol_transfer_expr(), None),
        ("Y(s) (unit step)", step.laplace, step.latex["Y(s)"]),
        ("y(t), t >= 0", step.time, step.latex["y(t)"]),
        ("y(inf) (final value theorem)", step.final_value, step.latex["y(inf)"]),
        ("(1/T_OL) dT_OL/dKm at nominal", rel["Km"].nominal, rel["Km"].latex),
        ("(1/T_OL) dT_OL/dTm at nominal", rel["Tm"].nominal, rel["Tm"].latex),
    ])
    kms = sorted({box.km_min, box.km0, box.km_max})
    tms = sorted({box.tm_min_s, box.tm0_s, box.tm_max_s})
    fam = ol_step_family(box.km0, box.tm0_s, to_s, ts_s, kms, tms)
    sens = relative_sensitivity_tfs(box.km0, box.tm0_s, to_s, kc)
    data = {"ranges": json.loads(box.to_json()), "to_s": to_s, "ts_s": ts_s,
            "formulas": formulas, "tustin": ol.to_dict(),
            "step_family": fam.to_dict()["cases"]}
    return Derivation("open-loop", formulas, data, {"family": fam, "sens": sens})


def closed_loop_derivation(box: ModelRanges, to_s: float, ts_s: float, kc: float, *,
                           interval: FeasibleInterval | None = None) -> Derivation:
    """Handout 3.2: L, T_CL, S, the closed-loop relative sensitivities and their ratio to the
    open-loop ones (= S), margins at ``kc`` on the nominal plant, Bode family, root locus.

    ``interval`` is the box's feasible interval if already computed (the workshop hands down the
    design's); it is certified here only when missing or for another box or sampling period.
    """
    rel = sy.cl_relative_sensitivities()
    cmp = sy.compare_sensitivities()
    formulas = _formulas([
        ("L(s) = Kc G", sy.Kc * sy.plant_expr(), None),
        ("T_CL(s)", sy.cl_transfer_expr(), None),
        ("S(s)", sy.sensitivity_expr(), None),
        ("(1/T_CL) dT_CL/dKm at nominal", rel["Km"].nominal, rel["Km"].latex),
        ("(1/T_CL) dT_CL/dTm at nominal", rel["Tm"].nominal, rel["Tm"].latex),
        ("closed-loop / open-loop (both parameters)", cmp.ratio["Km"], cmp.latex),
    ])
    a = analyze_feedback(kc, box.km0, box.tm0_s, ts_s)
    bode = [analyze_feedback(k, box.km0, box.tm0_s, ts_s) for k in sorted({1.0, 2.0, kc, 2 * kc})]
    iv = interval
    if iv is None or iv.ranges != box or iv.specs.ts_s != ts_s:
        iv = feasible_kc_interval(box, FeedbackSpecs(ts_s=ts_s))
    data = {"ranges": json.loads(box.to_json()), "to_s": to_s, "ts_s": ts_s,
            "formulas": formulas, "ratio_equals_sensitivity": cmp.equals_sensitivity,
            "nominal": a.to_dict(), "interval": iv.to_dict()}
    figures = {"sens": relative_sensitivity_tfs(box.km0, box.tm0_s, to_s, kc), "bode": bode,
               "root": root_locus(box.km0, box.tm0_s, kc, ts_s, interval=iv)}
    return Derivation("closed-loop", formulas, data, figures)


@dataclass(frozen=True, eq=False, repr=False)
class DesignBundle(Summary):
    """:func:`ev3drive.design.proportional.design_feedback` plus the Bode family and root locus
    to draw."""

    result: FeedbackDesign
    family: list[Any]
    root: Any

    def _summary_items(self) -> list[Item]:
        iv = self.result.interval
        return [Item("Kc in", f"({num(iv.kc_min)}, {num(iv.kc_max)})"),
                Item("recommended", num(iv.recommended_kc)),
                Item("Bode family", "Kc " + ", ".join(f"{a.kc:.3g}" for a in self.family)),
                Item("root locus at Kc", f"{self.root.kc:.3g}")]


def design_bundle(box: ModelRanges, specs: FeedbackSpecs, *, kc: float, to_s: float,
                  interval: FeasibleInterval | None = None) -> DesignBundle:
    """Certify Kc over ``box`` and prepare the design figures (Bode family around the chosen
    gain, root locus with the recommended gain, or ``kc`` when no gain is feasible);
    ``interval`` is the box's feasible interval if already computed."""
    res = design_feedback(box, specs, kc=kc, to_s=to_s, interval=interval)
    chosen = res.interval.recommended_kc or kc
    kcs = sorted({1.0, 2.0, chosen, kc, 2.0 * max(chosen, kc)})
    fam = [analyze_feedback(k, box.km0, box.tm0_s, specs.ts_s, specs.delay_samples,
                            specs.speed_deg_s) for k in kcs]
    rl = root_locus(box.km0, box.tm0_s, chosen, specs.ts_s, specs.delay_samples, res.interval)
    return DesignBundle(res, fam, rl)
