"""The step-by-step response of G(s) = Km / (s (Tm s + 1)) for logs with jittery time stamps.

Compiled (numba) and kept apart from :mod:`ev3drive.ident.response`, which imports it only for
such a log: a uniformly sampled one is filtered (:func:`ev3drive.model._filter.lfilter`), and
a command that fits one then never imports numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ev3drive import _jitcache  # noqa: F401  (the cache folder, before anything compiles)
from ev3drive.model.motor import zoh_terms

__all__ = ["events_kernel"]

_zoh_terms = njit(cache=True)(zoh_terms)  # the one ZOH formula, compiled for the kernel


@njit(cache=True)  # the step-by-step kernel for logs with jittery time stamps
def events_kernel(t: np.ndarray, u: np.ndarray, km: float, tm: float, delay: float,
                  theta0: float, w0: float, out: np.ndarray) -> None:  # pragma: no cover
    k_n = t.size
    th = theta0
    w = w0
    out[0] = th
    tc = t[0]
    j = -1
    while j + 1 < k_n and t[j + 1] + delay <= tc:
        j += 1
    for k in range(1, k_n):
        tend = t[k]
        while True:
            nxt = t[j + 1] + delay if j + 1 < k_n else np.inf
            seg = min(nxt, tend)
            h = seg - tc
            if h > 0.0:
                uj = u[j] if j >= 0 else 0.0
                e1, g = _zoh_terms(h, tm)  # g = h - tm e1 without cancellation
                th = th + tm * e1 * w + km * uj * g
                w = (1.0 - e1) * w + km * e1 * uj
                tc = seg
            if nxt <= tend:
                j += 1
            else:
                break
        out[k] = th
