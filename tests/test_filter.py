"""ev3drive.model._filter.lfilter (scipy's compiled filter, loaded without scipy.signal)
against scipy.signal.lfilter: bit for bit, and the public function when that module is not
there.

The library filters every sampled-loop response with it, so the feasible-Kc limits, the
design's headroom and the identification's model responses are the numbers scipy would give.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import signal

from ev3drive.model._filter import lfilter
from ev3drive.model.motor import zoh_coefficients
from ev3drive.model.reference import triangle_reference
from ev3drive.model.sampled_loop import SampledLoop

coef = st.floats(-4.0, 4.0, allow_nan=False, allow_infinity=False)


@given(b=st.lists(coef, min_size=1, max_size=6),
       a_tail=st.lists(coef, min_size=0, max_size=5),
       a0=st.floats(0.25, 3.0) | st.floats(-3.0, -0.25),
       x=st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=300))
def test_equals_scipy_bit_for_bit(b, a_tail, a0, x):
    # random filters, most of them unstable: the overflow to inf/nan must match too (x is
    # never empty: scipy's FIR path refuses an empty signal, ours returns one)
    a = [a0, *a_tail]
    with np.errstate(all="ignore"):
        ref = signal.lfilter(b, a, np.asarray(x, dtype=float))
        got = lfilter(b, a, x)
    assert got.dtype == np.float64 and got.shape == ref.shape
    np.testing.assert_array_equal(got, ref)


def test_the_loops_own_filters_equal_scipy():
    # the P loop of the lab (Kc 4, Km 7, Tm 0.1, Ts 5 ms) on the handout's triangle, and the
    # motor's ZOH model with a fractional delay, as the library calls them
    loop = SampledLoop.proportional(4.0, 7.0, 0.1, 0.005)
    _, r = triangle_reference(0.005, 210.0, 1 / 6)
    for num, den in (loop.r_to_u, loop.r_to_y):
        np.testing.assert_array_equal(lfilter(num, den, r), signal.lfilter(num, den, r))
    b, a = zoh_coefficients(7.0, 0.1, 0.005, 0.0123)
    u = np.sign(np.sin(np.linspace(0.0, 12.0, 2401)))
    np.testing.assert_array_equal(lfilter(b, a, u), signal.lfilter(b, a, u))


@pytest.mark.parametrize(("b", "a", "x", "match"), [
    ([], [1.0], [1.0], "at least one coefficient"),
    ([1.0], [0.0, 1.0], [1.0], r"a\[0\] != 0"),
    ([[1.0]], [1.0], [1.0], "1-D"),
])
def test_refuses_what_it_does_not_filter(b, a, x, match):
    with pytest.raises(ValueError, match=match):
        lfilter(b, a, x)


def test_without_scipys_module_the_public_lfilter_is_used(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    import ev3drive._scipy_ext
    from ev3drive.model import _filter

    b, a = zoh_coefficients(7.0, 0.1, 0.005, 0.0)
    x = np.linspace(-1.0, 1.0, 500)
    with monkeypatch.context() as m:
        m.setattr(ev3drive._scipy_ext, "load_extension_alone", lambda name: None)
        _filter._iir.cache_clear()
        try:
            assert _filter._iir() is signal.lfilter
            np.testing.assert_array_equal(lfilter(b, a, x), signal.lfilter(b, a, x))
        finally:
            _filter._iir.cache_clear()
    assert _filter._iir() is not signal.lfilter  # scipy's module again, once it is there
