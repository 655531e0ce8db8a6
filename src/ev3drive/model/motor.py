"""The linear motor model G(s) = Km / (s (Tm s + 1)) and its exact ZOH discretisation.

This module is the one place that discretises G: :func:`zoh_coefficients` (numpy, exact for a
held command, with an optional transport delay) is used by the sampled loop
(:mod:`ev3drive.model.loop`), identification and the comparisons; :func:`motor_tf` and
:func:`motor_tf_zoh` wrap it as python-control systems for plots and cross-checks.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ev3drive.errors import check_positive

__all__ = ["zoh_coefficients", "motor_tf", "motor_tf_zoh"]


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


def motor_tf(km: float, tm_s: float) -> Any:
    """Return ``G(s) = Km / (s (Tm s + 1))`` as a python-control transfer function (deg per %).

    Handout eq. (3). python-control is imported here, not at module import, so the numeric
    paths that only need :func:`zoh_coefficients` start fast.
    """
    import control

    check_positive("km", km)
    check_positive("tm_s", tm_s)
    return control.tf([km], [tm_s, 1.0, 0.0])


def motor_tf_zoh(km: float, tm_s: float, ts_s: float, delay_samples: int = 0) -> Any:
    """Return ``z^-d Gd(z)``, G discretised by zero-order hold at ``ts_s``, as a python-control
    transfer function; the coefficients are :func:`zoh_coefficients` (equal to
    ``control.c2d(G, Ts, 'zoh')``, checked in the tests)."""
    import control

    check_positive("km", km)
    check_positive("tm_s", tm_s)
    check_positive("ts_s", ts_s)
    b, a = zoh_coefficients(km, tm_s, ts_s)
    b = np.trim_zeros(b, "b")
    n = max(b.size, a.size) + delay_samples
    num = np.zeros(n)
    num[delay_samples:delay_samples + b.size] = b
    den = np.zeros(n)
    den[: a.size] = a
    # equal-length z^-1 coefficient arrays are also descending powers of z
    return control.tf(np.trim_zeros(num, "f"), den, ts_s)
