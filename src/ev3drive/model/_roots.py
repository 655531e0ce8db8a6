"""``scipy.optimize.brentq`` without importing the package ``scipy.optimize``.

The design's searches (the saturation limit, the recommendation, the margins' crossovers) need
Brent's root finder, and importing ``scipy.optimize`` costs 0.15-0.2 s of every ``ev3drive
design`` (its ``__init__`` loads the whole package: linear programming, the minimisers, and
``scipy.linalg``). :func:`brentq` calls scipy's own compiled Brent, the C function that
``scipy.optimize.brentq`` calls (``scipy.optimize._zeros._brentq``), after the same argument
checks and with the same test for a NaN function value, so the roots are scipy's to the bit
(``tests/test_roots.py``). The extension module is loaded by itself under its own name
(:func:`ev3drive._scipy_ext.load_extension_alone`); a later ``import scipy.optimize`` finds it
loaded and uses it.

That function is not scipy's public API: the module checks it on a known root when it loads it,
and uses ``scipy.optimize.brentq`` itself if anything about it differs, or if
``scipy.optimize`` is already imported.
"""

from __future__ import annotations

import functools
import operator
import sys
from collections.abc import Callable

import numpy as np

from ev3drive._scipy_ext import load_extension_alone

__all__ = ["brentq"]

#: scipy.optimize.brentq's defaults.
XTOL = 2e-12
RTOL = 4 * float(np.finfo(float).eps)
MAXITER = 100
_NAME = "scipy.optimize._zeros"


def _load() -> Callable[..., float] | None:
    module = load_extension_alone(_NAME)
    return None if module is None else getattr(module, "_brentq", None)


@functools.cache
def _compiled() -> Callable[..., float] | None:
    """scipy's compiled Brent if it loads alone and answers a known root, else None."""
    if "scipy.optimize" in sys.modules:
        return None  # loaded anyway: its own brentq
    try:
        solve = _load()
        if solve is None:
            return None
        # the call scipy.optimize.brentq makes (scipy 1.17.1 here; older ones are not assumed:
        # this check decides)
        root = solve(lambda x: x * x - 2.0, 0.0, 2.0, XTOL, RTOL, MAXITER, (), False, True)
    except Exception:  # noqa: BLE001 - anything unexpected: the package's own brentq
        return None
    return solve if abs(root - 2.0 ** 0.5) < 1e-11 else None


def brentq(f: Callable[[float], float], a: float, b: float, *, xtol: float = XTOL,
           rtol: float = RTOL, maxiter: int = MAXITER) -> float:
    """A root of ``f`` in ``[a, b]``: ``scipy.optimize.brentq(f, a, b, xtol=, rtol=, maxiter=)``.

    Parameters
    ----------
    f : callable
        A continuous function of one float with ``f(a)`` and ``f(b)`` of opposite signs.
    a, b : float
        The bracket.
    xtol, rtol : float
        scipy's tolerances (``xtol > 0``, ``rtol >= 4 eps``).
    maxiter : int
        Iterations before scipy's ``RuntimeError``.

    Returns
    -------
    float
        scipy's root, to the bit.

    Raises
    ------
    ValueError
        As scipy: a bracket without a sign change, tolerances too small, or a NaN value of
        ``f`` (the message names ``x``).
    RuntimeError
        As scipy: no convergence in ``maxiter`` iterations.
    """
    solve = _compiled()
    if solve is None:
        from scipy.optimize import brentq as full

        return float(full(f, a, b, xtol=xtol, rtol=rtol, maxiter=maxiter))
    maxiter = operator.index(maxiter)
    if xtol <= 0:
        raise ValueError(f"xtol too small ({xtol:g} <= 0)")
    if rtol < RTOL:
        raise ValueError(f"rtol too small ({rtol:g} < {RTOL:g})")

    def checked(x: float) -> float:
        fx = f(x)
        if np.isnan(fx):
            raise ValueError(f"The function value at x={x} is NaN; solver cannot continue.")
        return fx

    return float(solve(checked, a, b, xtol, rtol, maxiter, (), False, True))
