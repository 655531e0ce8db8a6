"""Certification of any controller over the box (ev3drive.design.certify) against brute force.

The oracle is an independent simulation of the linear sampled-data loop: the plant from
python-control's ``c2d(G, Ts, 'zoh')``, the controller's difference equation stepped sample by
sample, vectorised over an 11 x 11 grid of the box.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from ev3drive.design.certify import (
    certify_box,
    path_from_angles,
    push_response,
    torque_per_pct,
    two_wheel_response,
)
from ev3drive.design.families import PIDDesign, ProportionalDesign, TwoDOFDesign
from ev3drive.design.recommendation import spec_headroom
from ev3drive.errors import Ev3DriveError
from ev3drive.model.controllers import DiscreteController, open_loop_inverse
from ev3drive.model.params import LAB_MODEL_BOX, FeedbackSpecs, ModelRanges
from ev3drive.model.reference import reference_samples
from ev3drive.model.sampled_loop import SampledLoop

SPECS = FeedbackSpecs()
IDENT = ModelRanges(7.41, 0.101, 6.10, 7.90, 0.0756, 0.108)


def _brute(c: DiscreteController, kms: np.ndarray, tms: np.ndarray, specs: FeedbackSpecs,
           ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(max |u|, r - y at the end)`` at every (Km, Tm), all points stepped together."""
    b = np.empty((kms.size, 3))
    a = np.empty((kms.size, 3))
    for i, (km, tm) in enumerate(zip(kms, tms, strict=True)):
        gd = control.c2d(control.tf([km], [tm, 1.0, 0.0]), specs.ts_s, method="zoh")
        nb, da = (np.asarray(x[0][0], dtype=float) for x in (gd.num, gd.den))
        b[i] = np.concatenate([np.zeros(3 - nb.size), nb]) / da[0]
        a[i] = da / da[0]
    n, d, ff = (np.asarray(x, dtype=float) for x in (c.num, c.den, c.ff_num or (0.0,)))
    nk, npt, dl = ref.size, kms.size, specs.delay_samples
    y = np.zeros((nk, npt))
    u = np.zeros((nk, npt))
    e = np.zeros((nk, npt))
    v = np.zeros((nk + dl, npt))
    for k in range(nk):
        y[k] = sum(b[:, i] * v[k - i] for i in range(1, 3) if k - i >= 0) - sum(
            a[:, i] * y[k - i] for i in range(1, 3) if k - i >= 0)
        e[k] = ref[k] - y[k]
        u[k] = (sum(n[i] * e[k - i] for i in range(n.size) if k - i >= 0)
                + sum(ff[i] * ref[k - i] for i in range(ff.size) if k - i >= 0)
                - sum(d[i] * u[k - i] for i in range(1, d.size) if k - i >= 0)) / d[0]
        v[k + dl] = u[k]
    return np.max(np.abs(u), axis=0), e[-1]


def _grid(ranges: ModelRanges, m: int = 11) -> tuple[np.ndarray, np.ndarray]:
    km, tm = np.meshgrid(np.linspace(ranges.km_min, ranges.km_max, m),
                         np.linspace(ranges.tm_min_s, ranges.tm_max_s, m))
    return km.ravel(), tm.ravel()


def test_p_certificate_equals_the_proportional_headroom() -> None:
    kc = 3.3620507861052062
    cert = certify_box(ProportionalDesign(0.005, kc=kc), LAB_MODEL_BOX, SPECS, refine=False,
                       metrics=False)
    h = spec_headroom(kc, LAB_MODEL_BOX, SPECS)
    assert math.isclose(cert.headroom("ramp")[0], h.ramp, rel_tol=1e-12)
    assert math.isclose(cert.headroom("saturation")[0], h.saturation, rel_tol=1e-12)
    assert math.isclose(cert.headroom("stability")[0], h.stability, rel_tol=1e-9)
    assert cert.binding == "saturation"
    assert cert.worst.where == "corner (Km_min, Tm_max)"
    assert round(cert.min_headroom, 4) == 0.0848
    assert len(cert.points) == 25


@pytest.mark.parametrize(("design", "ranges", "specs"), [
    (PIDDesign(0.005, kp=2.69, ti_s=0.41, td_s=0.024, n_filter=8.0), LAB_MODEL_BOX, SPECS),
    (PIDDesign(0.010, kp=2.69, ti_s=0.41, td_s=0.024, n_filter=8.0), IDENT,
     FeedbackSpecs(ts_s=0.010, delay_samples=1)),
    (TwoDOFDesign(0.005, feedback=ProportionalDesign(0.005, kc=1.5), km0=6.95, tm0_s=0.095,
                  to_s=0.04), LAB_MODEL_BOX, SPECS),
], ids=["pid-5ms", "pid-10ms-delay-ident", "2dof"])
def test_certificate_against_brute_force_on_a_fine_grid(design: object, ranges: ModelRanges,
                                                        specs: FeedbackSpecs) -> None:
    cert = certify_box(design, ranges, specs)
    kms, tms = _grid(ranges)
    peak, _ = _brute(design.controller(), kms, tms, specs, reference_samples(specs))
    brute_sat = float(np.min(1.0 - peak / specs.u_limit_pct))
    got_sat = cert.headroom("saturation")[0]
    # the certificate's worst is never better than the fine grid's (the search only lowers
    # it) and here the worst sits on a corner both evaluate
    # (1e-8: the PID's coefficients of +/-26 round differently in the two recursions)
    assert got_sat <= brute_sat + 1e-8
    assert abs(got_sat - brute_sat) < 1e-8
    # ramp error: a 40 s ramp from rest has settled; its last error is the steady error
    nk = int(40.0 / specs.ts_s)
    ramp = specs.speed_deg_s * np.arange(nk) * specs.ts_s
    _, e_end = _brute(design.controller(), kms, tms, specs, ramp)
    brute_ramp = float(np.min(1.0 - np.abs(e_end) / specs.ramp_error_limit_deg))
    assert abs(cert.headroom("ramp")[0] - brute_ramp) < 1e-6
    assert cert.passed


def test_stability_verdicts_match_brute_force_divergence() -> None:
    # a PID too hot for 10 ms with a delay: unstable at the fast corners (Tm_min), not all over
    specs = FeedbackSpecs(ts_s=0.010, delay_samples=1)
    hot = PIDDesign(0.010, kp=20.0, ti_s=0.2, td_s=0.05, n_filter=10.0)
    cert = certify_box(hot, LAB_MODEL_BOX, specs, metrics=False, refine=False)
    kms = np.array([p.km for p in cert.points])
    tms = np.array([p.tm_s for p in cert.points])
    with np.errstate(over="ignore", invalid="ignore"):
        _, e_end = _brute(hot.controller(), kms, tms, specs, np.ones(int(30.0 / specs.ts_s)))
    diverged = ~np.isfinite(e_end) | (np.abs(e_end) > 1e3)
    stable = np.array([p.checks[0].passed for p in cert.points])
    assert 0 < int(diverged.sum()) < diverged.size  # some points each way
    np.testing.assert_array_equal(stable, ~diverged)
    assert not cert.passed
    assert cert.binding == "stability"
    assert cert.headroom("stability")[0] == -math.inf


def test_push_response_against_brute_force() -> None:
    loop = SampledLoop.proportional(3.4, 6.5, 0.12, 0.005, 1)
    d_pct = 0.06 / torque_per_pct()
    y, peak, settle = push_response(loop, d_pct, 0.5)
    # brute force: the same loop with the offset added at the plant input, reference at rest
    gd = control.c2d(control.tf([6.5], [0.12, 1.0, 0.0]), 0.005, method="zoh")
    dist = np.zeros(y.size)
    dist[:100] = d_pct
    t = np.arange(y.size) * 0.005
    closed = control.feedback(gd, 3.4 * control.tf([1.0], [1.0, 0.0], 0.005))
    want = control.forced_response(closed, T=t, U=dist).outputs
    np.testing.assert_allclose(y, want, rtol=0, atol=1e-9)
    assert math.isclose(peak, float(np.max(np.abs(want))), rel_tol=1e-12)
    last_out = np.flatnonzero(np.abs(want) > 1.0)[-1]
    assert settle == (last_out + 1) * 0.005
    # the built-in robot: eta Ke Voc slope / (100 R), mean of left (Ke 0.476, R 5.6) and
    # right (Ke 0.465, R 5.4) with eta 0.6, Voc 7.4 V, slope 0.95
    assert round(torque_per_pct(), 7) == 0.0036087


def test_two_wheels_without_sync_are_the_single_loops_and_the_path_is_the_body() -> None:
    c = ProportionalDesign(0.005, kc=3.4).controller()
    ref = 210.0 * np.arange(600) * 0.005
    u, th = two_wheel_response(c, ((7.0, 0.1), (7.35, 0.1)), ref, 0.005, 1)
    for w, km in enumerate((7.0, 7.35)):
        np.testing.assert_allclose(th[w], SampledLoop(c, km, 0.1, 0.005, 1).respond(ref)[1],
                                   rtol=0, atol=1e-9)
    # spinning on the spot: right forward, left back by the same angle: no travel, heading
    # r (thR - thL) / (2 b) = 0.028 x 2 x 90 deg / 0.12
    x, y, psi = path_from_angles(np.array([[0.0, -90.0], [0.0, 90.0]]))
    assert np.allclose(x, 0.0) and np.allclose(y, 0.0)
    assert math.isclose(psi[-1], 0.028 * 180.0 / 0.12, rel_tol=1e-12)


def test_certify_refuses_an_open_loop_controller_and_a_ts_mismatch() -> None:
    with pytest.raises(Ev3DriveError, match="input='error'"):
        certify_box(open_loop_inverse(6.95, 0.095, 0.02, 0.005), LAB_MODEL_BOX, SPECS)
    with pytest.raises(Ev3DriveError, match="Ts differs"):
        certify_box(ProportionalDesign(0.01, kc=3.0), LAB_MODEL_BOX, SPECS)


@pytest.mark.parametrize("design", [PIDDesign(0.005, kp=2.69, ti_s=0.41, td_s=0.024),
                                    TwoDOFDesign(0.005, feedback=ProportionalDesign(
                                        0.005, kc=30.0), to_s=0.0277)],
                         ids=["pid", "2dof-unstable"])
def test_certify_only_some_metrics_keeps_the_verdicts(design: object) -> None:
    # the optimiser's search asks for the tracking metrics only; the verdicts, the headroom
    # and the metrics it asked for are the full certificate's
    full = certify_box(design, LAB_MODEL_BOX, n=3, refine=False)
    part = certify_box(design, LAB_MODEL_BOX, n=3, refine=False, only={"tracking"})
    assert [p.headroom for p in part.points] == [p.headroom for p in full.points]
    assert part.min_headroom == full.min_headroom and part.binding == full.binding
    assert part.worst_metric("tracking_rms_deg") == full.worst_metric("tracking_rms_deg")
    assert all(set(p.metrics) == {"tracking_peak_deg", "tracking_rms_deg"}
               for p in part.points)
    assert math.isnan(part.worst_metric("phase_margin_deg")[0])
    assert not math.isnan(full.worst_metric("phase_margin_deg")[0])
    with pytest.raises(Ev3DriveError, match="only"):
        certify_box(design, LAB_MODEL_BOX, n=2, refine=False, only={"speed"})


def test_unstable_certificate_prints_unstable_not_minus_inf() -> None:
    cert = certify_box(ProportionalDesign(0.005, kc=100.0), LAB_MODEL_BOX, SPECS, refine=False,
                       metrics=False)
    assert cert.unstable is True
    assert (cert.min_headroom, cert.binding) == (-math.inf, "stability")
    assert cert.headroom_text("saturation") == "unstable at corner (Km_min, Tm_min)"
    assert "smallest headroom unstable (stability) at corner (Km_min, Tm_min)" in repr(cert)
    assert "inf %" not in repr(cert)
    assert cert.summary()["unstable"] is True
