"""Stability margins and bandwidth of a loop: :class:`Margins`, sampled and continuous.

:meth:`SampledLoop.margins <ev3drive.model.sampled_loop.SampledLoop.margins>` reads them off the
sampled loop with the searches here (:func:`peak_on_circle`, :func:`bandwidth`);
:func:`continuous_margins` gives those of the continuous ``Kc G(s)`` in closed form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ev3drive.display import Item, Summary, ms, num
from ev3drive.encoding import finite_or_none as _fin
from ev3drive.model._roots import brentq
from ev3drive.model.polynomials import polyval_zi

__all__ = ["Margins", "bandwidth", "continuous_margins", "peak_on_circle"]


def peak_on_circle(p: np.ndarray, q: np.ndarray, w: np.ndarray, ts_s: float) -> float:
    """``max |P/Q|(e^{j w Ts})`` over the grid ``w`` (rad/s; ``P``, ``Q`` in powers of z^-1):
    the grid's best point, refined to where the slope of ``log |P/Q|`` in ``w`` changes sign
    between its neighbours.

    With ``x = z^-1 = e^{-j w Ts}``, ``d log|F| / dw = Ts Im(x F'(x) / F(x))`` and
    ``x F'/F = (sum i p_i x^i) / P - (sum i q_i x^i) / Q``: a closed form, whose root
    :func:`~ev3drive.model._roots.brentq` finds. The grid's value stands where the slope does
    not change sign in the bracket (the peak at an end of the grid) or is not finite.
    """
    zi = np.exp(-1j * w * ts_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        vals = np.abs(polyval_zi(p, zi) / polyval_zi(q, zi))
    i = int(np.argmax(vals))
    if not math.isfinite(float(vals[i])):  # a pole on the grid
        return float(vals[i])
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, w.size - 1)]
    ip, iq = np.arange(p.size) * p, np.arange(q.size) * q

    def slope(x: float) -> float:
        z = np.exp(-1j * np.array([x]) * ts_s)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = polyval_zi(ip, z) / polyval_zi(p, z) - polyval_zi(iq, z) / polyval_zi(q, z)
        return float(g[0].imag)

    s_lo, s_hi = slope(lo), slope(hi)
    if not (hi > lo and math.isfinite(s_lo) and math.isfinite(s_hi) and s_lo > 0.0 > s_hi):
        return float(vals[i])
    x = brentq(slope, lo, hi, xtol=1e-12 * hi, rtol=1e-13)
    z = np.exp(-1j * np.array([x]) * ts_s)
    peak = float(np.abs(polyval_zi(p, z) / polyval_zi(q, z))[0])
    return max(float(vals[i]), peak)


@dataclass(frozen=True, repr=False)
class Margins(Summary):
    """Stability margins of a loop ``L`` and the bandwidth of ``T = L / (1 + L)``.

    Attributes
    ----------
    gain_margin : float
        Ratio (``inf`` if the phase never reaches -180 deg, as for the continuous P loop).
    gain_margin_db : float
    phase_margin_deg : float
    phase_crossover_rad_s : float
        Where the phase is -180 deg (``nan`` if nowhere).
    gain_crossover_rad_s : float
        Where ``|L| = 1``.
    bandwidth_rad_s : float
        First frequency where ``|T|`` drops 3 dB below ``|T(0)|`` (``nan`` if ``T`` is
        unstable).
    peak_sensitivity : float
        ``max |S|`` (``1 / stability margin``, the distance of ``L`` from -1).
    ts_s : float or None
        Sampling period for a discrete loop, ``None`` for a continuous one.
    """

    gain_margin: float
    gain_margin_db: float
    phase_margin_deg: float
    phase_crossover_rad_s: float
    gain_crossover_rad_s: float
    bandwidth_rad_s: float
    peak_sensitivity: float
    ts_s: float | None

    def _summary_items(self) -> list[Item]:
        return [Item("GM", f"{num(self.gain_margin_db)} dB"),
                Item("PM", f"{num(self.phase_margin_deg)} deg"),
                Item("crossover", f"{num(self.gain_crossover_rad_s)} rad/s"),
                Item("bandwidth", f"{num(self.bandwidth_rad_s)} rad/s"),
                Item("max |S|", num(self.peak_sensitivity)),
                Item("loop", "continuous" if self.ts_s is None
                     else f"sampled at Ts {ms(self.ts_s)}", False)]

    def _detail_items(self) -> list[Item]:
        return [Item("phase crossover", f"{num(self.phase_crossover_rad_s)} rad/s"),
                Item("gain margin (ratio)", num(self.gain_margin))]

    def to_dict(self) -> dict[str, float | None]:
        """Return a JSON-ready dict (``inf``/``nan`` as ``None``)."""
        return {
            "gain_margin": _fin(self.gain_margin), "gain_margin_db": _fin(self.gain_margin_db),
            "phase_margin_deg": _fin(self.phase_margin_deg),
            "phase_crossover_rad_s": _fin(self.phase_crossover_rad_s),
            "gain_crossover_rad_s": _fin(self.gain_crossover_rad_s),
            "bandwidth_rad_s": _fin(self.bandwidth_rad_s),
            "peak_sensitivity": _fin(self.peak_sensitivity), "ts_s": self.ts_s,
        }


def continuous_margins(kc: float, km: float, tm_s: float) -> Margins:
    """Margins of the continuous ``Kc G(s)``, ``G = Km / (s (Tm s + 1))``, in closed form.

    Parameters
    ----------
    kc : float
        Gain, %/deg.
    km, tm_s : float
        Plant, deg/(s %) and s.

    Returns
    -------
    Margins
    """
    tm, kv = tm_s, kc * km
    # |L(jw)| = 1: w^2 (1 + w^2 Tm^2) = Kv^2
    wgc = math.sqrt((-1.0 + math.sqrt(1.0 + 4.0 * tm * tm * kv * kv)) / (2.0 * tm * tm))
    pm = 90.0 - math.degrees(math.atan(wgc * tm))
    # |T(jw)|^2 = g (3 dB below 1, as control.bandwidth) with T = Kv / (Tm s^2 + s + Kv):
    # Tm^2 x^2 + (1 - 2 Tm Kv) x + Kv^2 (1 - 1/g) = 0 in x = w^2
    g = 10 ** (-3.0 / 10.0)
    bq = 1.0 - 2.0 * tm * kv
    x = (-bq + math.sqrt(bq * bq - 4.0 * tm * tm * kv * kv * (1.0 - 1.0 / g))) / (
        2.0 * tm * tm)
    # max |S(jw)|, S = s (Tm s + 1) / (Tm s^2 + s + Kv): |S|^2 = R(x) in x = w^2 with
    # R = (Tm^2 x^2 + x) / (Tm^2 x^2 + (1 - 2 Tm Kv) x + Kv^2); R' = 0 where
    # 2 Tm^3 x^2 - 2 Tm^2 Kv x - Kv = 0 (the cubic terms cancel); R rises from 0 to that
    # one positive root and falls to 1 after it
    xs = (tm * tm * kv + math.sqrt(tm ** 4 * kv * kv + 2.0 * tm ** 3 * kv)) / (2.0 * tm ** 3)
    peak_s = math.sqrt((tm * tm * xs * xs + xs)
                       / (tm * tm * xs * xs + (1.0 - 2.0 * tm * kv) * xs + kv * kv))
    return Margins(math.inf, math.inf, pm, math.nan, wgc, math.sqrt(x), peak_s, None)


def bandwidth(w: np.ndarray, t_of: Any) -> float:
    """The first frequency of the grid ``w`` where ``|T|`` falls 3 dB below ``|T(w[0])|``, rad/s.

    Refined by Brent between that grid point and the one before; ``w[0]`` if the first point
    is already below, ``inf`` if none is, ``nan`` if ``T`` is not finite on the grid. ``t_of``
    maps an array of frequencies (rad/s) to complex ``T``.
    """
    mag = np.abs(t_of(w))
    if not np.all(np.isfinite(mag)):
        return math.nan
    target = mag[0] * 10 ** (-3.0 / 20.0)
    below = np.flatnonzero(mag < target)
    if below.size == 0:
        return math.inf
    i = int(below[0])
    if i == 0:
        return float(w[0])
    return float(brentq(lambda x: abs(complex(t_of(x)[0])) - target, w[i - 1], w[i],
                       xtol=1e-12))
