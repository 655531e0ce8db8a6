"""The gains at which a root of ``A + k B`` (polynomials in ``z^-1``) reaches the unit circle.

:func:`unit_circle_gains` gives the sampled loop its stability limit exactly, without a search
over the gain (:attr:`ev3drive.model.sampled_loop.SampledLoop.gain_limit`).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ev3drive.model.polynomials import freeze, polyval_zi

__all__ = ["unit_circle_gains"]


@functools.lru_cache(maxsize=32)
def _chebyshev_u_matrix(n: int) -> np.ndarray:
    """Row ``m`` holds the power-basis coefficients (descending, ``n`` of them) of ``U_m(x)``,
    the Chebyshev polynomials of the second kind (``sin((m + 1) t) = sin(t) U_m(cos t)``)."""
    rows = np.zeros((n, n))  # ascending while built
    for m in range(n):
        if m == 0:
            rows[0, 0] = 1.0
        else:  # U_m = 2 x U_(m-1) - U_(m-2)
            rows[m, 1:] = 2.0 * rows[m - 1, :-1]
            if m > 1:
                rows[m] -= rows[m - 2]
    return freeze(rows[:, ::-1])


def unit_circle_gains(a_poly: np.ndarray, b_poly: np.ndarray) -> np.ndarray:
    """Every gain ``k > 0`` at which ``A + k B`` has a root on the unit circle, ascending.

    ``A`` and ``B`` are polynomials in ``z^-1`` (ascending powers). On ``|z| = 1``,
    ``A + k B = 0`` needs ``A(z) conj(B(z))`` real, i.e. ``sum_m (c_m - c_-m) sin(m t) = 0``
    with ``c_m`` the coefficients of ``A(z) B(1/z)`` and ``z^-1 = e^(jt)``: ``t = 0``, ``t = pi``
    or a root in ``[-1, 1]`` of the Chebyshev-U series in ``x = cos t``
    (:func:`_chebyshev_u_matrix`), found as polynomial roots and polished by secant steps on
    ``A`` and ``B``. Then ``k = -A/B`` there. Exact up to the roots' rounding, with no search
    over ``k``.
    """
    a = np.trim_zeros(np.asarray(a_poly, dtype=float), "b")
    b = np.trim_zeros(np.asarray(b_poly, dtype=float), "b")
    if a.size == 0 or b.size == 0:
        return np.empty(0)
    top = max(a.size, b.size) - 1
    # c_m for m = -top..top: A(z) B(1/z) = sum a_i b_j z^-(i - j)
    c = np.zeros(2 * top + 1)
    full = np.convolve(a, b[::-1])  # index i - j + (b.size - 1)
    c[top - (b.size - 1): top - (b.size - 1) + full.size] = full
    e = c[top + 1:] - c[top - 1::-1][:top]
    f = np.trim_zeros(e @ _chebyshev_u_matrix(e.size), "f")
    ts = [0.0, math.pi]
    if f.size > 1:
        for r in np.roots(f):
            if abs(r.imag) <= 1e-7 and -1.0 - 1e-9 <= r.real <= 1.0 + 1e-9:
                ts.append(_polish_phase(a, b, math.acos(min(max(r.real, -1.0), 1.0))))
    zi = np.exp(1j * np.array(ts))
    with np.errstate(divide="ignore", invalid="ignore"):
        k = -polyval_zi(a, zi) / polyval_zi(b, zi)
    ok = np.isfinite(k) & (k.real > 0.0) & (np.abs(k.imag) <= 1e-6 * np.abs(k))
    return np.unique(k.real[ok])


def _polish_phase(a: np.ndarray, b: np.ndarray, t: float) -> float:
    """Refine a root ``t`` of ``Im(A conj(B))`` at ``z^-1 = e^(jt)`` by secant steps on the
    polynomials themselves (the power-basis series in ``cos t`` loses digits at high order)."""
    ar, br = a[::-1].tolist(), b[::-1].tolist()  # Horner on Python complex: small, fast

    def horner(p: list[float], zi: complex) -> complex:
        out = 0j
        for c in p:
            out = out * zi + c
        return out

    def g(x: float) -> float:
        zi = complex(math.cos(x), math.sin(x))
        av, bv = horner(ar, zi), horner(br, zi)
        m = abs(av) * abs(bv)
        return (av * bv.conjugate()).imag / m if m > 0.0 else 0.0

    x0, x1 = t, t + 1e-7 * max(abs(t), 1e-3)
    g0, g1 = g(x0), g(x1)
    for _ in range(6):
        if g1 == g0:
            break
        x0, x1, g0 = x1, x1 - g1 * (x1 - x0) / (g1 - g0), g1
        g1 = g(x1)
        if g1 == 0.0 or abs(x1 - x0) <= 1e-15 * max(abs(x1), 1.0):
            break
    # keep the polished root only if it is a better one (a secant step can wander off)
    return x1 if math.isfinite(x1) and abs(g(x1)) <= abs(g(t)) else t

