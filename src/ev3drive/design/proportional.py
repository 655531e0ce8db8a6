"""Controller design for the handout's section 3: the open-loop inverse and proportional feedback.

Open loop (handout 3.1): ``C_OL(s) = s (Tm0 s + 1) / (Km0 (To s + 1)^2)`` and its Tustin
discretisation at ``Ts``, with the coefficients MATLAB's ``c2d(COL, Ts, 'tustin')`` and
``tfdata(..., 'v')`` give (powers of ``z^-1``, ``den[0] = 1``).

Feedback (handout 3.2): ``C_CL = Kc`` on ``G(s) = Km / (s (Tm s + 1))``. The three specs are
checked on the linear *sampled-data* loop (G discretised by ZOH at ``Ts``, the error sampled every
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
:class:`~ev3drive.params.ModelRanges` box, names the binding point of each bound, and recommends a
gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control
import numpy as np

from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.loop import (
    CommandResponse,
    FeedbackSpecs,
    closed_loop_poles,
    command_response,
    max_pole_radius,
    peak_command_pct,
    plant,
    plant_zoh,
    ramp_error_deg,
    saturation_limit_kc,
    stability_limit_kc,
    triangle_reference,
)
from ev3drive.model.params import ModelRanges

__all__ = [
    "OpenLoopDesign",
    "PointCheck",
    "KcCheck",
    "Bound",
    "FeasibleInterval",
    "ol_controller",
    "design_open_loop",
    "box_points",
    "check_point",
    "check_kc",
    "feasible_kc_interval",
    "recommend_kc",
    "RECOMMENDATION_RULE",
    # re-exported from ev3drive.feedback, the sampled-data loop the specs are checked on
    "FeedbackSpecs",
    "CommandResponse",
    "plant",
    "plant_zoh",
    "triangle_reference",
    "command_response",
    "peak_command_pct",
    "ramp_error_deg",
    "closed_loop_poles",
    "max_pole_radius",
    "stability_limit_kc",
    "saturation_limit_kc",
]


# --------------------------------------------------------------------------------------------
# Open-loop control (handout 3.1)


def _check_to_ts(to_s: float, ts_s: float) -> None:
    check_positive("to_s", to_s)
    check_positive("ts_s", ts_s)
    if ts_s >= to_s:
        # Sampling must be faster than the time constant the controller imposes, else the
        # Tustin map warps the roll-off beyond recognition (and To loses its meaning).
        raise ParameterError("ts_s", ts_s, f"must be < to_s = {to_s} s (sample faster than To)")


def ol_controller(km0: float, tm0_s: float, to_s: float) -> control.TransferFunction:
    """Return ``C_OL(s) = s (Tm0 s + 1) / (Km0 (To s + 1)^2)``, the lab's ``COL``.

    Parameters
    ----------
    km0 : float
        Nominal plant gain, deg/(s %).
    tm0_s : float
        Nominal plant time constant, s.
    to_s : float
        Roll-off time constant of the controlled system, s.
    """
    check_positive("km0", km0)
    check_positive("tm0_s", tm0_s)
    check_positive("to_s", to_s)
    # Same polynomial layout as the lab script: tf([Tm0 1 0], Km0*[To*To 2*To 1]).
    return control.tf([tm0_s, 1.0, 0.0], [km0 * to_s**2, km0 * 2.0 * to_s, km0])


@dataclass(frozen=True)
class OpenLoopDesign:
    """The open-loop controller, continuous and Tustin-discretised.

    Attributes
    ----------
    km0, tm0_s, to_s, ts_s : float
        Nominal gain deg/(s %), nominal time constant s, roll-off time constant s, sampling s.
    controller : control.TransferFunction
        ``C_OL(s)``.
    discrete : control.TransferFunction
        ``C_OL(z)`` by Tustin at ``ts_s``.
    num_z, den_z : tuple of float
        ``COLnum``, ``COLden``: coefficients in powers of ``z^-1``, ``den_z[0] = 1`` (MATLAB's
        ``tfdata(COLdisc, 'v')``), ready for a discrete-transfer-function block.
    """

    km0: float
    tm0_s: float
    to_s: float
    ts_s: float
    controller: control.TransferFunction
    discrete: control.TransferFunction
    num_z: tuple[float, ...]
    den_z: tuple[float, ...]

    def to_dict(self) -> dict[str, object]:
        """Return the numbers as a JSON-ready dict."""
        return {
            "km0": self.km0, "tm0_s": self.tm0_s, "to_s": self.to_s, "ts_s": self.ts_s,
            "num_z": list(self.num_z), "den_z": list(self.den_z),
        }


def design_open_loop(km0: float, tm0_s: float, to_s: float, ts_s: float) -> OpenLoopDesign:
    """Build ``C_OL`` and its Tustin discretisation (``c2d(COL, Ts, 'tustin')``).

    Parameters
    ----------
    km0 : float
        Nominal plant gain, deg/(s %).
    tm0_s : float
        Nominal plant time constant, s.
    to_s : float
        Roll-off time constant, s; must be > 0.
    ts_s : float
        Sampling period, s; must be > 0 and < ``to_s``.

    Returns
    -------
    OpenLoopDesign

    Raises
    ------
    ParameterError
        For a non-positive argument or ``ts_s >= to_s``.
    """
    _check_to_ts(to_s, ts_s)
    c = ol_controller(km0, tm0_s, to_s)
    cd = control.c2d(c, ts_s, method="tustin")
    num = np.asarray(cd.num[0][0], dtype=float)
    den = np.asarray(cd.den[0][0], dtype=float)
    # Polynomials in z of equal degree (C_OL is biproper), so dividing by z^n gives z^-1 powers;
    # normalise den[0] = 1 as tfdata does.
    num = np.concatenate([np.zeros(len(den) - len(num)), num]) / den[0]
    den = den / den[0]
    return OpenLoopDesign(
        float(km0), float(tm0_s), float(to_s), float(ts_s), c, cd,
        tuple(float(v) for v in num), tuple(float(v) for v in den),
    )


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


@dataclass(frozen=True)
class PointCheck:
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

    @property
    def ok(self) -> bool:
        """All three specs met."""
        return self.ramp_ok and self.saturation_ok and self.stable


def check_point(
    kc: float, km: float, tm_s: float, specs: FeedbackSpecs, where: str = ""
) -> PointCheck:
    """Check the three specs for gain ``kc`` at one plant ``(km, tm_s)``."""
    e = ramp_error_deg(kc, km, specs.speed_deg_s)
    rad = max_pole_radius(kc, km, tm_s, specs.ts_s, specs.delay_samples)
    peak = peak_command_pct(kc, km, tm_s, specs)
    return PointCheck(
        where or f"(Km={km:.4g}, Tm={tm_s:.4g} s)", float(km), float(tm_s), float(kc), e, peak,
        rad, e < specs.ramp_error_limit_deg, peak <= specs.u_limit_pct, rad < 1.0,
    )


@dataclass(frozen=True)
class KcCheck:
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


@dataclass(frozen=True)
class Bound:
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

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready dict (``inf`` as ``None``)."""
        fin = lambda v: v if math.isfinite(v) else None  # noqa: E731
        return {
            "kind": self.kind, "spec": self.spec, "kc": fin(self.kc), "where": self.where,
            "km": self.km, "tm_s": self.tm_s, "is_corner": self.is_corner,
            "per_point": {k: fin(v) for k, v in self.per_point.items()},
        }


#: How :func:`recommend_kc` picks a gain inside the feasible interval.
RECOMMENDATION_RULE = (
    "geometric mean sqrt(Kc_min Kc_max): it maximises the smaller of the two gain-ratio margins "
    "Kc/Kc_min and Kc_max/Kc, which it makes equal"
)


def recommend_kc(kc_min: float, kc_max: float) -> float:
    """Return the recommended gain ``sqrt(Kc_min Kc_max)`` (see :data:`RECOMMENDATION_RULE`).

    A model error in ``Km`` scales the loop gain, so margins are ratios; the geometric mean makes
    ``Kc / Kc_min = Kc_max / Kc``, the largest possible value of the smaller margin.
    """
    check_positive("kc_min", kc_min)
    check_positive("kc_max", kc_max)
    if kc_min >= kc_max:
        raise ParameterError("kc_min", kc_min, f"must be < kc_max = {kc_max} (empty interval)")
    return math.sqrt(kc_min * kc_max)


@dataclass(frozen=True)
class FeasibleInterval:
    """The gains meeting all three specs over the whole box, and a recommendation.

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
        """``Kc/Kc_min = Kc_max/Kc`` at the recommendation (``None`` if infeasible)."""
        if self.recommended_kc is None:
            return None
        return self.recommended_kc / self.kc_min

    def contains(self, kc: float) -> bool:
        """Whether ``kc`` lies strictly inside the interval (all specs met everywhere)."""
        return self.kc_min < kc < self.kc_max

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready dict."""
        m = self.margin_ratio
        return {
            "ranges": {k: getattr(self.ranges, k) for k in
                       ("km0", "tm0_s", "km_min", "km_max", "tm_min_s", "tm_max_s")},
            "specs": self.specs.to_dict(),
            "kc_min": self.kc_min,
            "kc_max": self.kc_max if math.isfinite(self.kc_max) else None,
            "lower": self.lower.to_dict(),
            "upper": self.upper.to_dict(),
            "upper_saturation": self.upper_saturation.to_dict(),
            "upper_stability": self.upper_stability.to_dict(),
            "feasible": self.feasible,
            "recommended_kc": self.recommended_kc,
            "recommendation_rule": RECOMMENDATION_RULE,
            "margin_ratio": m,
            "margin_db": None if m is None else 20.0 * math.log10(m),
            "conflict": self.conflict,
            "points_checked": self.points_checked,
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
            if max_pole_radius(kc_in, km, tm, specs.ts_s, specs.delay_samples) >= 1.0:
                s_val = stability_limit_kc(km, tm, specs.ts_s, specs.delay_samples)
                pts[name] = (km, tm)
                up_stab = _upper_bound("stability", {**up_stab.per_point, name: s_val}, pts)

    upper = up_sat if up_sat.kc <= up_stab.kc else up_stab
    feasible = kc_lo < upper.kc
    conflict = ""
    rec = None
    if feasible:
        rec = recommend_kc(kc_lo, upper.kc) if math.isfinite(upper.kc) else None
    else:
        conflict = (
            f"no Kc meets all specs: ramp error needs Kc > {kc_lo:.4g} %/deg (Kc Km > "
            f"{specs.min_loop_gain_per_s:g} /s at Km_min = {ranges.km_min:g}) but {upper.spec} "
            f"needs Kc < {upper.kc:.4g} %/deg at {upper.where}"
        )
    return FeasibleInterval(ranges, specs, lower, up_sat, up_stab, upper, feasible, rec,
                            conflict, checked)
