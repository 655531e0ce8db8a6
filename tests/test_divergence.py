"""Divergence is an error: the RK4 step guard for the gear contact, and run-time plausibility."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.errors import DivergenceError, Ev3DriveError, ParameterError
from ev3drive.model.params import DisturbanceParams, Push, RobotParams
from ev3drive.sim.config import SimConfig
from ev3drive.sim.engine import PLAUSIBLE_FACTOR
from ev3drive.sim.run import simulate, simulate_batch
from ev3drive.sim.stability import RK4_SAFETY, gear_modes, rk4_step_limit

runner = CliRunner()
STIFF_MSG = (
    "robot.left.gear_stiffness_n_m_rad = 10000.0: with the left motor inertia 0.0025 kg m^2 "
    "and the wheel-side inertia 0.000373 kg m^2 the gear contact has its natural frequency at "
    "884 Hz (damping ratio 0.014); the RK4 step 1.25 ms exceeds the stability limit 0.412 ms "
    "(0.8 of RK4's bound |lambda h| <= 2.86); use substeps >= 13 or a smaller stiffness")


def _robot_with_push(torque: float) -> RobotParams:
    return dataclasses.replace(
        RobotParams(), disturbance=DisturbanceParams((Push(2.0, 0.5, left_n_m=torque),)))


def _one_line(text: str) -> str:
    return " ".join(text.split())


# --- the step-size guard --------------------------------------------------------------------

def test_rk4_stability_limits_are_the_textbook_values():
    assert rk4_step_limit(-1.0 + 0j) == pytest.approx(2.785293563405, abs=1e-9)
    assert rk4_step_limit(1j) == pytest.approx(2.0 * math.sqrt(2.0), abs=1e-9)
    assert rk4_step_limit(-1000.0 + 0j) == pytest.approx(2.785293563405e-3, abs=1e-12)
    assert math.isinf(rk4_step_limit(0j))


def test_default_robot_passes_with_a_wide_margin():
    left, right = gear_modes(RobotParams())
    assert left.j_wheel_kg_m2 == pytest.approx(3.728e-4, rel=1e-3)
    assert left.freq_hz == pytest.approx(39.52, abs=0.01)
    assert left.zeta == pytest.approx(0.310, abs=1e-3)
    # with the 0.8 safety factor the limit is 9.09 ms; the default step 1.25 ms uses 13.8 % of
    # it: 7.3x margin (9.1x to RK4's exact bound); the electrical guard 2 L/R binds first
    assert left.h_limit_s == pytest.approx(9.09e-3, rel=1e-3)
    assert right.h_limit_s == pytest.approx(9.06e-3, rel=1e-3)
    assert 1.25e-3 / min(left.h_limit_s, right.h_limit_s) == pytest.approx(0.138, abs=1e-3)
    assert SimConfig().n_substeps == 4
    SimConfig(substeps=3)
    with pytest.raises(ParameterError, match="2 L/R"):
        SimConfig(substeps=2)
    assert RK4_SAFETY == 0.8


def test_stiff_gear_is_refused_naming_the_stiffness():
    r = RobotParams()
    stiff = dataclasses.replace(r, left=dataclasses.replace(r.left, gear_stiffness_n_m_rad=1e4))
    with pytest.raises(ParameterError) as exc:
        SimConfig(robot=stiff)
    assert str(exc.value) == STIFF_MSG
    SimConfig(robot=stiff, substeps=13)  # the suggested count is accepted
    with pytest.raises(ParameterError, match="use substeps >= 13"):
        SimConfig(robot=stiff, substeps=12)


def test_overdamped_contact_is_refused_naming_the_damping():
    r = RobotParams()
    damped = dataclasses.replace(r, right=dataclasses.replace(r.right, gear_damping_n_m_s_rad=10.0))
    with pytest.raises(ParameterError, match=r"^robot\.right\.gear_damping_n_m_s_rad = 10\.0: .*"
                       r"use substeps >= 70 or a smaller damping$"):
        SimConfig(robot=damped)


def test_stiff_gear_file_via_the_cli_exits_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[sim]\nmode = "closed-loop"\n[robot.left]\ngear_stiffness_n_m_rad = 1e4\n')
    out = tmp_path / "DIR"
    res = runner.invoke(app, ["simulate", "--params", str(bad), "--out", str(out)])
    assert res.exit_code == 2
    # the CLI names the file and the line the stiffness was written on
    assert _one_line(res.output) == f"error: bad.toml:4: {STIFF_MSG}"
    assert not out.exists()
    assert not list(tmp_path.glob(".ev3drive-staging-*"))


# --- run-time divergence --------------------------------------------------------------------

@pytest.mark.parametrize(("torque", "state", "value"), [
    (-1000.0, "motor current", 44.43),
    (-300.0, "motor current", 13.43),
])
def test_huge_push_raises_divergence_error(torque, state, value):
    cfg = SimConfig(mode="closed-loop", robot=_robot_with_push(torque), disturbance=True,
                    duration_s=4.0)
    with pytest.raises(DivergenceError) as exc:
        simulate(cfg)
    e = exc.value
    assert isinstance(e, Ev3DriveError)
    assert (e.time_s, e.wheel, e.state, e.unit) == (pytest.approx(2.005), "left", state, "A")
    assert e.value == pytest.approx(value, abs=0.01)
    assert str(e) == (
        f"the simulation diverged at t = 2.005 s: the left {state} reached {value:.4g} A, beyond "
        "the plausible +/-13.2 A (10x the stall current Voc/R = 1.32 A); likely cause: the push "
        f"of {torque:g} N m on the left wheel from 2 s, {-torque / 0.37745:.3g}x the motor's "
        "stall torque 0.377 N m")


def test_push_file_via_the_cli_exits_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "push.toml"
    bad.write_text('[sim]\nmode = "closed-loop"\ndisturbance = true\nduration_s = 4.0\n'
                   '[[robot.disturbance.pushes]]\nstart_s = 2.0\nduration_s = 0.5\n'
                   'left_n_m = -300.0\n')
    out = tmp_path / "DIR"
    res = runner.invoke(app, ["simulate", "--params", str(bad), "--out", str(out)])
    assert res.exit_code == 2
    assert _one_line(res.output).startswith(
        "error: the simulation diverged at t = 2.005 s: the left motor current reached 13.43 A")
    assert "likely cause: the push of -300 N m on the left wheel from 2 s" in _one_line(res.output)
    assert not out.exists()


def test_batch_marks_the_diverged_row_next_to_a_normal_one():
    # disturbance_scale 0.001 makes the -300 N m push a 0.3 N m hand; 1.0 leaves it absurd
    cfg = SimConfig(mode="closed-loop", robot=_robot_with_push(-300.0), disturbance=True,
                    duration_s=4.0)
    b = simulate_batch(cfg, {"disturbance_scale": [0.001, 1.0]})
    assert b.diverged.dtype == bool
    np.testing.assert_array_equal(b.diverged, [False, True])
    assert np.isnan(b.summary_of("diverged_at_s")[0])
    assert b.summary_of("diverged_at_s")[1] == pytest.approx(2.005)
    assert b.summary_of("diverged_wheel")[1] == 0.0 and b.summary_of("diverged_state")[1] == 0.0
    assert np.all(np.isfinite(b.angle_deg[0]))
    k = int(round(2.005 / 0.005))
    assert np.all(np.isfinite(b.angle_deg[1, :k]))
    assert np.all(np.isnan(b.angle_deg[1, k + 1:]))
    nt = simulate_batch(cfg, {"disturbance_scale": [0.001, 1.0]}, traces=False)
    np.testing.assert_array_equal(nt.diverged, [False, True])
    # the normal row equals a single run with the push scaled down
    small = simulate(cfg.replace(robot=_robot_with_push(-0.3)))
    np.testing.assert_allclose(b.angle_deg[0], small.angle_deg, atol=1e-9)


def test_plausible_pushes_and_the_default_scenarios_do_not_diverge():
    assert PLAUSIBLE_FACTOR == 10.0
    for torque in (-3.0, -1.0, 1.0):  # 8x the stall torque still passes
        r = simulate(SimConfig(mode="closed-loop", robot=_robot_with_push(torque),
                               disturbance=True, duration_s=4.0))
        assert r.summary["diverged"] == 0.0 and math.isnan(r.summary["diverged_at_s"])
    for mode in ("identify", "open-loop", "closed-loop"):
        r = simulate(SimConfig(mode=mode, disturbance=True))
        assert r.summary["diverged"] == 0.0
