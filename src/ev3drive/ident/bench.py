"""Bench figures of the simulated motors, measured the way the public bench logs measure them.

The public EV3 Large Motor data the ``bench`` preset is held against (ev3dev step tests at
every percent, step sequences; Pybricks' motor model; see :mod:`ev3drive.model.presets`) are
of *free* motors: no robot on the wheel. :func:`free_motor_robot` lifts the simulated robot
(the body's mass, yaw inertia and rolling load to almost nothing, the wheel still on its hub),
and :func:`bench_figures` runs the tests on it:

* ``time_constant_s``: 63 % rise time of the speed after a step from rest to 50 %;
* ``breakaway_pct``: the smallest integer command that starts the motor from rest (it turns
  more than 1 deg within 1 s);
* ``gain_ratio_10_100``: steady speed per percent at 10 % relative to that at 100 %;
* ``asymmetry``: steady forward speed at +50 % over the reverse speed at -50 %, minus 1.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ev3drive.model.params import BodyParams, RobotParams, SensorParams
from ev3drive.model.signals import step
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate

__all__ = ["BenchFigures", "bench_figures", "free_motor_robot"]

_STEADY_S = 1.5  # a free motor settles within 5 time constants (0.5 s) long before this


@dataclass(frozen=True)
class BenchFigures:
    """Bench figures of one simulated free motor (see the module docstring)."""

    time_constant_s: float
    breakaway_pct: float
    gain_ratio_10_100: float
    asymmetry: float
    speed_100_deg_s: float

    def to_dict(self) -> dict[str, float]:
        """The figures as a JSON-ready dict."""
        return dataclasses.asdict(self)


def free_motor_robot(robot: RobotParams) -> RobotParams:
    """``robot`` lifted off the floor: the motors drive their wheels and nothing else.

    Encoders unquantised so that the speed is differentiated without the 1-degree steps.
    """
    body = BodyParams(mass_kg=1e-3, wheel_radius_m=robot.body.wheel_radius_m,
                      half_track_m=robot.body.half_track_m, yaw_inertia_kg_m2=1e-6,
                      wheel_inertia_kg_m2=robot.body.wheel_inertia_kg_m2, rolling_load_n_m=0.0)
    return dataclasses.replace(robot, body=body, sensors=SensorParams(quantise=False))


def _run(robot: RobotParams, u: float, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    # 8 sub-steps: the wheel alone on the gear contact is a stiffer mode than the robot's
    res = simulate(SimConfig(robot=robot, mode="identify", duration_s=duration_s,
                             test_signal=step(u), substeps=8))
    return res.time_s, res.angle_deg


def _steady_speed(robot: RobotParams, u: float, wheel: int) -> float:
    t, th = _run(robot, u, _STEADY_S)
    tail = t >= _STEADY_S - 0.5
    return float(np.polyfit(t[tail], th[tail, wheel], 1)[0])


def bench_figures(robot: RobotParams, *, wheel: int = 0) -> BenchFigures:
    """Measure the bench figures of one motor (0 left, 1 right) of ``robot``, lifted.

    Parameters
    ----------
    robot : RobotParams
        The robot; :func:`free_motor_robot` lifts it first.
    wheel : int
        0 for the left motor, 1 for the right.

    Returns
    -------
    BenchFigures
    """
    free = free_motor_robot(robot)
    t, th = _run(free, 50.0, _STEADY_S)
    w = np.gradient(th[:, wheel], t)
    w_inf = float(np.mean(w[t >= _STEADY_S - 0.5]))
    k63 = int(np.argmax(w >= 0.632 * w_inf))
    # linear interpolation between the samples either side of the 63 % crossing
    t63 = t[k63 - 1] + (0.632 * w_inf - w[k63 - 1]) / (w[k63] - w[k63 - 1]) * (t[k63] - t[k63 - 1])
    breakaway = float("nan")
    for u in range(1, 31):
        _, thu = _run(free, float(u), 1.0)
        if np.max(np.abs(thu[:, wheel])) > 1.0:
            breakaway = float(u)
            break
    s10 = _steady_speed(free, 10.0, wheel)
    s100 = _steady_speed(free, 100.0, wheel)
    fwd = _steady_speed(free, 50.0, wheel)
    rev = _steady_speed(free, -50.0, wheel)
    return BenchFigures(time_constant_s=float(t63), breakaway_pct=breakaway,
                        gain_ratio_10_100=(s10 / 10.0) / (s100 / 100.0),
                        asymmetry=fwd / -rev - 1.0, speed_100_deg_s=s100)
