"""The body: centre-of-mass offset, caster friction and tyre slip (model/body.py).

The derivation the right-hand side is held against, in the body's own coordinates (forward
speed v of the axle's midpoint, yaw rate w), with the wheels gripping: the kinetic energy
``m |v_C|^2 / 2 + Ic w^2 / 2 + Jw (wL^2 + wR^2) / 2`` with ``wL = (v - b w)/r``,
``wR = (v + b w)/r`` and the centre of mass at ``(dx, dy)`` gives::

    [m + 2 Jw/r^2     -m dy          ] [dv/dt]   [(tL + tR)/r + m dx w^2 + Fc1      ]
    [-m dy            IA + 2 Jw b^2/r^2] [dw/dt] = [b (tR - tL)/r - m dx w v + Mc     ]

``IA = Ic + m (dx^2 + dy^2)``; ``tL``, ``tR`` the wheel torques; the caster at ``(lc, 0)``
with Coulomb force ``Fcast`` against its contact velocity ``(v, w lc)``:
``Fc1 = -Fcast v / s``, ``Mc = -Fcast lc^2 w / s``, ``s = sqrt(v^2 + (w lc)^2 + vs^2)``.
The engine's body integrates a different but equivalent formulation (each tyre's traction
solved from its no-slip constraint), so this is an independent check of it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ev3drive.errors import ParameterError
from ev3drive.model import body as bodymod
from ev3drive.model import plant
from ev3drive.model.params import BodyParams, RobotParams, SensorParams
from ev3drive.model.signals import square_wave, step
from ev3drive.sim.config import SimConfig
from ev3drive.sim.packing import pack_params
from ev3drive.sim.run import simulate

#: The lab's earlier body model: centre of mass 0.1 m from the axle at 0.1 rad.
EARLIER = {"com_offset_m": 0.1, "com_angle_rad": 0.1}


def _robot(symmetric: bool = False, smooth: bool = True, **body: float) -> RobotParams:
    base = RobotParams()
    r = dataclasses.replace(base, body=dataclasses.replace(base.body, **body))
    if symmetric:
        r = dataclasses.replace(r, right=r.left)
    if smooth:  # unquantised, unrounded: the loop is a function of the state alone
        r = dataclasses.replace(r, sensors=SensorParams(quantise=False),
                                firmware=dataclasses.replace(r.firmware,
                                                             integer_command=False))
    return r


def _derived_accel(b: BodyParams, v: float, w: float, tl: float, tr: float
                   ) -> np.ndarray:
    m, r, bb, jw = b.mass_kg, b.wheel_radius_m, b.half_track_m, b.wheel_inertia_kg_m2
    dx = b.com_offset_m * math.cos(b.com_angle_rad)
    dy = b.com_offset_m * math.sin(b.com_angle_rad)
    ia = b.yaw_inertia_kg_m2 + m * (dx * dx + dy * dy)
    lc, fc = b.caster_distance_m, b.caster_friction_n
    sp = math.sqrt(v * v + (w * lc) ** 2 + bodymod.CASTER_SMOOTHING_M_S ** 2)
    mass = np.array([[m + 2 * jw / r**2, -m * dy], [-m * dy, ia + 2 * jw * bb**2 / r**2]])
    force = np.array([(tl + tr) / r + m * dx * w * w - fc * v / sp,
                      bb * (tr - tl) / r - m * dx * w * v - fc * lc * lc * w / sp])
    return np.linalg.solve(mass, force)


@pytest.mark.parametrize("body", [
    {},
    EARLIER,
    {**EARLIER, "caster_friction_n": 0.4},
    {"com_offset_m": 0.05, "com_angle_rad": 2.6, "caster_friction_n": 1.5,
     "caster_distance_m": -0.12, "yaw_inertia_kg_m2": 6e-3},
])
def test_the_yaw_response_to_a_wheel_speed_difference_matches_the_derivation(body):
    robot = _robot(**body)
    p = pack_params(SimConfig(robot=robot))
    q = plant.derive_coeffs(p)
    c = bodymod.derive_body(p)
    bp = robot.body
    r, bb = bp.wheel_radius_m, bp.half_track_m
    v, w = 0.15, 1.3  # forward speed and yaw rate: the wheels turn at different speeds
    wl, wr = (v - bb * w) / r, (v + bb * w) / r
    # motors centred in their play and without current: the wheel torques are the rolling
    # load and the disturbance torques alone
    s = (0.0, 0.2, wl, 0.0, -0.1, wr, 0.2, -0.1, wl, wr, 0.0, 0.0, 1.0, 0.0)
    tq_l, tq_r = 0.013, -0.021
    ds, dsb = bodymod.body_rhs(s, (v, w, 0.0), 0.0, 0.0, tq_l, tq_r, q, c,
                               (0.0, 0.0, 0.0, 0.0))
    roll = bp.rolling_load_n_m
    ws2 = robot.left.friction_smoothing_rad_s ** 2
    tl = -roll * wl / math.sqrt(wl * wl + ws2) + tq_l
    tr = -roll * wr / math.sqrt(wr * wr + ws2) + tq_r
    expected = _derived_accel(bp, v, w, tl, tr)
    assert np.allclose(dsb[:2], expected, rtol=1e-11, atol=0.0)
    # the gripping wheels follow the ground: their accelerations are v' -/+ b w' over r
    assert np.allclose([ds[8], ds[9]], [(expected[0] - bb * expected[1]) / r,
                                        (expected[0] + bb * expected[1]) / r],
                       rtol=1e-11, atol=0.0)


def test_the_body_without_its_effects_is_the_plants_body():
    # CoM on the axle, no caster: body_rhs and the plant's wheel mass matrix agree
    p = pack_params(SimConfig(robot=_robot()))
    q = plant.derive_coeffs(p)
    c = bodymod.derive_body(p)
    s = (0.3, 0.02, 4.0, -0.2, 0.01, 3.0, 0.0, 0.0, 5.0, 3.5, 0.0, 0.0, 1.0, 0.0)
    r, bb = 0.028, 0.06
    sb = (r * (5.0 + 3.5) / 2, r * (3.5 - 5.0) / (2 * bb), 0.0)
    ours, _ = bodymod.body_rhs(s, sb, 0.4, -0.3, 0.01, 0.0, q, c, (0.0, 0.0, 0.0, 0.0))
    theirs = plant.robot_rhs(s, 0.4, -0.3, 0.01, 0.0, q)
    assert np.allclose(ours, theirs, rtol=1e-12, atol=1e-12)


def test_a_straight_run_with_the_com_on_the_heading_is_unchanged_and_off_it_veers():
    # symmetric motors driven alike: the wheels turn alike, w = 0, so the terms m dx w^2 and
    # m dx w v vanish and a CoM straight ahead (angle 0) changes nothing; at 0.1 rad the CoM's
    # sideways offset dy couples the forward acceleration into yaw (-m dy dv/dt)
    cfg = SimConfig(mode="identify", duration_s=2.0, test_signal=step(60.0))
    flat = simulate(cfg.replace(robot=_robot(symmetric=True)))
    ahead = simulate(cfg.replace(robot=_robot(symmetric=True, com_offset_m=0.1)))
    assert np.max(np.abs(ahead.angle_deg - flat.angle_deg)) < 1e-9
    # heading and y: rounding only (fused multiply-adds may differ between the wheels)
    assert np.max(np.abs(ahead.traces[:, 12])) < 1e-9
    assert np.max(np.abs(ahead.traces[:, 11])) < 1e-12
    veer = simulate(cfg.replace(robot=_robot(symmetric=True, **EARLIER)))
    # in wheel coordinates the -m dy coupling adds e = m dy r^2 / (2 b) to the left wheel's
    # inertia and takes it from the right's: the left wheel, nearer the CoM, accelerates less,
    # and the robot turns left at first (positive heading)
    k = int(np.searchsorted(veer.time_s, 0.1))
    assert veer.traces[k, 12] > 1e-3
    assert np.max(np.abs(veer.angle_deg[:, 0] - veer.angle_deg[:, 1])) > 0.01


def _reference(config: SimConfig) -> np.ndarray:
    """Angles (deg), x, y (m) and heading (deg) at every sample by solve_ivp (DOP853)."""
    p = pack_params(config)
    q = plant.derive_coeffs(p)
    c = bodymod.derive_body(p)
    ts = config.lab.ts_s
    y = np.array(plant.INITIAL_STATE + bodymod.BODY_INITIAL)
    out = np.empty((config.n_steps + 1, 5))
    ref = config.references()[0]
    kc = config.lab.kc
    for k in range(config.n_steps + 1):
        t = k * ts
        th = np.degrees([y[1], y[4]])
        out[k] = (*th, y[10], y[11], math.degrees(y[16]))
        if k == config.n_steps:
            break
        duty = []
        for w in range(2):
            u = max(-100.0, min(100.0, kc * (float(ref(t)) - th[w])))
            duty.append(0.0 if u == 0 else math.copysign(5.0 + 0.95 * abs(u), u) / 100.0)

        def f(_t, yy, d=tuple(duty)):
            ds, dsb = bodymod.body_rhs(tuple(yy[:14]), tuple(yy[14:]), d[0], d[1], 0.0, 0.0,
                                       q, c, (0.0, 0.0, 0.0, 0.0))
            return np.array(ds + dsb)

        y = solve_ivp(f, (t, t + ts), y, method="DOP853", rtol=1e-10, atol=1e-12).y[:, -1]
    return out


def test_the_body_with_offset_and_caster_agrees_with_solve_ivp():
    config = SimConfig(robot=_robot(**EARLIER, caster_friction_n=0.4), mode="closed-loop",
                       duration_s=4.0, disturbance=False)
    res = simulate(config)
    ref = _reference(config)
    assert np.max(np.abs(res.angle_deg - ref[:, :2])) < 0.01
    assert np.max(np.abs(res.traces[:, 10:12] - ref[:, 2:4])) < 1e-5
    assert np.max(np.abs(res.traces[:, 12] - ref[:, 4])) < 0.01
    # and the effects are there: the heading differs from the plain body's by degrees' tenths
    plain = simulate(config.replace(robot=_robot()))
    assert np.max(np.abs(res.traces[:, 12] - plain.traces[:, 12])) > 0.05


def test_a_centre_of_mass_outside_the_support_is_refused():
    with pytest.raises(ParameterError, match="body.com_offset_m"):
        BodyParams(com_offset_m=0.2, caster_distance_m=0.15)
    with pytest.raises(ParameterError, match="body.caster_distance_m"):
        BodyParams(caster_distance_m=0.0)


# --- tyre slip ----------------------------------------------------------------------------

def test_below_the_friction_limit_the_run_is_the_gripping_one():
    # a limit never reached (mu = 100): the modes stay 'gripping', the arithmetic is the
    # no-slip body's bit for bit; and with no other body effect it is the plant's to rounding
    cfg = SimConfig(mode="closed-loop", duration_s=10.0, disturbance=True)
    grip = simulate(cfg.replace(robot=_robot(**EARLIER, caster_friction_n=0.4)))
    limit = simulate(cfg.replace(robot=_robot(**EARLIER, caster_friction_n=0.4,
                                              tyre_friction_coeff=100.0)))
    assert np.array_equal(grip.traces, limit.traces)
    lab = simulate(cfg.replace(robot=_robot()))
    lab_limit = simulate(cfg.replace(robot=_robot(tyre_friction_coeff=100.0)))
    assert np.max(np.abs(lab_limit.traces - lab.traces)) < 1e-9


def test_above_the_limit_the_wheel_runs_ahead_and_the_ground_accelerates_at_mu_g():
    # +/-100 % square wave on two identical motors, mu = 0.05: the traction needed exceeds
    # mu N = mu m g / 2 per wheel, both tyres slip, and the body, pulled by mu m g in all,
    # accelerates at exactly mu g until the ground catches up with the rims
    mu = 0.05
    res = simulate(SimConfig(robot=_robot(symmetric=True, tyre_friction_coeff=mu),
                             mode="identify", duration_s=4.0,
                             test_signal=square_wave(100.0, 0.25)))
    t, x = res.time_s, res.traces[:, 10]
    ahead = np.radians(res.angle_deg[:, 0]) * 0.028 - x  # rim distance minus ground (m)
    acc = np.diff(x, 2) / 0.005**2  # ground acceleration at t[1:-1]
    tm = t[1:-1]
    fwd = (tm > 0.05) & (tm < 0.7)
    assert np.max(np.abs(acc[fwd] - mu * 9.81)) < 1e-8
    assert ahead[int(np.searchsorted(t, 0.9))] > 0.11  # 0.1116 m: wheel far ahead of ground
    gripped = (t > 1.0) & (t < 1.95)  # gripping again: rim and ground move together
    assert np.ptp(ahead[gripped]) < 1e-6
    # reversing at 2 s: the tyres slip backwards, the ground decelerates at mu g
    back = (tm > 2.05) & (tm < 3.4)
    assert np.max(np.abs(acc[back] + mu * 9.81)) < 1e-8
    assert ahead[int(np.searchsorted(t, 3.5))] < -0.4
    # energy: a tyre only dissipates, its traction (the ground's acceleration) has the sign
    # of its slip (the rim's speed over the ground's)
    slip_rate = np.diff(ahead)[1:]
    both = fwd | back
    assert np.all(np.sign(acc[both]) == np.sign(slip_rate[both]))


def test_a_tyre_friction_coefficient_is_checked():
    with pytest.raises(ParameterError, match="body.tyre_friction_coeff"):
        BodyParams(tyre_friction_coeff=-0.1)
