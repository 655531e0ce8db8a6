"""The rules that turn estimates into flags and notes: a parameter at a bound, an interval
through zero, a pair the test cannot separate, and the headline G(s) against the dead-zone
model.
"""

from __future__ import annotations

import math

import numpy as np

from ev3drive.ident.data import MIN_SEGMENT_S, IdentData
from ev3drive.ident.fit import IdentResult
from ev3drive.ident.real.evidence import one_frequency_hz
from ev3drive.ident.real.hammerstein import _BOUND_RTOL, TM_BOUNDS_S
from ev3drive.ident.real.results import Flag, LogAnalysis, SegmentFit

#: Estimates whose correlation exceeds this in magnitude are not separated by the test (a
#: good step test correlates Tm with the dead time by -0.97 and still pins both to 1 %).
CORRELATED = 0.99



def _fmt(v: float, unit: str) -> str:
    return f"{1000 * v:.1f} ms" if unit == "s" and abs(v) < 0.5 and v != 0 else f"{v:.4g} {unit}"



def _ci_u(ci: tuple[float, float], unit: str) -> str:
    if not (math.isfinite(ci[0]) and math.isfinite(ci[1])):
        return "(no interval)"
    if unit == "s":
        return f"({1000 * ci[0]:.1f}, {1000 * ci[1]:.1f}) ms"
    return f"({ci[0]:.4g}, {ci[1]:.4g})"



def _param_flags(w: str, name: str, v: float, ci: tuple[float, float], at_bound: bool,
                 lo: float, hi: float, unit: str) -> list[Flag]:
    if at_bound:
        b = lo if abs(v - lo) <= abs(v - hi) else hi
        return [Flag(w, name, "at_bound", f"{name} = {v:.4g} {unit} sits at the fitter's bound "
                     f"{b:g} {unit}: not estimated, no interval")]
    if not (math.isfinite(ci[0]) and math.isfinite(ci[1])):
        return [Flag(w, name, "no_interval", f"{name} = {v:.4g} {unit} has no interval (the "
                     "data do not constrain it)")]
    if name.startswith("u0") and ci[1] < 0:
        return [Flag(w, name, "negative_estimate", f"{name} = {v:+.2f} {unit} with 95 % "
                     f"interval ({ci[0]:+.2f}, {ci[1]:+.2f}): a negative dead zone, a motor "
                     "that runs faster than its command allows; impossible where the driver "
                     "passes the duty through (ev3dev), and lms2012's +5 % duty offset "
                     "explains no more than -5.3 %: not supported")]
    if name.startswith("u0") and ci[0] < 0 < ci[1]:
        return [Flag(w, name, "interval_changes_sign", f"{name} = {v:+.2f} {unit} with 95 % "
                     f"interval ({ci[0]:+.2f}, {ci[1]:+.2f}): changes sign, so the data cannot "
                     "tell friction from the firmware offset (consistent with no dead zone)")]
    if not name.startswith("u0") and ci[0] <= 0:
        return [Flag(w, name, "interval_includes_zero", f"{name} = {v:.4g} {unit} with 95 % "
                     f"interval ({ci[0]:.4g}, {ci[1]:.4g}): includes zero")]
    return []



def _delay_findings(w: str, name: str, v: float, ci: tuple[float, float], lo: float,
                    hi: float) -> tuple[list[Flag], list[Flag]]:
    """One rule for a dead time: an interval down to 0 is no measurable dead time, at most its
    upper end (a note); at the upper bound of the fit, a flag."""
    top = ci[1]
    if math.isfinite(top) and top >= hi - _BOUND_RTOL * (hi - lo) or v >= hi - _BOUND_RTOL * (
            hi - lo):
        return [Flag(w, name, "at_bound", f"{name} = {1000 * v:.1f} ms reaches the fitter's "
                     f"bound {1000 * hi:g} ms: not estimated")], []
    if not math.isfinite(ci[0]) or ci[0] <= lo + _BOUND_RTOL * (hi - lo):
        most = f"at most {1000 * top:.1f} ms" if math.isfinite(top) else "no upper limit"
        return [], [Flag(w, name, "no_measurable_dead_time",
                         f"no measurable dead time in the dead-zone model: {name} = "
                         f"{1000 * v:.1f} ms, its 95 % "
                         f"profile interval reaches 0 ({most})")]
    return [], []



def _dead_zone_notes(found: list[Flag], km_ci: tuple[float, float], km_at_bound: bool
                     ) -> tuple[list[Flag], list[Flag]]:
    """Split a dead zone's findings into (flags, notes): an interval that changes sign is a note
    when the direction's Km is supported (not at a bound, interval clear of zero), since the
    gain then holds whatever the dead zone; otherwise it stays a flag."""
    km_ok = not km_at_bound and math.isfinite(km_ci[0]) and km_ci[0] > 0
    notes = [f for f in found if f.reason == "interval_changes_sign" and km_ok]
    return [f for f in found if f not in notes], notes



def _segment_flags(w: str, sf: SegmentFit) -> list[Flag]:
    subj = f"segment {sf.index}"
    at = f"at {sf.command_pct:g} % ({sf.start_s:.2f}-{sf.stop_s:.2f} s)"
    ci = sf.tm_ci95_s
    if not (math.isfinite(ci[0]) and math.isfinite(ci[1])):
        return [Flag(w, subj, "at_bound" if sf.tm_s <= TM_BOUNDS_S[0] * (1 + _BOUND_RTOL)
                     else "no_interval",
                     f"Tm = {sf.tm_s:.4g} s {at} has no interval (at the fitter's bound "
                     f"{TM_BOUNDS_S[0]:g} s or unconstrained)")]
    if ci[0] <= 0:
        return [Flag(w, subj, "interval_includes_zero", f"Tm = {sf.tm_s:.4g} s {at} with 95 % "
                     f"interval ({ci[0]:.4g}, {ci[1]:.4g}): includes zero")]
    if not (sf.km_ci95[0] > 0):
        return [Flag(w, subj, "interval_includes_zero", f"Km = {sf.km:.4g} {at} with 95 % "
                     f"interval ({sf.km_ci95[0]:.4g}, {sf.km_ci95[1]:.4g}): includes zero")]
    return []



def _inseparable(names: list[str], corr: np.ndarray, data: IdentData, i: int,
                 segs: list[tuple[int, int]]) -> list[tuple[str, str, str]]:
    """The pairs of estimates this test cannot separate, with the reason: by the kind of test
    (so every log of that kind is judged alike), then any pair whose estimates correlate by
    more than :data:`CORRELATED`."""
    u, t = data.command_pct[:, i], data.time_s
    out: list[tuple[str, str, str]] = []
    for name in names:
        if not name.startswith("u0"):
            continue
        sign = 1.0 if name.endswith("+") else -1.0
        lv = {round(abs(float(u[a])), 6) for a, _ in segs if np.sign(u[a]) == sign}
        if len(lv) < 2:
            held = "no command level" if not lv else f"one command level ({min(lv):g} %)"
            out.append((f"Km{name[2]}", name, f"{held} held >= {MIN_SEGMENT_S:g} s in this "
                        "direction: the dead zone and the gain are one steady speed per level"))
    f = one_frequency_hz(t, u)
    if "delay" in names and f is not None:
        out.append(("Tm", "delay", f"one frequency, {f:.3g} Hz: its phase lag is one number"))
    seen = {(a, b) for a, b, _ in out}
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            c = corr[a, b]
            if math.isfinite(c) and abs(c) > CORRELATED and (names[a], names[b]) not in seen:
                out.append((names[a], names[b], "the estimates correlate"))
    return out



def linear_fit_flags(result: IdentResult) -> list[Flag]:
    """Flags for the linear fit of :func:`ev3drive.ident.fit.identify` (one Km, Tm per wheel):
    Tm or Km at a fitter bound (with the bound) or without an interval, an interval that
    includes zero.

    Parameters
    ----------
    result : IdentResult
        The fit.

    Returns
    -------
    list of Flag
        Subjects ``linear Km`` / ``linear Tm``.
    """
    out = []
    for w in result.wheels:
        bound = dict(w.at_bound)
        for name, v, ci, unit in (("linear Km", w.km, w.km_ci95, "deg/(s %)"),
                                  ("linear Tm", w.tm_s, w.tm_ci95_s, "s")):
            if name[7:] in bound:
                out.append(Flag(w.wheel, name, "at_bound", f"{name} = {v:.4g} {unit} sits at "
                                f"the fitter's bound {bound[name[7:]]:g} {unit}: not "
                                "estimated, no interval"))
            elif not (math.isfinite(ci[0]) and math.isfinite(ci[1])):
                out.append(Flag(w.wheel, name, "no_interval", f"{name} = {v:.4g} {unit} has no "
                                "interval (at a fitter bound or unconstrained)"))
            elif ci[0] <= 0:
                out.append(Flag(w.wheel, name, "interval_includes_zero",
                                f"{name} = {v:.4g} {unit} with 95 % interval ({ci[0]:.4g}, "
                                f"{ci[1]:.4g}): includes zero"))
    return out



def _overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return a[0] <= b[1] and b[0] <= a[1]



def _span(v: float, ci: tuple[float, float]) -> tuple[float, float]:
    """The interval, or the point where there is none."""
    return ci if math.isfinite(ci[0]) and math.isfinite(ci[1]) else (v, v)



def _bound_flag(w: str, subj: str, name: str, b1: float | None, v1: float,
                c1: tuple[float, float], b2: float | None, v2: float, c2: tuple[float, float]
                ) -> Flag:
    """The flag of a comparison one side of which sits at a fitter bound: the bound, and the
    other side as an estimate only where it is one."""

    def side(who: str, b: float | None, v: float, c: tuple[float, float]) -> str:
        if b is not None:
            return f"{who} {name} sits at the fitter's bound {1000 * b:g} ms (not estimated)"
        ci = (f" ({1000 * c[0]:.1f}, {1000 * c[1]:.1f})" if math.isfinite(c[0])
              and math.isfinite(c[1]) else " (no interval)")
        return f"{who} {name} = {1000 * v:.1f} ms{ci}"

    lin, dz = side("the G(s) table's", b1, v1, c1), side("the dead-zone model's", b2, v2, c2)
    return Flag(w, subj, "at_bound", f"{lin} and {dz}: not compared (an estimate at a bound "
                "says only that the data push it there)")



def headline_flags(result: IdentResult, analysis: LogAnalysis) -> list[Flag]:
    """:func:`linear_fit_flags`, then where the headline G(s) (no dead zone, one Km) and the
    per-direction dead-zone model of the same log disagree beyond their 95 % intervals: Tm, the
    dead time, and Km against the gains the dead-zone model gives over the log's command levels
    (``Km (1 - u0/|u|)`` per direction, at its lowest and highest |u|, with Km's interval).

    Parameters
    ----------
    result : IdentResult
        The headline fit.
    analysis : LogAnalysis
        :func:`~ev3drive.ident.real.analyse_log` of the same data.

    Returns
    -------
    list of Flag
        Subjects ``linear Km`` / ``linear Tm`` (their own flags), ``G(s) vs dead-zone model``
        (reason ``models_disagree``; ``at_bound`` where either side of a comparison sits at a
        fitter bound, which is then named with the bound and not compared).
    """
    out = linear_fit_flags(result)
    subj = "G(s) vs dead-zone model"
    for lw in result.wheels:
        try:
            rw = analysis.wheel(lw.wheel)
        except KeyError:
            continue
        lin_b, dz_b = dict(lw.at_bound), dict(rw.at_bound)
        for name, key, v1, c1, v2, c2 in (
                ("Tm", "Tm", lw.tm_s, lw.tm_ci95_s, rw.tm_s, rw.tm_ci95_s),
                ("dead time", "delay", lw.delay_s, lw.delay_ci95_s, rw.delay_s,
                 rw.delay_ci95_s)):
            if key in lin_b or key in dz_b:
                # an estimate at a bound is no estimate: say so with the bound, compare nothing
                out.append(_bound_flag(lw.wheel, subj, name, lin_b.get(key), v1, c1,
                                       dz_b.get(key), v2, c2))
                continue
            a, b = _span(v1, c1), _span(v2, c2)
            # only two intervals can disagree beyond each other (an estimate without one, at
            # a bound, has its own flag or note)
            if a[0] < a[1] and b[0] < b[1] and not _overlap(a, b):
                out.append(Flag(lw.wheel, subj, "models_disagree", (
                    f"the G(s) table's {name} = {1000 * v1:.1f} ms ({1000 * a[0]:.1f}, "
                    f"{1000 * a[1]:.1f}) and the dead-zone model's {name} = {1000 * v2:.1f} ms "
                    f"({1000 * b[0]:.1f}, {1000 * b[1]:.1f}) disagree beyond their 95 % "
                    "intervals (the linear model has no dead zone: what a dead zone does to "
                    "the response it puts into its Tm, delay and Km)")))
        km_b = sorted(n for n in dz_b if n.startswith(("Km", "u0")))
        if "Km" in lin_b or km_b:
            out.append(Flag(lw.wheel, subj, "at_bound", "Km is not compared: " + "; ".join(
                ([f"the G(s) table's Km sits at the fitter's bound {lin_b['Km']:g} deg/(s %)"]
                 if "Km" in lin_b else [])
                + [f"the dead-zone model's {n} sits at the fitter's bound {dz_b[n]:g} "
                   f"{'%' if n.startswith('u0') else 'deg/(s %)'}" for n in km_b])
                + " (not estimated: no interval)"))
            continue
        gains = []
        for d in rw.directions:
            u0 = d.u0_pct if d.u0_fitted else 0.0
            k_lo, k_hi = _span(d.km, d.km_ci95)
            for lv in d.levels_pct:
                if lv > 0:
                    gains += [k_lo * (1 - u0 / lv), k_hi * (1 - u0 / lv)]
        if gains:
            g = (min(gains), max(gains))
            a = _span(lw.km, lw.km_ci95)
            if not _overlap(a, g):
                out.append(Flag(lw.wheel, subj, "models_disagree", (
                    f"the G(s) table's Km = {lw.km:.3f} ({a[0]:.3f}, {a[1]:.3f}) deg/(s %) lies "
                    f"outside the gains the dead-zone model gives over this log's command "
                    f"levels, {g[0]:.3f} to {g[1]:.3f} deg/(s %) (Km (1 - u0/|u|) per "
                    "direction, with Km's 95 % interval): the two models disagree")))
    return out
