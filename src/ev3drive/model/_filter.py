"""``scipy.signal.lfilter`` for 1-D float64 data, without importing ``scipy.signal``.

Importing ``scipy.signal`` costs 0.4-0.8 s (its array-API wrappers parse hundreds of docstrings
at import), more than every other import a ``design`` or ``verify`` command makes, and the
library needs only ``lfilter`` from it. :func:`lfilter` calls what ``scipy.signal.lfilter``
calls for such data: the compiled ``scipy.signal._sigtools._linear_filter`` (loaded by itself,
:func:`ev3drive._scipy_ext.load_extension_alone`, 0.4 ms), after the same checks, and
``np.convolve`` for a FIR filter, as scipy's Python wrapper does; so every output is scipy's
(``tests/test_filter.py`` compares them on random filters and signals, unstable ones
included). Should that module be missing or answer wrongly on a known filter when loaded (a
scipy that renamed it), the public ``scipy.signal.lfilter`` is used: slower to import, not
different. Before, this was a numba kernel of scipy's algorithm; calling scipy's own code
keeps numba out of a process that needs nothing else of it (``identify --log``).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import numpy as np

__all__ = ["lfilter"]

_NAME = "scipy.signal._sigtools"


@cache
def _iir() -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """scipy's compiled IIR filter ``f(b, a, x)`` along the last axis."""
    from ev3drive._scipy_ext import load_extension_alone

    module = load_extension_alone(_NAME)
    fn = getattr(module, "_linear_filter", None)
    if fn is not None:
        try:  # y[k] = x[k] + 0.5 y[k-1] from rest: 1, 0.5, 0.25; and 1/a[0] applied
            ok = np.array_equal(fn(np.array([2.0]), np.array([2.0, -1.0]),
                                   np.array([1.0, 0.0, 0.0]), -1), [1.0, 0.5, 0.25])
        except Exception:  # noqa: BLE001 - any failure: the public function instead
            ok = False
        if ok:
            return lambda b, a, x: fn(b, a, x, -1)
    from scipy import signal

    return signal.lfilter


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
    if not x.size:
        return np.empty(0)
    with np.errstate(all="ignore"):  # an unstable filter overflows silently, as scipy's does
        return np.asarray(_iir()(b, a, x), dtype=float)
