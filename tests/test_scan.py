"""The compiled saturation scan (ev3drive.model._scan.first_saturating) against a plain
one-gain-after-another scan of the same recursion, written again here in Python.

The kernel runs several gains side by side (:data:`LANES`); the index it returns must be the one
the sequential scan returns, including gains that saturate late, never, or at once, partial last
blocks and non-finite commands.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ev3drive.model._scan import LANES, first_saturating
from ev3drive.model.reference import triangle_reference
from ev3drive.model.sampled_loop import SampledLoop


def _sequential(b: np.ndarray, a: np.ndarray, delay: int, kcs: np.ndarray, ref: np.ndarray,
                limit: float) -> int:
    n = ref.size
    for j, kc in enumerate(kcs):
        y = np.zeros(n)
        v = np.zeros(n)
        for k in range(n):
            acc = 0.0
            for i in range(1, min(b.size, k + 1)):
                acc += b[i] * v[k - i]
            for i in range(1, min(a.size, k + 1)):
                acc -= a[i] * y[k - i]
            y[k] = acc / a[0]
            if k + delay < n:
                u = kc * (ref[k] - y[k])
                if not abs(u) < limit:
                    return j
                v[k + delay] = u
    return -1


@settings(max_examples=40, deadline=None)
@given(km=st.floats(2.0, 15.0), tm=st.floats(0.02, 0.3), delay=st.integers(0, 2),
       kmax=st.floats(0.5, 80.0), n_gains=st.integers(1, 3 * LANES + 1),
       limit=st.floats(10.0, 200.0), speed=st.floats(50.0, 600.0))
def test_lanes_give_the_index_of_the_sequential_scan(km: float, tm: float, delay: int,
                                                     kmax: float, n_gains: int, limit: float,
                                                     speed: float) -> None:
    b, a = SampledLoop.proportional(1.0, km, tm, 0.01, delay).plant_z
    ref = triangle_reference(0.01, speed, 1.0, 1)[1][:150]  # short: the reference is Python
    kcs = np.geomspace(kmax * 1e-3, kmax, n_gains)
    b, a = np.ascontiguousarray(b, dtype=float), np.ascontiguousarray(a, dtype=float)
    assert first_saturating(b, a, delay, kcs, ref, limit) == _sequential(b, a, delay, kcs, ref,
                                                                        limit)


def test_a_gain_with_a_non_finite_command_counts_as_saturating() -> None:
    b, a = SampledLoop.proportional(1.0, 7.0, 0.1, 0.005, 0).plant_z
    b, a = np.ascontiguousarray(b, dtype=float), np.ascontiguousarray(a, dtype=float)
    ref = triangle_reference(0.005, 210.0, 1 / 6, 1)[1][:200]
    kcs = np.array([1e-3, 2e-3, math.nan, 1e-3, 1e-3])
    assert first_saturating(b, a, 0, kcs, ref, 100.0) == 2
    assert first_saturating(b, a, 0, kcs[:2], ref, 100.0) == -1
