"""Tests of ev3drive.design / ev3drive.feedback: Tustin C_OL, the sampled-data specs, the interval.

References are derived independently of the code under test: the Tustin coefficients by hand
(and by sympy substitution), the ZOH plant and the stability limit by the textbook closed forms
(Jury test), the sampled-data simulation by an explicit matrix-exponential stepping loop.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.linalg
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from ev3drive.design.kc_check import box_points, check_kc, check_point
from ev3drive.design.kc_interval import feasible_kc_interval, saturation_limit_kc
from ev3drive.design.openloop import design_open_loop, ol_controller
from ev3drive.design.proportional import design_feedback
from ev3drive.design.recommendation import (
    HEADROOM_CONDITIONS,
    RECOMMENDATION_RULE,
    quantised_headroom,
    recommend_kc,
    spec_headroom,
)
from ev3drive.errors import ParameterError
from ev3drive.model.motor import motor_tf_zoh
from ev3drive.model.params import FeedbackSpecs, LabParams, ModelRanges
from ev3drive.model.proportional_loop import (
    command_response,
    max_pole_radius,
    peak_command_pct,
    ramp_error_deg,
    stability_limit_kc,
)
from ev3drive.model.reference import triangle_reference

LAB_BOX = ModelRanges(6.95, 0.095, 6.5, 7.5, 0.08, 0.12)
SPECS = FeedbackSpecs()


# --- Tustin discretisation of C_OL ----------------------------------------------------------


def _tustin_by_hand(km0: float, tm0: float, to: float, ts: float) -> tuple[list, list]:
    """C_OL with s = c (z-1)/(z+1), c = 2/Ts, multiplied through by (z+1)^2 (worked by hand).

    num: Tm0 c^2 (z-1)^2 + c (z-1)(z+1) = (Tm0 c^2 + c) z^2 - 2 Tm0 c^2 z + (Tm0 c^2 - c)
    den: Km0 [To^2 c^2 (z-1)^2 + 2 To c (z^2-1) + (z+1)^2]
       = Km0 [(To c + 1)^2 z^2 + 2 (1 - To^2 c^2) z + (To c - 1)^2]
    Divide by z^2 (powers of z^-1) and by den[0] = Km0 (To c + 1)^2, as MATLAB's tfdata shows.
    """
    c = 2.0 / ts
    num = [tm0 * c * c + c, -2.0 * tm0 * c * c, tm0 * c * c - c]
    den = [km0 * (to * c + 1) ** 2, km0 * 2 * (1 - to * to * c * c), km0 * (to * c - 1) ** 2]
    return [v / den[0] for v in num], [v / den[0] for v in den]


def test_tustin_coefficients_lab_values_by_hand() -> None:
    # Km0 = 6.95, Tm0 = 0.095, To = 0.02, Ts = 0.005: c = 400, Tm0 c^2 = 15200, To c = 8, so
    # num = [15600, -30400, 14800] / 562.95 and den = [81, -126, 49] / 81 (562.95 = 6.95 * 81).
    d = design_open_loop(6.95, 0.095, 0.02, 0.005)
    ref_num = [15600 / 562.95, -30400 / 562.95, 14800 / 562.95]
    ref_den = [1.0, -126 / 81, 49 / 81]
    np.testing.assert_allclose(d.num_z, ref_num, rtol=1e-10, atol=0)
    np.testing.assert_allclose(d.den_z, ref_den, rtol=1e-10, atol=0)
    hand_num, hand_den = _tustin_by_hand(6.95, 0.095, 0.02, 0.005)
    np.testing.assert_allclose(d.num_z, hand_num, rtol=1e-10)
    np.testing.assert_allclose(d.den_z, hand_den, rtol=1e-10)
    # The lab script's own three lines, through python-control (as MATLAB's c2d + tfdata).
    col = control.tf([0.095, 1, 0], 6.95 * np.array([0.02 * 0.02, 2 * 0.02, 1]))
    cd = control.c2d(col, 0.005, "tustin")
    np.testing.assert_allclose(d.num_z, cd.num[0][0] / cd.den[0][0][0], rtol=1e-10)
    np.testing.assert_allclose(d.den_z, cd.den[0][0] / cd.den[0][0][0], rtol=1e-10)


@pytest.mark.parametrize("params", [(6.95, 0.095, 0.02, 0.005), (7.3, 0.12, 0.03, 0.008),
                                    (5.0, 0.05, 0.011, 0.01)])
def test_tustin_matches_sympy_substitution(params: tuple[float, ...]) -> None:
    km0, tm0, to, ts = params
    # Exact rationals, so that cancel() removes the common factors exactly.
    q_km0, q_tm0, q_to, q_ts = (sp.Rational(str(v)) for v in params)
    s, z = sp.symbols("s z")
    col = s * (q_tm0 * s + 1) / (q_km0 * (q_to * s + 1) ** 2)
    expr = sp.cancel(col.subs(s, 2 / q_ts * (z - 1) / (z + 1)))
    num, den = (sp.Poly(p, z).all_coeffs() for p in sp.fraction(expr))
    num = np.array([float(v) for v in num])
    den = np.array([float(v) for v in den])
    d = design_open_loop(km0, tm0, to, ts)
    np.testing.assert_allclose(d.num_z, num / den[0], rtol=1e-10)
    np.testing.assert_allclose(d.den_z, den / den[0], rtol=1e-10)
    # Tustin maps s = 0 to z = 1: the differentiating zero survives (numerator sums to 0).
    assert abs(sum(d.num_z)) < 1e-9 * max(abs(v) for v in d.num_z)


def test_old_tustin_coefficients_name_warns_and_serves_the_one_closed_form() -> None:
    import ev3drive.design.openloop as openloop
    from ev3drive.model.controllers import tustin_open_loop_coeffs

    with pytest.warns(DeprecationWarning, match=r"design\.openloop\.tustin_coefficients is "
                      r"deprecated .* use ev3drive\.model\.controllers\.tustin_open_loop_coeffs"):
        old = openloop.tustin_coefficients
    assert old is tustin_open_loop_coeffs


def test_ol_controller_is_the_lab_col() -> None:
    c = ol_controller(6.95, 0.095, 0.02)
    w = np.array([0.3, 3.0, 30.0, 300.0])
    s = 1j * w
    expected = s * (0.095 * s + 1) / (6.95 * (0.02 * s + 1) ** 2)
    np.testing.assert_allclose(c(s), expected, rtol=1e-12)


@pytest.mark.parametrize(
    ("kw", "name"),
    [({"to_s": 0.0}, "to_s"), ({"to_s": -0.01}, "to_s"), ({"ts_s": 0.02}, "ts_s"),
     ({"ts_s": 0.03}, "ts_s"), ({"ts_s": 0.0}, "ts_s"), ({"km0": 0.0}, "km0"),
     ({"tm0_s": -1.0}, "tm0_s")],
)
def test_open_loop_bad_input(kw: dict, name: str) -> None:
    args = {"km0": 6.95, "tm0_s": 0.095, "to_s": 0.02, "ts_s": 0.005} | kw
    with pytest.raises(ParameterError) as exc:
        design_open_loop(**args)
    assert exc.value.name == name


# --- the sampled-data loop -------------------------------------------------------------------


def test_zoh_plant_matches_closed_form() -> None:
    # ZOH of Km/(s(Tm s+1)), p = exp(-Ts/Tm): Km [(Ts - Tm(1-p)) z + (Tm(1-p) - p Ts)]
    # / ((z-1)(z-p)) (Franklin, Powell & Workman, Digital Control, table of ZOH equivalents).
    km, tm, ts = 7.0, 0.1, 0.005
    p = math.exp(-ts / tm)
    gd = motor_tf_zoh(km, tm, ts)
    b1, b0 = km * (ts - tm * (1 - p)), km * (tm * (1 - p) - p * ts)
    np.testing.assert_allclose(gd.num[0][0], [b1, b0], rtol=1e-9)
    np.testing.assert_allclose(gd.den[0][0], [1.0, -(1 + p), p], rtol=1e-12)


def _explicit_loop(kc: float, km: float, tm: float, ts: float, r: np.ndarray,
                   delay: int) -> np.ndarray:
    """Independent sampled-data simulation: exact ZOH step of the state-space plant."""
    a = np.array([[0.0, 1.0], [0.0, -1.0 / tm]])
    b = np.array([0.0, km / tm])
    m = scipy.linalg.expm(np.block([[a, b[:, None]], [np.zeros((1, 3))]]) * ts)
    ad, bd = m[:2, :2], m[:2, 2]
    x = np.zeros(2)
    errs = [0.0] * delay
    u = np.empty_like(r)
    for k, rk in enumerate(r):
        errs.append(rk - x[0])
        u[k] = kc * errs[-1 - delay]
        x = ad @ x + bd * u[k]
    return u


@pytest.mark.parametrize("delay", [0, 1])
def test_command_response_matches_explicit_simulation(delay: int) -> None:
    specs = FeedbackSpecs(delay_samples=delay)
    res = command_response(4.0, 7.0, 0.1, specs)
    u_ref = _explicit_loop(4.0, 7.0, 0.1, 0.005, res.ref_deg, delay)
    np.testing.assert_allclose(res.u_pct, u_ref, rtol=0, atol=1e-8)


def test_lab_reference_numbers() -> None:
    # Km = 7, Tm = 0.1, Kc = 4: ramp lag 210/(4*7) = 7.5 deg (reference.md: "lagged 7-8 deg").
    assert ramp_error_deg(4, 7, 210) == pytest.approx(7.5, rel=1e-15)
    res = command_response(4.0, 7.0, 0.1, SPECS)
    i = int(round(2.995 / 0.005))  # just before the first reversal at 3 s: steady ramp
    assert res.ref_deg[i] - res.theta_deg[i] == pytest.approx(7.5, abs=1e-3)
    # On the first ramp (from rest) the peak command is about 60 % (reference.md: about 65 % on
    # the detailed model); at the reversals the speed changes by 2 x 210 deg/s and the peak on
    # the triangle is higher: about 89 % (checked by the explicit simulation above).
    first = np.max(np.abs(res.u_pct[res.t_s < 3.0]))
    assert 55.0 < first < 66.0
    assert res.peak_u_pct == pytest.approx(88.78, abs=0.01)
    # The sampled loop's peak tends to the continuous loop's as Ts -> 0 (python-control).
    t = np.linspace(0, 12, 120001)
    r = 210 * (3 - np.abs(np.mod(t, 6) - 3))
    u_cont = control.forced_response(control.feedback(4, plant_zoh_cont()), t, r).outputs
    fine = peak_command_pct(4.0, 7.0, 0.1, FeedbackSpecs(ts_s=0.0002))
    assert fine == pytest.approx(np.max(np.abs(u_cont)), rel=5e-3)


def plant_zoh_cont() -> control.TransferFunction:
    return control.tf([7.0], [0.1, 1.0, 0.0])


def test_triangle_reference_definition() -> None:
    t, r = triangle_reference(0.005, 210.0, 1 / 6, 2)
    assert t[-1] == pytest.approx(12.0)
    assert r[0] == 0.0 and r[600] == pytest.approx(630.0) and r[1200] == pytest.approx(0.0)
    slope = np.diff(r) / 0.005
    assert np.allclose(slope[:600], 210.0) and np.allclose(slope[600:1200], -210.0)


def test_triangle_reference_matches_signals_module() -> None:
    signals = pytest.importorskip("ev3drive.model.signals")
    t, r = triangle_reference(0.005, 210.0, 1 / 6, 2)
    # Same definition (sign, phase, amplitude); the simulator's signal may carry a tiny time
    # epsilon at the sample instants, hence 1e-4 deg.
    np.testing.assert_allclose(signals.triangle_wave(210.0, 1 / 6)(t), r, rtol=0, atol=1e-4)


def _jury_limit(km: float, tm: float, ts: float) -> float:
    """Kc at which z^2 + (Kc b1 - 1 - p) z + (p + Kc b0) leaves the unit circle (Jury test)."""
    p = math.exp(-ts / tm)
    b1, b0 = km * (ts - tm * (1 - p)), km * (tm * (1 - p) - p * ts)
    lim = (1 - p) / b0  # |a0| < 1
    if b1 > b0:
        lim = min(lim, 2 * (1 + p) / (b1 - b0))  # 1 - a1 + a0 > 0
    return lim


@pytest.mark.parametrize(("km", "tm", "ts"), [(7.0, 0.1, 0.005), (6.5, 0.12, 0.008),
                                              (7.5, 0.08, 0.01), (14.7, 0.028, 0.005)])
def test_stability_limit_against_jury_and_gain_margin(km: float, tm: float, ts: float) -> None:
    k = stability_limit_kc(km, tm, ts)
    assert k == pytest.approx(_jury_limit(km, tm, ts), rel=1e-9)
    assert max_pole_radius(k * (1 - 1e-6), km, tm, ts) < 1 < max_pole_radius(k * (1 + 1e-6), km,
                                                                            tm, ts)
    with pytest.warns(UserWarning):  # python-control's frd fallback notice for discrete loops
        gm = control.stability_margins(motor_tf_zoh(km, tm, ts))[0]
    assert k == pytest.approx(gm, rel=1e-5)


@settings(max_examples=60, deadline=None)
@given(km=st.floats(1.0, 30.0), tm=st.floats(0.01, 0.5), ts=st.sampled_from([0.002, 0.005,
       0.008, 0.01, 0.02]), d=st.integers(0, 6))
def test_stability_limit_is_the_first_crossing(km: float, tm: float, ts: float, d: int) -> None:
    """Any plant and delay: stable just below the limit, unstable just above (1e-7), and for
    no delay Jury's closed form to 1e-12."""
    k = stability_limit_kc(km, tm, ts, d)
    below = max_pole_radius(k * (1 - 1e-7), km, tm, ts, d)
    above = max_pole_radius(k * (1 + 1e-7), km, tm, ts, d)
    assert below < 1.0 < above
    if d == 0:
        assert k == pytest.approx(_jury_limit(km, tm, ts), rel=1e-12)


def test_stability_limit_with_delay_against_gain_margin() -> None:
    gd = motor_tf_zoh(7.0, 0.1, 0.005) * control.tf([1], [1, 0], 0.005)
    with pytest.warns(UserWarning):
        gm = control.stability_margins(gd)[0]
    k = stability_limit_kc(7.0, 0.1, 0.005, 1)
    assert k == pytest.approx(gm, rel=1e-5)
    assert k < stability_limit_kc(7.0, 0.1, 0.005, 0) / 2  # a delay costs a lot of gain


def test_saturation_limit_is_a_crossing() -> None:
    k = saturation_limit_kc(6.5, 0.12, SPECS)
    assert peak_command_pct(k, 6.5, 0.12, SPECS) == pytest.approx(100.0, abs=1e-6)
    assert peak_command_pct(k * 0.999, 6.5, 0.12, SPECS) < 100.0
    assert peak_command_pct(k * 1.001, 6.5, 0.12, SPECS) > 100.0


# --- the feasible interval -------------------------------------------------------------------


def test_default_lab_interval_and_binding_corners() -> None:
    iv = feasible_kc_interval(LAB_BOX, SPECS)
    assert iv.feasible and iv.conflict == ""
    # Spec 2: Kc Km > 20 /s at Km_min: 20/6.5.
    assert iv.kc_min == pytest.approx(20 / 6.5, rel=1e-15)
    assert iv.lower.spec == "ramp error" and iv.lower.km == 6.5
    # Spec 3 binds at the slow, weak corner: the peak grows with Tm and falls with Km.
    assert iv.upper is iv.upper_saturation
    assert iv.upper.where == "corner (Km_min, Tm_max)"
    assert peak_command_pct(iv.kc_max, 6.5, 0.12, SPECS) == pytest.approx(100.0, abs=1e-6)
    # Spec 1 on the sampled loop: highest gain Km_max, slowest Tm_max (Jury closed form).
    assert iv.upper_stability.where == "corner (Km_max, Tm_max)"
    assert iv.upper_stability.kc == pytest.approx(_jury_limit(7.5, 0.12, 0.005), rel=1e-9)
    assert 3.85 < iv.kc_max < 3.95
    # Max-min headroom: ramp and saturation headrooms equal, 8.48 % each; the
    # geometric mean 3.470 would leave 11.3 % on the ramp error but only 6.75 % on saturation.
    assert 3.36 < iv.recommended_kc < 3.37
    h = iv.headroom
    assert h.ramp == pytest.approx(h.saturation, abs=1e-9)
    assert h.ramp == pytest.approx(1 - iv.kc_min / iv.recommended_kc, rel=1e-12)
    assert h.ramp == pytest.approx(0.0848, abs=5e-4)
    geo = spec_headroom(math.sqrt(iv.kc_min * iv.kc_max), LAB_BOX, SPECS)
    assert geo.ramp == pytest.approx(0.1134, abs=5e-4)
    assert geo.saturation == pytest.approx(0.0675, abs=5e-4)
    # The lab's default Kc = 4 is just outside: 101.2 % at the binding corner.
    chk = check_kc(4.0, LAB_BOX, SPECS)
    assert not chk.ok and chk.worst_saturation.where == "corner (Km_min, Tm_max)"
    assert chk.worst_saturation.peak_u_pct > 100.0
    assert check_kc(iv.recommended_kc, LAB_BOX, SPECS).ok


def test_stability_can_bind() -> None:
    # The system is linear, so the peak command scales with the reference speed while the ramp
    # spec is relative to it: at 20 deg/s the sampled-data stability limit binds.
    specs = FeedbackSpecs(speed_deg_s=20.0, ts_s=0.01, delay_samples=1)
    iv = feasible_kc_interval(LAB_BOX, specs)
    assert iv.upper is iv.upper_stability and iv.upper.where == "corner (Km_max, Tm_max)"
    assert max_pole_radius(iv.kc_max, 7.5, 0.12, 0.01, 1) == pytest.approx(1.0, abs=1e-9)
    assert iv.upper_saturation.kc > iv.kc_max
    assert peak_command_pct(4.0, 7.0, 0.1, specs) == pytest.approx(
        peak_command_pct(4.0, 7.0, 0.1, FeedbackSpecs(ts_s=0.01, delay_samples=1)) * 20 / 210,
        rel=1e-9)


def test_infeasible_box_names_the_conflict() -> None:
    box = ModelRanges(6.0, 0.1, 3.0, 8.0, 0.08, 0.2)
    iv = feasible_kc_interval(box, SPECS)
    assert not iv.feasible and iv.recommended_kc is None
    assert iv.kc_min >= iv.kc_max
    assert "ramp error" in iv.conflict and "no saturation" in iv.conflict
    assert iv.upper.where in iv.conflict


def test_recommendation_rule() -> None:
    # Without a box there is no peak command to weigh: the geometric mean.
    k = recommend_kc(2.0, 8.0)
    assert k == 4.0 and k / 2.0 == 8.0 / k
    assert "max-min headroom" in RECOMMENDATION_RULE
    with pytest.raises(ParameterError):
        recommend_kc(3.0, 3.0)


def test_recommendation_maximises_the_smallest_headroom() -> None:
    # Independent cross-check of the brentq crossing: a plain scan of min(headroom) over the
    # interval peaks at the recommendation (to the scan's step).
    iv = feasible_kc_interval(LAB_BOX, SPECS)
    kcs = np.linspace(iv.kc_min * 1.001, iv.kc_max * 0.999, 121)
    worst = [spec_headroom(k, LAB_BOX, SPECS).smallest[1] for k in kcs]
    best = kcs[int(np.argmax(worst))]
    assert abs(best - iv.recommended_kc) <= kcs[1] - kcs[0]
    assert max(worst) <= iv.headroom.smallest[1] + 1e-9


def test_headroom_rows_delay_and_quantised() -> None:
    res = design_feedback(LAB_BOX, SPECS)
    conds = [h.condition for h in res.headroom]
    assert conds == list(HEADROOM_CONDITIONS)
    nominal, delayed, quant = res.headroom
    # A sample of delay leaves the ramp headroom (FVT: the delay is 1 at z = 1) and costs
    # saturation and stability headroom.
    assert delayed.ramp == pytest.approx(nominal.ramp, rel=1e-12)
    assert delayed.saturation < nominal.saturation and delayed.stability < nominal.stability
    # Whole-degree encoders and whole-percent commands: within 2 % of the limit of the linear
    # headroom on this box (the quantisers' errors average out over the ramp window).
    assert abs(quant.ramp - nominal.ramp) < 0.02
    assert abs(quant.saturation - nominal.saturation) < 0.02
    assert quant.stability == nominal.stability
    assert res.ts_study_kc == res.interval.recommended_kc


def test_box_points_corners_first_and_degenerate() -> None:
    pts = box_points(LAB_BOX, 3)
    assert [p[0] for p in pts[:4]] == ["corner (Km_min, Tm_min)", "corner (Km_min, Tm_max)",
                                       "corner (Km_max, Tm_min)", "corner (Km_max, Tm_max)"]
    assert len(pts) == 9
    point = ModelRanges(7.0, 0.1, 7.0, 7.0, 0.1, 0.1)
    assert len(box_points(point, 5)) == 1
    iv = feasible_kc_interval(point, SPECS)
    assert iv.kc_min == pytest.approx(20 / 7) and iv.feasible


@pytest.mark.parametrize("bad", [
    lambda: check_kc(0.0, LAB_BOX, SPECS),
    lambda: check_kc(-1.0, LAB_BOX, SPECS),
    lambda: command_response(0.0, 7.0, 0.1, SPECS),
    lambda: ModelRanges(7.0, 0.1, 7.5, 6.5, 0.08, 0.12),
    lambda: ModelRanges(7.0, 0.1, 6.5, 7.5, 0.12, 0.08),
    lambda: ModelRanges(7.0, 0.1, 0.0, 7.5, 0.08, 0.12),
    lambda: FeedbackSpecs(delay_samples=-1),
    lambda: FeedbackSpecs(ts_s=0.0),
    lambda: FeedbackSpecs(ts_s=2.0),
])
def test_bad_input_raises_parameter_error(bad) -> None:
    with pytest.raises(ParameterError):
        bad()


def test_from_lab_and_to_dict() -> None:
    sp_ = FeedbackSpecs.from_lab(LabParams(ts_s=0.008), delay_samples=1)
    assert sp_.ts_s == 0.008 and sp_.delay_samples == 1 and sp_.min_loop_gain_per_s == 20.0
    assert sp_.to_dict()["ramp_error_limit_deg"] == pytest.approx(10.5)


# --- properties ------------------------------------------------------------------------------

boxes = st.builds(
    lambda km, dkm, tm, dtm: ModelRanges(km + dkm / 2, tm + dtm / 2, km, km + dkm, tm, tm + dtm),
    st.floats(4.0, 10.0), st.floats(0.0, 2.5), st.floats(0.04, 0.2), st.floats(0.0, 0.08),
)
# A slow reference (20 deg/s) makes the peak command small, so that stability binds instead.
specs_st = st.builds(FeedbackSpecs, ts_s=st.sampled_from([0.005, 0.008, 0.01]),
                     delay_samples=st.sampled_from([0, 1]),
                     speed_deg_s=st.sampled_from([210.0, 210.0, 20.0]))


@settings(max_examples=25, deadline=None)
@given(box=boxes, specs=specs_st, frac=st.floats(0.01, 0.99),
       interior=st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=4, max_size=4))
def test_interval_property(box: ModelRanges, specs: FeedbackSpecs, frac: float,
                           interior: list[tuple[float, float]]) -> None:
    iv = feasible_kc_interval(box, specs)
    # The lower end meets spec 2 with equality at Km_min.
    assert ramp_error_deg(iv.kc_min, box.km_min, specs.speed_deg_s) == pytest.approx(
        specs.ramp_error_limit_deg, rel=1e-12)
    # The upper end meets its spec with equality at the named point.
    b = iv.upper
    if b.spec == "no saturation":
        assert peak_command_pct(b.kc, b.km, b.tm_s, specs) == pytest.approx(
            specs.u_limit_pct, abs=1e-6)
    else:
        assert max_pole_radius(b.kc, b.km, b.tm_s, specs.ts_s,
                               specs.delay_samples) == pytest.approx(1.0, abs=1e-9)
    if not iv.feasible:
        assert iv.conflict and iv.recommended_kc is None
        return
    kc = iv.kc_min + frac * (iv.kc_max - iv.kc_min)
    pts = [(km, tm) for _, km, tm in box_points(box, 2)]
    pts += [(box.km_min + a * (box.km_max - box.km_min),
             box.tm_min_s + c * (box.tm_max_s - box.tm_min_s)) for a, c in interior]
    for km, tm in pts:
        assert check_point(kc, km, tm, specs).ok, (kc, km, tm)
    assert iv.kc_min < iv.recommended_kc < iv.kc_max


@pytest.mark.parametrize(("ts_s", "delay", "km", "tm_s"), [
    (0.005, 0, 6.5, 0.12), (0.005, 1, 7.5, 0.08), (0.01, 1, 6.5, 0.12), (0.008, 2, 12.0, 0.12),
    (0.01, 0, 12.0, 0.03), (0.02, 2, 3.0, 0.3), (0.005, 2, 7.5, 0.03),
])
def test_compiled_scan_gives_the_filter_scan_bit_for_bit(monkeypatch: pytest.MonkeyPatch,
                                                         ts_s: float, delay: int, km: float,
                                                         tm_s: float) -> None:
    """The compiled bracket (model/_scan.py) only finds where to refine: the limit is the one
    the filter-only scan finds, to the last bit, including the cases where the peak is not
    monotone in Kc near the stability limit (several crossings: (0.008, 2, 12, 0.12),
    (0.005, 2, 7.5, 0.03)) and the last one where no gain below the limit saturates."""
    import ev3drive.design.kc_interval as prop

    specs = FeedbackSpecs(ts_s=ts_s, delay_samples=delay)
    answers: list[float | None] = []
    real = prop._bracket_saturation
    monkeypatch.setattr(prop, "_bracket_saturation",
                        lambda *a, **k: answers.append(real(*a, **k)) or answers[-1])
    fast = saturation_limit_kc(km, tm_s, specs)
    assert answers and answers[0] is not None  # the compiled bracket was used, not the fallback
    monkeypatch.setattr(prop, "_bracket_saturation", lambda *a, **k: None)
    slow = saturation_limit_kc(km, tm_s, specs)
    assert fast == slow


def test_unstable_gain_has_no_saturation_or_ramp_headroom_number() -> None:
    # Kc = 100 is past the stability limit 53.706 at (Km_max, Tm_max): the peak command of the
    # diverging loop after two periods (about 4.5e26 %) must not be reported as a headroom
    h = spec_headroom(100.0, LAB_BOX, SPECS)
    assert h.unstable is True
    assert h.stability == pytest.approx(1.0 - 100.0 / 53.70628283960129, rel=1e-9)
    assert h.stability_where == "corner (Km_max, Tm_max)"
    assert h.saturation == -math.inf
    assert h.ramp == -math.inf  # Kc = 100 is past every Km_min point's limit too
    assert h.smallest == ("stability", h.stability)
    d = h.to_dict()
    assert (d["unstable"], d["saturation"], d["ramp"], d["smallest_spec"]) == (
        True, None, None, "stability")
    assert round(d["smallest"], 6) == -0.86198


def test_gain_unstable_only_at_the_fast_corner_keeps_the_ramp_headroom() -> None:
    # 60 %/deg: unstable at Km_max (limit 53.706), stable on the edge Km_min (limit 61.969)
    h = spec_headroom(60.0, LAB_BOX, SPECS)
    assert h.unstable is True
    assert h.ramp == pytest.approx(1.0 - (20.0 / 6.5) / 60.0, rel=1e-12)
    assert h.saturation == -math.inf
    assert h.smallest[0] == "stability"


def test_stable_gain_headroom_is_unchanged() -> None:
    h = spec_headroom(4.0, LAB_BOX, SPECS)
    assert h.unstable is False
    assert h.smallest[0] == "no saturation"
    assert round(h.smallest[1], 6) == -0.012462
    assert h.to_dict()["unstable"] is False


def test_quantised_headroom_of_an_unstable_gain_is_not_a_number() -> None:
    q = quantised_headroom(100.0, LAB_BOX, SPECS)
    assert q.unstable is True
    assert (q.ramp, q.saturation) == (-math.inf, -math.inf)
