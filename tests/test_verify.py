"""Validation on the detailed robot: spec checks, robustness, model comparison, paths."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.errors import ParameterError
from ev3drive.model.controllers import open_loop_inverse, proportional
from ev3drive.model.params import FeedbackSpecs, LabParams, RobotParams
from ev3drive.model.proportional_loop import command_response
from ev3drive.model.signals import triangle_wave
from ev3drive.sim.config import SimConfig
from ev3drive.validate.detailed_vs_linear import compare_with_model, linear_response, path_study
from ev3drive.validate.verify import (
    make_controller,
    sample_robots,
    verify_controller,
    verify_robustness,
)

runner = CliRunner()
LAB = LabParams(kc=3.6)


def test_recommended_feedback_passes_every_spec_with_numbers():
    v = verify_controller("closed-loop", lab=LAB)
    assert v.passed
    by = {(c.spec, c.wheel): c for c in v.checks}
    # ramp error on the detailed robot near speed / (Kc Km) = 210 / (3.6 * 7) = 8.3 deg
    for w in ("left", "right"):
        assert 7.0 < by[("ramp_error", w)].measured < 9.5
        assert by[("ramp_error", w)].limit == pytest.approx(10.5)
        assert 60 < by[("no_saturation", w)].measured < 100
        assert by[("stable", w)].margin > 0


def test_open_loop_fails_the_ramp_spec_on_the_detailed_robot():
    # C_OL inverts one nominal model; the real motors differ, so the ramp error grows
    v = verify_controller("open-loop", lab=LAB)
    ramp = [c for c in v.checks if c.spec == "ramp_error"]
    assert not any(c.passed for c in ramp)
    assert all(c.measured > 10.5 for c in ramp)


def test_too_high_gain_reports_the_saturation_time_and_wheel():
    v = verify_controller("closed-loop", lab=LAB, controller=proportional(12.0))
    fails = v.failures()
    assert fails and {c.spec for c in fails} == {"no_saturation"}
    assert "first saturation at" in fails[0].detail and fails[0].wheel in fails[0].detail
    assert fails[0].measured > 100


def test_robustness_is_reproducible_and_names_the_worst_robot():
    a = verify_robustness("closed-loop", lab=LAB, n_robots=30, seed=3)
    b = verify_robustness("closed-loop", lab=LAB, n_robots=30, seed=3)
    assert json.dumps(a.to_dict(), sort_keys=True) == json.dumps(b.to_dict(), sort_keys=True)
    assert len(a.variants) == 37 and a.passed
    worst = a.worst()
    assert set(worst) == {"stable", "ramp_error", "no_saturation"}
    # the worst ramp error is a robot at least as bad as the nominal one
    nominal = [c for c in a.checks[0] if c.spec == "ramp_error"]
    assert worst["ramp_error"][0].measured >= max(c.measured for c in nominal)
    c = verify_robustness("closed-loop", lab=LAB, n_robots=30, seed=4)
    assert c.to_dict() != a.to_dict()


def test_robustness_batch_agrees_with_single_verification():
    variants = sample_robots(2, seed=0)
    rob = verify_robustness("closed-loop", lab=LAB, n_robots=2, seed=0)
    low = RobotParams().with_battery(7.0)
    single = verify_controller("closed-loop", lab=LAB, robot=low)
    i = [v.label for v in variants].index("battery 7.0 V")
    for c_batch, c_one in zip(rob.checks[i], single.checks, strict=True):
        assert c_batch.measured == pytest.approx(c_one.measured, rel=1e-12)


def test_linear_response_matches_the_design_loop():
    # the feedback branch of linear_response must equal feedback.command_response (lfilter)
    specs = FeedbackSpecs()
    ref = command_response(4.0, 7.0, 0.1, specs)
    theta, u = linear_response(proportional(4.0), 7.0, 0.1, 0.005, np.asarray(ref.ref_deg))
    np.testing.assert_allclose(theta, ref.theta_deg, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(u, ref.u_pct, rtol=1e-9, atol=1e-9)
    # open loop on the nominal plant: T_OL = 1/(To s + 1)^2, so the angle lags the reference
    c = open_loop_inverse(7.0, 0.1, 0.02, 0.005)
    th, _ = linear_response(c, 7.0, 0.1, 0.005, np.asarray(ref.ref_deg))
    assert np.max(np.abs(th - ref.ref_deg)[200:]) < 0.04 * 210 + 1.0


def test_model_comparison_attributes_the_difference():
    lab = LAB
    c = make_controller("closed-loop", lab)
    cfg = SimConfig(mode="closed-loop", lab=lab, duration_s=12.0,
                    reference=triangle_wave(210, 1 / 6), controller_left=c, controller_right=c)
    cmp = compare_with_model(cfg, 7.06, 0.093)
    assert cmp.rms_diff_deg[0] < 3.0  # feedback makes the detailed robot follow G(s)'s loop
    assert {e.name for e in cmp.effects} >= {"backlash", "quantisation", "battery sag"}
    assert all(0 <= e.share_pct <= 100 for e in cmp.effects)
    assert "saturation: none" in cmp.text()


def test_paths_open_loop_drifts_and_does_not_recover_feedback_does():
    ps = path_study(make_controller("open-loop", LAB), make_controller("closed-loop", LAB),
                    robot=RobotParams(), lab=LAB)
    m = ps.metrics()
    assert m["open-loop"]["max_abs_heading_deg"] > 3 * m["closed-loop"]["max_abs_heading_deg"]
    assert not m["open-loop-disturbance"]["recovers"]
    assert m["closed-loop-disturbance"]["recovers"]
    assert "does not recover" in ps.text()


def test_bad_controller_choices_are_refused():
    with pytest.raises(ParameterError, match="controller"):
        make_controller("pid", LAB)
    with pytest.raises(ParameterError, match="num/den"):
        make_controller("open-loop", LAB, num=[1.0])
    with pytest.raises(ParameterError, match="unstable"):
        make_controller("open-loop", LAB, num=[1.0], den=[1.0, -2.0])
    with pytest.raises(ParameterError, match="robots"):
        sample_robots(-1, 0)


def test_cli_verify_exits_1_on_failure_with_time_and_wheel(tmp_path):
    res = runner.invoke(app, ["verify", "--controller", "closed-loop", "--kc", "12", "--json",
                              "--out", str(tmp_path / "v")])
    assert res.exit_code == 1
    doc = json.loads(res.stdout)
    sat = [c for c in doc["checks"] if c["spec"] == "no_saturation"]
    assert all(not c["passed"] for c in sat)
    assert any("first saturation at" in c["detail"] for c in sat)
    assert (tmp_path / "v" / "verify.json").exists()


def test_cli_verify_passes_and_checks_robots():
    res = runner.invoke(app, ["verify", "--kc", "3.6", "--robots", "10", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["passed"] and doc["robustness"]["robots"] == 17


@pytest.mark.parametrize("args", [["--kc", "-1"], ["--num", "1 2"], ["--num", "a", "--den", "1"],
                                  ["--controller", "pid"], ["--ts", "nan"]])
def test_cli_verify_bad_input_exits_2(args):
    res = runner.invoke(app, ["verify", *args])
    assert res.exit_code == 2, res.output


def test_summary_mean_error_is_the_signed_steady_ramp_error():
    v = verify_controller("closed-loop", lab=LAB)
    r = v.ramp
    win = r.time_s >= 3.0
    mean = np.mean(r.ref_deg[win, 0] - r.angle_deg[win, 0])
    assert r.summary["mean_error_left_deg"] == pytest.approx(mean, rel=1e-9)
    assert not math.isnan(r.summary["mean_error_left_deg"])


def test_verify_prints_the_parameter_files_notes() -> None:
    # the same notes as `simulate --params`: which lines of the lab's script were skipped
    from pathlib import Path

    from typer.testing import CliRunner

    from ev3drive.apps.cli.app import app

    script = Path(__file__).resolve().parents[1] / "examples" / "Robot_model_param.m"
    res = CliRunner().invoke(app, ["verify", "--params", str(script), "--robots", "0"])
    assert res.exit_code == 0, res.output  # Kc = 4 of the script passes the built-in robot
    assert "Robot_model_param.m:23: COL is C_OL(s)" in " ".join(res.stderr.split())
