"""The sampled loop with the EV3's quantisers, compiled: :meth:`SampledLoop.respond_quantised`.

The encoders report whole degrees and the firmware applies a whole-percent duty, so the loop is
not linear and cannot be filtered (:mod:`ev3drive.model._filter`); it runs sample by sample.
Written in Python it cost about 0.1 s of every ``ev3drive design`` (the quantised headroom's
six runs of the triangle and the ramp; ``design_feedback`` on the lab box went from 0.35 s to
0.23 s warm, timed in process). This kernel keeps the Python loop's order of operations
(each sum from zero in index order, then added to or taken from the accumulator) and is
compiled without fast-math licences, so every output is the Python loop's to the bit
(``tests/test_loop.py`` runs both on random loops, unstable ones included).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ev3drive import _jitcache  # noqa: F401  (cache keyed by the compiled sources)
from ev3drive.model.controllers import round_half_away

__all__ = ["quantised_loop"]

_round_half_away = njit(cache=True, error_model="numpy")(round_half_away)


@njit(cache=True, error_model="numpy")
def quantised_loop(b: np.ndarray, a: np.ndarray, n: np.ndarray, d: np.ndarray, ff: np.ndarray,
                   delay: int, r: np.ndarray, resolution: float, feedback: bool,
                   integer_command: bool) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """``(u, y)``: controller output and angle of the loop ``A y = B v``, ``D u = N e + FF r``
    with ``e = r - round(y / res) res`` (``r`` without feedback) and the applied command ``v``
    the output rounded half away from zero, ``delay`` samples later; from rest."""
    nk = r.size
    y = np.zeros(nk)
    u = np.zeros(nk)
    e = np.zeros(nk)
    v = np.zeros(nk)
    for k in range(nk):
        acc = 0.0
        for i in range(1, min(b.size, k + 1)):
            acc += b[i] * v[k - i]
        s = 0.0
        for i in range(1, min(a.size, k + 1)):
            s += a[i] * y[k - i]
        acc -= s
        y[k] = acc / a[0]
        yk = y[k]
        # np.floor, not math.floor: numba types math.floor as an int64, which a diverging
        # angle overflows
        meas = np.floor(yk / resolution + 0.5) * resolution if math.isfinite(yk) else yk
        e[k] = (r[k] - meas) if feedback else r[k]
        acc = 0.0
        for i in range(min(n.size, k + 1)):
            acc += n[i] * e[k - i]
        s = 0.0
        for i in range(min(ff.size, k + 1)):
            s += ff[i] * r[k - i]
        acc += s
        s = 0.0
        for i in range(1, min(d.size, k + 1)):
            s += d[i] * u[k - i]
        acc -= s
        u[k] = acc / d[0]
        if k + delay < nk:
            c = u[k]
            if integer_command and math.isfinite(c):
                c = _round_half_away(c)
            v[k + delay] = c
    return u, y
