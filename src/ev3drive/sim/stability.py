"""How long an RK4 step the detailed robot allows: the gear contact's stiff mode.

:func:`rk4_step_limit` is classical RK4's exact stability bound on the linear test equation;
:func:`gear_modes` linearises each motor's engaged gear contact and gives the largest step
(:data:`RK4_SAFETY` of that bound) the simulator may take. :class:`~ev3drive.sim.config.SimConfig`
refuses a sub-step count above it, and a diverged run names the mode.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from ev3drive.model.params import MotorParams, RobotParams

__all__ = ["RK4_SAFETY", "GearMode", "gear_modes", "rk4_step_limit"]

#: Fraction of RK4's exact linear stability limit a step may use. The gear contact is linear
#: beyond the play, so past the limit the run truly diverges; the 20 % margin covers what the
#: linearisation leaves out (the rounded corners of the dead zone, the friction and back-EMF
#: coupling, the other wheel's gear engaging at the same time).
RK4_SAFETY = 0.8


def _rk4_gain(z: np.ndarray) -> np.ndarray:
    return np.abs(1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0))))


@functools.lru_cache(maxsize=512)
def rk4_step_limit(lam: complex) -> float:
    """Largest step ``h`` (s) for which classical RK4 is stable on ``dx/dt = lam x``.

    Exact for the linear test equation: the first ``|lam h|`` along the ray of ``lam`` where
    the amplification ``|1 + z + z^2/2 + z^3/6 + z^4/24|`` exceeds 1 (2.785 on the negative
    real axis, 2 sqrt 2 = 2.83 on the imaginary axis). ``inf`` for ``lam = 0``.
    """
    mag = abs(lam)
    if mag == 0.0:
        return math.inf
    u = lam / mag
    r = np.linspace(0.0, 4.0, 401)[1:]
    bad = np.nonzero(_rk4_gain(r * u) > 1.0 + 1e-12)[0]
    if bad.size == 0:  # only in the right half plane, never for a passive contact
        return 0.0
    lo, hi = (r[bad[0] - 1] if bad[0] > 0 else 0.0), r[bad[0]]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _rk4_gain(np.array(mid * u)) > 1.0 + 1e-12:
            hi = mid
        else:
            lo = mid
    return lo / mag


class GearMode(NamedTuple):
    """The stiff mode of one motor's gear contact (backlash engaged), linearised."""

    side: str  #: "left" or "right"
    j_motor_kg_m2: float  #: the motor's inertia at the output shaft
    j_wheel_kg_m2: float  #: wheel-side inertia: the smallest eigenvalue of the wheel mass matrix
    freq_hz: float  #: undamped natural frequency sqrt(k / J_red) / 2 pi
    zeta: float  #: damping ratio c / (2 sqrt(k J_red))
    eigenvalue: complex  #: the fastest root of J_red s^2 + c s + k
    h_limit_s: float  #: RK4_SAFETY times RK4's exact stability limit for that root
    blame: str  #: the parameter that makes the mode fast (stiffness, or damping if overdamped)


def gear_modes(robot: RobotParams) -> tuple[GearMode, GearMode]:
    """The (left, right) gear-contact modes and the largest RK4 step each allows.

    When the play is taken up, the contact (stiffness k, damping c) couples the motor inertia
    J_m to the wheel side. The wheel side's smallest inertia is the smallest eigenvalue
    ``a - |c_M|`` of the wheel mass matrix ``[[a, c_M], [c_M, a]]`` (the in- or anti-phase motion
    of both wheels); with the reduced inertia ``J_red = J_m J_w / (J_m + J_w)`` the contact obeys
    ``J_red x'' + c x' + k x = 0``.
    """
    b = robot.body
    r = b.wheel_radius_m
    trans = b.mass_kg * r * r / 4.0
    rot = b.yaw_inertia_kg_m2 * r * r / (4.0 * b.half_track_m ** 2)
    j_w = trans + rot + b.wheel_inertia_kg_m2 - abs(trans - rot)
    return tuple(_gear_mode(side, getattr(robot, side), j_w)  # type: ignore[return-value]
                 for side in ("left", "right"))


@functools.lru_cache(maxsize=256)  # SimConfig checks it on every construction
def _gear_mode(side: str, m: MotorParams, j_w: float) -> GearMode:
    j_m = m.inertia_kg_m2
    j_red = j_m * j_w / (j_m + j_w)
    k, c = m.gear_stiffness_n_m_rad, m.gear_damping_n_m_s_rad
    disc = complex(c * c - 4.0 * k * j_red) ** 0.5
    roots = ((-c + disc) / (2.0 * j_red), (-c - disc) / (2.0 * j_red))
    lam = max(roots, key=abs)
    zeta = c / (2.0 * math.sqrt(k * j_red)) if k > 0 else math.inf
    blame = "gear_damping_n_m_s_rad" if zeta > 1.0 else "gear_stiffness_n_m_rad"
    return GearMode(side, j_m, j_w, math.sqrt(k / j_red) / (2.0 * math.pi), zeta, lam,
                    float(RK4_SAFETY * rk4_step_limit(lam)), f"robot.{side}.{blame}")
