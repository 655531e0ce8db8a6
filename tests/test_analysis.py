"""Tests of ev3drive.analysis and ev3drive.openloop against closed forms and python-control."""

from __future__ import annotations

import json
import math
import warnings

import control
import numpy as np
import pytest

from ev3drive.analysis.locus import kc_for_pole, root_locus
from ev3drive.analysis.openloop import (
    ol_step_family,
    relative_sensitivity_latex,
    relative_sensitivity_response,
    relative_sensitivity_tfs,
)
from ev3drive.design.proportional import design_feedback, feasible_kc_interval, peak_vs_kc, ts_study
from ev3drive.errors import ParameterError
from ev3drive.model.feedback import analyze_feedback
from ev3drive.model.params import FeedbackSpecs, ModelRanges
from ev3drive.model.proportional_loop import stability_limit_kc
from ev3drive.model.sampled_loop import SampledLoop

LAB_BOX = ModelRanges(6.95, 0.095, 6.5, 7.5, 0.08, 0.12)
CASES = [(4.0, 7.0, 0.1), (4.0, 6.95, 0.095), (3.47, 6.5, 0.12), (10.0, 7.5, 0.08)]


def _analytic_pm(k: float, tm: float) -> tuple[float, float]:
    """L = K/(s(Tm s+1)): |L(jw)| = 1 at w^2 = (sqrt(1 + 4 K^2 Tm^2) - 1)/(2 Tm^2),
    PM = 180 - 90 - atan(Tm w) deg."""
    w = math.sqrt((math.sqrt(1 + 4 * k * k * tm * tm) - 1) / (2 * tm * tm))
    return w, 90.0 - math.degrees(math.atan(tm * w))


def _analytic_bw(k: float, tm: float) -> float:
    """T = wn^2/(s^2 + 2 z wn s + wn^2), |T| = g = 10^(-3/20) (python-control's -3 dB, not
    1/sqrt 2): with x = (w/wn)^2, (1-x)^2 + 4 z^2 x = 1/g^2, so
    x = 1 - 2z^2 + sqrt((1 - 2z^2)^2 + 1/g^2 - 1) (the textbook formula when g^2 = 1/2)."""
    wn = math.sqrt(k / tm)
    z = 1 / (2 * tm * wn)
    g2 = 10 ** (-3 / 10)
    return wn * math.sqrt(1 - 2 * z * z + math.sqrt((1 - 2 * z * z) ** 2 + 1 / g2 - 1))


@pytest.mark.parametrize(("kc", "km", "tm"), CASES)
def test_continuous_margins_against_closed_forms(kc: float, km: float, tm: float) -> None:
    a = analyze_feedback(kc, km, tm)
    w, pm = _analytic_pm(kc * km, tm)
    assert a.margins.gain_crossover_rad_s == pytest.approx(w, rel=1e-6)
    assert a.margins.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert math.isinf(a.margins.gain_margin)  # phase tends to -180 deg, never crosses
    assert a.margins.bandwidth_rad_s == pytest.approx(_analytic_bw(kc * km, tm), rel=1e-6)
    gm, pm_c, sm, _, wgc, _ = control.stability_margins(kc * control.tf([km], [tm, 1, 0]))
    assert a.margins.phase_margin_deg == pytest.approx(pm_c, rel=1e-12)
    assert a.margins.peak_sensitivity == pytest.approx(1 / sm, rel=1e-12)
    # Closed-loop poles of Tm s^2 + s + Kc Km, damping 1/(2 sqrt(Kc Km Tm)).
    np.testing.assert_allclose(np.sort_complex(a.poles),
                               np.sort_complex(np.roots([tm, 1, kc * km])), rtol=1e-10)
    assert a.damping == pytest.approx(1 / (2 * math.sqrt(kc * km * tm)), rel=1e-12)
    assert a.ramp_error_deg == pytest.approx(210 / (kc * km), rel=1e-15)
    assert a.stable


@pytest.mark.parametrize(("kc", "km", "tm"), CASES)
@pytest.mark.parametrize("delay", [0, 1])
def test_sampled_margins(kc: float, km: float, tm: float, delay: int) -> None:
    a = analyze_feedback(kc, km, tm, 0.005, delay)
    md = a.margins_d
    # The gain margin is the exact (pole-based) stability limit divided by Kc.
    assert md.gain_margin == pytest.approx(stability_limit_kc(km, tm, 0.005, delay) / kc,
                                           rel=1e-5)
    # At the phase crossover the phase of L(e^{jwTs}) is -180 deg.
    z = np.exp(1j * md.phase_crossover_rad_s * 0.005)
    assert np.degrees(np.angle(a.loop_d(z))) == pytest.approx(-180.0, abs=1e-3) or np.degrees(
        np.angle(a.loop_d(z))) == pytest.approx(180.0, abs=1e-3)
    # |L| = 1 at the gain crossover; |T| is 3 dB down at the bandwidth.
    assert abs(a.loop_d(np.exp(1j * md.gain_crossover_rad_s * 0.005))) == pytest.approx(1, rel=1e-6)
    t_bw = abs(a.complementary_d(np.exp(1j * md.bandwidth_rad_s * 0.005)))
    assert t_bw == pytest.approx(10 ** (-3 / 20), rel=1e-6)
    # Sampling costs phase: about w_gc Ts/2 for the ZOH plus w_gc Ts per sample of delay.
    lag = math.degrees(md.gain_crossover_rad_s * 0.005 * (0.5 + delay))
    assert a.margins.phase_margin_deg - md.phase_margin_deg == pytest.approx(lag, rel=0.05)
    assert a.stable_d


def test_unstable_sampled_loop_detected() -> None:
    k = stability_limit_kc(7.0, 0.1, 0.01, 1)
    assert analyze_feedback(0.99 * k, 7.0, 0.1, 0.01, 1).stable_d
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        bad = analyze_feedback(1.01 * k, 7.0, 0.1, 0.01, 1)
    assert not bad.stable_d and bad.margins_d.gain_margin < 1.0
    assert math.isnan(bad.margins_d.bandwidth_rad_s)
    json.dumps(bad.to_dict(), allow_nan=False)


def test_ts_study_margins_shrink_with_ts_and_delay() -> None:
    rows = ts_study(4.0, 6.95, 0.095)
    assert [(r.ts_s, r.delay_samples) for r in rows] == [
        (0.005, 0), (0.005, 1), (0.008, 0), (0.008, 1), (0.01, 0), (0.01, 1)]
    for d in (0, 1):
        sel = [r for r in rows if r.delay_samples == d]
        for a, b in zip(sel, sel[1:], strict=False):
            assert b.margins.gain_margin < a.margins.gain_margin
            assert b.margins.phase_margin_deg < a.margins.phase_margin_deg
            assert b.stability_limit_kc < a.stability_limit_kc
    for r0, r1 in zip(rows[::2], rows[1::2], strict=True):
        assert r1.margins.phase_margin_deg < r0.margins.phase_margin_deg
        assert r1.peak_u_pct > r0.peak_u_pct
    # At 10 ms with one sample of delay Kc = 4 saturates on the nominal plant.
    assert rows[-1].peak_u_pct > 100.0
    json.dumps([r.to_dict() for r in rows], allow_nan=False)


def test_ts_study_with_box_reports_interval_top() -> None:
    rows = ts_study(4.0, 6.95, 0.095, ts_values=(0.005, 0.01), delays=(1,), ranges=LAB_BOX)
    for r in rows:
        iv = feasible_kc_interval(LAB_BOX, FeedbackSpecs(ts_s=r.ts_s, delay_samples=1))
        assert r.kc_max_box == pytest.approx(iv.kc_max, rel=1e-12)
        assert r.kc_max_where == "no saturation, corner (Km_min, Tm_max)"
    assert rows[1].kc_max_box < rows[0].kc_max_box  # slower sampling shrinks the interval


def test_analyze_feedback_emits_no_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = analyze_feedback(4.0, 7.0, 0.1)
        assert a.margins_d.gain_margin > 1


def test_ol_step_family() -> None:
    fam = ol_step_family(6.95, 0.095, 0.02, 0.005, [6.5, 6.95, 7.5], [0.08, 0.12], t_end_s=2.0)
    assert len(fam.cases) == 6
    for c in fam.cases:
        assert c.max_abs_diff < 1e-9  # sympy closed form vs python-control simulation
        assert c.final_value == pytest.approx(c.km / 6.95, rel=1e-15)
        assert c.simulated[-1] == pytest.approx(c.final_value, rel=1e-6)
        # Sampled-data realisation (Tustin controller on the ZOH plant): same final value.
        assert c.sampled[-1] == pytest.approx(c.final_value, rel=1e-6)
        # and close to the continuous response throughout (Ts = To/4: a few % at most).
        cont = np.interp(c.t_sampled_s, fam.t_s, c.closed_form)
        assert np.max(np.abs(c.sampled - cont)) < 0.05
    json.dumps(fam.to_dict(), allow_nan=False)
    with pytest.raises(ParameterError):
        ol_step_family(6.95, 0.095, 0.02, 0.005, [], [0.1])
    with pytest.raises(ParameterError):
        ol_step_family(6.95, 0.095, 0.02, 0.03, [7.0], [0.1])


def test_root_locus_marks_gain_and_region() -> None:
    iv = feasible_kc_interval(LAB_BOX)
    rl = root_locus(6.95, 0.095, 3.47, interval=iv)
    np.testing.assert_allclose(np.sort_complex(rl.poles),
                               np.sort_complex(np.roots([0.095, 1, 3.47 * 6.95])), rtol=1e-10)
    lo, hi = rl.wn_bounds_rad_s
    assert lo == pytest.approx(math.sqrt(iv.kc_min * 6.95 / 0.095))
    assert hi == pytest.approx(math.sqrt(iv.kc_max * 6.95 / 0.095))
    assert lo < abs(rl.poles[0]) < hi  # the chosen gain's poles lie in the annulus
    # Each row of the loci is the pole set for that gain (python-control root_locus_map).
    i = int(np.argmin(np.abs(rl.gains - 3.47)))
    np.testing.assert_allclose(np.sort_complex(rl.loci[i]), np.sort_complex(rl.poles), rtol=1e-9)
    assert np.max(np.abs(rl.loci_d[-1])) > 1.0  # the z-plane locus leaves the unit circle


def test_relative_sensitivity_tfs_ratio_is_s() -> None:
    rs = relative_sensitivity_tfs(6.95, 0.095, 0.02, 4.0)
    s = 1j * np.array([0.3, 3.0, 30.0, 300.0])
    np.testing.assert_allclose(rs.cl_km(s), rs.sensitivity(s) * rs.ol_km(s), rtol=1e-12)
    np.testing.assert_allclose(rs.cl_tm(s), rs.sensitivity(s) * rs.ol_tm(s), rtol=1e-12)
    np.testing.assert_allclose(rs.ol_km(s), 1 / 6.95, rtol=1e-12)
    assert set(rs.latex) == {"ol_Km", "ol_Tm", "cl_Km", "cl_Tm", "ratio"}


def test_peak_vs_kc_corners() -> None:
    kcs = [1.0, 3.0, 3.9, 1e3]
    curves = peak_vs_kc(LAB_BOX, FeedbackSpecs(), kcs)
    assert len(curves) == 4
    worst = curves["corner (Km_min, Tm_max)"]
    assert np.all(np.diff(worst[:3]) > 0) and math.isinf(worst[-1])
    for other in curves.values():
        assert np.all(other[:3] <= worst[:3])


def test_design_feedback_summary() -> None:
    res = design_feedback(LAB_BOX, kc=4.0)
    assert not res.kc_check.ok and res.recommended_check.ok
    assert res.recommended.kc == pytest.approx(res.interval.recommended_kc)
    d = res.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert d["open_loop_controller"]["den_z"][0] == 1.0
    assert d["kc_check"]["worst_peak_where"] == "corner (Km_min, Tm_max)"
    assert "recommendation_rule" in text
    with pytest.raises(ParameterError):
        design_feedback(LAB_BOX, kc=0.0)
    with pytest.raises(ParameterError):
        analyze_feedback(-1.0, 7.0, 0.1)


@pytest.mark.parametrize("kc", [0.5, 3.362, 20.0, 100.0])
def test_kc_for_pole_recovers_the_gain_of_its_own_pole(kc: float) -> None:

    km, tm, ts = 6.95, 0.095, 0.005
    p = SampledLoop.proportional(kc, km, tm, ts).poles
    z = complex(p[np.argmax(p.imag)])  # the upper pole of the complex pair
    assert kc_for_pole(km, tm, ts, z, plane="z") == pytest.approx(kc, rel=1e-6)
    assert kc_for_pole(km, tm, ts, np.log(z) / ts, plane="s") == pytest.approx(kc, rel=1e-6)


def test_kc_for_pole_off_the_locus_and_at_the_range_ends() -> None:
    km, tm, ts = 6.95, 0.095, 0.005
    # a point beside the locus gets the gain of the nearest pole, inside the searched range
    k = kc_for_pole(km, tm, ts, complex(-5, 60), plane="s")
    assert round(k, 3) == 48.921
    assert kc_for_pole(km, tm, ts, complex(5, 0), plane="s") == 0.01  # right of s = 0
    assert kc_for_pole(km, tm, ts, complex(0, 0.9), plane="z", kc_hi=50.0) == 50.0
    with pytest.raises(ParameterError, match="plane"):
        kc_for_pole(km, tm, ts, 0.5, plane="w")
    with pytest.raises(ParameterError, match="point"):
        kc_for_pole(km, tm, ts, complex(math.nan, 0))


def test_relative_sensitivity_response_is_the_tfs_on_the_imaginary_axis() -> None:
    w = np.geomspace(0.1, 600.0, 50)
    rs = relative_sensitivity_response(7.0, 0.1, 0.02, 4.1, w)
    tfs = relative_sensitivity_tfs(7.0, 0.1, 0.02, 4.1)
    for key in ("ol_km", "ol_tm", "cl_km", "cl_tm", "sensitivity"):
        ref = np.asarray(getattr(tfs, key)(1j * w)).ravel()
        assert rs[key].shape == (50,)
        np.testing.assert_allclose(rs[key], ref, rtol=1e-12, err_msg=key)
    # the handout's identity cl = S0 ol holds on the numbers too
    np.testing.assert_allclose(rs["cl_km"], rs["sensitivity"] * rs["ol_km"], rtol=1e-12)
    assert tfs.latex == relative_sensitivity_latex()
    with pytest.raises(ParameterError, match="kc"):
        relative_sensitivity_response(7.0, 0.1, 0.02, 0.0, w)


def test_kc_for_pole_near_a_gain_searches_only_a_factor_around_it() -> None:
    km, tm, ts = 7.0, 0.1, 0.005
    point = complex(-4.6, 46.0)  # 30 1/s above the upper pole at Kc 4, on its branch
    assert kc_for_pole(km, tm, ts, point, plane="s") > 20
    k = kc_for_pole(km, tm, ts, point, plane="s", near_kc=4.0, max_ratio=2.0)
    assert k == pytest.approx(8.0, rel=1e-9)  # the window's edge, towards the point
    assert kc_for_pole(km, tm, ts, point, plane="s", near_kc=0.011) >= 0.01  # clipped range
    with pytest.raises(ParameterError, match="max_ratio"):
        kc_for_pole(km, tm, ts, point, near_kc=4.0, max_ratio=1.0)


# --- the closed-form locus, step characteristics, frequency curves, schedule intervals --------


@pytest.mark.parametrize(("kc", "km", "tm", "ts"), [(4.0, 6.95, 0.095, 0.005),
                                                     (20.0, 7.5, 0.08, 0.02)])
def test_locus_branches_are_the_roots_of_each_gains_characteristic(kc, km, tm, ts) -> None:
    from ev3drive.analysis.locus import locus_branches

    rl = locus_branches(kc, km, tm, ts, n=60)
    loop = SampledLoop.proportional(kc, km, tm, ts)
    b, a = loop.plant_z
    for j in (0, 17, 59):  # each gain's pair, cross-checked against numpy's companion roots
        k = rl.gains[j]
        want_c = np.sort_complex(np.roots([tm, 1.0, k * km]))
        np.testing.assert_allclose(np.sort_complex(rl.continuous[:, j]), want_c, rtol=1e-9,
                                   atol=1e-9)
        want_z = np.sort_complex(np.roots([1.0, a[1] + k * b[1], a[2] + k * b[2]]))
        np.testing.assert_allclose(np.sort_complex(rl.sampled_z[:, j]), want_z, atol=1e-12)
        np.testing.assert_allclose(np.exp(rl.sampled_s[:, j] * ts), rl.sampled_z[:, j],
                                   atol=1e-12)
    # the gain range passes the stability limit (the sampled branches leave the unit circle)
    lim = stability_limit_kc(km, tm, ts)
    assert rl.kc_stability_limit == pytest.approx(lim, rel=1e-9)
    inside = np.abs(rl.sampled_z).max(axis=0) < 1
    assert inside[rl.gains < 0.99 * lim].all() and not inside[rl.gains > 1.01 * lim].any()
    np.testing.assert_allclose(np.sort_complex(rl.poles_sampled_z),
                               np.sort_complex(loop.poles), atol=1e-12)
    xmin, xmax, ymax = rl.extent
    assert xmin <= -1.2 / tm and xmax >= 0.25 / tm and ymax >= 0.5 / tm


def test_step_characteristics_of_a_first_and_a_second_order_response() -> None:
    from ev3drive.analysis.step import step_characteristics

    # first order, tau = 0.1 s: 10-90 % rise tau ln 9, 2 % settling tau ln 50, no overshoot
    t = np.linspace(0.0, 3.0, 30001)
    y = 20.0 * (1 - np.exp(-t / 0.1))
    sc = step_characteristics(np.r_[-0.5, t + 0.5], np.r_[0.0, y], 20.0, start_s=0.5)
    assert not sc.diverged and sc.overshoot_pct == pytest.approx(0.0, abs=1e-9)
    assert sc.rise_s == pytest.approx(0.1 * math.log(9), abs=2e-4)
    assert sc.settling_s == pytest.approx(0.1 * math.log(50), abs=2e-4)
    assert sc.final_error == pytest.approx(20.0 * math.exp(-30), abs=1e-9)
    # second order, zeta = 0.3: overshoot 100 exp(-pi zeta / sqrt(1 - zeta^2)) %
    z, wn = 0.3, 10.0
    wd = wn * math.sqrt(1 - z * z)
    y2 = 1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t))
    sc2 = step_characteristics(t, y2, 1.0)
    assert sc2.overshoot_pct == pytest.approx(100 * math.exp(-math.pi * z / math.sqrt(1 - z * z)),
                                              rel=1e-4)
    assert sc2.peak == pytest.approx(1 + sc2.overshoot_pct / 100, rel=1e-9)
    # a gap (None) or a blow-up is a diverged trace; a trace short of 90 % has no rise time
    assert step_characteristics([0.0, 0.1, 0.2, 0.3], [0.0, None, 1.0, 1.0], 1.0).diverged
    assert step_characteristics(t, 1e4 * t, 1.0).diverged
    slow = step_characteristics(t, 0.5 * (1 - np.exp(-t)), 1.0)
    assert not slow.diverged and slow.rise_s is None and slow.peak == pytest.approx(
        0.5 * (1 - math.exp(-3.0)), rel=1e-12)


def test_loop_frequency_curves_are_the_loops_response_in_db() -> None:
    from ev3drive.analysis.frequency import loop_frequency_curves

    kc, km, tm, ts = 4.0, 6.95, 0.095, 0.005
    f = loop_frequency_curves(kc, km, tm, ts, n=50)
    assert f.w_rad_s.size == 50 and f.w_rad_s[-1] == pytest.approx(0.999 * math.pi / ts)
    lc = kc * km / (1j * f.w_rad_s * (tm * 1j * f.w_rad_s + 1))  # Kc G(jw) by hand
    np.testing.assert_allclose(f.lc_mag_db, 20 * np.log10(np.abs(lc)), rtol=1e-12)
    np.testing.assert_allclose(f.tc_mag_db, 20 * np.log10(np.abs(lc / (1 + lc))), atol=1e-9)
    # the sampled phase starts below 0 and lags the continuous one (the ZOH's half sample)
    assert -180 < f.ld_phase_deg[0] < 0 and f.ld_phase_deg[-1] < f.lc_phase_deg[-1]
    assert f.tol_mag_db is None and f.stable
    assert f.kc_stability_limit == pytest.approx(stability_limit_kc(km, tm, ts), rel=1e-9)


def test_interval_stats_and_log_instants() -> None:
    from ev3drive.analysis.schedule import interval_stats, log_instants

    st = interval_stats(np.array([0.0, 0.005, 0.010, 0.016, 0.036]))
    assert st.n_intervals == 4
    assert st.median_interval_ms == pytest.approx(5.5) and st.max_interval_ms == pytest.approx(20)
    # across a restart (interval 2) the clock's jump is replaced by the assumed period
    t = log_instants(np.array([1.0, 1.005, 0.0, 0.005]), np.array([True, False, True]), 0.005)
    np.testing.assert_allclose(t, [1.0, 1.005, 1.010, 1.015])


def test_the_root_locus_modules_old_path_warns_and_serves_the_new_one() -> None:
    import importlib
    import sys

    import ev3drive.analysis.locus as new

    sys.modules.pop("ev3drive.analysis.root_locus", None)
    with pytest.warns(DeprecationWarning, match=r"module ev3drive\.analysis\.root_locus is "
                      r"deprecated .* use module ev3drive\.analysis\.locus"):
        old = importlib.import_module("ev3drive.analysis.root_locus")
    assert old is new and old.root_locus is new.root_locus
    sys.modules.pop("ev3drive.analysis.root_locus", None)
