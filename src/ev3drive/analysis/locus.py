"""The root locus of the proportional loop, continuous and sampled (handout 3.2).

:func:`root_locus` computes it with :func:`control.root_locus_map` and returns it as data, drawn
by :mod:`ev3drive.plots.design`; :func:`locus_branches` solves the same second-order loop's
characteristic quadratics in closed form, branch by branch (what a page draws as two lines);
:func:`kc_for_pole` inverts the locus: the gain that puts a pole nearest to a point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ev3drive.design.proportional import FeasibleInterval
from ev3drive.display import Item, PlotMixin, Summary, ms, num
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.loop import SampledLoop, stability_limit_kc
from ev3drive.model.motor import motor_tf, motor_tf_zoh

__all__ = ["RootLocus", "root_locus", "LocusBranches", "locus_branches", "kc_for_pole"]


@dataclass(frozen=True, repr=False)
class RootLocus(Summary, PlotMixin):
    """Closed-loop poles of ``Kc G`` (s-plane) and ``Kc z^-d Gd`` (z-plane) against ``Kc``.

    ``.plot()`` draws both loci with the chosen gain's poles and the feasible region.

    Attributes
    ----------
    km, tm_s, ts_s : float
    gains : ndarray
    loci, loci_d : ndarray
        Poles per gain (rows), continuous and sampled-data.
    kc : float
        The chosen gain; ``poles``/``poles_d`` its poles.
    kc_min, kc_max : float or None
        The feasible interval (the spec-derived region), if given.
    wn_bounds_rad_s : tuple of float or None
        The natural-frequency annulus ``sqrt(Kc Km / Tm)`` the feasible gains map to.
    """

    km: float
    tm_s: float
    ts_s: float
    delay_samples: int
    gains: np.ndarray
    loci: np.ndarray
    loci_d: np.ndarray
    kc: float
    poles: np.ndarray
    poles_d: np.ndarray
    kc_min: float | None
    kc_max: float | None
    wn_bounds_rad_s: tuple[float, float] | None

    def _summary_items(self) -> list[Item]:
        items = [Item("on", f"Km {self.km:.4g}, Tm {self.tm_s:.4g} s"),
                 Item("at Ts", ms(self.ts_s)), Item("Kc", f"{self.kc:.4g}")]
        if self.kc_min is not None and self.kc_max is not None:
            items.append(Item("feasible", f"({num(self.kc_min)}, {num(self.kc_max)})"))
        items.append(Item("gains", f"{self.gains.size} from {num(self.gains.min())} to "
                                   f"{num(self.gains.max())}", False))
        return items

    def _detail_items(self) -> list[Item]:
        rows = [Item("delay", f"{self.delay_samples} samples"),
                Item("poles at Kc (z)", ", ".join(f"{complex(p):.4f}" for p in self.poles_d))]
        if self.wn_bounds_rad_s is not None:
            lo, hi = self.wn_bounds_rad_s
            rows.append(Item("wn of the feasible gains", f"{num(lo)}..{num(hi)} rad/s"))
        return rows


def root_locus(
    km: float, tm_s: float, kc: float, ts_s: float = 0.005, delay_samples: int = 0,
    interval: FeasibleInterval | None = None, kc_top: float | None = None,
) -> RootLocus:
    """Compute the root loci with :func:`control.root_locus_map` and mark the chosen gain.

    The spec-derived region: for the second-order closed loop ``Tm s^2 + s + Kc Km`` the poles'
    natural frequency is ``sqrt(Kc Km / Tm)``, so the feasible ``[Kc_min, Kc_max]`` is an annulus
    of the s-plane (ramp spec inside radius, saturation/stability outside radius).
    """
    check_positive("kc", kc)
    top = kc_top or 1.2 * stability_limit_kc(km, tm_s, ts_s, delay_samples)
    gains = np.unique(np.concatenate([np.geomspace(top * 1e-4, top, 400), [kc]]))
    import control

    g = motor_tf(km, tm_s)
    gd = motor_tf_zoh(km, tm_s, ts_s, delay_samples)
    loci = control.root_locus_map(g, gains).loci
    loci_d = control.root_locus_map(gd, gains).loci
    lo = hi = None
    wn = None
    if interval is not None and interval.feasible:
        lo, hi = interval.kc_min, interval.kc_max
        wn = (math.sqrt(lo * km / tm_s), math.sqrt(hi * km / tm_s))
    return RootLocus(
        float(km), float(tm_s), float(ts_s), delay_samples, gains, np.asarray(loci),
        np.asarray(loci_d), float(kc), np.asarray(control.feedback(kc * g, 1).poles()),
        np.asarray(control.feedback(kc * gd, 1).poles()), lo, hi, wn,
    )


@dataclass(frozen=True)
class LocusBranches:
    """The proportional loop's closed-loop poles along the gain, as two ordered branches.

    Attributes
    ----------
    km, tm_s, ts_s, kc : float
        The plant, the sampling period and the chosen gain.
    gains : ndarray
        The gains, geometric from ``top / 1000`` to ``top``.
    kc_stability_limit : float
        The sampled loop's largest stable gain (:attr:`SampledLoop.gain_limit` times ``kc``).
    continuous : ndarray, shape (2, n)
        The roots of ``Tm s^2 + s + K Km`` per gain, ``(-1 + r) / 2 Tm`` then ``(-1 - r) / 2 Tm``
        with ``r = sqrt(1 - 4 Tm K Km)``.
    sampled_z : ndarray, shape (2, n)
        The roots of ``z^2 + (a1 + K b1) z + (a2 + K b2)`` (the ZOH plant ``B/A``), in the same
        order: ``(-p + sqrt(p^2 - 4 q)) / 2`` then ``-``.
    sampled_s : ndarray, shape (2, n)
        ``ln(z) / Ts`` of ``sampled_z`` (``-inf`` for a pole at 0, ``nan`` where undefined).
    poles_continuous, poles_sampled_z, poles_sampled_s : ndarray
        The closed-loop poles at ``kc``: of ``Tm s^2 + s + Kc Km``, of the sampled loop, and
        those in the s-plane.
    open_loop_poles_z : ndarray
        The roots of the ZOH plant's denominator.
    extent : tuple of float
        ``(xmin, xmax, ymax)``: an s-plane window that shows every finite pole within 0.9 of
        the Nyquist band ``|Im s| < pi / Ts`` with a tenth to spare, and at least
        ``[-1.2/Tm, 0.25/Tm] x [-0.5/Tm, 0.5/Tm]``.
    """

    km: float
    tm_s: float
    ts_s: float
    kc: float
    gains: np.ndarray
    kc_stability_limit: float
    continuous: np.ndarray
    sampled_z: np.ndarray
    sampled_s: np.ndarray
    poles_continuous: np.ndarray
    poles_sampled_z: np.ndarray
    poles_sampled_s: np.ndarray
    open_loop_poles_z: np.ndarray
    extent: tuple[float, float, float]


def locus_branches(kc: float, km: float, tm_s: float, ts_s: float, n: int = 240
                   ) -> LocusBranches:
    """The root locus of ``Kc G`` and ``Kc Gd`` in closed form, each branch in order.

    The gains run geometrically over ``[top/1000, top]`` with ``top = max(1.5 Kc_lim, 1.2 Kc)``
    (``Kc_lim`` the sampled loop's stability limit), so the sampled branches leave the unit
    circle inside the range. Both loops are second order (no computation delay), so each gain's
    poles are the roots of a quadratic, taken in a fixed order: a branch is one line, where
    :func:`root_locus` (python-control) returns each gain's poles as a set.

    Parameters
    ----------
    kc, km, tm_s, ts_s : float
        The chosen gain, the plant and the sampling period.
    n : int
        Number of gains.

    Returns
    -------
    LocusBranches
    """
    p_loop = SampledLoop.proportional(kc, km, tm_s, ts_s)
    kc_lim = kc * p_loop.gain_limit
    top = max(1.5 * kc_lim, 1.2 * kc)
    k = np.geomspace(top * 1e-3, top, n)
    # continuous: Tm s^2 + s + K Km = 0
    root = np.sqrt(1.0 - 4.0 * tm_s * k * km + 0j)
    cont = [(-1.0 + root) / (2 * tm_s), (-1.0 - root) / (2 * tm_s)]
    # sampled: z^2 + (a1 + K b1) z + (a2 + K b2) = 0, shown in the s-plane as s = ln(z) / Ts
    b, a = p_loop.plant_z
    p = a[1] + k * b[1]
    q = a[2] + k * b[2]
    disc = np.sqrt(p * p - 4 * q + 0j)
    zb = [(-p + disc) / 2, (-p - disc) / 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        samp = [np.log(zb[0]) / ts_s, np.log(zb[1]) / ts_s]
    pc = np.roots([tm_s, 1.0, kc * km])
    with np.errstate(divide="ignore"):
        pd = np.log(p_loop.poles) / ts_s
    pts = np.concatenate([*cont, *samp, pc, pd])
    vis = pts[np.isfinite(pts) & (np.abs(pts.imag) < 0.9 * math.pi / ts_s)]
    xmin = min(-1.2 / tm_s, float(vis.real.min()) * 1.1)
    xmax = max(0.25 / tm_s, float(vis.real.max()) * 1.1)
    ymax = max(float(np.abs(vis.imag).max()) * 1.1, 0.5 / tm_s)
    return LocusBranches(
        float(km), float(tm_s), float(ts_s), float(kc), k, float(kc_lim), np.array(cont),
        np.array(zb), np.array(samp), pc, np.asarray(p_loop.poles), pd, np.roots(a),
        (xmin, xmax, ymax))


def _locus_poles(gains: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Closed-loop poles (z) of ``A + K B`` for each gain (rows), ``A``, ``B`` in powers of
    ``z^-1`` padded to one length (the same coefficients in powers of ``z``)."""
    return np.array([np.roots(a + k * b) for k in gains])


def kc_for_pole(km: float, tm_s: float, ts_s: float, point: complex, *, plane: str = "s",
                delay_samples: int = 0, kc_lo: float = 0.01, kc_hi: float = 1000.0,
                near_kc: float | None = None, max_ratio: float = 2.0) -> float:
    """The gain whose sampled-data closed-loop pole is nearest to ``point`` (dragging a pole).

    The poles of ``Kc z^-d Gd(z)`` in feedback are the roots of ``A(z) + Kc z^-d B(z)`` with
    ``Gd = B/A`` the ZOH plant (:attr:`ev3drive.model.loop.SampledLoop.plant_z`). The distance
    from ``point`` to the nearest pole is minimised over ``kc_lo <= Kc <= kc_hi``: on a
    600-gain geometric grid, then by a bounded scalar search in ``log Kc`` between the grid
    neighbours of the best gain.

    Parameters
    ----------
    km, tm_s, ts_s : float
        The plant and the sampling period.
    point : complex
        Where the pole is dragged to.
    plane : {"s", "z"}
        ``"z"``: ``point`` is in the z-plane; ``"s"``: in the s-plane of the studio's root
        locus, where a sampled pole ``z`` is drawn at ``ln(z) / Ts``.
    delay_samples : int
        Computation delay of the loop.
    kc_lo, kc_hi : float
        The gains searched (the studio's Kc control range).
    near_kc : float, optional
        Follow the locus from this gain (a drag in progress): only gains within a factor
        ``max_ratio`` of it are searched, so a small move of the pointer is a small move
        along the branch, never a jump to a far part of the locus that happens to pass closer
        (the whole range, searched from a pointer beside a branch, sent Kc from 4 to 54).
    max_ratio : float
        With ``near_kc``: the largest factor one call moves the gain (> 1).

    Returns
    -------
    float
        The gain, ``kc_lo <= Kc <= kc_hi``.

    Raises
    ------
    ParameterError
        ``plane`` is neither, ``point`` is not finite, or the range is empty.
    """
    from scipy.optimize import minimize_scalar

    for name, v in (("km", km), ("tm_s", tm_s), ("ts_s", ts_s), ("kc_lo", kc_lo)):
        check_positive(name, v)
    if plane not in ("s", "z"):
        raise ParameterError("plane", plane, 'must be "s" or "z"')
    point = complex(point)
    if not (math.isfinite(point.real) and math.isfinite(point.imag)):
        raise ParameterError("point", str(point), "must be a finite complex number")
    if not kc_hi > kc_lo:
        raise ParameterError("kc_hi", kc_hi, f"must be > kc_lo = {kc_lo}")
    if near_kc is not None:
        check_positive("near_kc", near_kc)
        if not (math.isfinite(max_ratio) and max_ratio > 1.0):
            raise ParameterError("max_ratio", max_ratio, "must be a finite number > 1")
        near = min(max(float(near_kc), kc_lo), kc_hi)
        kc_lo, kc_hi = max(kc_lo, near / max_ratio), min(kc_hi, near * max_ratio)
    b, a = SampledLoop.proportional(1.0, km, tm_s, ts_s, delay_samples).plant_z
    b = np.concatenate([np.zeros(delay_samples), b])
    n = max(a.size, b.size)
    a, b = np.pad(a, (0, n - a.size)), np.pad(b, (0, n - b.size))

    def dist(poles: np.ndarray) -> np.ndarray:
        if plane == "s":
            with np.errstate(divide="ignore"):  # a pole at z = 0 is at -inf in the s-plane
                poles = np.log(poles.astype(complex)) / ts_s
        d = np.abs(poles - point)
        return np.min(np.where(np.isfinite(d), d, np.inf), axis=-1)

    grid = np.geomspace(kc_lo, kc_hi, 600 if near_kc is None else 120)
    i = int(np.argmin(dist(_locus_poles(grid, a, b))))
    lo, hi = math.log(grid[max(i - 1, 0)]), math.log(grid[min(i + 1, grid.size - 1)])
    res = minimize_scalar(lambda lk: float(dist(_locus_poles(np.array([math.exp(lk)]), a, b))[0]),
                          bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
    best = math.exp(res.x) if res.fun <= dist(_locus_poles(grid[i:i + 1], a, b))[0] else grid[i]
    return float(min(max(best, kc_lo), kc_hi))
