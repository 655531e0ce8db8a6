"""Proportional feedback judged at the points of a (Km, Tm) box: one plant, then the grid.

:func:`box_points` names the ``n x n`` grid of a box (corners first); :func:`check_point` judges
the three specs (:func:`ev3drive.specs.judge.judge_linear`) for one gain at one plant of it, and
:func:`check_kc` at every point of the grid, keeping the worst point of each spec. The feasible
interval (:mod:`ev3drive.design.kc_interval`) is the set of gains :func:`check_kc` passes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ev3drive.display import Item, Summary, num
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.loop import SampledLoop
from ev3drive.model.params import FeedbackSpecs, ModelRanges
from ev3drive.specs.judge import SpecCheck, judge_linear

__all__ = ["PointCheck", "KcCheck", "box_points", "check_point", "check_kc"]


def _at(km: float, tm_s: float) -> str:
    """A plant of the box in the repr's words: ``(Km 6.5, Tm 0.12 s)``."""
    return f"(Km {km:.4g}, Tm {tm_s:.4g} s)"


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
