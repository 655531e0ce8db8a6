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

from ev3drive import _jitcache  # noqa: F401  (the cache folder, before anything compiles)

__all__ = ["first_saturating"]


#: Gains run side by side (one SIMD vector of doubles): the recursion of one gain is a chain of
#: dependent multiply-adds, so several independent gains fill the pipeline.
LANES = 4


@njit(cache=True, error_model="numpy")
def first_saturating(b: np.ndarray, a: np.ndarray, delay: int, kcs: np.ndarray,
                     ref: np.ndarray, limit: float) -> int:  # pragma: no cover - compiled
    """Index of the first gain in ``kcs`` whose applied command reaches ``limit``; -1 if none.

    The loop is ``A y = B v``, ``u[k] = Kc (r[k] - y[k])``, ``v[k] = u[k - delay]`` from rest
    (``b[0] = 0``); only commands applied within the run count, as in
    :meth:`ev3drive.model.sampled_loop.SampledLoop.respond`. A non-finite command counts as reaching
    the limit. The gains run :data:`LANES` at a time, each with the arithmetic it has alone
    (same order of operations), so the index is that of a scan one gain after another.
    """
    n = ref.size
    nb, na = b.size, a.size
    y = np.zeros((n, LANES))
    v = np.zeros((n, LANES))
    kc = np.zeros(LANES)
    acc = np.zeros(LANES)
    hit = np.zeros(LANES, dtype=np.bool_)
    for j0 in range(0, kcs.size, LANES):
        m = min(LANES, kcs.size - j0)
        for lane in range(LANES):
            kc[lane] = kcs[j0 + lane] if lane < m else 0.0
            hit[lane] = False
        y[:, :] = 0.0
        v[:, :] = 0.0
        for k in range(n):
            acc[:] = 0.0
            for i in range(1, min(nb, k + 1)):
                bi = b[i]
                for lane in range(LANES):
                    acc[lane] += bi * v[k - i, lane]
            for i in range(1, min(na, k + 1)):
                ai = a[i]
                for lane in range(LANES):
                    acc[lane] -= ai * y[k - i, lane]
            for lane in range(LANES):
                y[k, lane] = acc[lane] / a[0]
            if k + delay < n:
                r = ref[k]
                for lane in range(LANES):
                    u = kc[lane] * (r - y[k, lane])
                    if not abs(u) < limit:  # also catches nan
                        hit[lane] = True
                    v[k + delay, lane] = u
                if hit[0]:  # the block's first gain: every earlier gain ran to the end
                    return j0
        for lane in range(m):
            if hit[lane]:
                return j0 + lane
    return -1
