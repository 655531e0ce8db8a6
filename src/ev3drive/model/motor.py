"""The linear motor model G(s) = Km / (s (Tm s + 1)) and its exact ZOH discretisation."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["zoh_coefficients"]


def zoh_coefficients(km: float, tm_s: float, ts_s: float,
                     delay_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(b, a)`` in powers of ``z^-1`` of the exact ZOH discretisation of G(s) e^(-s d).

    Parameters
    ----------
    km : float
        Gain, deg/(s %).
    tm_s : float
        Time constant, s.
    ts_s : float
        Sample period, s.
    delay_s : float
        Input delay, s (``>= -ts_s``; the fractional part splits each hold interval).

    Returns
    -------
    b, a : ndarray
        Numerator and denominator for :func:`scipy.signal.lfilter`; with ``delay_s = 0`` they
        equal ``control.c2d(G, Ts, 'zoh')``.
    """
    d = delay_s / ts_s
    n = math.floor(d + 1e-12)
    f = min(max(d - n, 0.0), 1.0)
    a = math.exp(-ts_s / tm_s)
    one_a = -math.expm1(-ts_s / tm_s)

    def gam(tau: float) -> tuple[float, float]:
        e1 = -math.expm1(-tau / tm_s)
        return km * (tau - tm_s * e1), km * e1

    g0 = gam((1.0 - f) * ts_s)
    gf = gam(f * ts_s)
    e1 = -math.expm1(-(1.0 - f) * ts_s / tm_s)
    g1 = (gf[0] + tm_s * e1 * gf[1], (1.0 - e1) * gf[1])
    b = np.zeros(n + 4)
    for g, lag in ((g0, n + 1), (g1, n + 2)):
        b[lag] += g[0]
        b[lag + 1] += tm_s * one_a * g[1] - a * g[0]
    return b, np.array([1.0, -(1.0 + a), a])
