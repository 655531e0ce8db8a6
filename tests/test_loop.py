"""The one sampled-data loop (ev3drive.model.sampled_loop.SampledLoop) against python-control.

python-control 0.10 is the oracle: ``c2d(G, Ts, 'zoh')`` for the plant, ``feedback`` for the
closed loop and its poles, ``stability_margins`` for margins, ``forced_response`` for time
responses. Tolerances are stated where each comparison is made.
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ev3drive.errors import ParameterError
from ev3drive.model.controllers import discrete_tf, open_loop_inverse, proportional, round_half_away
from ev3drive.model.reference import triangle_reference
from ev3drive.model.sampled_loop import SampledLoop

CASES = [(4.0, 7.0, 0.1, 0.005, 0), (3.5, 6.95, 0.095, 0.005, 0), (10.0, 7.5, 0.08, 0.01, 1),
         (2.0, 6.5, 0.12, 0.008, 0), (20.0, 7.0, 0.1, 0.005, 1)]


def _oracle_loop(kc: float, km: float, tm: float, ts: float, d: int) -> control.TransferFunction:
    gd = control.c2d(control.tf([km], [tm, 1.0, 0.0]), ts, method="zoh")
    if d:
        gd = gd * control.tf([1.0], [1.0] + [0.0] * d, ts)
    return kc * gd


@pytest.mark.parametrize(("kc", "km", "tm", "ts", "d"), CASES)
def test_poles_match_python_control(kc: float, km: float, tm: float, ts: float, d: int) -> None:
    loop = SampledLoop.proportional(kc, km, tm, ts, d)
    want = np.sort_complex(control.feedback(_oracle_loop(kc, km, tm, ts, d), 1).poles())
    got = np.sort_complex(loop.poles[np.abs(loop.poles) > 1e-12])
    want = want[np.abs(want) > 1e-12]
    np.testing.assert_allclose(got, want, atol=1e-10)


@pytest.mark.parametrize(("kc", "km", "tm", "ts", "d"), CASES)
def test_margins_match_python_control(kc: float, km: float, tm: float, ts: float, d: int) -> None:
    m = SampledLoop.proportional(kc, km, tm, ts, d).margins()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, _, wpc, wgc, _ = control.stability_margins(_oracle_loop(kc, km, tm, ts, d))
    # python-control falls back to a frequency-response search for discrete loops: 1e-4
    assert m.gain_margin == pytest.approx(gm, rel=1e-4)
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-3)
    assert m.phase_crossover_rad_s == pytest.approx(wpc, rel=1e-4)
    assert m.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-4)


@pytest.mark.parametrize(("kc", "km", "tm", "ts", "d"), CASES)
def test_gain_limit_is_where_a_pole_reaches_the_circle(kc: float, km: float, tm: float,
                                                        ts: float, d: int) -> None:
    loop = SampledLoop.proportional(kc, km, tm, ts, d)
    k = kc * loop.gain_limit
    below = SampledLoop.proportional(k * (1 - 1e-7), km, tm, ts, d)
    above = SampledLoop.proportional(k * (1 + 1e-7), km, tm, ts, d)
    assert below.max_pole_radius < 1.0 < above.max_pole_radius
    assert abs(loop.critical_pole) == pytest.approx(1.0, abs=1e-9)


def test_continuous_margins_closed_forms_match_python_control() -> None:
    loop = SampledLoop.proportional(4.0, 7.0, 0.1, 0.005)
    m = loop.continuous_margins()
    lc = control.tf([28.0], [0.1, 1.0, 0.0])
    gm, pm, _, _, wgc, _ = control.stability_margins(lc)
    assert math.isinf(m.gain_margin) and math.isinf(gm)
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-9)
    assert m.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-9)
    assert m.bandwidth_rad_s == pytest.approx(control.bandwidth(control.feedback(lc, 1)), rel=1e-6)


def test_sampled_bandwidth_and_peak_sensitivity_from_a_fine_search() -> None:
    loop = SampledLoop.proportional(4.0, 7.0, 0.1, 0.005)
    m = loop.margins()
    w = np.linspace(1e-3, math.pi / 0.005 * 0.999999, 400_000)
    fr = loop.frequency_response(w)
    t = np.abs(fr["T"])
    target = t[0] * 10 ** (-3.0 / 20.0)  # 3 dB, as control.bandwidth
    assert m.bandwidth_rad_s == pytest.approx(w[np.argmax(t < target)], rel=1e-4)
    assert m.peak_sensitivity == pytest.approx(np.max(np.abs(fr["S"])), rel=1e-4)


@settings(max_examples=25, deadline=None)
@given(kc=st.floats(0.3, 25.0), km=st.floats(1.0, 15.0), tm=st.floats(0.02, 0.4),
       delay=st.integers(0, 3))
def test_peak_sensitivity_is_the_top_of_a_fine_search(kc: float, km: float, tm: float,
                                                      delay: int) -> None:
    # the peak from the slope's closed form (loop._peak_on_circle) is the maximum of |S| on
    # the unit circle: not below a two-level search of it, and above it only by what that
    # search's spacing misses (second order at the top)
    loop = SampledLoop.proportional(kc, km, tm, 0.005, delay)

    def s_abs(w: np.ndarray) -> np.ndarray:
        return np.abs(loop.frequency_response(w)["S"])

    w = np.linspace(1e-3, math.pi / 0.005 * (1 - 1e-9), 200_000)
    i = int(np.argmax(s_abs(w)))  # then 200,000 points between the neighbours of the top
    near = np.linspace(w[max(i - 1, 0)], w[min(i + 1, w.size - 1)], 200_000)
    fine = float(np.max(s_abs(near)))
    peak = loop.margins().peak_sensitivity
    assert fine <= peak * (1 + 1e-12)
    assert peak == pytest.approx(fine, rel=1e-10)


@pytest.mark.parametrize(("kc", "km", "tm"), [(4.0, 7.0, 0.1), (0.2, 3.0, 0.05),
                                               (40.0, 12.0, 0.3), (1e-3, 7.0, 0.1)])
def test_continuous_peak_sensitivity_closed_form(kc: float, km: float, tm: float) -> None:
    # max |S(jw)| of Kc Km / (s (Tm s + 1)): the closed form against python-control's stability
    # margin (1 / min |1 + L|) and a fine search
    m = SampledLoop.proportional(kc, km, tm, 0.005).continuous_margins()
    _, _, sm, _, _, _ = control.stability_margins(kc * control.tf([km], [tm, 1, 0]))
    assert m.peak_sensitivity == pytest.approx(1 / sm, rel=1e-9)
    def s_abs(w: np.ndarray) -> np.ndarray:
        s = 1j * w
        return np.abs(s * (tm * s + 1) / (tm * s * s + s + kc * km))

    w = np.geomspace(1e-4, 1e5, 200_000)
    i = int(np.argmax(s_abs(w)))
    fine = float(np.max(s_abs(np.linspace(w[i - 1], w[i + 1], 200_000))))
    assert fine <= m.peak_sensitivity * (1 + 1e-12)
    assert m.peak_sensitivity == pytest.approx(fine, rel=1e-10)


@pytest.mark.parametrize("d", [0, 1])
def test_triangle_response_matches_forced_response(d: int) -> None:
    loop = SampledLoop.proportional(4.0, 7.0, 0.1, 0.005, d)
    res = loop.triangle_response(210.0, 1 / 6)
    t, r = triangle_reference(0.005, 210.0, 1 / 6)
    cl = control.feedback(_oracle_loop(4.0, 7.0, 0.1, 0.005, d), 1)
    y = control.forced_response(cl, t, r).outputs
    np.testing.assert_allclose(res.theta_deg, y, atol=1e-8)
    # u = e * Kc delayed; e = r - y
    e = r - y
    u = 4.0 * np.concatenate([np.zeros(d), e[: e.size - d]])
    np.testing.assert_allclose(res.u_pct, u, atol=1e-8)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(kc=st.floats(0.5, 30.0), km=st.floats(3.0, 12.0), tm=st.floats(0.03, 0.3),
       d=st.integers(0, 2))
def test_ramp_error_fvt_equals_velocity_constant(kc: float, km: float, tm: float, d: int) -> None:
    # Analytic: a type-1 loop's ramp error is speed / (Kc Km) (ZOH keeps Kv, z^-d is 1 at z=1)
    loop = SampledLoop.proportional(kc, km, tm, 0.005, d)
    if loop.stable:
        assert loop.ramp_error_deg(210.0) == pytest.approx(210.0 / (kc * km), rel=1e-7)
    else:
        assert math.isinf(loop.ramp_error_deg(210.0))


def test_ramp_error_of_a_dynamic_controller_matches_a_long_simulation() -> None:
    # a lead controller (Tustin of (0.1 s + 1)/(0.02 s + 1), gain 3): the FVT value against the
    # error at the end of a 20 s ramp
    c = control.c2d(control.tf([0.3, 3.0], [0.02, 1.0]), 0.005, method="tustin")
    num = tuple(float(v) for v in c.num[0][0])
    den = tuple(float(v) for v in c.den[0][0])
    loop = SampledLoop(discrete_tf(num, den, on="error"), 7.0, 0.1, 0.005)
    t = np.arange(4001) * 0.005
    _, y = loop.respond(210.0 * t)
    assert loop.ramp_error_deg(210.0) == pytest.approx(210.0 * t[-1] - y[-1], rel=1e-6)
    assert loop.ramp_error_deg(210.0) == pytest.approx(210.0 / (3.0 * 7.0), rel=1e-9)


def test_open_loop_inverse_is_stable_in_series_and_marginal_as_feedback() -> None:
    c_ol = open_loop_inverse(6.95, 0.095, 0.02, 0.005)
    series = SampledLoop(c_ol, 7.0, 0.1, 0.005)
    assert series.stable and not series.feedback
    assert series.dc_gain == pytest.approx(7.0 / 6.95, rel=1e-9)  # y(inf) = Km / Km0
    assert math.isinf(series.ramp_error_deg(210.0))  # T(1) != 1: the ramp error grows
    as_fb = SampledLoop(discrete_tf(c_ol.num, c_ol.den, on="error"), 7.0, 0.1, 0.005)
    assert as_fb.max_pole_radius == pytest.approx(1.0, abs=1e-9)  # the integrator's pole
    assert not as_fb.stable and as_fb.gain_limit == 0.0


def test_unstable_loop_responses_grow_without_error() -> None:
    loop = SampledLoop.proportional(200.0, 7.0, 0.1, 0.005)
    assert not loop.stable
    r = triangle_reference(0.005, 210.0, 1 / 6)[1]
    assert loop.peak_command_pct(r) > 1e30  # grows without bound, never a warning


def test_open_loop_has_no_feedback_margins() -> None:
    with pytest.raises(ParameterError, match="open-loop series has no feedback margins"):
        SampledLoop(open_loop_inverse(6.95, 0.095, 0.02, 0.005), 7.0, 0.1, 0.005).margins()


def test_bad_loops_are_refused() -> None:
    with pytest.raises(ParameterError, match="km"):
        SampledLoop(proportional(4.0), -7.0, 0.1, 0.005)
    with pytest.raises(ParameterError, match="delay_samples"):
        SampledLoop(proportional(4.0), 7.0, 0.1, 0.005, -1)


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_quantised_response_reduces_to_lfilter_without_quantisers(delay: int) -> None:
    # With a vanishing encoder step and no command rounding the difference-equation loop is the
    # linear one: the same samples as lfilter on the loop's transfer functions.
    loop = SampledLoop.proportional(3.4, 6.9, 0.1, 0.005, delay)
    ref = 210.0 * np.arange(400) * 0.005
    u, y = loop.respond(ref)
    uq, yq = loop.respond_quantised(ref, resolution_deg=1e-12, integer_command=False)
    # respond() gives the applied (delayed) command, respond_quantised() the controller output
    # when it is computed: the same samples shifted by the delay.
    assert np.allclose(uq[: uq.size - delay], u[delay:], rtol=0, atol=1e-8)
    assert np.allclose(yq, y, rtol=0, atol=1e-8)


def test_quantised_response_uses_whole_degrees_and_percents() -> None:
    # Kc = 0.5 on a 1 deg step reference: the encoder reads 0 until the wheel passes 0.5 deg, so
    # the controller output is a multiple of 0.5 and the applied command (rounded) moves in 1 %.
    loop = SampledLoop.proportional(0.5, 6.9, 0.1, 0.005)
    u, y = loop.respond_quantised(np.full(200, 10.0))
    assert np.allclose(u * 2, np.round(u * 2))
    assert u[0] == 5.0 and np.all(np.isfinite(y))



def _quantised_in_python(loop: SampledLoop, ref: np.ndarray, res: float, integer: bool
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The quantised loop as it was written in Python before it was compiled (the reference
    of the compiled kernel, ev3drive.model._quantised)."""
    r = np.asarray(ref, dtype=float)
    b, a = loop.plant_z
    n, d = loop.controller_z
    ff = np.asarray(loop.controller.ff_num, dtype=float)
    dl = loop.delay_samples
    nk = r.size
    y, u, e, v = (np.zeros(nk) for _ in range(4))
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(nk):
            acc = sum(b[i] * v[k - i] for i in range(1, min(b.size, k + 1)))
            acc -= sum(a[i] * y[k - i] for i in range(1, min(a.size, k + 1)))
            y[k] = acc / a[0]
            meas = math.floor(y[k] / res + 0.5) * res if math.isfinite(y[k]) else y[k]
            e[k] = (r[k] - meas) if loop.feedback else r[k]
            acc = sum(n[i] * e[k - i] for i in range(min(n.size, k + 1)))
            acc += sum(ff[i] * r[k - i] for i in range(min(ff.size, k + 1)))
            acc -= sum(d[i] * u[k - i] for i in range(1, min(d.size, k + 1)))
            u[k] = acc / d[0]
            if k + dl < nk:
                c = u[k]
                if integer and math.isfinite(c):
                    c = round_half_away(c)  # the firmware's rounding, exact for every double
                v[k + dl] = c
    return u, y


@settings(max_examples=60, deadline=None)
@given(kc=st.floats(0.05, 60.0), km=st.floats(0.5, 20.0), tm=st.floats(0.01, 0.5),
       delay=st.integers(0, 4), res=st.sampled_from([1.0, 0.5, 1e-9]),
       integer=st.booleans(), kind=st.sampled_from(["p", "lag", "series"]))
def test_compiled_quantised_loop_is_the_python_loop_bit_for_bit(
        kc: float, km: float, tm: float, delay: int, res: float, integer: bool,
        kind: str) -> None:
    # unstable loops included (large Kc, long delay): their overflow to inf/nan must match too
    if kind == "p":
        loop = SampledLoop.proportional(kc, km, tm, 0.005, delay)
    else:  # a first-order controller on the error, or in series on the reference
        ctrl = discrete_tf([kc, -0.6 * kc], [1.0, -0.9], "error" if kind == "lag" else
                           "reference")
        loop = SampledLoop(ctrl, km, tm, 0.005, delay)
    ref = triangle_reference(0.005, 210.0, 1 / 6, 2)[1]
    got = loop.respond_quantised(ref, res, integer)
    want = _quantised_in_python(loop, ref, res, integer)
    for g, w in zip(got, want, strict=True):
        assert g.tobytes() == w.tobytes()


# --- the stability limit from the unit-circle crossings (no search over the gain) ---------


def test_unit_circle_gains_of_hand_solved_polynomials() -> None:
    from ev3drive.model.unit_circle import unit_circle_gains

    # 1 + (k - 0.5) z^-1: the root 0.5 - k reaches -1 at k = 1.5 (and +1 at k = -0.5 < 0)
    np.testing.assert_allclose(unit_circle_gains(np.array([1.0, -0.5]), np.array([0.0, 1.0])),
                               [1.5], rtol=1e-15)
    # (1 - 0.25 z^-2) + k z^-2: roots +-sqrt(0.25 - k) j, on the circle at k = 1.25
    np.testing.assert_allclose(
        unit_circle_gains(np.array([1.0, 0.0, -0.25]), np.array([0.0, 0.0, 1.0])), [1.25],
        rtol=1e-14)
    assert unit_circle_gains(np.array([1.0]), np.array([0.0])).size == 0


def test_the_public_path_serves_every_part_of_the_loop() -> None:
    """``ev3drive.model.loop`` re-exports the names of the loop's modules, the same objects."""
    import ev3drive.model.loop as loop
    from ev3drive.model import feedback, margins, proportional_loop, reference, sampled_loop

    homes = {"SampledLoop": sampled_loop, "CommandResponse": sampled_loop,
             "Margins": margins, "FeedbackAnalysis": feedback, "analyze_feedback": feedback,
             "triangle_reference": reference, "reference_samples": reference,
             "peak_command_pct": proportional_loop, "ramp_error_deg": proportional_loop,
             "stability_limit_kc": proportional_loop, "command_response": proportional_loop,
             "closed_loop_poles": proportional_loop, "max_pole_radius": proportional_loop}
    for name, home in homes.items():
        assert getattr(loop, name) is getattr(home, name), name
    assert set(homes) <= set(loop.__all__)
