"""Named robots with the source of every number: ``lab`` (today's) and ``bench``.

``lab``
    The built-in :class:`~ev3drive.model.params.RobotParams`: it reproduces the lab's
    protected model (Km0 6.95, Tm0 0.095 s; ``shared/reference.md`` section 2) and the
    published Large Motor figures. Every issue-17 effect is off, so its runs are those of the
    engine before them (``tests/test_physics_presets.py`` holds the traces).
``bench``
    The motors of the public bench logs of free EV3 Large Motors (the bench logs' table: ev3dev
    step tests at every percent, step sequences, sine commands; Pybricks' motor model):
    mechanical time constant 0.05-0.08 s, breakaway command 6-7 %, speed per percent at 10 %
    0.69-0.73 of that at 100 %, forward/reverse asymmetry 2-6.5 %. The changes from ``lab``
    and the figure each one sets (measured by :func:`ev3drive.ident.bench.bench_figures`,
    ``benchmarks/bench_presets.py``):

    * ``inertia_kg_m2`` 1.6e-3 / 1.55e-3 (lab 2.5e-3 / 2.4e-3): the time constant,
      ``J / (b + eta Ke^2 / R)``;
    * ``coulomb_n_m`` 0.030 / 0.031 (lab 0.018 / 0.016): the running dead zone of about 3 %
      (half the breakaway), and with it the low-command gain ratio;
    * ``static_friction_n_m`` 0.040 / 0.040 (lab 0: off): the breakaway command;
    * ``reverse_gain`` 0.96 / 0.975 (lab 1): the asymmetry.

    Battery, firmware, body and the other motor constants are the lab's.

    **Motor-to-motor spread.** Between the public datasets the free speed at 100 % differs by
    about +/-30 % (the bench logs). :data:`SPEED_SPREAD_100` states it as a distribution,
    each motor's speed factor ``f`` uniform in [0.7, 1.3], independent between motors, and
    :func:`scale_motor_speed` realises a factor: the motor's speed at every command times
    ``f`` and nothing else of its free behaviour (time constant, dead zone, breakaway), by
    ``Ke / f``, ``J / f^2``, ``b / f^2``, ``Tc / f``, ``Ts / f`` and the Stribeck speed times
    ``f`` (substitute ``w = f w'`` in ``J dw/dt = eta Ke i - b w - T(w)`` and
    ``L di/dt = V - R i - Ke w``). The datasets come from different motors *and* different
    supplies, so part of the +/-30 % is the battery's; all of it is given to the motors here,
    the wider reading. :func:`ev3drive.validate.population.preset_population` draws
    ``verify``'s random robots from it for ``bench``; the ``lab`` population keeps its +/-5 %.
"""

from __future__ import annotations

import dataclasses
import math

from ev3drive.errors import ParameterError
from ev3drive.model.params import MotorParams, RobotParams

__all__ = ["PRESETS", "PROVENANCE", "SPEED_FACTOR_EXPONENTS", "SPEED_SPREAD_100",
           "effects_on", "preset", "scale_motor_speed"]

#: Each motor's free speed at 100 % relative to the preset's, for ``bench``: uniform in this
#: range, independent between motors (about +/-30 % across the datasets).
SPEED_SPREAD_100: tuple[float, float] = (0.7, 1.3)
#: How a speed factor ``f`` enters a motor: field -> exponent of ``f`` (see the docstring).
SPEED_FACTOR_EXPONENTS: dict[str, int] = {
    "ke_v_s_rad": -1, "inertia_kg_m2": -2, "viscous_n_m_s_rad": -2, "coulomb_n_m": -1,
    "static_friction_n_m": -1, "stribeck_speed_rad_s": 1,
}


def _bench() -> RobotParams:
    lab = RobotParams()
    return dataclasses.replace(
        lab,
        left=dataclasses.replace(lab.left, inertia_kg_m2=1.6e-3, coulomb_n_m=0.030,
                                 static_friction_n_m=0.040, reverse_gain=0.96),
        right=dataclasses.replace(lab.right, inertia_kg_m2=1.55e-3, coulomb_n_m=0.031,
                                  static_friction_n_m=0.040, reverse_gain=0.975))


#: The preset names, each with the function that builds it.
PRESETS = {"lab": RobotParams, "bench": _bench}

#: Where each preset's numbers come from (shown by the CLI, written into sidecars).
PROVENANCE: dict[str, str] = {
    "lab": "the built-in robot: the lab's protected model (Km0 6.95, Tm0 0.095 s) and the "
           "published EV3 Large Motor figures (shared/reference.md section 2); issue-17 "
           "effects off",
    "bench": "public bench logs of free EV3 Large Motors: time constant "
             "0.05-0.08 s, breakaway 6-7 %, gain at 10 % over 100 % 0.69-0.73, asymmetry "
             "2-6.5 %; inertia, Coulomb and static friction and reverse gain set to them; "
             "motor speed at 100 % spread +/-30 % (SPEED_SPREAD_100) in its population "
             "(model/presets.py)",
}


def scale_motor_speed(motor: MotorParams, factor: float) -> MotorParams:
    """Return ``motor`` running ``factor`` times as fast at every command, free behaviour
    otherwise unchanged (:data:`SPEED_FACTOR_EXPONENTS`).

    Raises
    ------
    ParameterError
        For a factor that is not a positive finite number.
    """
    if not (isinstance(factor, int | float) and math.isfinite(factor) and factor > 0):
        raise ParameterError("speed factor", factor, "must be a finite number > 0")
    return dataclasses.replace(motor, **{f: getattr(motor, f) * factor ** e
                                         for f, e in SPEED_FACTOR_EXPONENTS.items()})


def effects_on(robot: RobotParams) -> list[tuple[str, dict[str, float], str]]:
    """The issue-17 effects ``robot`` has switched on, each with the change that removes it.

    For the ablations of the mismatch accounts (:mod:`ev3drive.ident.mismatch`,
    :mod:`ev3drive.validate.detailed_vs_linear`): a list of ``(name, {batch parameter: value},
    why)``; an effect that is off is not listed (its removal would change nothing), so the
    ``lab`` robot's list is empty.
    """
    out: list[tuple[str, dict[str, float], str]] = []
    motors = {"left": robot.left, "right": robot.right}
    if any(m.static_friction_n_m > 0 for m in motors.values()):
        out.append(("stick-slip", {f"robot.{w}.static_friction_n_m": 0.0 for w in motors},
                    "static friction above Coulomb holds a motor still until the command "
                    "breaks it away, and catches it again at every reversal"))
    if any(m.reverse_gain != 1.0 for m in motors.values()):
        out.append(("direction asymmetry", {f"robot.{w}.reverse_gain": 1.0 for w in motors},
                    "the motor drives weaker in reverse, so the two half-waves differ"))
    if robot.battery.discharge_v_per_a_s > 0:
        out.append(("battery discharge", {"robot.battery.discharge_v_per_a_s": 0.0},
                    "the battery loses voltage with the charge drawn, so Km falls during "
                    "the run"))
    body = robot.body
    if body.com_offset_m > 0:
        out.append(("centre-of-mass offset", {"robot.body.com_offset_m": 0.0},
                    "a centre of mass off the axle couples the wheels through the body's "
                    "inertia: one wheel carries more of it, and turning swings the mass"))
    if body.caster_friction_n > 0:
        out.append(("caster friction", {"robot.body.caster_friction_n": 0.0},
                    "the caster drags against the motion, and more against turning (its "
                    "lever arm)"))
    if body.tyre_friction_coeff > 0:
        out.append(("tyre slip", {"robot.body.tyre_friction_coeff": 0.0},
                    "a tyre needing more traction than mu N slips: the wheel turns without "
                    "the robot"))
    return out


def preset(name: str) -> RobotParams:
    """Return the robot of preset ``name`` (``lab`` or ``bench``).

    Raises
    ------
    ParameterError
        For an unknown name, listing the known ones.
    """
    try:
        return PRESETS[name]()
    except KeyError:
        raise ParameterError("robot.preset", name,
                             f"unknown preset (known: {', '.join(PRESETS)})") from None
