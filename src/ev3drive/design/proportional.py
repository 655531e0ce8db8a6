"""Proportional feedback of handout 3.2 certified over a (Km, Tm) box: the feasible Kc interval.

``C_CL = Kc`` on ``G(s) = Km / (s (Tm s + 1))``. The three specs are judged by
:func:`ev3drive.specs.judge.judge_linear` on the linear *sampled-data* loop
(:class:`ev3drive.model.loop.SampledLoop`: G discretised by ZOH at ``Ts``, the error sampled every
``Ts``, optionally ``d`` samples of computation delay), which is exact at the sampling instants
because the command is piecewise constant:

1. stability: every closed-loop pole inside the unit circle (the continuous loop is stable for
   every ``Kc > 0``; the sampled one is not, which gives an upper bound on ``Kc``);
2. ramp error: ``e_ss = speed / (Kc Km) < 0.05 * speed * 1 s``, i.e. ``Kc Km > 20 /s``, a lower
   bound ``Kc > 20 / Km_min`` (ZOH keeps the velocity constant ``Kc Km`` and a delay does not
   change it);
3. no saturation: ``max |u| <= 100 %`` for the triangle reference (the integral of a square wave of
   speed ``ThDotRef`` at ``SqWaveFreq``) from rest over two periods; the peak grows with ``Kc`` and
   gives the other upper bound.

The pieces have a module each: the checks at the points of the box
(:mod:`ev3drive.design.kc_check`), the feasible interval with its binding points
(:mod:`ev3drive.design.kc_interval`, the one computation of it), the headroom and the
recommendation (:mod:`ev3drive.design.recommendation`), the sampled loop at several periods
(:mod:`ev3drive.design.sampling_periods`); this module re-exports their public names and holds
what ``ev3drive design`` reports: :func:`design_feedback` adds margins (nominal and at the worst
corner), the Ts study and the open-loop controller to the box's interval, computing it once and
handing it on. This is a worst case over a model box; :mod:`ev3drive.validate.verify` checks
particular detailed robots (:data:`ev3drive.specs.judge.SCOPE_NOTE` says why the two can differ).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from ev3drive.design.kc_check import (
    KcCheck,
    PointCheck,
    _at,
    box_points,
    check_kc,
    check_point,
)
from ev3drive.design.kc_interval import (
    Bound,
    FeasibleInterval,
    delay_assumption,
    feasible_kc_interval,
    peak_vs_kc,
    saturation_limit_kc,
)
from ev3drive.design.openloop import OpenLoopDesign, design_open_loop
from ev3drive.design.recommendation import (
    HEADROOM_CONDITIONS,
    RECOMMENDATION_RULE,
    Headroom,
    _headroom,
    headroom_curve,
    quantised_headroom,
    recommend_kc,
    spec_headroom,
)
from ev3drive.design.sampling_periods import TsStudyRow, ts_study
from ev3drive.display import Item, PlotMixin, Summary, ms, num
from ev3drive.model.loop import FeedbackAnalysis, analyze_feedback
from ev3drive.model.params import FeedbackSpecs, ModelRanges
from ev3drive.specs.judge import SCOPE_NOTE

__all__ = [
    "PointCheck",
    "KcCheck",
    "Bound",
    "FeasibleInterval",
    "TsStudyRow",
    "FeedbackDesign",
    "box_points",
    "check_point",
    "check_kc",
    "feasible_kc_interval",
    "recommend_kc",
    "saturation_limit_kc",
    "peak_vs_kc",
    "ts_study",
    "design_feedback",
    "delay_assumption",
    "worst_corner_analysis",
    "RECOMMENDATION_RULE",
    "HEADROOM_CONDITIONS",
    "Headroom",
    "spec_headroom",
    "headroom_curve",
    "quantised_headroom",
]


@dataclass(frozen=True, repr=False)
class FeedbackDesign(Summary, PlotMixin):
    """Everything ``ev3drive design`` reports.

    ``repr`` gives the feasible interval with the recommended gain, its phase margins (nominal
    and at the worst corner) and the verdict on the studied gain; the notebook table adds the
    margins, the Ts study and C_OL. ``.plot()`` draws ``"interval"`` (default), ``"triangle"``,
    ``"bode"`` or ``"ts"``.

    Attributes
    ----------
    interval : FeasibleInterval
        The certified gains and the recommendation.
    kc : float
        The gain under study (the user's ``--kc``).
    kc_check : KcCheck
        That gain checked over the box.
    nominal : FeedbackAnalysis
        That gain on the nominal plant ``(Km0, Tm0)``.
    recommended : FeedbackAnalysis or None
        The recommended gain on the nominal plant.
    recommended_check : KcCheck or None
        The recommended gain checked over the box.
    ts_rows : tuple of TsStudyRow
        The recommended gain (the user's if none is feasible) on the nominal plant at 5, 8,
        10 ms, with and without delay, and the feasible interval's upper end over the box at
        each.
    open_loop : OpenLoopDesign
        The Tustin open-loop controller for the same nominal plant.
    worst_corner : FeedbackAnalysis or None
        The recommended gain (the studied one if none is feasible) at the corner of the box
        with the smallest sampled phase margin.
    headroom : tuple of Headroom
        The recommended gain's headroom on each spec over the box under each of
        :data:`~ev3drive.design.recommendation.HEADROOM_CONDITIONS` (empty if no gain is feasible).
    """

    interval: FeasibleInterval
    kc: float
    kc_check: KcCheck
    nominal: FeedbackAnalysis
    recommended: FeedbackAnalysis | None
    recommended_check: KcCheck | None
    ts_rows: tuple[TsStudyRow, ...]
    open_loop: OpenLoopDesign
    worst_corner: FeedbackAnalysis | None = None
    headroom: tuple[Headroom, ...] = ()

    @property
    def ts_study_kc(self) -> float:
        """The gain of the Ts study: the recommended one, else the studied one."""
        return self.interval.recommended_kc or self.kc

    def _verdict(self) -> str:
        c = self.kc_check
        if c.ok:
            return f"passes the box (worst peak {num(c.worst_saturation.peak_u_pct, 4)} %)"
        parts = []
        if not c.worst_stability.stable:
            p = c.worst_stability
            parts.append(f"unstable (|z| {num(p.max_pole_radius, 4)}) at {_at(p.km, p.tm_s)}")
        if not c.worst_saturation.saturation_ok:
            p = c.worst_saturation
            parts.append(f"peak {num(p.peak_u_pct, 4)} % at {_at(p.km, p.tm_s)}")
        if not c.worst_ramp.ramp_ok:
            p = c.worst_ramp
            parts.append(f"ramp error {num(p.ramp_error_deg)} deg at {_at(p.km, p.tm_s)}")
        return "fails the box: " + "; ".join(parts[:2])

    def _summary_items(self) -> list[Item]:
        iv = self.interval
        items = []
        if iv.recommended_kc is not None:
            items.append(Item("recommended Kc", f"{num(iv.recommended_kc)} in "
                                                f"({num(iv.kc_min)}, {num(iv.kc_max)})"))
        elif iv.feasible:
            items.append(Item("Kc >", f"{num(iv.kc_min)} (no upper bound)"))
        else:
            items.append(Item("verdict", f"no feasible Kc (ramp error needs > {num(iv.kc_min)}, "
                                         f"{iv.upper.spec} < {num(iv.kc_max)})", False))
        if self.recommended is not None:
            pm = f"{self.recommended.margins_d.phase_margin_deg:.1f} deg nominal"
            wc = self.worst_corner
            if wc is not None:
                pm += f", {wc.margins_d.phase_margin_deg:.1f} at {_at(wc.km, wc.tm_s)}"
            items.append(Item("PM", pm))
        if iv.recommended_kc is None or not math.isclose(self.kc, iv.recommended_kc):
            items.append(Item(f"Kc {self.kc:g}", self._verdict()))
        return items

    def _detail_items(self) -> list[Item]:
        rows = [Item("timing assumed", delay_assumption(self.interval.specs))]
        for name, a in (("recommended, nominal", self.recommended),
                        ("recommended, worst corner" if self.recommended is not None
                         else f"Kc {self.kc:g}, worst corner", self.worst_corner),
                        (f"Kc {self.kc:g}, nominal", self.nominal)):
            if a is not None:
                m = a.margins_d
                rows.append(Item(f"{name}", f"Kc {a.kc:.4g} on {_at(a.km, a.tm_s)}: GM "
                                 f"{num(m.gain_margin_db)} dB, PM {num(m.phase_margin_deg)} deg, "
                                 f"crossover {num(m.gain_crossover_rad_s)} rad/s, bandwidth "
                                 f"{num(m.bandwidth_rad_s)} rad/s"))
        for r in self.ts_rows:
            top = "" if r.kc_max_box is None else f", box Kc_max {num(r.kc_max_box)}"
            rows.append(Item(f"Kc {self.kc:g} at Ts {ms(r.ts_s)}, delay {r.delay_samples}",
                             f"GM {num(r.margins.gain_margin_db)} dB, PM "
                             f"{num(r.margins.phase_margin_deg)} deg{top}"))
        ol = self.open_loop
        rows.append(Item("C_OL(z)", f"COLnum {[round(v, 4) for v in ol.num_z]}, "
                                    f"COLden {[round(v, 4) for v in ol.den_z]}"))
        rows.append(Item("scope", "worst case over the (Km, Tm) box on the linear "
                                  "sampled-data model"))
        return rows

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready dict."""
        def chk(c: KcCheck | None) -> dict[str, object] | None:
            if c is None:
                return None
            return {"kc": c.kc, "ok": c.ok, "points_checked": len(c.points),
                    "worst_ramp_error_deg": c.worst_ramp.ramp_error_deg,
                    "worst_ramp_where": c.worst_ramp.where,
                    "worst_peak_u_pct": c.worst_saturation.peak_u_pct,
                    "worst_peak_where": c.worst_saturation.where,
                    "worst_pole_radius": c.worst_stability.max_pole_radius,
                    "worst_pole_where": c.worst_stability.where}

        return {
            "interval": self.interval.to_dict(), "kc": self.kc, "kc_check": chk(self.kc_check),
            "nominal": self.nominal.to_dict(),
            "recommended": None if self.recommended is None else self.recommended.to_dict(),
            "recommended_check": chk(self.recommended_check),
            "ts_study": [r.to_dict() for r in self.ts_rows],
            "ts_study_kc": self.ts_study_kc,
            "headroom": [h.to_dict() for h in self.headroom],
            "open_loop_controller": self.open_loop.to_dict(),
            "p_controller_z": {"num_z": [self.kc], "den_z": [1.0]},
            "worst_corner": None if self.worst_corner is None else self.worst_corner.to_dict(),
            "scope": "worst case over the (Km, Tm) box on the linear sampled-data model",
            "scope_note": SCOPE_NOTE,
            "timing_assumption": delay_assumption(self.interval.specs),
        }


def design_feedback(
    ranges: ModelRanges, specs: FeedbackSpecs | None = None, *, kc: float = 4.0,
    to_s: float = 0.02, ts_values: Sequence[float] = (0.005, 0.008, 0.010),
    interval: FeasibleInterval | None = None,
) -> FeedbackDesign:
    """Certify proportional feedback over ``ranges``: interval, recommendation, margins.

    Parameters
    ----------
    ranges : ModelRanges
        Nominal plant and box.
    specs : FeedbackSpecs, optional
        The handout's specs by default.
    kc : float
        A gain to study as well (the lab's default is 4 %/deg).
    to_s : float
        Roll-off of the open-loop controller reported alongside.
    ts_values : sequence of float
        Sampling periods of the Ts study.
    interval : FeasibleInterval, optional
        The box's interval if already computed (for the same ``ranges`` and ``specs``).
    """
    specs = specs or FeedbackSpecs()
    kc_check = check_kc(kc, ranges, specs)  # checks the user's kc, the one check of it
    ol = design_open_loop(ranges.km0, ranges.tm0_s, to_s, specs.ts_s)
    if interval is None or interval.ranges != ranges or interval.specs != specs:
        interval = feasible_kc_interval(ranges, specs)
    km0, tm0 = ranges.km0, ranges.tm0_s
    d = specs.delay_samples
    nominal = analyze_feedback(kc, km0, tm0, specs.ts_s, d, specs.speed_deg_s)
    rec = rec_chk = None
    if interval.recommended_kc is not None:
        rec = analyze_feedback(interval.recommended_kc, km0, tm0, specs.ts_s, d,
                               specs.speed_deg_s)
        rec_chk = check_kc(interval.recommended_kc, ranges, specs)
    chosen = interval.recommended_kc or kc
    rows = ts_study(chosen, km0, tm0, ts_values, delays=(0, 1), specs=specs, ranges=ranges,
                    intervals=(interval,))
    worst = worst_corner_analysis(chosen, ranges, specs)
    head: tuple[Headroom, ...] = ()
    if interval.recommended_kc is not None and interval.headroom is not None:
        delayed = dataclasses.replace(specs, delay_samples=specs.delay_samples + 1)
        head = (interval.headroom,
                _headroom(chosen, ranges, delayed, condition=HEADROOM_CONDITIONS[1]),
                quantised_headroom(chosen, ranges, specs))
    return FeedbackDesign(interval, float(kc), kc_check, nominal, rec, rec_chk, rows, ol, worst,
                          head)


def worst_corner_analysis(kc: float, ranges: ModelRanges, specs: FeedbackSpecs
                          ) -> FeedbackAnalysis:
    """The gain on the corner of the box with the smallest sampled phase margin.

    The nominal point's margins flatter the design; the corner (usually ``(Km_max, Tm_max)``,
    the strongest and slowest motor) is where the loop is closest to oscillating.
    """
    def pm(a: FeedbackAnalysis) -> float:
        v = a.margins_d.phase_margin_deg
        return v if math.isfinite(v) else -math.inf  # no crossover: the worst

    return min((analyze_feedback(kc, km, tm, specs.ts_s, specs.delay_samples, specs.speed_deg_s)
                for _, km, tm in box_points(ranges, 2)), key=pm)
