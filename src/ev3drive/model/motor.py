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

__all__ = ["zoh_terms", "zoh_coefficients", "motor_tf", "motor_tf_zoh"]


def zoh_terms(tau_s: float, tm_s: float) -> tuple[float, float]:
    """Return ``e1 = 1 - exp(-tau/Tm)`` and ``g = tau - Tm (1 - exp(-tau/Tm))``, both accurate.

    Over a hold of length ``tau``, G(s) = Km/(s(Tm s+1)) moves its speed by ``Km e1 u`` and
    its angle by ``Tm e1 w + Km g u``. Written as a difference, ``g`` cancels: for
    ``Tm >> tau`` both terms are nearly ``tau`` and their difference ``tau^2/(2 Tm)`` is lost
    (at ``Tm = 1e308`` it is exactly 0 and the angle follows a pure integrator, ``Km tau u``
    per hold). Here ``g = tau psi(x)`` with ``x = tau/Tm`` and
    ``psi(x) = 1 - (1 - e^-x)/x = x/2 - x^2/6 + x^3/24 - ...``, summed as a series for
    ``x < 0.5`` (where the difference would lose digits) and directly above.

    Plain ``math`` only, so the compiled simulator compiles the same function
    (``numba.njit(zoh_terms)``): one formula for every copy of the ZOH.

    Parameters
    ----------
    tau_s : float
        Hold length, s (>= 0).
    tm_s : float
        Time constant, s (> 0).
    """
    x = tau_s / tm_s
    e1 = -math.expm1(-x)
    if x < 0.5:
        term = 0.5 * x  # the n = 1 term of sum (-1)^(n+1) x^n / (n+1)!
        psi = term
        n = 1
        while n < 40 and abs(term) > 1e-17 * abs(psi):
            n += 1
            term *= -x / (n + 1)
            psi += term
    else:
        psi = 1.0 - e1 / x
    return e1, tau_s * psi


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
        e1, g = zoh_terms(tau, tm_s)  # g = tau - tm (1 - e^(-tau/tm)) without cancellation
        return km * g, km * e1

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
