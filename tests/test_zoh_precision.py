"""The ZOH of G(s) = Km/(s(Tm s+1)) stays exact for a huge Tm (``--tm 1e308`` gave a
green-block angle that followed a pure integrator, because ``Ts - Tm (1 - exp(-Ts/Tm))``
cancelled)."""

from __future__ import annotations

import math

import mpmath
import pytest

from ev3drive.model.motor import zoh_coefficients, zoh_terms
from ev3drive.model.params import LabParams
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate


def _exact_b(km: float, tm: float, ts: float) -> tuple[mpmath.mpf, mpmath.mpf]:
    # 700 digits: at Tm = 1e308 the two terms of b1 agree to 311 digits before they differ
    with mpmath.workdps(700):
        km_, tm_, ts_ = (mpmath.mpf(v) for v in (km, tm, ts))
        a = mpmath.exp(-ts_ / tm_)
        return km_ * (ts_ - tm_ * (1 - a)), km_ * (tm_ * (1 - a) - a * ts_)


@pytest.mark.parametrize("tm", [0.095, 0.4, 1e3, 1e12, 1e100, 1e300])
def test_zoh_numerator_matches_700_digit_arithmetic(tm: float) -> None:
    b, a = zoh_coefficients(7.0, tm, 0.005)
    b1, b2 = _exact_b(7.0, tm, 0.005)
    assert float(abs((b[1] - b1) / b1)) < 1e-15
    assert float(abs((b[2] - b2) / b2)) < 1e-15
    assert a[0] == 1.0 and a[2] == math.exp(-0.005 / tm)


def test_zoh_numerator_at_tm_1e308_is_the_subnormal_tau_squared_over_2_tm() -> None:
    # the true b1 = b2 = Km Ts^2 / (2 Tm) = 8.75e-313 is subnormal: ~11 digits survive
    b, _ = zoh_coefficients(7.0, 1e308, 0.005)
    b1, b2 = _exact_b(7.0, 1e308, 0.005)
    assert float(abs((b[1] - b1) / b1)) < 1e-10
    assert float(abs((b[2] - b2) / b2)) < 1e-10


@pytest.mark.parametrize("x", [0.0, 1e-300, 1e-9, 0.1, 0.4999, 0.5, 2.0, 50.0])
def test_zoh_terms_on_both_sides_of_the_series_switch(x: float) -> None:
    e1, g = zoh_terms(x, 1.0)
    with mpmath.workdps(60):
        xe = mpmath.mpf(x)
        e1_exact = -mpmath.expm1(-xe)
        g_exact = xe - e1_exact
    assert e1 == pytest.approx(float(e1_exact), rel=2e-16, abs=0.0)
    assert g == pytest.approx(float(g_exact), rel=4e-16, abs=0.0)


@pytest.mark.parametrize("tm", [1e6, 1e12, 1e308])
def test_simulated_green_block_follows_km_u_t2_over_2tm(tm: float) -> None:
    # 2 s of the +30 % half of the square wave: theta = Km u (t - Tm (1 - e^(-t/Tm)))
    r = simulate(SimConfig(lab=LabParams(km=7.0, tm_s=tm), duration_s=2.0))
    with mpmath.workdps(700):
        t, tm_ = mpmath.mpf(2), mpmath.mpf(tm)
        want = float(7 * 30 * (t - tm_ * (1 - mpmath.exp(-t / tm_))))
    got = r.model_angle_deg[-1]
    assert got[0] == got[1]
    assert got[0] == pytest.approx(want, rel=1e-9)
