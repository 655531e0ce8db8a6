"""The feasible Kc interval: the gains meeting all three specs over a whole (Km, Tm) box.

The one computation of the interval (:func:`feasible_kc_interval`): the lower bound from the
ramp error (``Kc > 20 / Km_min``), the upper bounds from saturation
(:func:`saturation_limit_kc`, root-found at every grid point) and from the sampled-data
stability limit, each with its binding point named (:class:`Bound`), verified on a finer grid,
and the recommendation inside it (:func:`ev3drive.design.recommendation.recommend_kc`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ev3drive.design.kc_check import _at, box_points
from ev3drive.design.recommendation import (
    RECOMMENDATION_RULE,
    Headroom,
    _headroom,
    _max_min_kc,
)
from ev3drive.display import Item, PlotMixin, Summary, ms, num
from ev3drive.encoding import finite_or_none as _fin
from ev3drive.errors import check_positive
from ev3drive.model._roots import brentq
from ev3drive.model.loop import (
    SampledLoop,
    reference_samples,
    stability_limit_kc,
)
from ev3drive.model.params import FeedbackSpecs, ModelRanges
from ev3drive.model.proportional_loop import trusted_peak_command_pct

__all__ = ["Bound", "FeasibleInterval", "feasible_kc_interval", "saturation_limit_kc",
           "peak_vs_kc", "delay_assumption"]


def delay_assumption(specs: FeedbackSpecs) -> str:
    """The timing a Kc bound assumes, in words (printed beside every bound)."""
    d = specs.delay_samples
    return (f"Ts = {specs.ts_s * 1e3:g} ms, "
            + ("no computation delay (u[k] = Kc e[k])" if d == 0 else
               f"{d} sample{'s' if d > 1 else ''} of computation delay (u[k] = Kc e[k-{d}])"))

def _timing(specs: FeedbackSpecs) -> str:
    return f"Ts {ms(specs.ts_s)}, delay {specs.delay_samples}"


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
        See :data:`~ev3drive.design.recommendation.RECOMMENDATION_RULE`; ``None`` if infeasible.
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
        return _headroom(self.recommended_kc, self.ranges, self.specs)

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
    sat = {name: _saturation_limit(km, tm, specs, stab[name])
           for name, (km, tm) in pts.items()}
    up_stab = _upper_bound("stability", stab, pts)
    up_sat = _upper_bound("no saturation", sat, pts)

    # Verify on a finer grid: any point where the bound is violated tightens it.
    checked = len(pts)
    if n_verify > n:
        extra = [p for p in box_points(ranges, n_verify) if p[0] not in pts]
        checked += len(extra)
        for name, km, tm in extra:
            if math.isfinite(up_sat.kc) and trusted_peak_command_pct(up_sat.kc, km, tm, specs) > (
                specs.u_limit_pct * (1 + 1e-9)
            ):
                s_val = _saturation_limit(km, tm, specs)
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
        rec = (_max_min_kc(kc_lo, upper.kc, ranges, specs) if math.isfinite(upper.kc)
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
    check_positive("km", km)  # the user's plant: the box's points are valid already
    check_positive("tm_s", tm_s)
    return _saturation_limit(km, tm_s, specs, kc_stability)


def _saturation_limit(km: float, tm_s: float, specs: FeedbackSpecs,
                      kc_stability: float | None = None) -> float:
    """:func:`saturation_limit_kc` at a point of a (validated) box."""
    kmax = kc_stability or stability_limit_kc(km, tm_s, specs.ts_s, specs.delay_samples)
    lim = specs.u_limit_pct
    grid = np.geomspace(kmax * 1e-5, kmax * (1.0 - 1e-9), 60)
    fast = _bracket_saturation(grid, km, tm_s, specs)
    if fast is not None:
        return fast
    prev = grid[0]
    if trusted_peak_command_pct(prev, km, tm_s, specs) >= lim:
        return float(prev)
    for k in grid[1:]:
        if trusted_peak_command_pct(k, km, tm_s, specs) >= lim:
            return float(brentq(lambda x: trusted_peak_command_pct(x, km, tm_s, specs) - lim,
                                prev, k, xtol=1e-12, rtol=1e-13, maxiter=200))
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
        return trusted_peak_command_pct(k, km, tm_s, specs) >= lim

    if j < 0:
        return math.inf if not over(float(grid[-1])) else None
    if j == 0:
        return float(grid[0]) if over(float(grid[0])) else None
    lo, hi = float(grid[j - 1]), float(grid[j])
    if over(lo) or not over(hi):
        return None
    return float(brentq(lambda x: trusted_peak_command_pct(x, km, tm_s, specs) - lim, lo, hi,
                        xtol=1e-12, rtol=1e-13, maxiter=200))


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
        out[name] = np.array([trusted_peak_command_pct(k, km, tm, specs) if k < lim else math.inf
                              for k in kcs])
    return out
