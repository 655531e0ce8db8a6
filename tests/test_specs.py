"""The one spec judge (ev3drive.specs.judge): the same verdict wherever the question is asked.

Numbers measured on the built-in robot (triangle for two periods, a 3 s hold, the last 2 s
judged): Kc = 3.5 and 4 come to rest (0 encoder reversals); Kc = 60 and 200 chatter at 11-13.5 Hz
(44-54 reversals) inside the gear play; C_OL's coefficients used as error feedback chatter by
one count (132 reversals) and lag the ramp by about 500 deg.
"""

from __future__ import annotations

import json
import math

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.apps.studio.controls import parse_controls
from ev3drive.apps.studio.views import update_views
from ev3drive.design.proportional import check_point
from ev3drive.model.controllers import discrete_tf, open_loop_inverse, proportional
from ev3drive.model.params import FeedbackSpecs, LabParams
from ev3drive.model.sampled_loop import SampledLoop
from ev3drive.specs.judge import SETTLE_REVERSALS, judge_linear, worst_by_spec
from ev3drive.validate.verify import verify_controller

runner = CliRunner()


@pytest.mark.parametrize("kc", [60.0, 200.0])
def test_high_gains_fail_stability_on_the_robot_with_the_oscillation_named(kc: float) -> None:
    v = verify_controller("closed-loop", lab=LabParams(kc=kc))
    st = [c for c in v.checks if c.spec == "stable"]
    assert st and all(c.status == "fail" for c in st)
    assert all("sustained oscillation" in c.detail and "Hz" in c.detail for c in st)
    assert all(c.measured > 10 * SETTLE_REVERSALS for c in st)
    # specs 2 and 3 of a loop that does not converge say so instead of passing
    rest = [c for c in v.checks if c.spec != "stable"]
    assert all(c.status == "not meaningful" and not c.passed for c in rest)


@pytest.mark.parametrize("kc", [2.0, 10.0, 20.0, 40.0])
def test_gains_up_to_40_come_to_rest(kc: float) -> None:
    # the judge's docstring and the README: Kc 2-40 leave the encoder still during the hold
    v = verify_controller("closed-loop", lab=LabParams(kc=kc))
    assert all(c.passed and c.measured == 0 for c in v.checks if c.spec == "stable")


@pytest.mark.parametrize("kc", [60.0, 200.0])
def test_high_gains_chatter_at_11_to_13_5_hz(kc: float) -> None:
    v = verify_controller("closed-loop", lab=LabParams(kc=kc))
    freqs = [float(c.detail.split("at about ")[1].split(" Hz")[0])
             for c in v.checks if c.spec == "stable"]
    assert freqs and all(11.0 <= f <= 13.5 for f in freqs), freqs


@pytest.mark.parametrize("kc", [3.5, 4.0])
def test_lab_gains_pass_every_spec_on_the_robot(kc: float) -> None:
    v = verify_controller("closed-loop", lab=LabParams(kc=kc))
    assert v.passed, [c.detail for c in v.failures()]
    assert all(c.measured == 0 for c in v.checks if c.spec == "stable")


def test_open_loop_inverse_as_feedback_fails() -> None:
    c = open_loop_inverse(6.95, 0.095, 0.02, 0.005)
    fb = discrete_tf(c.num, c.den, on="error")
    v = verify_controller("closed-loop", controller=fb)
    assert not v.passed
    assert all(c.status == "fail" for c in v.checks if c.spec == "stable")
    # the linear judge agrees: the integrator's pole stays on the unit circle
    lin = judge_linear(SampledLoop(fb, 6.95, 0.095, 0.005), FeedbackSpecs())
    assert lin[0].status == "fail" and "cancels the integrator" in lin[0].detail
    assert [c.status for c in lin[1:]] == ["not meaningful", "not meaningful"]


def test_cli_verify_kc_60_exits_1_with_spec_1_failed() -> None:
    res = runner.invoke(app, ["verify", "--controller", "closed-loop", "--kc", "60", "--json"])
    assert res.exit_code == 1
    doc = json.loads(res.stdout)
    st = [c for c in doc["checks"] if c["spec"] == "stable"]
    assert st and all(not c["passed"] and "sustained oscillation" in c["detail"] for c in st)
    assert doc["scope_note"].startswith("design certifies the worst case")


@pytest.mark.parametrize("kc", [3.5, 4.0])
def test_cli_verify_lab_gains_exit_0(kc: float) -> None:
    res = runner.invoke(app, ["verify", "--controller", "closed-loop", "--kc", str(kc),
                              "--json"])
    assert res.exit_code == 0, res.stdout


@pytest.mark.parametrize("kc", [4.0, 80.0])
def test_cli_studio_and_design_give_one_answer(kc: float) -> None:
    """The studio's spec panel is the library's judge: same status and values as verify and
    as the design's point check."""
    views = update_views(parse_controls({"kc": kc, "km": 7.0, "tm_s": 0.1}))
    rows = {r["key"]: r for r in views["specs"]}
    ver = verify_controller("closed-loop", lab=LabParams(kc=kc, km=7.0, tm_s=0.1))
    worst = worst_by_spec(list(ver.checks))  # the studio shows the worse wheel
    for key, spec in (("stability", "stable"), ("ramp", "ramp_error"),
                      ("saturation", "no_saturation")):
        assert rows[key]["robot"]["status"] in {"pass", "fail", "not meaningful"}
        assert (rows[key]["robot"]["status"] == "pass") == all(
            c.passed for c in ver.checks if c.spec == spec)
        if math.isfinite(worst[spec].measured) and spec == "stable":
            assert rows[key]["robot"]["value"] == pytest.approx(worst[spec].measured)
    point = check_point(kc, 7.0, 0.1, FeedbackSpecs())
    lin = judge_linear(SampledLoop(proportional(kc), 7.0, 0.1, 0.005), FeedbackSpecs())
    assert rows["stability"]["linear"]["ok"] == point.stable == lin[0].passed
    assert rows["saturation"]["linear"]["ok"] == point.saturation_ok == lin[2].passed


def test_design_states_its_scope_and_timing(tmp_path) -> None:
    res = runner.invoke(app, ["design", "--no-figures", "--json", "--delay", "1",
                              "--out", str(tmp_path / "d")])
    assert res.exit_code == 0
    doc = json.loads(res.stdout)
    assert doc["scope"].startswith("worst case over the (Km, Tm) box")
    assert doc["timing_assumption"] == ("Ts = 5 ms, 1 sample of computation delay "
                                        "(u[k] = Kc e[k-1])")
    assert doc["interval"]["timing_assumption"] == doc["timing_assumption"]
    wc = doc["worst_corner"]
    assert wc["margins_sampled"]["phase_margin_deg"] <= (
        doc["recommended"]["margins_sampled"]["phase_margin_deg"])


# --- optional margin targets ------------------------------------------------------------------


@pytest.mark.parametrize("kc", [1.0, 4.0, 20.0, 60.0])
def test_margin_targets_pass_exactly_when_the_margin_reaches_them(kc):
    from ev3drive.model.sampled_loop import SampledLoop
    from ev3drive.specs.judge import judge_margin_targets

    loop = SampledLoop.proportional(kc, 6.95, 0.095, 0.005)
    m = loop.margins()
    if not loop.stable:
        checks = judge_margin_targets(m, False, gain_margin_db=0.0, phase_margin_deg=0.0)
        assert [c.status for c in checks] == ["not meaningful"] * 2
        assert not any(c.passed for c in checks)
        return
    for gm_t, pm_t in ((m.gain_margin_db - 0.01, m.phase_margin_deg - 0.01),
                       (m.gain_margin_db + 0.01, m.phase_margin_deg + 0.01)):
        gm, pm = judge_margin_targets(m, True, gain_margin_db=gm_t, phase_margin_deg=pm_t)
        assert gm.passed is (gm_t <= m.gain_margin_db) and pm.passed is (pm_t <=
                                                                          m.phase_margin_deg)
        assert gm.margin == pytest.approx(m.gain_margin_db - gm_t)
        assert gm.unit == "dB" and pm.unit == "deg"
    assert judge_margin_targets(m, True) == ()


@pytest.mark.parametrize("kc", [0.5, 2.0, 2.87, 2.88, 4.0, 10.0])
def test_the_ramp_bound_on_l_is_the_linear_ramp_spec(kc):
    """Kv = Kc Km against v / limit gives the same verdict as the final-value ramp error."""
    import numpy as np

    from ev3drive.analysis.frequency import ramp_error_bound
    from ev3drive.model.params import FeedbackSpecs
    from ev3drive.model.sampled_loop import SampledLoop
    from ev3drive.specs.judge import judge_linear

    specs, km = FeedbackSpecs(), 6.95
    loop = SampledLoop.proportional(kc, km, 0.095, 0.005)
    ramp = next(c for c in judge_linear(loop, specs) if c.spec == "ramp_error")
    rb = ramp_error_bound(kc * km, specs.speed_deg_s, specs.ramp_error_limit_deg,
                          np.geomspace(0.01, 600, 200))
    assert rb.kv_min == pytest.approx(20.0)  # 5 % of the speed x 1 s: v / (0.05 v)
    if ramp.status != "not meaningful":
        assert rb.met is ramp.passed
    assert rb.w_rad_s.max() < rb.kv_min and rb.bound_db.min() > 0
