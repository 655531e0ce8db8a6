"""The sampled-data engine's behaviour: modes, green model, encoders, delay, batch, files."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ev3drive.errors import ParameterError
from ev3drive.model.controllers import discrete_tf
from ev3drive.model.params import LabParams, RobotParams
from ev3drive.model.signals import ramp, zero
from ev3drive.sim.config import SimConfig, mode_from_switches
from ev3drive.sim.engine import CHANNELS, SERIAL_MAX_RUNS, SUMMARY
from ev3drive.sim.results import CSV_COLUMNS, SimResult
from ev3drive.sim.run import simulate, simulate_batch


@pytest.fixture(scope="module")
def runs() -> dict[str, SimResult]:
    return {m: simulate(SimConfig(mode=m)) for m in ("identify", "open-loop", "closed-loop")}


def test_identify_drives_both_motors_with_the_square_wave(runs):
    r = runs["identify"]
    t = r.time_s
    expected = np.where((t * (1 / 6) + 1e-9) % 1 < 0.5, 30.0, -30.0)
    np.testing.assert_array_equal(r.command_pct[:, 0], expected)
    np.testing.assert_array_equal(r.command_pct[:, 1], expected)
    assert np.all(r.angle_deg == np.round(r.angle_deg))  # integer-degree encoders
    assert t[-1] == pytest.approx(10.0) and len(t) == 2001


def test_green_model_equals_python_controls_zoh_response(runs):
    # G(s) = Km / (s (Tm s + 1)) driven by the applied command, sampled: python-control's exact
    # ZOH discretisation and forced_response are the reference.
    r = runs["closed-loop"]
    lab = r.config.lab
    g = control.c2d(control.tf([lab.km], [lab.tm_s, 1, 0]), lab.ts_s, "zoh")
    for w in range(2):
        resp = control.forced_response(g, T=r.time_s, U=r.command_pct[:, w])
        np.testing.assert_allclose(r.model_angle_deg[:, w], resp.outputs, rtol=1e-9, atol=1e-8)


def test_open_loop_applies_the_tustin_controller_to_the_reference(runs):
    r = runs["open-loop"]
    c = r.config.controllers()[0]
    d = control.tf(list(c.num), list(c.den), r.config.lab.ts_s)
    # MATLAB-style coefficients are in z^-1; as a tf in z they need equal-length padding
    num = np.array(c.num)
    den = np.array(c.den)
    d = control.tf(num, den, r.config.lab.ts_s)
    u = control.forced_response(d, T=r.time_s, U=r.ref_deg[:, 0]).outputs
    np.testing.assert_allclose(r.controller_pct[:, 0], u, rtol=1e-9, atol=1e-8)
    np.testing.assert_array_equal(r.command_pct[:, 0], np.clip(np.round(u), -100, 100))


def test_closed_loop_tracks_ramp_with_the_proportional_lag():
    # steady-state ramp error of a type-1 loop with P control: speed / (Kc Km); Km ~ 6.9-7.2
    cfg = SimConfig(mode="closed-loop", reference=ramp(210.0), duration_s=3.0)
    r = simulate(cfg)
    late = r.time_s > 2.0
    err = (r.ref_deg - r.angle_deg)[late].mean(axis=0)
    assert np.all((210 / (4 * 7.5) < err) & (err < 210 / (4 * 6.5))), err


def test_feedback_holds_heading_better_than_open_loop(runs):
    # the motors differ by ~5 %: open loop drifts, feedback makes both wheels follow one reference
    assert abs(runs["open-loop"].heading_deg[-1]) > 3 * abs(runs["closed-loop"].heading_deg[-1])


def test_disturbance_pushes_the_left_wheel_at_2_s():
    base = SimConfig(mode="closed-loop")
    calm, pushed = simulate(base), simulate(base.replace(disturbance=True))
    window = (calm.time_s > 2.0) & (calm.time_s < 2.5)
    extra = (pushed.controller_pct - calm.controller_pct)[window].mean(axis=0)
    assert extra[0] > 10 and abs(extra[1]) < 2  # holding the left wheel back costs ~20 %


def test_one_sample_delay_applies_the_previous_command():
    r = simulate(SimConfig(mode="closed-loop", delay_samples=1, duration_s=2.0))
    u = np.clip(np.round(r.controller_pct[:, 0]), -100, 100)
    np.testing.assert_array_equal(r.command_pct[1:, 0], u[:-1])
    assert r.command_pct[0, 0] == 0


def test_too_high_gain_saturates_and_reports_when():
    r = simulate(SimConfig(mode="closed-loop", lab=LabParams(kc=40.0)))
    assert r.summary["max_abs_controller_left_pct"] > 100
    assert 0 <= r.summary["first_saturation_left_s"] < 1.0
    assert np.max(np.abs(r.command_pct)) == 100


def test_slow_loops_stay_stable_with_the_default_sub_steps():
    # Ts = 10 ms with a sample of delay: 8 sub-steps keep RK4 stable; feedback still tracks
    r = simulate(SimConfig(mode="closed-loop", lab=LabParams(ts_s=0.01), delay_samples=1))
    assert r.config.n_substeps == 8
    assert r.summary["diverged"] == 0 and r.summary["rms_error_left_deg"] < 12


def test_runs_are_deterministic(runs):
    again = simulate(SimConfig(mode="closed-loop"))
    np.testing.assert_array_equal(again.traces, runs["closed-loop"].traces)


def test_batch_equals_single_runs():
    # a batch of at most SERIAL_MAX_RUNS runs goes through the single-run loop: bit for bit
    cfg = SimConfig(mode="closed-loop", duration_s=4.0, disturbance=True)
    kc = np.array([2.5, 4.0, 6.0])
    mass = np.array([0.7, 0.9, 1.4])
    batch = simulate_batch(cfg, {"Kc": kc, "mass_kg": mass})
    for i in range(3):
        one = simulate(cfg.replace(lab=dataclasses.replace(cfg.lab, kc=kc[i]),
                                   robot=cfg.robot.with_mass(mass[i])))
        np.testing.assert_array_equal(batch.traces[i], one.traces)
    small = simulate_batch(cfg, {"Kc": kc, "mass_kg": mass}, traces=False)
    np.testing.assert_array_equal(small.summary, batch.summary)
    assert small.traces is None


def test_parallel_batch_equals_single_runs():
    # above SERIAL_MAX_RUNS the parallel kernel runs: every encoder reading, command and
    # controller output is the single run's exactly; the continuous channels (position,
    # heading, voltages) to 1e-12: the batch kernel's copy of the loop is compiled in another
    # context, and which products become fused multiply-adds can then differ in the last bit
    # (seen as 2e-14 m in y on a cold-cache CI run)
    n = SERIAL_MAX_RUNS + 3
    cfg = SimConfig(mode="closed-loop", duration_s=1.5, disturbance=True)
    kc = np.linspace(2.5, 6.0, n)
    mass = np.linspace(0.7, 1.4, n)
    batch = simulate_batch(cfg, {"Kc": kc, "mass_kg": mass})
    small = simulate_batch(cfg, {"Kc": kc, "mass_kg": mass}, traces=False)
    np.testing.assert_array_equal(small.summary, batch.summary)
    # a few rows in the parallel kernel on request give the same numbers as the same rows of
    # the large batch (each row is computed alone)
    asked = simulate_batch(cfg, {"Kc": kc[:3], "mass_kg": mass[:3]}, traces=False,
                           parallel=True)
    np.testing.assert_array_equal(asked.summary, batch.summary[:3])
    exact = [i for i, c in enumerate(CHANNELS) if not c.startswith(("x_m", "y_m", "heading",
                                                                    "voltage", "battery"))]
    for i in (0, n // 2, n - 1):
        one = simulate(cfg.replace(lab=dataclasses.replace(cfg.lab, kc=kc[i]),
                                   robot=cfg.robot.with_mass(mass[i])))
        np.testing.assert_array_equal(batch.traces[i][:, exact], one.traces[:, exact])
        np.testing.assert_allclose(batch.traces[i], one.traces, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(batch.summary[i], [one.summary[k] for k in SUMMARY],
                                   rtol=1e-12, atol=1e-12)


def test_batch_varies_open_loop_controller_and_test_voltage():
    ol = SimConfig(mode="open-loop", duration_s=2.0)
    b = simulate_batch(ol, {"Km0": [6.0, 8.0]})
    one = simulate(ol.replace(lab=dataclasses.replace(ol.lab, km0=8.0)))
    np.testing.assert_allclose(b.traces[1], one.traces, rtol=1e-12, atol=1e-9)
    ident = simulate_batch(SimConfig(duration_s=2.0), {"Vm": [15, 60]})
    assert np.max(ident.command_pct[0]) == 15 and np.max(ident.command_pct[1]) == 60


@pytest.mark.parametrize(
    ("variations", "match"),
    [({"Ts": [0.005, 0.01]}, "cannot vary"), ({"wheel_size": [1.0]}, "not a batch parameter"),
     ({"Kc": [1.0, 2.0], "Vm": [1.0]}, "same length"), ({"battery_v": [7.0, -1.0]}, "> 0"),
     ({"robot.left.inductance_h": [np.nan]}, "finite"),
     # a parameter that may be 0 may not be negative, as RobotParams and SimConfig say
     ({"robot.battery.discharge_v_per_a_s": [0.0, -0.1]},
      r"robot.battery.discharge_v_per_a_s = np.float64\(-0.1\): must be >= 0"),
     ({"robot.body.rolling_load_n_m": [-0.5]}, r"rolling_load_n_m = np.float64\(-0.5\)"),
     ({"sync.ki": [0.1, -1.0]}, r"sync.ki = np.float64\(-1.0\): must be >= 0")],
)
def test_batch_refuses_bad_variations(variations, match):
    with pytest.raises(ParameterError, match=match):
        simulate_batch(SimConfig(mode="closed-loop", duration_s=1.0), variations)


def test_batch_sweeps_the_synchronisation_gain_from_off():
    # 0 is the layer off (SimConfig's default), so a sweep may start there
    cfg = SimConfig(mode="closed-loop", duration_s=2.0)
    b = simulate_batch(cfg, {"sync.kp": [0.0, 0.5]})
    np.testing.assert_array_equal(b.traces[0], simulate(cfg).traces)
    np.testing.assert_array_equal(b.traces[1], simulate(cfg.replace(sync_kp=0.5)).traces)
    assert not np.array_equal(b.traces[0], b.traces[1])


def test_switch_settings_map_to_modes_and_inconsistent_ones_are_refused():
    assert mode_from_switches("down", "up", "down", "up") == ("identify", False)
    assert mode_from_switches("down", "up", "up", "down", "up") == ("open-loop", True)
    assert mode_from_switches("up", "down", "up", "down") == ("closed-loop", False)
    with pytest.raises(ParameterError) as info:
        mode_from_switches("up", "up", "down", "up")
    assert "SW1=up SW2=up SW3=down SW4=up" in str(info.value)


@pytest.mark.parametrize(
    ("kw", "name"),
    [({"duration_s": 10.0012}, "duration_s"), ({"substeps": 0}, "substeps"),
     ({"mode": "feedback"}, "mode"), ({"delay_samples": 2}, "delay_samples"),
     ({"lab": LabParams(ts_s=4.0), "duration_s": 8.0}, "ts_s"),
     ({"mode": "open-loop", "lab": LabParams(ts_s=0.025)}, "ts_s"),
     ({"substeps": 2}, "substeps")],  # h = 2.5 ms > 2 L/R = 1.8 ms: RK4 unstable
)
def test_bad_configurations_are_refused(kw, name):
    with pytest.raises(ParameterError) as info:
        SimConfig(**kw)
    assert info.value.name == name


def test_csv_round_trip_reproduces_the_run(tmp_path, runs):
    r = simulate(SimConfig(mode="open-loop", disturbance=True,
                           robot=RobotParams().with_battery(7.9),
                           controller_left=discrete_tf([0.5], [1.0])))
    csv_path, side = r.write_csv(tmp_path / "run.csv")
    header = csv_path.read_text().splitlines()[0].split(",")
    assert tuple(header) == CSV_COLUMNS
    assert {"time_s", "ref_left_deg", "command_left_pct", "angle_left_deg",
            "model_angle_left_deg", "x_m", "y_m", "heading_deg"} <= set(header)
    back = SimResult.read_csv(csv_path)
    assert back.config.to_dict() == r.config.to_dict()
    np.testing.assert_allclose(back.traces, r.traces, rtol=1e-9, atol=1e-9)
    # the sidecar alone reproduces the run exactly
    np.testing.assert_array_equal(simulate(back.config).traces, r.traces)
    assert "numpy" in side.read_text()


@settings(max_examples=15, deadline=None)
@given(kc=st.floats(1.0, 8.0), battery=st.floats(6.8, 8.4), mass=st.floats(0.5, 2.0))
def test_identical_motors_drive_straight(kc, battery, mass):
    # invariant: with both motors alike and the same reference, nothing can turn the robot
    base = RobotParams().with_battery(battery).with_mass(mass)
    robot = dataclasses.replace(base, right=base.left)
    r = simulate(SimConfig(mode="closed-loop", robot=robot, duration_s=3.0,
                           lab=LabParams(kc=kc)))
    np.testing.assert_array_equal(r.angle_deg[:, 0], r.angle_deg[:, 1])
    assert np.max(np.abs(r.heading_deg)) < 1e-9 and np.max(np.abs(r.y_m)) < 1e-12
    assert r.x_m[-1] > 0.05  # and it did drive forward


def test_no_command_no_motion():
    r = simulate(SimConfig(mode="identify", test_signal=zero(), duration_s=2.0,
                           disturbance=False))
    assert np.all(r.angle_deg == 0) and np.all(r.command_pct == 0)
    assert np.max(np.abs(r.x_m)) == 0.0


def test_the_names_that_moved_out_of_sim_config_warn_and_are_the_new_objects() -> None:
    import ev3drive.sim.config as old
    from ev3drive.sim import packing, stability, variations

    for name, home in (("pack_params", packing), ("BATCH_ALIASES", variations),
                       ("GearMode", stability), ("RK4_SAFETY", stability),
                       ("gear_modes", stability), ("rk4_step_limit", stability)):
        with pytest.warns(DeprecationWarning, match=rf"ev3drive\.sim\.config\.{name} is "
                          rf"deprecated .* use {home.__name__}\.{name}"):
            assert getattr(old, name) is getattr(home, name)
