"""The compiled engine against an independent integration of the same equations.

The reference integrates ``plant.robot_rhs`` with scipy's ``solve_ivp`` (DOP853, rtol 1e-10)
sample by sample, with the sampled-data loop (test voltage or P control, integer rounding,
saturation, firmware PWM map, zero-order hold) written again here in plain Python. The issue's
accuracy requirement: angle error below 0.01 degree over 10 s without quantisation.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ev3drive.model.params import RobotParams, SensorParams
from ev3drive.model.plant import INITIAL_STATE, derive_coeffs, disturbance_torque, robot_rhs
from ev3drive.sim.config import SimConfig
from ev3drive.sim.packing import pack_params, pushes_array
from ev3drive.sim.run import simulate


def _duty(u: float, integer: bool) -> float:
    # firmware map of lms2012 d_pwm.c: 5 % + 0.95 |u|, 0 brakes; int8 command when `integer`
    cmd = math.copysign(math.floor(abs(u) + 0.5), u) if integer else u
    cmd = max(-100.0, min(100.0, cmd))
    return 0.0 if cmd == 0 else math.copysign(5.0 + 0.95 * abs(cmd), cmd) / 100.0


def _reference_run(config: SimConfig) -> np.ndarray:
    """Motor angles (deg) at every sample, by solve_ivp between samples."""
    q = derive_coeffs(pack_params(config))
    pushes = pushes_array(config)
    ts = config.lab.ts_s
    h = ts / config.n_substeps
    x = np.array(INITIAL_STATE)
    angles = np.empty((config.n_steps + 1, 2))
    ref_sig = config.references()[0]
    test_sig = config.test_signals()[0]
    for k in range(config.n_steps + 1):
        t = k * ts
        th = np.degrees([x[1], x[4]])
        angles[k] = th
        if config.mode == "identify":
            u = (float(test_sig(t)),) * 2
        else:
            r = float(ref_sig(t))
            u = tuple(config.lab.kc * (r - th[w]) for w in range(2))
        integer = config.robot.firmware.integer_command
        dl, dr = _duty(u[0], integer), _duty(u[1], integer)
        if k == config.n_steps:
            break
        for j in range(config.n_substeps):  # the disturbance is held on the sub-step grid
            tq = disturbance_torque(t + (j + 0.5) * h, q, pushes)

            def f(_t, s, dl=dl, dr=dr, tq=tq):
                return np.array(robot_rhs(tuple(s), dl, dr, tq[0], tq[1], q))

            sol = solve_ivp(f, (t + j * h, t + (j + 1) * h), x, method="DOP853",
                            rtol=1e-10, atol=1e-12)
            x = sol.y[:, -1]
    return angles


def _unquantised(**kw) -> SimConfig:
    # no encoder quantisation and no integer command: the loop is then a smooth function of
    # the state, so two correct integrators must agree to their tolerance
    base = RobotParams()
    robot = dataclasses.replace(
        base, sensors=SensorParams(quantise=False),
        firmware=dataclasses.replace(base.firmware, integer_command=False))
    return SimConfig(robot=robot, **kw)


def test_identify_run_matches_solve_ivp_within_0p01_deg_over_10s():
    config = _unquantised(mode="identify", duration_s=10.0)
    ours = simulate(config).angle_deg
    ref = _reference_run(config)
    err = np.max(np.abs(ours - ref))
    assert err < 0.01, f"max angle error {err:.2e} deg"
    # and the run is not trivial: the wheels travel hundreds of degrees and reverse
    assert np.ptp(ref[:, 0]) > 500


@pytest.mark.slow
def test_closed_loop_with_disturbance_matches_solve_ivp():
    config = _unquantised(mode="closed-loop", duration_s=10.0, disturbance=True)
    ours = simulate(config).angle_deg
    ref = _reference_run(config)
    assert np.max(np.abs(ours - ref)) < 0.01
