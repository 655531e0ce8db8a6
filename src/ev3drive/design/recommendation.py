"""Each spec's headroom at one gain over the box, and the gain that maximises the smallest.

:class:`Headroom` is ``1 - worst / limit`` of each of the three specs over the box;
:func:`spec_headroom` computes it on the linear loop, :func:`quantised_headroom` with whole-degree
encoders and whole-percent commands, :func:`headroom_curve` against ``Kc`` for the figure.
:func:`recommend_kc` picks the gain inside the feasible interval by
:data:`RECOMMENDATION_RULE` (max-min headroom).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ev3drive.design.kc_check import box_points
from ev3drive.encoding import finite_or_none as _fin
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model._roots import brentq
from ev3drive.model.loop import (
    SampledLoop,
    reference_samples,
    stability_limit_kc,
)
from ev3drive.model.params import FeedbackSpecs, ModelRanges
from ev3drive.model.proportional_loop import trusted_peak_command_pct

__all__ = ["RECOMMENDATION_RULE", "HEADROOM_CONDITIONS", "Headroom", "spec_headroom",
           "quantised_headroom", "headroom_curve", "recommend_kc"]


#: How :func:`recommend_kc` picks a gain inside the feasible interval.
RECOMMENDATION_RULE = (
    "max-min headroom: the Kc that maximises the smallest spec headroom over the box, each "
    "headroom being 1 - worst/limit (ramp error, peak command, gain against the stability "
    "limit); the ramp headroom 1 - Kc_min/Kc is also the tolerated relative drop of Km below "
    "Km_min"
)

#: The conditions under which :func:`~ev3drive.design.proportional.design_feedback` reports
#: the recommendation's headroom.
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
    check_positive("kc", kc)  # the user's gain: the one check on the way in
    return _headroom(kc, ranges, specs, n=n, condition=condition)


def _headroom(kc: float, ranges: ModelRanges, specs: FeedbackSpecs, *, n: int = 5,
              condition: str = "as designed") -> Headroom:
    """:func:`spec_headroom` for a gain the caller already holds valid (inside an interval)."""
    pts = box_points(ranges, n)
    lim_e = specs.ramp_error_limit_deg
    stab = {name: stability_limit_kc(km, tm, specs.ts_s, specs.delay_samples)
            for name, km, tm in pts}
    # a diverging loop's peak over the two periods is finite but meaningless (1e27 %): inf
    peaks = {name: trusted_peak_command_pct(kc, km, tm, specs) if kc < stab[name] else math.inf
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
    # the user's numbers: checked here once (feasible_kc_interval calls _max_min_kc directly)
    check_positive("kc_min", kc_min)
    check_positive("kc_max", kc_max)
    if kc_min >= kc_max:
        raise ParameterError("kc_min", kc_min, f"must be < kc_max = {kc_max} (empty interval)")
    if ranges is None or not math.isfinite(kc_max):
        return math.sqrt(kc_min * kc_max)
    return _max_min_kc(kc_min, kc_max, ranges, specs or FeedbackSpecs())


def _max_min_kc(kc_min: float, kc_max: float, ranges: ModelRanges, specs: FeedbackSpecs
                ) -> float:
    """:func:`recommend_kc` inside a non-empty finite interval ``0 < kc_min < kc_max``."""
    def gap(k: float) -> float:
        h = _headroom(k, ranges, specs)
        return h.ramp - min(h.saturation, h.stability)

    lo, hi = kc_min * (1 + 1e-9), kc_max * (1 - 1e-9)
    if gap(lo) >= 0:  # cannot happen for a feasible box; keep the bound safe
        return lo
    if gap(hi) <= 0:
        return hi
    return float(brentq(gap, lo, hi, xtol=1e-10, rtol=1e-12))
