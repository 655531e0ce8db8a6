"""Controller families (ev3drive.design.families): discretisations against python-control's c2d,
the two-degree-of-freedom loop against python-control's feedback, the anti-windup hook of the
simulator against a reference back-calculation PI on a saturating step."""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ev3drive.design.families import (
    FAMILIES,
    LeadLagDesign,
    PIDDesign,
    PIDesign,
    ProportionalDesign,
    TwoDOFDesign,
    discretise,
    family_from_box,
)
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.model.controllers import DiscreteController
from ev3drive.model.params import LAB_MODEL_BOX, FeedbackSpecs
from ev3drive.model.sampled_loop import SampledLoop
from ev3drive.model.signals import step
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate

TS = 0.005
DESIGNS = [
    LeadLagDesign(TS, k=3.6, zero_rad_s=9.5, pole_rad_s=20.3),
    LeadLagDesign(TS, k=6.7, zero_rad_s=1.4, pole_rad_s=0.7),
    PIDesign(TS, kp=2.7, ti_s=0.41),
    PIDDesign(TS, kp=2.7, ti_s=0.41, td_s=0.024, n_filter=8.0),
    LeadLagDesign(0.010, k=3.6, zero_rad_s=9.5, pole_rad_s=20.3),
    PIDDesign(0.010, kp=2.0, ti_s=0.6, td_s=0.03, n_filter=5.0),
]


def _zinv(sysd: control.TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    n = np.asarray(sysd.num[0][0], dtype=float)
    d = np.asarray(sysd.den[0][0], dtype=float)
    n = np.concatenate([np.zeros(d.size - n.size), n])
    return n / d[0], d / d[0]


@pytest.mark.parametrize("design", DESIGNS, ids=lambda d: f"{d.family}-{d.ts_s}")
@pytest.mark.parametrize("method", ["tustin", "zoh"])
def test_discretisation_equals_c2d(design: object, method: str) -> None:
    d = dataclasses.replace(design, method=method)
    got_n, got_d = d.coefficients()
    want_n, want_d = _zinv(control.c2d(d.tf(), d.ts_s, method=method))
    np.testing.assert_allclose(got_n, want_n, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got_d, want_d, rtol=0, atol=1e-10)


@pytest.mark.parametrize("design", DESIGNS[:4], ids=lambda d: d.family)
def test_prewarped_tustin_equals_c2d(design: object) -> None:
    w = 14.0
    d = dataclasses.replace(design, prewarp_rad_s=w)
    got_n, got_d = d.coefficients()
    want_n, want_d = _zinv(control.c2d(d.tf(), TS, method="tustin", prewarp_frequency=w))
    np.testing.assert_allclose(got_n, want_n, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got_d, want_d, rtol=0, atol=1e-10)
    # prewarping: the discrete response equals the continuous one at w (exactly, to rounding)
    z = np.exp(1j * w * TS)
    cz = np.polyval(got_n[::-1], 1 / z) / np.polyval(got_d[::-1], 1 / z)
    cs = np.polyval(d.continuous()[0], 1j * w) / np.polyval(d.continuous()[1], 1j * w)
    assert abs(cz - cs) < 1e-10 * abs(cs)


@pytest.mark.parametrize("design", DESIGNS[:2] + DESIGNS[4:5], ids=lambda d: d.family)
def test_matched_lead_lag_equals_c2d(design: object) -> None:
    d = dataclasses.replace(design, method="matched")
    got_n, got_d = d.coefficients()
    want_n, want_d = _zinv(control.c2d(d.tf(), d.ts_s, method="matched"))
    np.testing.assert_allclose(got_n, want_n, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got_d, want_d, rtol=0, atol=1e-10)


@pytest.mark.parametrize("design", [DESIGNS[2], DESIGNS[3], DESIGNS[5]], ids=lambda d: d.family)
def test_matched_with_integrator_is_c2d_of_the_rest_times_ts_over_z_minus_1(design: object
                                                                           ) -> None:
    # python-control cannot match the DC gain of 1/s; the integrator-free part is matched by
    # c2d and the integrator is Ts / (z - 1)
    d = dataclasses.replace(design, method="matched")
    ns, ds = d.continuous()
    rest = control.tf(ns, np.trim_zeros(ds, "b"))
    want = control.c2d(rest, d.ts_s, method="matched") * control.tf([d.ts_s], [1.0, -1.0],
                                                                      d.ts_s)
    want_n, want_d = _zinv(want)
    got_n, got_d = d.coefficients()
    np.testing.assert_allclose(got_n, want_n, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got_d, want_d, rtol=0, atol=1e-10)


@pytest.mark.parametrize("method", ["tustin", "zoh", "matched"])
def test_proportional_is_its_gain_under_every_method(method: str) -> None:
    c = ProportionalDesign(TS, method, kc=3.25).controller()
    assert (c.num, c.den, c.input) == ((3.25,), (1.0,), "error")


def test_pi_difference_equation_and_coefficients() -> None:
    pi = PIDesign(0.005, kp=2.0, ti_s=0.5)
    n, d = pi.coefficients()
    # Tustin: Kp (1 + Ts/(2 Ti)) e[k] - Kp (1 - Ts/(2 Ti)) e[k-1] + u[k-1]
    np.testing.assert_allclose(n, [2.0 * 1.005, -2.0 * 0.995], rtol=0, atol=1e-13)
    np.testing.assert_allclose(d, [1.0, -1.0], rtol=0, atol=1e-15)
    assert pi.difference_equation() == "u[k] = 2.01 e[k] - 1.99 e[k-1] + 1 u[k-1]"
    assert pi.controller().aw_beta == 1.0


def test_two_dof_loop_equals_separate_feedforward_and_feedback_filters() -> None:
    km, tm = 7.3, 0.11
    d = TwoDOFDesign(TS, feedback=PIDesign(TS, kp=1.5, ti_s=0.8), km0=6.95, tm0_s=0.095,
                     to_s=0.04)
    loop = SampledLoop(d.controller(), km, tm, TS, 1)
    # oracle: the plant from python-control's c2d, feedforward and feedback as two separate
    # filters (not the shared denominator the controller uses), stepped sample by sample
    gd = control.c2d(control.tf([km], [tm, 1.0, 0.0]), TS, method="zoh")
    b, a = (np.asarray(x[0][0], dtype=float) for x in (gd.num, gd.den))
    b = np.concatenate([np.zeros(a.size - b.size), b]) / a[0]
    a = a / a[0]
    nf, df = d.feedforward_coefficients()
    nb, db = d.feedback.coefficients()
    r = np.linspace(0.0, 50.0, 400)
    uff = np.zeros(r.size)
    ufb = np.zeros(r.size)
    e = np.zeros(r.size)
    y = np.zeros(r.size)
    v = np.zeros(r.size)  # applied command, one sample late
    for k in range(r.size):
        y[k] = sum(b[i] * v[k - i] for i in range(1, min(b.size, k + 1))) - sum(
            a[i] * y[k - i] for i in range(1, min(a.size, k + 1)))
        e[k] = r[k] - y[k]
        uff[k] = sum(nf[i] * r[k - i] for i in range(min(nf.size, k + 1))) - sum(
            df[i] * uff[k - i] for i in range(1, min(df.size, k + 1)))
        ufb[k] = sum(nb[i] * e[k - i] for i in range(min(nb.size, k + 1))) - sum(
            db[i] * ufb[k - i] for i in range(1, min(db.size, k + 1)))
        if k + 1 < r.size:
            v[k + 1] = uff[k] + ufb[k]
    u_got, y_got = loop.respond(r)
    # rtol 1e-8: the closed loop's one recursion has a root pair near z = 1 (two integrators),
    # so the two evaluation orders round differently at a few 1e-9 relative over 400 samples
    np.testing.assert_allclose(y_got, y, rtol=1e-8, atol=1e-9)
    # the command is a difference of feedforward terms of a few hundred % (7.8 r[k] - 15.1
    # r[k-1] + ...) that cancel to a few %: 1e-6 absolute is that cancellation's rounding
    np.testing.assert_allclose(u_got[1:], v[1:], rtol=0, atol=1e-6)
    # the poles are those of the feedback law's loop plus C_OL's (stable) poles
    lp = SampledLoop(d.feedback.controller(), km, tm, TS, 1)
    assert math.isclose(loop.gain_limit, lp.gain_limit, rel_tol=1e-9)
    # the steady ramp error: speed |1 - Km/Km0| / (Kc Km) with P feedback
    p2 = TwoDOFDesign(TS, feedback=ProportionalDesign(TS, kc=1.2), km0=6.95, tm0_s=0.095,
                      to_s=0.04)
    e = SampledLoop(p2.controller(), km, tm, TS, 0).ramp_error_deg(210.0)
    assert math.isclose(e, 210.0 * abs(1 - km / 6.95) / (1.2 * km), rel_tol=1e-7)


def test_every_family_designs_from_the_default_box() -> None:
    specs = FeedbackSpecs()
    got = {n: family_from_box(n, LAB_MODEL_BOX, specs) for n in FAMILIES}
    assert {n: type(d).__name__ for n, d in got.items()} == {
        "p": "ProportionalDesign", "lead": "LeadLagDesign", "lag": "LeadLagDesign",
        "pi": "PIDesign", "pid": "PIDDesign", "2dof": "TwoDOFDesign"}
    assert got["lead"].kind == "lead" and got["lag"].kind == "lag"
    assert math.isclose(got["p"].kc, 3.3620507861052062, rel_tol=1e-9)
    # lead: DC gain Kc_min / 0.85 (15 % ramp headroom at Km_min)
    assert math.isclose(got["lead"].k, 20.0 / 6.5 / 0.85, rel_tol=1e-12)
    # lag: DC gain twice the P recommendation, high-frequency gain equal to it
    lag = got["lag"]
    assert math.isclose(lag.k * lag.pole_rad_s / lag.zero_rad_s, got["p"].kc, rel_tol=1e-12)
    with pytest.raises(ParameterError, match="must be one of"):
        family_from_box("pd", LAB_MODEL_BOX, specs)


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(Ev3DriveError, match="kp"):
        PIDesign(TS, kp=-1.0, ti_s=0.5)
    with pytest.raises(Ev3DriveError, match="aw_beta"):
        PIDesign(TS, kp=1.0, ti_s=0.5, aw_beta=2.0)
    with pytest.raises(Ev3DriveError, match="method"):
        PIDesign(TS, "euler", kp=1.0, ti_s=0.5)
    with pytest.raises(Ev3DriveError, match="Nyquist"):
        discretise([1.0, 1.0], [0.1, 1.0], TS, "tustin", prewarp_rad_s=700.0)
    with pytest.raises(Ev3DriveError, match="proper"):
        discretise([1.0, 1.0, 1.0], [1.0, 1.0], TS)
    with pytest.raises(Ev3DriveError, match="needs input='error'"):
        DiscreteController((1.0,), (1.0,), "reference", ff_num=(1.0,))
    with pytest.raises(Ev3DriveError, match=r"in \[0, 1\]"):
        DiscreteController((1.0,), (1.0, -1.0), "error", aw_beta=-0.1)


# --- anti-windup on the simulator ---------------------------------------------------------


def _reference_pi(e: np.ndarray, kp: float, ti: float, ts: float, lim: float, tt: float | None
                  ) -> np.ndarray:
    """Textbook positional PI with a Tustin integral and back-calculation (tracking time tt).

    ``u[k] = kp e[k] + I[k]``, ``I[k] = I[k-1] + kp ts/(2 ti) (e[k] + e[k-1]) + (ts/tt)
    (sat(u[k-1]) - u[k-1])``, ``sat`` the clamp to +/-lim; ``tt`` None: no anti-windup.
    """
    u = np.zeros(e.size)
    c = kp * ts / (2.0 * ti)
    integ = e_prev = u_prev = sat_prev = 0.0
    for k in range(e.size):
        integ += c * (e[k] + e_prev) + (0.0 if tt is None else (ts / tt) * (sat_prev - u_prev))
        u[k] = kp * e[k] + integ
        e_prev, u_prev, sat_prev = e[k], u[k], min(max(u[k], -lim), lim)
    return u


@pytest.mark.parametrize("beta", [1.0, 0.25, 0.0])
def test_anti_windup_matches_a_reference_back_calculation_on_a_saturating_step(beta: float
                                                                              ) -> None:
    kp, ti = 2.0, 0.3
    pi = PIDesign(TS, kp=kp, ti_s=ti, aw_beta=beta)
    cfg = SimConfig("closed-loop", duration_s=3.0, reference=step(200.0),
                    controller_left=pi.controller(), controller_right=pi.controller())
    res = simulate(cfg)
    e = res.channel("ref_left_deg") - res.channel("angle_left_deg")
    u = res.channel("controller_left_pct")
    lim = cfg.robot.firmware.command_limit_pct
    want = _reference_pi(e, kp, ti, TS, lim, None if beta == 0 else TS / beta)
    np.testing.assert_allclose(u, want, rtol=0, atol=1e-9)
    # the step saturates: 200 deg x 2 %/deg = 400 % at the start
    assert float(np.max(np.abs(u))) > 100.0
    applied = res.channel("command_left_pct")
    assert float(np.max(np.abs(applied))) == 100.0


# --- the synchronisation layer on the simulator --------------------------------------------


def test_sync_layer_adds_kp_ed_plus_ki_sum_to_the_left_and_takes_it_from_the_right() -> None:
    from scipy.signal import lfilter

    c = ProportionalDesign(TS, kc=3.0).controller()
    cfg = SimConfig("closed-loop", duration_s=4.0, disturbance=True, controller_left=c,
                    controller_right=c, sync_kp=1.5, sync_ki=0.8)
    res = simulate(cfg)
    e_l = res.channel("ref_left_deg") - res.channel("angle_left_deg")
    e_r = res.channel("ref_right_deg") - res.channel("angle_right_deg")
    e_d = e_l - e_r
    v = 1.5 * e_d + 0.8 * np.cumsum(e_d) * TS
    np.testing.assert_allclose(res.channel("controller_left_pct"),
                               lfilter(c.num, c.den, e_l) + v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.channel("controller_right_pct"),
                               lfilter(c.num, c.den, e_r) - v, rtol=0, atol=1e-9)
    assert float(np.max(np.abs(v))) > 1.0  # the pushes make the wheels differ
    # off by default: the sidecar has no sync entries and the law is the plain one
    assert "sync_kp" not in SimConfig().to_dict()["sim"]
    assert SimConfig.from_dict(cfg.to_dict()).sync_ki == 0.8


def test_sync_needs_feedback_on_both_wheels() -> None:
    with pytest.raises(ParameterError, match="input='error'"):
        SimConfig("open-loop", sync_kp=1.0)


def test_sync_design_halves_the_path_error_of_the_linear_straight_run() -> None:
    from ev3drive.design.sync import design_sync, difference_controller

    c = ProportionalDesign(TS, kc=3.362).controller()
    s = design_sync(c, LAB_MODEL_BOX, FeedbackSpecs())
    # the cap binds: kp = Kc, the difference loop's controller is Kc + 2 kp = 3 Kc
    assert s.kp == 3.362
    assert difference_controller(c, s.kp, 0.0, TS).num == (3 * 3.362,)
    assert s.stability_headroom > 0.3
    assert s.path_error_mm[1] < 0.5 * s.path_error_mm[0]


@pytest.mark.parametrize("design", [PIDesign(TS, kp=2.0, ti_s=0.5), TwoDOFDesign(TS)],
                         ids=["pi-anti-windup", "2dof"])
def test_export_carries_the_feedforward_and_the_anti_windup(design: object) -> None:
    from ev3drive.export.spec import build_spec

    # tests/test_export.py runs the generated programs against the simulator
    spec = build_spec(family=design)
    assert spec.controller == design.controller()
    assert spec.design["family"] == design.family


# --- dragging a zero or pole of C(s) ------------------------------------------------------------

def _zeros_poles(d):
    n, m = d.continuous()
    return np.roots(n), np.roots(m)


@given(st.floats(0.05, 500.0), st.floats(0.05, 500.0))
def test_lead_lag_singularities_are_the_roots_and_follow_a_drag(a, b):
    d = LeadLagDesign(0.005).with_singularity_at(0, complex(-a, 3.0)).with_singularity_at(1, -b)
    z, p = _zeros_poles(d)
    assert z[0] == pytest.approx(-a, rel=1e-9) and p[0] == pytest.approx(-b, rel=1e-9)
    assert [sg.s for sg in d.singularities()] == pytest.approx([-a, -b], rel=1e-12)


@given(st.floats(0.05, 200.0))
def test_pi_zero_follows_a_drag(a):
    d = PIDesign(0.005).with_singularity_at(0, -a)
    assert d.ti_s == pytest.approx(1.0 / a, rel=1e-12)
    assert _zeros_poles(d)[0][0] == pytest.approx(-a, rel=1e-9)


@given(st.floats(0.2, 100.0), st.floats(-80.0, -0.2), st.booleans())
def test_pid_zeros_follow_a_drag_at_the_same_filter(re_, im_or_other, complex_pair):
    """The new zeros are where they were dragged (the pair, or the point and the other zero)
    when a PID with that filter N has them; otherwise the drag is refused."""
    base = PIDDesign(0.005)  # zeros about -43.5 and -1.02, N = 8
    if complex_pair:
        point, want = complex(-re_, -im_or_other), sorted([complex(-re_, im_or_other),
                                                          complex(-re_, -im_or_other)],
                                                         key=lambda v: v.imag)
    else:
        point = complex(-re_, 0.0)
        want = sorted([point, base.singularities()[1].s], key=lambda v: v.real)
    try:
        d = base.with_singularity_at(0, point)
    except ParameterError as exc:
        assert "has these zeros" in exc.reason or "left half-plane" in exc.reason
        return
    assert d.n_filter == base.n_filter and d.kp == base.kp
    got = sorted(_zeros_poles(d)[0], key=lambda v: (v.real, v.imag) if not complex_pair
                 else (v.imag, v.real))
    for g, w in zip(got, want, strict=True):
        assert abs(g - w) <= 1e-6 * max(1.0, abs(w)), (got, want)
    assert math.isclose(d.singularities()[2].s.real, -d.n_filter / d.td_s)


@given(st.floats(0.3, 400.0))
def test_a_2dof_design_drags_its_feedforward_and_its_feedback(a):
    """2-DOF: the feedback's zeros and poles (parameters fb.NAME), then C_OL's zero at -1/Tm0
    and double pole at -1/To (the feedforward, off the loop); each follows a drag."""
    from ev3drive.design.families import TwoDOFDesign

    p = TwoDOFDesign(0.005)  # P feedback: only the feedforward's
    assert [(sg.kind, sg.params, sg.part) for sg in p.singularities()] == [
        ("zero", ("tm0_s",), "feedforward"), ("pole", ("to_s",), "feedforward")]
    d = p.with_singularity_at(0, complex(-a, 2.0))
    assert d.tm0_s == pytest.approx(1.0 / a, rel=1e-12) and d.to_s == p.to_s
    zeros = sorted(np.roots(d.feedforward_continuous()[0]).real)
    assert zeros == pytest.approx([-a, 0.0], abs=1e-9 * max(a, 1.0))  # the derivative's stays
    if 1.0 / a > p.ts_s:  # To must stay above Ts
        e = p.with_singularity_at(1, -a)
        assert np.roots(e.feedforward_continuous()[1]) == pytest.approx([-a, -a], rel=1e-6)
    lead = TwoDOFDesign(0.005, feedback=LeadLagDesign(0.005))
    sg = lead.singularities()
    assert [s.params for s in sg] == [("fb.zero_rad_s",), ("fb.pole_rad_s",), ("tm0_s",),
                                      ("to_s",)]
    assert [s.part for s in sg] == ["feedback", "feedback", "feedforward", "feedforward"]
    moved = lead.with_singularity_at(1, -a)
    assert moved.feedback.pole_rad_s == pytest.approx(a, rel=1e-12)
    assert moved.tm0_s == lead.tm0_s


def test_a_2dof_feedforward_pole_at_or_below_one_sample_is_refused():
    from ev3drive.design.families import TwoDOFDesign

    with pytest.raises(ParameterError, match=r"to_s = 0.005: must be > ts_s = 0.005 s"):
        TwoDOFDesign(0.005).with_singularity_at(1, -200.0)
    with pytest.raises(ParameterError, match=r"tm0_s = 'Re s = 3': must be in the left half"):
        TwoDOFDesign(0.005).with_singularity_at(0, 3.0)


@given(st.floats(-300.0, -0.01), st.floats(-600.0, 600.0), st.sampled_from([0.002, 0.005, 0.01]))
def test_a_singularity_in_the_z_plane_is_exp_s_ts_and_back(re_, im_, ts):
    """z = exp(s Ts) and s_of_z inverts it within the primary strip |Im s| < pi / Ts."""
    from ev3drive.design.families import Singularity, s_of_z

    im_ = math.copysign(min(abs(im_), 0.99 * math.pi / ts), im_)
    s = complex(re_, im_)
    z = Singularity("zero", s, ()).z(ts)
    assert abs(z) == pytest.approx(math.exp(re_ * ts), rel=1e-12)
    back = s_of_z(z, ts)
    assert abs(back - s) <= 1e-9 * max(1.0, abs(s))
    assert Singularity("pole", s, ()).to_dict(ts)["z"] == [z.real, z.imag]


def test_z_zero_has_no_s():
    from ev3drive.design.families import s_of_z

    with pytest.raises(ParameterError,
                       match=r"drag.point = 'z = 0\+0j': must be a finite point other than z = 0"):
        s_of_z(0j, 0.005)
