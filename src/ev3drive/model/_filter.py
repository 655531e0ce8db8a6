"""A compiled ``scipy.signal.lfilter`` for 1-D float64 data, bit for bit the same.

Importing ``scipy.signal`` costs 0.4-0.8 s (its array-API wrappers parse hundreds of docstrings
at import), more than every other import a ``design`` or ``verify`` command makes, and the
library needs only ``lfilter`` from it. This is scipy's own algorithm (``lfilter.c.src``:
coefficients divided by ``a[0]`` once, both padded to one length, the transposed direct form
II with each delay updated as ``(z[i+1] + b[i] x) - a[i] y``; a FIR filter by
``np.convolve``, as scipy's Python wrapper does), compiled without fast-math licences, so
every output equals scipy's exactly (``tests/test_filter.py`` compares them on random filters
and signals, unstable ones included).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ev3drive import _jitcache  # noqa: F401  (cache keyed by the compiled sources)

__all__ = ["lfilter"]


@njit(cache=True, error_model="numpy")
def _df2t(b: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:  # pragma: no cover
    n = b.size
    y = np.empty(x.size)
    z = np.zeros(max(n - 1, 1))
    for k in range(x.size):
        xn = x[k]
        if n > 1:
            yn = z[0] + b[0] * xn
            for i in range(n - 2):
                z[i] = z[i + 1] + xn * b[i + 1] - yn * a[i + 1]
            z[n - 2] = xn * b[n - 1] - yn * a[n - 1]
        else:
            yn = xn * b[0]
        y[k] = yn
    return y


def lfilter(b: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Filter ``x`` by ``B(z) / A(z)`` from rest: ``scipy.signal.lfilter(b, a, x)`` for 1-D data.

    Parameters
    ----------
    b, a : array_like
        Numerator and denominator in powers of ``z^-1``; ``a[0] != 0``.
    x : array_like
        The input samples (1-D).

    Returns
    -------
    ndarray
        The output, float64, the shape of ``x``; overflows to ``inf``/``nan`` without a warning
        (an unstable filter), as scipy's does.
    """
    b = np.array(b, dtype=float, ndmin=1)
    a = np.array(a, dtype=float, ndmin=1)
    x = np.ascontiguousarray(x, dtype=float)
    if b.ndim != 1 or a.ndim != 1 or x.ndim != 1 or b.size == 0 or a.size == 0:
        raise ValueError("lfilter takes 1-D b, a and x with at least one coefficient each")
    if a[0] == 0.0:
        raise ValueError("lfilter needs a[0] != 0")
    if a.size == 1:  # a FIR filter: scipy convolves (same order of sums, same bits)
        return np.convolve(b / a[0], x)[:x.size] if x.size else np.empty(0)
    m = max(b.size, a.size)
    bb = np.zeros(m)
    aa = np.zeros(m)
    bb[:b.size] = b
    aa[:a.size] = a
    a0 = aa[0]
    bb /= a0  # scipy normalises once, in place, before filtering
    aa /= a0
    return _df2t(bb, aa, x)
