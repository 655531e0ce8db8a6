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

:func:`feasible_kc_interval` finds the set of ``Kc`` meeting all three for every ``(Km, Tm)`` in a
:class:`~ev3drive.model.params.ModelRanges` box, names the binding point of each bound, and
recommends a gain; :func:`design_feedback` adds margins (nominal and at the worst corner), the
Ts study and the open-loop controller, computing the box's interval once and handing it on.
This is a worst case over a model box; :mod:`ev3drive.validate.verify` checks particular
detailed robots (:data:`ev3drive.specs.judge.SCOPE_NOTE` says why the two can differ).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ev3drive.design.openloop import OpenLoopDesign, design_open_loop
from ev3drive.display import Item, PlotMixin, Summary, ms, num
from ev3drive.encoding import finite_or_none as _fin
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model._roots import brentq
from ev3drive.model.loop import (
    FeedbackAnalysis,
    Margins,
    SampledLoop,
    analyze_feedback,
    peak_command_pct,
    reference_samples,
    stability_limit_kc,
)
from ev3drive.model.params import FeedbackSpecs, ModelRanges
from ev3drive.specs.judge import SCOPE_NOTE, SpecCheck, judge_linear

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


def delay_assumption(specs: FeedbackSpecs) -> str:
    """The timing a Kc bound assumes, in words (printed beside every bound)."""
    d = specs.delay_samples
    return (f"Ts = {specs.ts_s * 1e3:g} ms, "
            + ("no computation delay (u[k] = Kc e[k])" if d == 0 else
               f"{d} sample{'s' if d > 1 else ''} of computation delay (u[k] = Kc e[k-{d}])"))


def _at(km: float, tm_s: float) -> str:
    """A plant of the box in the repr's words: ``(Km 6.5, Tm 0.12 s)``."""
    return f"(Km {km:.4g}, Tm {tm_s:.4g} s)"


def _timing(specs: FeedbackSpecs) -> str:
    return f"Ts {ms(specs.ts_s)}, delay {specs.delay_samples}"


# --------------------------------------------------------------------------------------------
# Certification over the (Km, Tm) box


def _point_name(ranges: ModelRanges, km: float, tm: float) -> tuple[str, bool]:
    k = "Km_min" if km == ranges.km_min else "Km_max" if km == ranges.km_max else None
    m = "Tm_min" if tm == ranges.tm_min_s else "Tm_max" if tm == ranges.tm_max_s else None
    if k and m:
        return f"corner ({k}, {m})", True
    return f"point (Km={km:.4g}, Tm={tm:.4g} s)", False


def box_points(ranges: ModelRanges, n: int = 5) -> list[tuple[str, float, float]]:
    """Return ``(name, km, tm_s)`` on an ``n x n`` grid of the box, corners first.

    Corners are named ``corner (Km_min, Tm_max)`` etc.; a degenerate range gives fewer points.
    """
    if n < 2:
        raise ParameterError("n", n, "must be >= 2 (the corners)")
    kms = np.unique(np.linspace(ranges.km_min, ranges.km_max, n))
    tms = np.unique(np.linspace(ranges.tm_min_s, ranges.tm_max_s, n))
    kms[0], kms[-1] = ranges.km_min, ranges.km_max  # exact ends, so corners are recognised
    tms[0], tms[-1] = ranges.tm_min_s, ranges.tm_max_s
    pts = []
    for km in kms:
        for tm in tms:
            name, corner = _point_name(ranges, float(km), float(tm))
            pts.append((not corner, name, float(km), float(tm)))
    pts.sort(key=lambda p: p[0])  # stable: corners first, then the grid in order
    return [(name, km, tm) for _, name, km, tm in pts]


@dataclass(frozen=True, repr=False)
class PointCheck(Summary):
    """The three specs at one ``(Km, Tm)`` for one ``Kc``.

    Attributes
    ----------
    where : str
        The point's name (``corner (Km_min, Tm_max)`` or ``point (Km=..., Tm=...)``).
    km, tm_s, kc : float
    ramp_error_deg : float
        ``speed / (Kc Km)``, deg.
    peak_u_pct : float
        ``max |u|`` on the triangle reference, %.
    max_pole_radius : float
        Largest ``|z|`` of the sampled-data closed loop.
    ramp_ok, saturation_ok, stable : bool
    checks : tuple of SpecCheck
        The judge's three verdicts behind them.
    """

    where: str
    km: float
    tm_s: float
    kc: float
    ramp_error_deg: float
    peak_u_pct: float
    max_pole_radius: float
    ramp_ok: bool
    saturation_ok: bool
    stable: bool
    checks: tuple[SpecCheck, ...] = ()

    @property
    def ok(self) -> bool:
        """All three specs met."""
        return self.ramp_ok and self.saturation_ok and self.stable

    def _summary_items(self) -> list[Item]:
        failed = [name for name, ok in (("stability", self.stable), ("ramp error", self.ramp_ok),
                                        ("no saturation", self.saturation_ok)) if not ok]
        return [Item("Kc", f"{self.kc:.4g}"), Item("at", _at(self.km, self.tm_s)),
                Item("ramp error", f"{num(self.ramp_error_deg)} deg"),
                Item("peak", f"{num(self.peak_u_pct, 4)} %"),
                Item("max |z|", num(self.max_pole_radius, 4)),
                Item("verdict", "meets all specs" if not failed
                     else "fails " + ", ".join(failed), False)]

    def _detail_items(self) -> list[Item]:
        return [Item("point", self.where)]


def check_point(
    kc: float, km: float, tm_s: float, specs: FeedbackSpecs, where: str = ""
) -> PointCheck:
    """Judge the three specs (:func:`~ev3drive.specs.judge.judge_linear`) for gain ``kc`` at
    one plant ``(km, tm_s)``; an unstable point's ramp error and peak are ``inf``."""
    loop = SampledLoop.proportional(kc, km, tm_s, specs.ts_s, specs.delay_samples)
    st, ramp, sat = judge_linear(loop, specs)
    return PointCheck(
        where or f"(Km={km:.4g}, Tm={tm_s:.4g} s)", float(km), float(tm_s), float(kc),
        ramp.measured, sat.measured, st.measured, ramp.passed, sat.passed, st.passed,
        (st, ramp, sat),
    )


@dataclass(frozen=True, repr=False)
class KcCheck(Summary):
    """One ``Kc`` checked over the grid of a box; the worst point of each spec.

    Attributes
    ----------
    kc : float
    points : tuple of PointCheck
    worst_ramp, worst_saturation, worst_stability : PointCheck
        The points with the largest ramp error, peak command and pole radius.
    """

    kc: float
    points: tuple[PointCheck, ...]
    worst_ramp: PointCheck
    worst_saturation: PointCheck
    worst_stability: PointCheck

    @property
    def ok(self) -> bool:
        """All specs met at every point checked."""
        return all(p.ok for p in self.points)

    def _summary_items(self) -> list[Item]:
        bad = sum(not p.ok for p in self.points)
        n = len(self.points)
        sat, ramp = self.worst_saturation, self.worst_ramp
        return [Item("Kc", f"{self.kc:.4g}"),
                Item("verdict", f"passes at all {n} points" if not bad
                     else f"fails at {bad} of {n} points", False),
                Item("worst peak", f"{num(sat.peak_u_pct, 4)} % at {_at(sat.km, sat.tm_s)}"),
                Item("worst ramp error", f"{num(ramp.ramp_error_deg)} deg at "
                                         f"{_at(ramp.km, ramp.tm_s)}")]

    def _detail_items(self) -> list[Item]:
        st = self.worst_stability
        return [Item("largest |z|", f"{num(st.max_pole_radius, 4)} at {_at(st.km, st.tm_s)}"),
                Item("worst peak point", self.worst_saturation.where),
                Item("worst ramp point", self.worst_ramp.where)]


def check_kc(kc: float, ranges: ModelRanges, specs: FeedbackSpecs, n: int = 5) -> KcCheck:
    """Check gain ``kc`` at every point of an ``n x n`` grid of the box (corners included)."""
    check_positive("kc", kc)
    pts = tuple(check_point(kc, km, tm, specs, name) for name, km, tm in box_points(ranges, n))
    return KcCheck(
        float(kc), pts,
        max(pts, key=lambda p: p.ramp_error_deg),
        max(pts, key=lambda p: p.peak_u_pct),
        max(pts, key=lambda p: p.max_pole_radius),
    )


@dataclass(frozen=True, repr=False)
class Bound(Summary):
    """One end of the feasible ``Kc`` interval and the point of the box that sets it.

    Attributes
    ----------
    kind : str
        ``"lower"`` or ``"upper"``.
    spec : str
        ``"ramp error"``, ``"no saturation"`` or ``"stability"``.
    kc : float
        The bound, %/deg (``inf`` if the spec never binds).
    where : str
        The binding point, e.g. ``corner (Km_min, Tm_max)``.
    km, tm_s : float
        Its plant.
    is_corner : bool
    per_point : dict of str to float
        The bound's value at every point evaluated (for the report).
    """

    kind: str
    spec: str
    kc: float
    where: str
    km: float
    tm_s: float
    is_corner: bool
    per_point: dict[str, float] = field(default_factory=dict)

    def _summary_items(self) -> list[Item]:
        return [Item("bound", f"{self.kind} Kc {num(self.kc, 4)}", False),
                Item("spec", self.spec, False), Item("at", self.where)]

    def _detail_items(self) -> list[Item]:
        return [Item("plant", _at(self.km, self.tm_s)),
                Item("points evaluated", str(len(self.per_point)))]

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready dict (``inf`` as ``None``)."""
        fin = _fin
        return {
            "kind": self.kind, "spec": self.spec, "kc": fin(self.kc), "where": self.where,
            "km": self.km, "tm_s": self.tm_s, "is_corner": self.is_corner,
            "per_point": {k: fin(v) for k, v in self.per_point.items()},
        }


#: How :func:`recommend_kc` picks a gain inside the feasible interval.
RECOMMENDATION_RULE = (
    "max-min headroom: the Kc that maximises the smallest spec headroom over the box, each "
    "headroom being 1 - worst/limit (ramp error, peak command, gain against the stability "
    "limit); the ramp headroom 1 - Kc_min/Kc is also the tolerated relative drop of Km below "
    "Km_min"
)

#: The conditions under which :func:`design_feedback` reports the recommendation's headroom.
HEADROOM_CONDITIONS = ("as designed", "one sample of delay", "1-deg encoder, int8 command")


@dataclass(frozen=True)
class Headroom:
    """Each spec's headroom at one gain over the box: ``1 - worst / limit`` (fractions).

    A headroom of 0.1 means the worst point of the box is 10 % of the limit away from failing
    (ramp error and peak command), or that the gain can grow by 10 % of the stability limit
    before a pole reaches the unit circle. Negative: the spec fails somewhere in the box.

    Where the loop is unstable at some point of the box (``stability <= 0``) the ramp error and
    the peak command there are unbounded: their headroom is ``-inf`` (``None`` in
    :meth:`to_dict`), never the finite size of a diverging simulation, and :attr:`smallest`
    names stability.

    Attributes
    ----------
    condition : str
        One of :data:`HEADROOM_CONDITIONS` (or a caller's label).
    kc : float
        The gain, %/deg.
    ramp, saturation, stability : float
        Headroom of spec 2, spec 3 and spec 1.
    ramp_where, saturation_where, stability_where : str
        The point of the box where each is smallest.
    """

    condition: str
    kc: float
    ramp: float
    saturation: float
    stability: float
    ramp_where: str
    saturation_where: str
    stability_where: str

    @property
    def unstable(self) -> bool:
        """Whether the loop is unstable at some point of the box (a pole on or outside the
        unit circle)."""
        return self.stability <= 0.0

    @property
    def smallest(self) -> tuple[str, float]:
        """``(spec, headroom)`` of the spec closest to failing; ``stability`` if unstable
        (the other two are ``-inf`` there and say nothing about how far the gain is off)."""
        if self.unstable:
            return "stability", self.stability
        return min((("ramp error", self.ramp), ("no saturation", self.saturation),
                    ("stability", self.stability)), key=lambda t: t[1])

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready dict."""
        spec, val = self.smallest
        return {"condition": self.condition, "kc": self.kc, "ramp": _fin(self.ramp),
                "saturation": _fin(self.saturation), "stability": _fin(self.stability),
                "ramp_where": self.ramp_where, "saturation_where": self.saturation_where,
                "stability_where": self.stability_where, "smallest_spec": spec,
                "smallest": _fin(val), "unstable": self.unstable}


def spec_headroom(kc: float, ranges: ModelRanges, specs: FeedbackSpecs, *, n: int = 5,
                  condition: str = "as designed") -> Headroom:
    """Headroom of the three specs at ``kc`` over the ``n x n`` grid of the box (linear loop).

    Ramp: ``1 - (speed / (Kc Km_min)) / limit = 1 - Kc_min / Kc``; saturation:
    ``1 - max |u| / 100 %`` at the worst grid point; stability: ``1 - Kc / Kc_stab`` at the grid
    point with the smallest sampled-data stability limit. At a point where ``Kc`` is at or past
    the stability limit the peak command (and, on the edge ``Km_min``, the ramp error) is
    unbounded: headroom ``-inf`` there, as :func:`ev3drive.design.certify.certify_point` has it.
    """
    check_positive("kc", kc)
    pts = box_points(ranges, n)
    lim_e = specs.ramp_error_limit_deg
    stab = {name: stability_limit_kc(km, tm, specs.ts_s, specs.delay_samples)
            for name, km, tm in pts}
    # a diverging loop's peak over the two periods is finite but meaningless (1e27 %): inf
    peaks = {name: peak_command_pct(kc, km, tm, specs) if kc < stab[name] else math.inf
             for name, km, tm in pts}
    ramp_where = f"edge Km_min = {ranges.km_min:.4g}"
    ramp = 1.0 - specs.speed_deg_s / (kc * ranges.km_min) / lim_e
    slow_unstable = [name for name, km, _ in pts if km == ranges.km_min and kc >= stab[name]]
    if slow_unstable:
        ramp, ramp_where = -math.inf, slow_unstable[0]
    sat_where = max(peaks, key=peaks.__getitem__)
    stab_where = min(stab, key=stab.__getitem__)
    return Headroom(condition, float(kc), ramp, 1.0 - peaks[sat_where] / specs.u_limit_pct,
                    1.0 - kc / stab[stab_where], ramp_where, sat_where, stab_where)


def quantised_headroom(kc: float, ranges: ModelRanges, specs: FeedbackSpecs, *,
                       resolution_deg: float = 1.0) -> Headroom:
    """Headroom at ``kc`` with whole-degree encoders and whole-percent commands in the loop.

    Evaluated at the four corners with :meth:`SampledLoop.respond_quantised`: the ramp error as
    the robot test measures it (mean error from 3 s to 6 s of a ramp from rest, the slow
    corners ``Km_min``), the peak controller output on the triangle reference. Quantisation does
    not move the poles of the linear part, so the stability headroom is the linear one.
    """
    from ev3drive.specs.judge import RAMP_DURATION_S, RAMP_WINDOW_S

    lin = spec_headroom(kc, ranges, specs, n=2)
    tri = reference_samples(specs)
    nk = round(RAMP_DURATION_S / specs.ts_s) + 1
    t = np.arange(nk) * specs.ts_s
    ramp_ref = specs.speed_deg_s * t
    win = t >= RAMP_WINDOW_S
    errs: dict[str, float] = {}
    peaks: dict[str, float] = {}
    for name, km, tm in box_points(ranges, 2):
        loop = SampledLoop.proportional(kc, km, tm, specs.ts_s, specs.delay_samples)
        if not loop.stable:  # unbounded, whatever a finite run of it measures
            peaks[name] = math.inf
            if km == ranges.km_min:
                errs[name] = math.inf
            continue
        u, _ = loop.respond_quantised(tri, resolution_deg)
        peaks[name] = float(np.max(np.abs(u))) if np.all(np.isfinite(u)) else math.inf
        if km == ranges.km_min:
            _, y = loop.respond_quantised(ramp_ref, resolution_deg)
            errs[name] = abs(float(np.mean(ramp_ref[win] - y[win])))
    ramp_where = max(errs, key=errs.__getitem__)
    sat_where = max(peaks, key=peaks.__getitem__)
    return Headroom(HEADROOM_CONDITIONS[2], float(kc),
                    1.0 - errs[ramp_where] / specs.ramp_error_limit_deg,
                    1.0 - peaks[sat_where] / specs.u_limit_pct, lin.stability, ramp_where,
                    sat_where, lin.stability_where)


def headroom_curve(ranges: ModelRanges, specs: FeedbackSpecs, kcs: Sequence[float], *,
                   n: int = 5) -> dict[str, np.ndarray]:
    """Each spec's headroom over the box against ``Kc`` (for the recommendation's figure).

    Returns
    -------
    dict
        ``kc``, ``ramp``, ``saturation``, ``stability``: arrays of :func:`spec_headroom` fields.
    """
    rows = [spec_headroom(float(k), ranges, specs, n=n) for k in kcs]
    return {"kc": np.asarray(kcs, dtype=float),
            **{f: np.array([getattr(h, f) for h in rows])
               for f in ("ramp", "saturation", "stability")}}


def recommend_kc(kc_min: float, kc_max: float, ranges: ModelRanges | None = None,
                 specs: FeedbackSpecs | None = None) -> float:
    """Return the recommended gain (see :data:`RECOMMENDATION_RULE`).

    The ramp headroom ``1 - Kc_min/Kc`` grows with ``Kc`` and the saturation and stability
    headrooms shrink, so the smallest of the three is largest where the ramp headroom meets the
    smaller of the other two: found by ``brentq`` on the difference inside
    ``(Kc_min, Kc_max)``. Without a box (``ranges`` None) the peak command cannot be evaluated
    and the geometric mean ``sqrt(Kc_min Kc_max)`` is returned, which equalises the gain ratios
    ``Kc/Kc_min`` and ``Kc_max/Kc``.

    Why not the geometric mean with a box: ``Kc/Kc_min`` is a real tolerance on ``Km`` (spec 2
    scales with ``1/(Kc Km)``) but ``Kc_max/Kc`` is not one, because the peak command is about
    affine in ``Kc`` (``speed/Km`` plus ``Kc Tm speed`` at the reversals): equal gain ratios
    leave unequal headrooms.
    """
    check_positive("kc_min", kc_min)
    check_positive("kc_max", kc_max)
    if kc_min >= kc_max:
        raise ParameterError("kc_min", kc_min, f"must be < kc_max = {kc_max} (empty interval)")
    if ranges is None or not math.isfinite(kc_max):
        return math.sqrt(kc_min * kc_max)
    specs = specs or FeedbackSpecs()

    def gap(k: float) -> float:
        h = spec_headroom(k, ranges, specs)
        return h.ramp - min(h.saturation, h.stability)

    lo, hi = kc_min * (1 + 1e-9), kc_max * (1 - 1e-9)
    if gap(lo) >= 0:  # cannot happen for a feasible box; keep the bound safe
        return lo
    if gap(hi) <= 0:
        return hi
    return float(brentq(gap, lo, hi, xtol=1e-10, rtol=1e-12))


@dataclass(frozen=True, repr=False)
class FeasibleInterval(Summary, PlotMixin):
    """The gains meeting all three specs over the whole box, and a recommendation.

    ``repr`` gives the interval, the recommendation and the binding specs; ``.plot()`` the peak
    command against Kc at the corners with the bounds marked.

    Attributes
    ----------
    ranges : ModelRanges
    specs : FeedbackSpecs
    lower : Bound
        Spec 2 (ramp error): ``Kc > 20 / Km_min``.
    upper_saturation, upper_stability : Bound
        Spec 3 and spec 1 on the sampled-data loop.
    upper : Bound
        The smaller (binding) of the two upper bounds.
    feasible : bool
        Whether ``lower.kc < upper.kc``.
    recommended_kc : float or None
        See :data:`RECOMMENDATION_RULE`; ``None`` if infeasible.
    conflict : str
        Which specs conflict, empty if feasible.
    points_checked : int
        Number of box points the bounds were evaluated at (grid plus verification grid).
    """

    ranges: ModelRanges
    specs: FeedbackSpecs
    lower: Bound
    upper_saturation: Bound
    upper_stability: Bound
    upper: Bound
    feasible: bool
    recommended_kc: float | None
    conflict: str
    points_checked: int

    @property
    def kc_min(self) -> float:
        """Lower end of the interval, %/deg."""
        return self.lower.kc

    @property
    def kc_max(self) -> float:
        """Upper end of the interval, %/deg."""
        return self.upper.kc

    @property
    def margin_ratio(self) -> float | None:
        """``Kc/Kc_min`` at the recommendation: the factor by which ``Km`` may fall below
        ``Km_min`` before spec 2 fails (``None`` if infeasible)."""
        if self.recommended_kc is None:
            return None
        return self.recommended_kc / self.kc_min

    @functools.cached_property
    def headroom(self) -> Headroom | None:
        """The recommendation's headroom on each spec over the box (``None`` if infeasible)."""
        if self.recommended_kc is None:
            return None
        return spec_headroom(self.recommended_kc, self.ranges, self.specs)

    def contains(self, kc: float) -> bool:
        """Whether ``kc`` lies strictly inside the interval (all specs met everywhere)."""
        return self.kc_min < kc < self.kc_max

    def _summary_items(self) -> list[Item]:
        up = self.upper
        where = _at(up.km, up.tm_s)
        if not self.feasible:
            return [Item("verdict", "no feasible Kc", False),
                    Item("ramp error needs Kc >", f"{num(self.kc_min)}"),
                    Item(f"{up.spec} needs Kc <", f"{num(self.kc_max)} at {where}"),
                    Item("timing", _timing(self.specs), False)]
        items = [Item("Kc in", f"({num(self.kc_min)}, {num(self.kc_max)}) %/deg")]
        if self.recommended_kc is not None:
            items.append(Item("recommended", num(self.recommended_kc)))
        items += [Item("lower", self.lower.spec),
                  Item("upper", f"{up.spec} at {where}" if math.isfinite(up.kc) else "none"),
                  Item("timing", _timing(self.specs), False)]
        return items

    def _detail_items(self) -> list[Item]:
        r = self.ranges
        m = self.margin_ratio
        return [
            Item("box", f"Km {r.km_min:g}..{r.km_max:g}, Tm {r.tm_min_s:g}..{r.tm_max_s:g} s "
                        f"(nominal {r.km0:g}, {r.tm0_s:g} s)"),
            Item("lower bound point", self.lower.where),
            Item("upper bound point", self.upper.where),
            Item("saturation bound", f"Kc < {num(self.upper_saturation.kc, 4)} at "
                                     f"{self.upper_saturation.where}"),
            Item("stability bound", f"Kc < {num(self.upper_stability.kc, 4)} at "
                                    f"{self.upper_stability.where}"),
            Item("margin", "n/a" if m is None
                 else f"x{m:.3f} ({20.0 * math.log10(m):.2f} dB) to either bound"),
            Item("rule", RECOMMENDATION_RULE),
            Item("points checked", str(self.points_checked)),
            Item("timing assumed", delay_assumption(self.specs)),
        ]

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready dict."""
        m = self.margin_ratio
        return {
            "ranges": {k: getattr(self.ranges, k) for k in
                       ("km0", "tm0_s", "km_min", "km_max", "tm_min_s", "tm_max_s")},
            "specs": self.specs.to_dict(),
            "kc_min": self.kc_min,
            "kc_max": _fin(self.kc_max),
            "lower": self.lower.to_dict(),
            "upper": self.upper.to_dict(),
            "upper_saturation": self.upper_saturation.to_dict(),
            "upper_stability": self.upper_stability.to_dict(),
            "feasible": self.feasible,
            "recommended_kc": self.recommended_kc,
            "recommendation_rule": RECOMMENDATION_RULE,
            "margin_ratio": m,
            "margin_db": None if m is None else 20.0 * math.log10(m),
            "headroom": None if self.headroom is None else self.headroom.to_dict(),
            "conflict": self.conflict,
            "points_checked": self.points_checked,
            "timing_assumption": delay_assumption(self.specs),
        }


def _upper_bound(
    spec: str, values: dict[str, float], pts: dict[str, tuple[float, float]]
) -> Bound:
    # Prefer a corner on ties (to 1e-12 relative): the named corner is the expected answer.
    best = min(values.values())
    name = next(n for n in values if values[n] <= best * (1 + 1e-12))
    km, tm = pts[name]
    return Bound("upper", spec, best, name, km, tm, name.startswith("corner"), dict(values))


def feasible_kc_interval(
    ranges: ModelRanges, specs: FeedbackSpecs | None = None, *, n: int = 5, n_verify: int = 9
) -> FeasibleInterval:
    """Find the ``Kc`` meeting all three specs for every ``(Km, Tm)`` in the box.

    Parameters
    ----------
    ranges : ModelRanges
        The box ``[Km_min, Km_max] x [Tm_min, Tm_max]`` (from identification or the user).
    specs : FeedbackSpecs, optional
        Defaults to the handout's (210 deg/s, 1/6 Hz, 5 %, 100 %, Ts = 5 ms, no delay).
    n : int
        The upper bounds are computed (by root-finding) at every point of an ``n x n`` grid,
        corners included, and the smallest is kept.
    n_verify : int
        The upper bound is then verified on a finer ``n_verify x n_verify`` grid; a point that
        violates it (the worst case is not on the coarse grid) tightens it.

    Returns
    -------
    FeasibleInterval
        ``lower.kc = 20 / Km_min`` (spec 2, binding at ``Km = Km_min`` for every ``Tm``); the
        upper bound the smaller of the saturation and sampled-data stability bounds, each with
        its binding point named.
    """
    specs = specs or FeedbackSpecs()
    grid = box_points(ranges, n)
    pts = {name: (km, tm) for name, km, tm in grid}

    kc_lo = specs.min_loop_gain_per_s / ranges.km_min
    tm_name = "Tm_min" if ranges.tm_min_s == ranges.tm_max_s else "Tm_max"
    # Spec 2 does not depend on Tm: name the Km_min edge, recorded at one of its corners.
    lower = Bound(
        "lower", "ramp error", kc_lo, f"edge Km_min (any Tm), e.g. corner (Km_min, {tm_name})",
        ranges.km_min, ranges.tm_max_s, True,
        {name: specs.min_loop_gain_per_s / km for name, (km, _) in pts.items()},
    )

    stab = {name: stability_limit_kc(km, tm, specs.ts_s, specs.delay_samples)
            for name, (km, tm) in pts.items()}
    sat = {name: saturation_limit_kc(km, tm, specs, kc_stability=stab[name])
           for name, (km, tm) in pts.items()}
    up_stab = _upper_bound("stability", stab, pts)
    up_sat = _upper_bound("no saturation", sat, pts)

    # Verify on a finer grid: any point where the bound is violated tightens it.
    checked = len(pts)
    if n_verify > n:
        extra = [p for p in box_points(ranges, n_verify) if p[0] not in pts]
        checked += len(extra)
        for name, km, tm in extra:
            if math.isfinite(up_sat.kc) and peak_command_pct(up_sat.kc, km, tm, specs) > (
                specs.u_limit_pct * (1 + 1e-9)
            ):
                s_val = saturation_limit_kc(km, tm, specs)
                pts[name] = (km, tm)
                up_sat = _upper_bound("no saturation", {**up_sat.per_point, name: s_val}, pts)
            kc_in = up_stab.kc * (1 - 1e-9)
            if not SampledLoop.proportional(kc_in, km, tm, specs.ts_s,
                                            specs.delay_samples).stable:
                s_val = stability_limit_kc(km, tm, specs.ts_s, specs.delay_samples)
                pts[name] = (km, tm)
                up_stab = _upper_bound("stability", {**up_stab.per_point, name: s_val}, pts)

    upper = up_sat if up_sat.kc <= up_stab.kc else up_stab
    feasible = kc_lo < upper.kc
    conflict = ""
    rec = None
    if feasible:
        rec = (recommend_kc(kc_lo, upper.kc, ranges, specs) if math.isfinite(upper.kc)
               else None)
    else:
        conflict = (
            f"no Kc meets all specs: ramp error needs Kc > {kc_lo:.4g} %/deg (Kc Km > "
            f"{specs.min_loop_gain_per_s:g} /s at Km_min = {ranges.km_min:g}) but {upper.spec} "
            f"needs Kc < {upper.kc:.4g} %/deg at {upper.where}"
        )
    return FeasibleInterval(ranges, specs, lower, up_sat, up_stab, upper, feasible, rec,
                            conflict, checked)


def saturation_limit_kc(
    km: float, tm_s: float, specs: FeedbackSpecs, *, kc_stability: float | None = None
) -> float:
    """Return the smallest ``Kc`` at which ``max |u|`` reaches ``u_limit_pct`` (spec 3).

    The peak grows with ``Kc`` (about ``Kc Tm speed`` at the reversals plus ``speed / Km``); the
    first crossing is bracketed on a logarithmic scan up to the stability limit and refined by
    ``brentq``. Returns ``inf`` if the peak stays below the limit up to instability.
    """
    check_positive("km", km)
    check_positive("tm_s", tm_s)
    kmax = kc_stability or stability_limit_kc(km, tm_s, specs.ts_s, specs.delay_samples)
    lim = specs.u_limit_pct
    grid = np.geomspace(kmax * 1e-5, kmax * (1.0 - 1e-9), 60)
    fast = _bracket_saturation(grid, km, tm_s, specs)
    if fast is not None:
        return fast
    prev = grid[0]
    if peak_command_pct(prev, km, tm_s, specs) >= lim:
        return float(prev)
    for k in grid[1:]:
        if peak_command_pct(k, km, tm_s, specs) >= lim:
            return float(brentq(lambda x: peak_command_pct(x, km, tm_s, specs) - lim, prev, k,
                                xtol=1e-12, rtol=1e-13, maxiter=200))
        prev = k
    return math.inf


def _bracket_saturation(grid: np.ndarray, km: float, tm_s: float, specs: FeedbackSpecs
                        ) -> float | None:
    """The scan of :func:`saturation_limit_kc` run by the compiled kernel, refined here.

    The kernel finds the first grid gain reaching the limit; the bracket is confirmed with the
    filter :func:`peak_command_pct` uses (so rounding in the kernel cannot move the answer)
    and refined by ``brentq``. ``None`` when the filter disagrees at the bracket: the caller
    then scans with the filter itself.
    """
    from ev3drive.model._scan import first_saturating

    lim = specs.u_limit_pct
    b, a = SampledLoop.proportional(1.0, km, tm_s, specs.ts_s, specs.delay_samples).plant_z
    j = int(first_saturating(np.ascontiguousarray(b, dtype=float),
                             np.ascontiguousarray(a, dtype=float), int(specs.delay_samples),
                             grid, reference_samples(specs), float(lim)))

    def over(k: float) -> bool:
        return peak_command_pct(k, km, tm_s, specs) >= lim

    if j < 0:
        return math.inf if not over(float(grid[-1])) else None
    if j == 0:
        return float(grid[0]) if over(float(grid[0])) else None
    lo, hi = float(grid[j - 1]), float(grid[j])
    if over(lo) or not over(hi):
        return None
    return float(brentq(lambda x: peak_command_pct(x, km, tm_s, specs) - lim, lo, hi,
                        xtol=1e-12, rtol=1e-13, maxiter=200))


@dataclass(frozen=True, repr=False)
class TsStudyRow(Summary):
    """The sampled-data loop at one sampling period and delay.

    Attributes
    ----------
    ts_s : float
    delay_samples : int
    margins : Margins
        Of ``Kc z^-d Gd(z)``.
    stability_limit_kc : float
        Largest stable gain, %/deg.
    peak_u_pct : float
        ``max |u|`` on the triangle reference at ``Kc`` (``inf`` if unstable).
    kc_max_box : float or None
        Upper end of the feasible interval over the box at this ``Ts`` and delay (if a box
        was given).
    kc_max_where : str or None
        Its binding spec and point.
    """

    ts_s: float
    delay_samples: int
    margins: Margins
    stability_limit_kc: float
    peak_u_pct: float
    kc_max_box: float | None = None
    kc_max_where: str | None = None

    def _summary_items(self) -> list[Item]:
        m = self.margins
        items = [Item("Ts", ms(self.ts_s)), Item("delay", str(self.delay_samples)),
                 Item("GM", f"{num(m.gain_margin_db)} dB"),
                 Item("PM", f"{num(m.phase_margin_deg)} deg"),
                 Item("stable up to Kc", num(self.stability_limit_kc)),
                 Item("peak", f"{num(self.peak_u_pct, 4)} %")]
        if self.kc_max_box is not None:
            items.append(Item("box Kc_max", num(self.kc_max_box)))
        return items

    def _detail_items(self) -> list[Item]:
        return [] if self.kc_max_where is None else [Item("box bound", self.kc_max_where)]

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready dict."""
        return {"ts_s": self.ts_s, "delay_samples": self.delay_samples,
                "margins": self.margins.to_dict(),
                "stability_limit_kc": _fin(self.stability_limit_kc),
                "peak_u_pct": _fin(self.peak_u_pct),
                "kc_max_box": None if self.kc_max_box is None else _fin(self.kc_max_box),
                "kc_max_where": self.kc_max_where}


def ts_study(
    kc: float, km: float, tm_s: float, ts_values: Sequence[float] = (0.005, 0.008, 0.010),
    delays: Sequence[int] = (0, 1), specs: FeedbackSpecs | None = None,
    ranges: ModelRanges | None = None, intervals: Sequence[FeasibleInterval] = (),
) -> tuple[TsStudyRow, ...]:
    """Margins of the sampled-data loop at several sampling periods (EV3 loops miss 5 ms).

    Parameters
    ----------
    kc, km, tm_s : float
        Gain and plant.
    ts_values : sequence of float
        Sampling periods, s.
    delays : sequence of int
        Controller delays, samples.
    specs : FeedbackSpecs, optional
        Reference for the peak command; its ``ts_s`` and ``delay_samples`` are replaced.
    ranges : ModelRanges, optional
        If given, the feasible interval's upper end over this box is added to each row.
    intervals : sequence of FeasibleInterval
        Intervals already computed for ``ranges``; a row whose ``(Ts, delay)`` matches one reuses
        it instead of certifying the box again.
    """
    specs = specs or FeedbackSpecs()
    known = {(iv.specs.ts_s, iv.specs.delay_samples): iv for iv in intervals
             if iv.ranges == ranges}
    rows = []
    for ts in ts_values:
        for d in delays:
            sp = dataclasses.replace(specs, ts_s=float(ts), delay_samples=int(d))
            a = analyze_feedback(kc, km, tm_s, ts, d, sp.speed_deg_s)
            peak = peak_command_pct(kc, km, tm_s, sp) if a.stable_d else math.inf
            top = where = None
            if ranges is not None:
                iv = known.get((sp.ts_s, sp.delay_samples)) or feasible_kc_interval(ranges, sp)
                up = iv.upper
                top, where = up.kc, f"{up.spec}, {up.where}"
            rows.append(TsStudyRow(float(ts), int(d), a.margins_d, a.stability_limit_kc, peak,
                                   top, where))
    return tuple(rows)


def peak_vs_kc(
    ranges: ModelRanges, specs: FeedbackSpecs, kcs: Sequence[float]
) -> dict[str, np.ndarray]:
    """Return ``max |u|`` (%) against ``Kc`` at each corner of the box (for the interval figure).

    Parameters
    ----------
    ranges : ModelRanges
    specs : FeedbackSpecs
    kcs : sequence of float
        Gains, %/deg; an unstable gain gives ``inf``.
    """
    out = {}
    for name, km, tm in box_points(ranges, 2):
        lim = stability_limit_kc(km, tm, specs.ts_s, specs.delay_samples)
        out[name] = np.array([peak_command_pct(k, km, tm, specs) if k < lim else math.inf
                              for k in kcs])
    return out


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
        :data:`HEADROOM_CONDITIONS` (empty if no gain is feasible).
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
    check_positive("kc", kc)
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
                spec_headroom(chosen, ranges, delayed, condition=HEADROOM_CONDITIONS[1]),
                quantised_headroom(chosen, ranges, specs))
    return FeedbackDesign(interval, float(kc), check_kc(kc, ranges, specs), nominal, rec, rec_chk,
                          rows, ol, worst, head)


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
