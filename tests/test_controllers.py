"""Discrete controllers: the lab's Tustin C_OL against python-control, and validation."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ev3drive.errors import ParameterError
from ev3drive.model.controllers import (
    DiscreteController,
    discrete_tf,
    open_loop_inverse,
    proportional,
    tustin_open_loop_coeffs,
)


def _matlab_way(km0, tm0, to, ts):
    # Robot_model_param.m: COL = tf([Tm0 1 0], Km0*[To*To 2*To 1]);
    # COLdisc = c2d(COL, Ts, 'tustin'); [COLnum, COLden] = tfdata(COLdisc, 'v')
    col = control.tf([tm0, 1, 0], km0 * np.array([to * to, 2 * to, 1]))
    d = control.c2d(col, ts, "tustin")
    num, den = d.num[0][0], d.den[0][0]
    return num / den[0], den / den[0]


def test_lab_tustin_coefficients_match_python_control_to_1e_10():
    c = open_loop_inverse(6.95, 0.095, 0.02, 0.005)
    num, den = _matlab_way(6.95, 0.095, 0.02, 0.005)
    np.testing.assert_allclose(c.num, num, rtol=1e-10)
    np.testing.assert_allclose(c.den, den, rtol=1e-10)
    # Hand derivation (c = 2/Ts = 400): num = [Tm0 c^2 + c, -2 Tm0 c^2, Tm0 c^2 - c] / d0,
    # den0 = Km0 (To c + 1)^2 = 6.95 * 81 = 562.95
    d0 = 6.95 * 81.0
    np.testing.assert_allclose(c.num, np.array([15600.0, -30400.0, 14800.0]) / d0, rtol=1e-12)
    np.testing.assert_allclose(c.den, [1.0, -126.0 / 81.0, 49.0 / 81.0], rtol=1e-12)


@given(km0=st.floats(1, 20), tm0=st.floats(0.01, 1), to=st.floats(0.01, 0.2),
       ts=st.floats(0.0005, 0.009))
def test_closed_form_tustin_equals_c2d(km0, tm0, to, ts):
    num, den = tustin_open_loop_coeffs(km0, tm0, to, ts)
    rnum, rden = _matlab_way(km0, tm0, to, ts)
    np.testing.assert_allclose(num, rnum, rtol=1e-9, atol=1e-12 * np.max(np.abs(rnum)))
    np.testing.assert_allclose(den, rden, rtol=1e-9, atol=1e-12)


def test_bad_controllers_are_refused():
    with pytest.raises(ParameterError, match="ts_s"):
        open_loop_inverse(6.95, 0.095, 0.005, 0.005)  # Ts >= To
    with pytest.raises(ParameterError, match="kc"):
        proportional(-1.0)
    with pytest.raises(ParameterError, match="unstable"):
        discrete_tf([1.0], [1.0, -1.5])
    with pytest.raises(ParameterError, match="den"):
        DiscreteController((1.0,), (0.0, 1.0), "reference")
    with pytest.raises(ParameterError, match="input"):
        DiscreteController((1.0,), (1.0,), "voltage")
