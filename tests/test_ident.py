"""Tests of the identification core: exact ZOH model, fits, intervals, shared pair, by hand.

Provenance of the numbers:
* synthetic data come from the exact model itself (``simulate_model``), rounded to whole degrees
  like the EV3 encoder, with seeded Gaussian noise; recovery within 1 % is the issue's check;
* calibration bands (Km in [6.5, 7.5], Tm in [0.08, 0.12], left/right Km 2-8 % apart) are the
  foundation issue's for the default robot at +/-30 %, 1/6 Hz; reference.md section 2 reports
  right 7.18/0.095, left 6.82/0.096 for the same robot sketch.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ev3drive.errors import ParameterError
from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import (
    SHARED_CRITERION,
    compare_by_hand,
    fit_shared,
    fit_wheel,
    identify,
    minimax_km,
)
from ev3drive.ident.response import fit_percent, simulate_model
from ev3drive.model.motor import zoh_coefficients


def square(t: np.ndarray, vm: float = 30.0, f: float = 1 / 6, start: float = 0.0) -> np.ndarray:
    """The lab's test signal: +Vm for the first half period, -Vm for the second."""
    tau = t - start
    u = np.where((tau * f) % 1.0 < 0.5, vm, -vm).astype(float)
    u[tau < 0] = 0.0
    return u


def synthetic(km: float, tm: float, ts: float, seed: int, *, sd: float = 0.5,
              dur: float = 10.0, f: float = 1 / 6, delay: float = 0.0, offset: float = 0.0,
              start: float = 0.0, wheels: int = 1) -> IdentData:
    """Exact-model angle + 1-degree quantisation + seeded noise."""
    t = np.arange(round(dur / ts) + 1) * ts
    u = square(t, f=f, start=start)
    rng = np.random.default_rng(seed)
    ys = [np.round(simulate_model(t, u, km * (1 + 0.05 * i), tm, delay_s=delay,
                                  theta0_deg=offset) + rng.normal(0, sd, t.size))
          for i in range(wheels)]
    return IdentData(t, u, np.column_stack(ys))


# --- the model --------------------------------------------------------------------------------


@pytest.mark.parametrize("km,tm,ts", [(7.0, 0.1, 0.005), (3.0, 0.03, 0.02), (14.7, 0.028, 0.001)])
def test_zoh_coefficients_equal_control_c2d(km: float, tm: float, ts: float) -> None:
    b, a = zoh_coefficients(km, tm, ts)
    g = control.c2d(control.tf([km], [tm, 1, 0]), ts, "zoh")
    num, den = np.asarray(g.num[0][0]), np.asarray(g.den[0][0])
    np.testing.assert_allclose(a, den / den[0], rtol=1e-12)
    np.testing.assert_allclose(np.trim_zeros(b[1:], "b"), num / den[0], rtol=1e-10)
    assert b[0] == 0.0  # strictly proper: theta(t_k) does not depend on u_k


def test_model_agrees_with_scipy_lsim() -> None:
    # an independent implementation: the continuous-time G(s) driven by a held input
    from scipy import signal

    t = np.arange(2001) * 0.005
    u = square(t)
    _, y_ref, _ = signal.lsim(signal.lti([7.0], [0.1, 1.0, 0.0]), u, t, interp=False)
    np.testing.assert_allclose(simulate_model(t, u, 7.0, 0.1), y_ref, atol=1e-6)


def test_integer_delay_is_a_shift_and_fractional_delay_is_exact() -> None:
    ts = 0.005
    t = np.arange(2001) * ts
    u = square(t)
    y0 = simulate_model(t, u, 7.0, 0.1)
    y3 = simulate_model(t, u, 7.0, 0.1, delay_s=3 * ts)
    np.testing.assert_allclose(y3[3:], y0[:-3], atol=1e-9)
    # a fractional delay: compare with a 10x finer grid, delayed by a whole number of fine steps
    tf = np.arange(20001) * ts / 10
    uf = np.repeat(u, 10)[:tf.size]
    yf = simulate_model(tf, uf, 7.0, 0.1, delay_s=0.0137)  # 27.4 fine steps: still fractional
    yc = simulate_model(t, u, 7.0, 0.1, delay_s=0.0137)
    np.testing.assert_allclose(yc, yf[::10], atol=1e-8)


def test_jittery_time_stamps_are_simulated_exactly() -> None:
    # samples at a random subset of a fine 1 ms grid: the command is held between samples
    rng = np.random.default_rng(3)
    fine = np.arange(12001) * 1e-3
    keep = np.sort(np.concatenate([[0], rng.choice(np.arange(1, 12001), 1400, replace=False)]))
    t = fine[keep]
    u = square(t)
    uf = u[np.searchsorted(t, fine, side="right") - 1]  # the held command on the fine grid
    y_fine = simulate_model(fine, uf, 7.0, 0.1, delay_s=0.0123)
    y = simulate_model(t, u, 7.0, 0.1, delay_s=0.0123)
    np.testing.assert_allclose(y, y_fine[keep], atol=1e-8)


def test_fit_percent_is_matlab_compare() -> None:
    y = np.array([0.0, 1.0, 3.0, 2.0])
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full(4, y.mean())) == pytest.approx(0.0, abs=1e-12)
    yhat = np.array([0.0, 1.0, 2.0, 2.0])
    assert fit_percent(y, yhat) == pytest.approx(100 * (1 - 1.0 / np.linalg.norm(y - 1.5)))


# --- fitting ----------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None, derandomize=True)
@given(km=st.floats(3.0, 15.0), tm=st.floats(0.03, 0.3),
       ts=st.sampled_from([0.002, 0.005, 0.008, 0.01, 0.02]), sd=st.floats(0.1, 0.5),
       seed=st.integers(0, 2**31 - 1))
def test_fit_recovers_km_tm_within_1_percent(km: float, tm: float, ts: float, sd: float,
                                             seed: int) -> None:
    w = fit_wheel(synthetic(km, tm, ts, seed, sd=sd), fit_delay=False)
    assert abs(w.km / km - 1) < 0.01
    assert abs(w.tm_s / tm - 1) < 0.01
    # The reported standard errors are honest: the truth lies within 4 of them (a 99.99 %
    # interval; the 95 % intervals' coverage frequency is checked in the next test).
    assert abs(w.km - km) <= 4 * w.km_se
    assert abs(w.tm_s - tm) <= 4 * w.tm_se_s
    assert w.km_ci95[0] < w.km < w.km_ci95[1]


def test_95_percent_intervals_cover_the_truth_95_percent_of_the_time() -> None:
    # 200 seeded data sets: binomial sd of the coverage is 1.5 %, so [0.90, 0.99] is +/-3 sd
    n, hits = 200, np.zeros(2)
    for seed in range(n):
        w = fit_wheel(synthetic(7.0, 0.1, 0.005, seed, sd=0.5), fit_delay=False)
        hits += [w.km_ci95[0] <= 7.0 <= w.km_ci95[1], w.tm_ci95_s[0] <= 0.1 <= w.tm_ci95_s[1]]
    cover = hits / n
    assert np.all(cover >= 0.90) and np.all(cover <= 0.99), cover


def test_offset_start_delay_and_latency_are_handled() -> None:
    # encoder starts at 1234.5 deg, the test starts 0.8 s into the log, and the motor responds
    # 13 ms (2.6 samples) after the command
    d = synthetic(6.5, 0.09, 0.005, 11, offset=1234.5, start=0.8, delay=0.013, dur=11.0)
    w = fit_wheel(d, fit_delay=True)
    assert abs(w.km / 6.5 - 1) < 0.01 and abs(w.tm_s / 0.09 - 1) < 0.01
    assert w.delay_s == pytest.approx(0.013, abs=1e-3)
    assert w.delay_ci95_s[0] <= 0.013 <= w.delay_ci95_s[1]
    assert w.offset_deg == pytest.approx(1234.5, abs=0.5)
    # without the delay the fit is biased: Tm absorbs the latency
    w0 = fit_wheel(d, fit_delay=False)
    assert w0.tm_s > 0.09 * 1.05


def test_log_starting_in_motion_needs_initial_speed() -> None:
    ts = 0.005
    t = np.arange(2001) * ts
    u = square(t)
    y = np.round(simulate_model(t, u, 7.0, 0.1, speed0_deg_s=-150.0, theta0_deg=40.0))
    d = IdentData(t, u, y)
    w = fit_wheel(d, fit_speed0=True, fit_delay=False)
    assert abs(w.km / 7 - 1) < 0.01 and abs(w.tm_s / 0.1 - 1) < 0.01
    assert w.speed0_deg_s == pytest.approx(-150.0, rel=0.05)
    assert fit_wheel(d, fit_delay=False).fit_pct < w.fit_pct


def test_jittery_log_is_fitted_on_its_own_time_stamps() -> None:
    # a Python loop on the brick: about 8 ms per sample with +/-2 ms jitter
    rng = np.random.default_rng(5)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.006, 0.010, 1500))])
    u = square(t)
    y = np.round(simulate_model(t, u, 7.2, 0.095) + rng.normal(0, 0.3, t.size))
    d = IdentData(t, u, y)
    assert not d.uniform
    w = fit_wheel(d, fit_delay=False)
    assert abs(w.km / 7.2 - 1) < 0.01 and abs(w.tm_s / 0.095 - 1) < 0.01


# --- the shared pair --------------------------------------------------------------------------


def test_minimax_km_matches_brute_force() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = []
        for _ in range(rng.integers(2, 4)):
            a = rng.uniform(0.5, 2)
            k0 = rng.uniform(3, 9)
            c0 = rng.uniform(0, 0.2)
            q.append((a, a * k0, a * k0 * k0 + c0))
        k, v = minimax_km(q)
        grid = np.linspace(0.01, 12, 120001)
        vals = np.max([a * grid ** 2 - 2 * b * grid + c for a, b, c in q], axis=0)
        assert v <= vals.min() + 1e-9
        assert v == pytest.approx(max(a * k * k - 2 * b * k + c for a, b, c in q))


def test_shared_pair_is_minimax_and_between_the_wheels() -> None:
    d = synthetic(7.0, 0.1, 0.005, 2, wheels=2)  # right wheel 5 % stronger
    res = identify(d, fit_delay=False)
    sh = res.shared
    assert sh is not None and sh.criterion == SHARED_CRITERION
    kl, kr = res.wheels[0].km, res.wheels[1].km
    assert kl < sh.km < kr
    # both wheels fit equally well at the minimax point (it lies on the crossing)
    assert sh.fit_pct[0] == pytest.approx(sh.fit_pct[1], abs=1e-6)
    # no pair on a grid around it does better for the worse wheel
    worst = []
    for k in np.linspace(kl, kr, 21):
        for tm in np.linspace(0.09, 0.11, 21):
            c = compare_by_hand(d, k, tm)
            worst.append(min(c.fit_pct))
    assert sh.worst_fit_pct >= max(worst) - 0.05  # compare_by_hand() starts from y[0], not fitted


def test_fit_shared_with_one_wheel_per_fit() -> None:
    d = synthetic(7.0, 0.1, 0.005, 4, wheels=2)
    fits = [fit_wheel(d, i, fit_delay=False) for i in range(2)]
    sh = fit_shared(d, fits)
    assert sh.model_angle_deg.shape == d.angle_deg.shape


def test_one_wheel_log_has_no_shared_pair() -> None:
    res = identify(synthetic(7.0, 0.1, 0.005, 1))
    assert res.shared is None and res.to_dict()["shared"] is None
    assert res.wheel("motor").km == pytest.approx(7.0, rel=0.01)
    with pytest.raises(ParameterError, match="wheel"):
        res.wheel("left")


# --- by hand ----------------------------------------------------------------------------------


def test_compare_by_hand_is_best_at_the_truth() -> None:
    d = synthetic(7.0, 0.1, 0.005, 9, wheels=2, sd=0.0)
    right = compare_by_hand(d, 7.0, 0.1)
    wrong = compare_by_hand(d, 8.0, 0.2)
    assert right.fit_pct[0] > 99.5
    assert all(w < r - 5 for w, r in zip(wrong.fit_pct, right.fit_pct, strict=True))
    np.testing.assert_allclose(right.model_angle_deg + right.residual_deg, d.angle_deg)
    assert right.to_dict()["worst_fit_pct"] == min(right.fit_pct)
    with pytest.raises(ParameterError, match="tm_s"):
        compare_by_hand(d, 7.0, -0.1)


# --- the default simulated robot --------------------------------------------------------------


def test_default_robot_at_30_percent_falls_in_the_calibration_bands() -> None:
    from ev3drive.model.params import LabParams
    from ev3drive.sim.config import SimConfig
    from ev3drive.sim.run import simulate

    cfg = SimConfig(mode="identify", lab=LabParams(vm_pct=30, sq_wave_freq_hz=1 / 6),
                    duration_s=10.0)
    res = identify(IdentData.from_sim(simulate(cfg)))
    for w in res.wheels:
        assert 6.5 <= w.km <= 7.5, w
        assert 0.08 <= w.tm_s <= 0.12, w
        assert w.fit_pct > 95
    kl, kr = res.wheel("left").km, res.wheel("right").km
    spread = abs(kr - kl) / min(kl, kr)
    assert 0.02 <= spread <= 0.08
    assert res.shared is not None and 6.5 <= res.shared.km <= 7.5
    # by hand with the lab's starting guess Km = 7, Tm = 0.1 the fit is good but not the best
    c = compare_by_hand(IdentData.from_sim(simulate(cfg)), 7.0, 0.1)
    assert all(90 < f < w.fit_pct for f, w in zip(c.fit_pct, res.wheels, strict=True))
    assert math.isfinite(res.wheels[0].km_se) and res.wheels[0].km_se > 0
