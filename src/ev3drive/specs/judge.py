"""The handout's three specifications, each defined once, and the one judge of them.

Handout section 3: (1) the controlled system is stable; (2) the angle error for a ramp reference
is below 5 % of its speed x 1 s in steady state; (3) the command for the triangle reference
(ThDotRef = 210 deg/s, SqWaveFreq = 1/6 Hz) never exceeds 100 %. Every verdict is a
:class:`SpecCheck` with its measured value, limit, margin and a status:

* ``"pass"`` / ``"fail"``;
* ``"not meaningful"`` for spec 2 or 3 on a loop that is not stable: a ramp error or a peak
  command of a loop that does not converge is no evidence of anything, so it never passes.

How each spec is judged, and why:

=================  ===========================================  =================================
spec               linear model (:class:`SampledLoop`)          detailed robot (one simulated run)
=================  ===========================================  =================================
1 stable           every closed-loop pole strictly inside       the motion converges: after two
                   ``|z| = 1`` (feedback: internal stability;   periods of the triangle the
                   open loop: reference-to-angle poles after    reference holds still for
                   C_OL's zero cancels the integrator); margin  ``HOLD_S``; over the last
                   ``1 - max|z|``                               ``SETTLE_S`` the encoder may
                                                                reverse direction at most
                                                                :data:`SETTLE_REVERSALS` times
                                                                and the error stay within
                                                                :data:`SETTLE_BAND_DEG` peak to
                                                                peak. More is a sustained
                                                                oscillation (a limit cycle held
                                                                by saturation or backlash),
                                                                named with its amplitude and
                                                                frequency; divergence fails
2 ramp error       exact steady state by the final-value        mean error from 3 s to 6 s of a
                   theorem on the sampled loop                  ramp from rest
3 no saturation    ``max |u|`` on two periods of the triangle   the controller output (before
                   from rest                                    the +/-100 % clamp) on the
                                                                triangle, first time it passes
=================  ===========================================  =================================

The thresholds of spec 1 on the robot. A servo with friction comes to rest: on the built-in robot
every gain from Kc = 2 to 40 leaves the encoder still over the last 2 s of the hold (0 reversals, 0
deg peak-to-peak), while Kc = 60 and 200 chatter at 11-13.5 Hz (44-54 reversals, +/-1 to +/-2 deg)
inside the gear play: a limit cycle the encoder sees as one or two counts. The amplitude alone
cannot tell them apart, so the verdict counts reversals: up to :data:`SETTLE_REVERSALS` (an encoder
flipping on a count boundary twice) is rest, more is oscillation. The band :data:`SETTLE_BAND_DEG`
= 2 encoder counts + the 3 deg play bounds a slow creep or a drift that never reverses.
(``tests/test_specs.py`` measures these cases.)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from ev3drive.display import Item, Summary, num
from ev3drive.encoding import finite_or_none
from ev3drive.model.loop import Margins, SampledLoop, reference_samples
from ev3drive.model.params import FeedbackSpecs

__all__ = [
    "SPEC_TITLES",
    "Status",
    "SpecCheck",
    "judge_linear",
    "judge_robot",
    "worst_by_spec",
    "MarginTargetCheck",
    "judge_margin_targets",
    "SCOPE_NOTE",
    "RAMP_DURATION_S",
    "RAMP_WINDOW_S",
    "TRIANGLE_PERIODS",
    "HOLD_S",
    "SETTLE_S",
    "SETTLE_BAND_DEG",
    "SETTLE_REVERSALS",
]

SPEC_TITLES = {"stable": "1 stable", "ramp_error": "2 ramp error",
               "no_saturation": "3 no saturation"}
Status = Literal["pass", "fail", "not meaningful"]
WHEELS = ("left", "right")

#: The robot's ramp test: 6 s from rest, steady error averaged from 3 s on.
RAMP_DURATION_S = 6.0
RAMP_WINDOW_S = 3.0
#: The robot's triangle test: two periods of the reference, then a hold of HOLD_S s whose last
#: SETTLE_S s decide convergence (the first second of the hold lets a stable loop settle).
TRIANGLE_PERIODS = 2
HOLD_S = 3.0
SETTLE_S = 2.0
#: Allowed peak-to-peak error over the settle window, deg (see the module docstring).
SETTLE_BAND_DEG = 5.0
#: Allowed direction reversals of the encoder over the settle window (two flips at rest).
SETTLE_REVERSALS = 4

#: Why ``design`` (worst case over a model box) and ``verify`` (particular robots) can differ.
SCOPE_NOTE = (
    "design certifies the worst case over the whole (Km, Tm) box on the linear model; verify "
    "checks particular detailed robots. A gain can fail at a corner of the box (a slow, weak "
    "motor) and still pass on robots whose behaviour lies away from that corner, and a gain "
    "certified on the box can still fail on a robot whose nonlinear effects (friction, "
    "backlash, battery sag) the linear model leaves out."
)


@dataclass(frozen=True, repr=False)
class SpecCheck(Summary):
    """One spec judged on one model (and one wheel of the robot).

    Attributes
    ----------
    spec : {"stable", "ramp_error", "no_saturation"}
    wheel : str
        ``"left"``/``"right"`` on the robot, ``""`` on the linear model.
    measured, limit : float
        The measured value and the limit it must stay below, in ``unit``.
    unit : str
    status : {"pass", "fail", "not meaningful"}
    detail : str
        What was measured where, and for a failure why.
    model : {"linear", "robot"}
    """

    spec: str
    wheel: str
    measured: float
    limit: float
    unit: str
    status: Status
    detail: str = ""
    model: str = "robot"

    @property
    def passed(self) -> bool:
        """True only for ``"pass"`` (a not-meaningful verdict does not pass)."""
        return self.status == "pass"

    @property
    def margin(self) -> float:
        """``limit - measured``: positive when the spec passes (in ``unit``)."""
        return self.limit - self.measured

    @property
    def relative_margin(self) -> float:
        """``margin / limit`` (``-inf`` when the measured value is not finite)."""
        m = self.margin
        return m / self.limit if math.isfinite(m) and self.limit else -math.inf

    def _summary_items(self) -> list[Item]:
        return [Item("spec", SPEC_TITLES.get(self.spec, self.spec)
                     + (f", {self.wheel}" if self.wheel else ""), False),
                Item("measured", f"{num(self.measured)} {self.unit}", False),
                Item("limit", f"{num(self.limit)} {self.unit}"),
                Item("status", self.status, False)]

    def _detail_items(self) -> list[Item]:
        return [Item("model", self.model), Item("detail", self.detail)]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready dict (infinite values as None), with ``passed`` and ``margin``."""
        d = dataclasses.asdict(self)
        d["passed"] = self.passed
        d["margin"] = self.margin
        return {k: finite_or_none(v) for k, v in d.items()}


def _status(ok: bool) -> Status:
    return "pass" if ok else "fail"


# --- the linear model -----------------------------------------------------------------------


def judge_linear(loop: SampledLoop, specs: FeedbackSpecs) -> tuple[SpecCheck, ...]:
    """The three specs on the linear sampled-data loop.

    Parameters
    ----------
    loop : SampledLoop
        Controller and plant (its ``ts_s`` and ``delay_samples`` are the ones judged).
    specs : FeedbackSpecs
        Speed, frequency, limits and periods of the references.

    Returns
    -------
    tuple of SpecCheck
        ``stable``, ``ramp_error``, ``no_saturation``, with ``model="linear"``.
    """
    rad = loop.max_pole_radius
    stable = loop.stable
    if loop.feedback:
        gm = loop.gain_limit
        how = (f"max |z| = {rad:.4f}; gain margin x{gm:.3g}" if math.isfinite(gm) and gm > 0
               else f"max |z| = {rad:.4f}")
        if loop.kc is not None and math.isfinite(gm):
            how += f", stable for Kc < {loop.kc * gm:.4g}"
        if not stable and rad >= 1.0 - 1e-6 and rad <= 1.0 + 1e-6:
            how += " (a pole on the unit circle: the controller cancels the integrator)"
    else:
        how = (f"max |z| = {rad:.4f}: poles of the reference-to-angle series, after common "
               "roots at z = 1 cancel (C_OL's zero cancels the integrator of G)")
    st = SpecCheck("stable", "", rad, 1.0, "|z|", _status(stable),
                   ("" if stable else "unstable: ") + how, "linear")
    lim2 = specs.ramp_error_limit_deg
    lim3 = specs.u_limit_pct
    if not stable:
        why = "not meaningful: the loop is unstable"
        return (st,
                SpecCheck("ramp_error", "", math.inf, lim2, "deg", "not meaningful", why,
                          "linear"),
                SpecCheck("no_saturation", "", math.inf, lim3, "%", "not meaningful", why,
                          "linear"))
    e = loop.ramp_error_deg(specs.speed_deg_s)
    if math.isfinite(e):
        txt = f"steady error {e:.3g} deg on a {specs.speed_deg_s:g} deg/s ramp"
    else:
        txt = (f"grows without bound: the reference-to-angle DC gain is {loop.dc_gain:.4g}, "
               "not 1")
    ramp = SpecCheck("ramp_error", "", e, lim2, "deg", _status(e < lim2),
                     txt + f" (limit {lim2:g} deg)", "linear")
    peak = loop.peak_command_pct(reference_samples(
        dataclasses.replace(specs, ts_s=loop.ts_s, delay_samples=loop.delay_samples)))
    sat = SpecCheck("no_saturation", "", peak, lim3, "%", _status(peak <= lim3),
                    f"max |u| {peak:.1f} % on {specs.periods} periods of the triangle from rest",
                    "linear")
    return st, ramp, sat


# --- optional margin targets (a designer's own requirement, beside the handout's three) -----


@dataclass(frozen=True)
class MarginTargetCheck:
    """A gain or phase margin target judged on the sampled loop's margins.

    Attributes
    ----------
    target : {"gain_margin", "phase_margin"}
    measured : float
        The loop's margin (dB or deg; ``nan`` where the loop has none, e.g. unstable).
    required : float
        The target the margin must reach (``measured >= required``).
    unit : {"dB", "deg"}
    status : {"pass", "fail", "not meaningful"}
    detail : str
    """

    target: str
    measured: float
    required: float
    unit: str
    status: Status
    detail: str

    @property
    def passed(self) -> bool:
        """True only for ``"pass"``."""
        return self.status == "pass"

    @property
    def margin(self) -> float:
        """``measured - required``: positive when the target is met."""
        return self.measured - self.required

    def to_dict(self) -> dict[str, object]:
        """JSON-ready dict (non-finite values as None), with ``passed`` and ``margin``."""
        d = dataclasses.asdict(self) | {"passed": self.passed, "margin": self.margin}
        return {k: finite_or_none(v) for k, v in d.items()}


def judge_margin_targets(margins: Margins, stable: bool, *,
                         gain_margin_db: float | None = None,
                         phase_margin_deg: float | None = None
                         ) -> tuple[MarginTargetCheck, ...]:
    """The sampled loop's gain and phase margins against optional targets.

    Parameters
    ----------
    margins : Margins
        Of the sampled loop (:meth:`SampledLoop.margins`).
    stable : bool
        Whether that loop is stable: an unstable loop's margins are distances past
        instability, so every target is "not meaningful" there (and does not pass).
    gain_margin_db, phase_margin_deg : float, optional
        The targets; a target not given is not judged.

    Returns
    -------
    tuple of MarginTargetCheck
        One per target given, gain margin first.
    """
    out = []
    for name, want, have, unit, where in (
            ("gain_margin", gain_margin_db, margins.gain_margin_db, "dB",
             margins.phase_crossover_rad_s),
            ("phase_margin", phase_margin_deg, margins.phase_margin_deg, "deg",
             margins.gain_crossover_rad_s)):
        if want is None:
            continue
        label = name.replace("_", " ")
        if not stable:
            out.append(MarginTargetCheck(name, math.nan, want, unit, "not meaningful",
                                         f"the loop is unstable: no {label}"))
            continue
        if math.isnan(have):  # no crossover: |L| never reaches 1, or the phase never -180
            out.append(MarginTargetCheck(name, math.inf, want, unit, "pass",
                                         f"infinite {label} (no crossover)"))
            continue
        ok = have >= want
        at = f" at {where:.4g} rad/s" if math.isfinite(where) else ""
        out.append(MarginTargetCheck(name, have, want, unit, _status(ok),
                                     f"{label} {have:.4g} {unit}{at}, target at least "
                                     f"{want:g} {unit}"))
    return tuple(out)


# --- the detailed robot ---------------------------------------------------------------------


def _oscillation(s: Mapping[str, float], w: str) -> tuple[float, float, float]:
    """Peak-to-peak error (deg), reversals and their frequency (Hz) over the settle window."""
    pp = s[f"settle_error_max_{w}_deg"] - s[f"settle_error_min_{w}_deg"]
    rev = float(s[f"settle_reversals_{w}"])
    return float(pp), rev, rev / (2.0 * SETTLE_S)


def judge_robot(triangle: Mapping[str, float], ramp: Mapping[str, float], *,
                specs: FeedbackSpecs, u_limit_pct: float) -> list[SpecCheck]:
    """The three specs on the detailed robot, per wheel, from the two runs' summaries.

    Parameters
    ----------
    triangle : mapping
        Summary (:data:`ev3drive.sim.engine.SUMMARY`) of the triangle-then-hold run, with its
        settle window over the last :data:`SETTLE_S` s.
    ramp : mapping
        Summary of the ramp run (error window from :data:`RAMP_WINDOW_S`).
    specs : FeedbackSpecs
        Speed and limits.
    u_limit_pct : float
        The firmware's command limit (100 %).
    """
    checks: list[SpecCheck] = []
    lim2 = specs.ramp_error_limit_deg
    for w in WHEELS:
        diverged = bool(triangle["diverged"]) or bool(ramp["diverged"])
        if diverged:
            st = SpecCheck("stable", w, math.inf, SETTLE_REVERSALS, "reversals", "fail",
                           "diverged: the simulated state left the physical range")
        else:
            pp, rev, freq = _oscillation(triangle, w)
            pp = pp if math.isfinite(pp) else math.inf
            cycling = rev > SETTLE_REVERSALS
            drifting = pp > SETTLE_BAND_DEG
            where = f"over the last {SETTLE_S:g} s of a {HOLD_S:g} s hold after the triangle"
            if cycling:
                txt = (f"sustained oscillation: {pp / 2:.1f} deg amplitude ({pp:.0f} deg "
                       f"peak-to-peak) at about {freq:.1f} Hz, {rev:.0f} reversals {where} (a "
                       f"limit cycle; at rest the encoder reverses at most {SETTLE_REVERSALS} "
                       "times)")
            elif drifting:
                txt = (f"not settled: the error moves {pp:.1f} deg peak-to-peak {where} "
                       f"(band {SETTLE_BAND_DEG:g} deg)")
            else:
                txt = (f"settled: {rev:.0f} reversals and {pp:.0f} deg peak-to-peak {where}")
            st = SpecCheck("stable", w, rev, SETTLE_REVERSALS, "reversals",
                           _status(not (cycling or drifting)), txt)
        checks.append(st)
        meaningful = st.passed
        why = "not meaningful: the motion does not converge (spec 1)"
        if meaningful:
            e = abs(float(ramp[f"mean_error_{w}_deg"]))
            checks.append(SpecCheck(
                "ramp_error", w, e, lim2, "deg", _status(e < lim2),
                f"mean error from {RAMP_WINDOW_S:g} s to {RAMP_DURATION_S:g} s of a "
                f"{specs.speed_deg_s:g} deg/s ramp (max {ramp[f'max_abs_error_{w}_deg']:.1f}"
                " deg)"))
        else:
            checks.append(SpecCheck("ramp_error", w, math.inf, lim2, "deg", "not meaningful",
                                    why))
        peak = float(triangle[f"max_abs_controller_{w}_pct"])
        t_sat = float(triangle[f"first_saturation_{w}_s"])
        if meaningful:
            sat = not math.isnan(t_sat)
            checks.append(SpecCheck(
                "no_saturation", w, peak, u_limit_pct, "%", _status(not sat),
                f"first saturation at {t_sat:.3f} s on the {w} wheel: the controller output "
                f"passes {u_limit_pct:g} % (peak {peak:.1f} %, before the clamp)" if sat
                else "peak |controller output| (before the clamp) on the triangle reference"))
        else:
            checks.append(SpecCheck("no_saturation", w, peak if math.isfinite(peak)
                                    else math.inf, u_limit_pct, "%", "not meaningful", why))
    return checks


def worst_by_spec(checks: list[SpecCheck]) -> dict[str, SpecCheck]:
    """For each spec, the check with the smallest relative margin (failures first)."""
    out: dict[str, SpecCheck] = {}
    for c in checks:
        best = out.get(c.spec)
        if best is None or (c.passed, c.relative_margin) < (best.passed, best.relative_margin):
            out[c.spec] = c
    return out

