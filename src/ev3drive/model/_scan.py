"""Compiled scan of the proportional loop's peak command over many gains (feasible-Kc search).

:func:`ev3drive.design.proportional.saturation_limit_kc` needs the first gain on a scan at
which ``max |u|`` reaches the limit. Filtering the reference once per gain costs about 60
filter runs per box point; this kernel runs the P loop's difference equation for the gains in
order and stops each run as soon as the limit is reached, and the scan at the first gain that
reaches it. It only brackets: the caller confirms the bracket with the exact filter and
refines it there, so the result does not depend on this kernel's rounding.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["first_saturating"]


@njit(cache=True, error_model="numpy")
def first_saturating(b: np.ndarray, a: np.ndarray, delay: int, kcs: np.ndarray,
                     ref: np.ndarray, limit: float) -> int:  # pragma: no cover - compiled
    """Index of the first gain in ``kcs`` whose applied command reaches ``limit``; -1 if none.

    The loop is ``A y = B v``, ``u[k] = Kc (r[k] - y[k])``, ``v[k] = u[k - delay]`` from rest
    (``b[0] = 0``); only commands applied within the run count, as in
    :meth:`ev3drive.model.loop.SampledLoop.respond`. A non-finite command counts as reaching
    the limit.
    """
    n = ref.size
    nb, na = b.size, a.size
    y = np.zeros(n)
    v = np.zeros(n)
    for j in range(kcs.size):
        kc = kcs[j]
        y[:] = 0.0
        v[:] = 0.0
        for k in range(n):
            acc = 0.0
            for i in range(1, min(nb, k + 1)):
                acc += b[i] * v[k - i]
            for i in range(1, min(na, k + 1)):
                acc -= a[i] * y[k - i]
            y[k] = acc / a[0]
            if k + delay < n:
                u = kc * (ref[k] - y[k])
                if not abs(u) < limit:  # also catches nan
                    return j
                v[k + delay] = u
    return -1
