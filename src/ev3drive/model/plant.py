"""The detailed nonlinear robot in continuous time: the equations the simulator integrates.

State vector (14 entries, SI units, angles in rad at the motor output shafts and wheels)::

    0 i_L   armature current, left (A)       7  thw_R  wheel angle, right (rad)
    1 thm_L motor output angle, left (rad)   8  ww_L   wheel speed, left (rad/s)
    2 wm_L  motor output speed, left (rad/s) 9  ww_R   wheel speed, right
    3 i_R   armature current, right          10 x      position (m)
    4 thm_R motor output angle, right        11 y      position (m)
    5 wm_R  motor output speed, right        12 cos psi, 13 sin psi (heading, rotated at the
    6 thw_L wheel angle, left (rad)             yaw rate instead of calling cos/sin)

Per motor (reference.md section 2)::

    L di/dt   = d V_bus - R i - Ke wm                     (average-voltage PWM, duty d in [-1, 1])
    J dwm/dt  = eta Ke i - b wm - Tc sm(wm) - tau_g       (gear efficiency eta < 1)
    tau_g     = k dz(thm - thw) + c dz' (wm - ww)        (backlash: dead zone of width 2 * half,
                                                          corners rounded over +/-0.1 deg)
    V_bus     = Voc - Rb (d_L i_L + d_R i_R)              (battery sag under load)

and the body couples both wheels (no slip, mass m, yaw inertia Iz, wheel radius r, half track b)::

    M [dww_L, dww_R] = [tau_gL - Tr sm(ww_L) + tau_dL, tau_gR - Tr sm(ww_R) + tau_dR]
    M = (m r^2/4) [[1, 1], [1, 1]] + (Iz r^2 / (4 b^2)) [[1, -1], [-1, 1]] + Jw I
    heading psi = r (thw_R - thw_L) / (2 b),  dx/dt = v cos psi,  dy/dt = v sin psi,
    v = r (ww_L + ww_R) / 2,  d(cos psi)/dt = -sin psi dpsi/dt,  d(sin psi)/dt = cos psi dpsi/dt

``sm(w) = w / sqrt(w^2 + ws^2)`` smooths Coulomb friction so a fixed-step integrator stays well
behaved through zero speed. All parameters come in one flat vector ``p`` whose names and integer
offsets (:mod:`ev3drive.model.layout`, ``PARAM_NAMES``) the compiled code reads it through.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ev3drive import _jitcache  # noqa: F401  (cache keyed by the compiled sources)
from ev3drive.model.lanes import FASTMATH, copysign, fabs, select, sqrt
from ev3drive.model.layout import (
    B_RB,
    B_VOC,
    BD_B,
    BD_IZ,
    BD_JW,
    BD_M,
    BD_ROLL,
    BD_RW,
    DIST_ON,
    DIST_SCALE,
    LEFT,
    M_BL,
    M_BV,
    M_C,
    M_ETA,
    M_J,
    M_K,
    M_KE,
    M_L,
    M_R,
    M_TC,
    M_TS,
    M_VST,
    M_WS,
    RIGHT,
)

__all__ = ["INITIAL_STATE", "N_STATE", "Q_SIZE", "TINY_RATE",
           "derive_coeffs", "disturbance_torque", "drive_torque_j", "event_value", "flush_tiny",
           "motor_drive_j", "robot_rhs", "robot_rhs_st", "rk4_step", "rk4_step_st",
           "stick_slip_step", "switch_mode", "event_bracket", "refine_event", "event_settled"]

N_STATE = 14
#: The robot at rest at the origin, heading along x (cos psi = 1), gears centred in their play.
INITIAL_STATE = (0.0,) * 12 + (1.0, 0.0)
# Floating-point licences for the right-hand side (model/lanes.py: fused multiply-add,
# reassociation, reciprocal multiplication; the same for one robot and for four lanes).
_FAST = set(FASTMATH)
#: Width over which the backlash dead zone's corners are rounded (deg at the output shaft).
BACKLASH_SMOOTHING_DEG = 0.1


# --- derived coefficients, computed once per run so the hot right-hand side only multiplies ---
(Q_INV_L, Q_R, Q_KE, Q_KT_J, Q_BV_J, Q_TC_J, Q_INV_J, Q_WS2, Q_HALF, Q_K, Q_C, Q_BL_EPS,
 Q_BL_LO, Q_BL_INV2EPS, Q_ST_J, Q_EX_J, Q_INV_VST2) = range(17)
QM = 17  # offset of the right motor's block
Q_VOC = 2 * QM
Q_RB = Q_VOC + 1
Q_ROLL = Q_VOC + 2
Q_WWS2 = Q_VOC + 3
Q_MD = Q_VOC + 4
Q_MO = Q_VOC + 5
Q_PSI = Q_VOC + 6
Q_V = Q_VOC + 7
Q_DIST = Q_VOC + 8
Q_DSCALE = Q_VOC + 9
Q_SIZE = Q_VOC + 10


@njit(cache=True, error_model="numpy")
def derive_coeffs(p: np.ndarray) -> tuple:
    """Return the derived coefficients the right-hand side uses (reciprocals, mass matrix).

    A tuple rather than an array: tuples pass by value, so the compiled right-hand side needs no
    reference counting per call (measured: 1.8x faster RK4 steps).
    """
    q = np.zeros(Q_SIZE)
    for base, qb in ((LEFT, 0), (RIGHT, QM)):
        inv_j = 1.0 / p[base + M_J]
        q[qb + Q_INV_L] = 1.0 / p[base + M_L]
        q[qb + Q_R] = p[base + M_R]
        q[qb + Q_KE] = p[base + M_KE]
        q[qb + Q_KT_J] = p[base + M_ETA] * p[base + M_KE] * inv_j
        q[qb + Q_BV_J] = p[base + M_BV] * inv_j
        q[qb + Q_TC_J] = p[base + M_TC] * inv_j
        q[qb + Q_INV_J] = inv_j
        q[qb + Q_WS2] = p[base + M_WS] ** 2
        q[qb + Q_HALF] = 0.5 * p[base + M_BL] * (math.pi / 180.0)
        q[qb + Q_K] = p[base + M_K]
        q[qb + Q_C] = p[base + M_C]
        eps = min(BACKLASH_SMOOTHING_DEG * math.pi / 180.0, 0.5 * q[qb + Q_HALF])
        q[qb + Q_BL_EPS] = eps
        q[qb + Q_BL_LO] = q[qb + Q_HALF] - eps
        q[qb + Q_BL_INV2EPS] = 0.5 / eps
        # stick-slip: static torque and its excess over Coulomb, per unit inertia (0: off)
        q[qb + Q_ST_J] = p[base + M_TS] * inv_j
        q[qb + Q_EX_J] = max(p[base + M_TS] - p[base + M_TC], 0.0) * inv_j
        q[qb + Q_INV_VST2] = 1.0 / p[base + M_VST] ** 2
    r = p[BD_RW]
    b = p[BD_B]
    trans = p[BD_M] * r * r / 4.0
    rot = p[BD_IZ] * r * r / (4.0 * b * b)
    a = trans + rot + p[BD_JW]
    c = trans - rot
    det = a * a - c * c
    q[Q_VOC] = p[B_VOC]
    q[Q_RB] = p[B_RB]
    q[Q_ROLL] = p[BD_ROLL]
    q[Q_WWS2] = p[LEFT + M_WS] ** 2
    q[Q_MD] = a / det  # inverse of the 2x2 wheel mass matrix [[a, c], [c, a]]
    q[Q_MO] = -c / det
    q[Q_PSI] = r / (2.0 * b)
    q[Q_V] = 0.5 * r
    q[Q_DIST] = p[DIST_ON]
    q[Q_DSCALE] = p[DIST_SCALE]
    return (q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8], q[9], q[10], q[11], q[12],
            q[13], q[14], q[15], q[16], q[17], q[18], q[19], q[20], q[21], q[22], q[23], q[24],
            q[25], q[26], q[27], q[28], q[29], q[30], q[31], q[32], q[33], q[34], q[35], q[36],
            q[37], q[38], q[39], q[40], q[41], q[42], q[43])


@njit(cache=True, error_model="numpy")
def disturbance_torque(t: float, q: tuple, pushes: np.ndarray) -> tuple[float, float]:
    """Load torques (left, right) in N m of the disturbance profile at time ``t``."""
    tq_l = 0.0
    tq_r = 0.0
    if q[Q_DIST] != 0.0:
        for j in range(pushes.shape[0]):
            if pushes[j, 0] <= t < pushes[j, 0] + pushes[j, 1]:
                tq_l += pushes[j, 2]
                tq_r += pushes[j, 3]
    return tq_l * q[Q_DSCALE], tq_r * q[Q_DSCALE]


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _gear_torque(m: tuple, thm: float, thw: float, wm: float, ww: float) -> float:
    # Backlash: a dead zone of half-width `half` between motor and wheel, then a stiff damped
    # contact. The dead zone's corners are rounded by quadratic blends of half-width `eps`, so
    # the torque and its slope are continuous (C1) and RK4 keeps its accuracy through contacts;
    # blends rather than sqrt-based smoothing keep the hot loop cheap. Written on |d| with
    # selects instead of branches, so that it runs on floats and on four lanes (model/lanes.py)
    d = thm - thw
    ad = fabs(d)
    lo = m[Q_BL_LO]
    a = ad - lo
    contact = a >= 2.0 * m[Q_BL_EPS]
    dz = select(contact, ad - m[Q_HALF], 0.5 * a * a * m[Q_BL_INV2EPS])
    engaged = select(contact, 1.0, a * m[Q_BL_INV2EPS])
    return select(ad <= lo, 0.0, copysign(m[Q_K] * dz, d) + m[Q_C] * engaged * (wm - ww))


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _motor(m: tuple, v_app: float, i: float, wm: float, tg: float) -> tuple[float, float]:
    di = (v_app - m[Q_R] * i - m[Q_KE] * wm) * m[Q_INV_L]
    dw = (m[Q_KT_J] * i - m[Q_BV_J] * wm
          - m[Q_TC_J] * wm / sqrt(wm * wm + m[Q_WS2])
          - m[Q_INV_J] * tg)
    return di, dw


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def robot_rhs(s: tuple, duty_l: float, duty_r: float, tq_l: float, tq_r: float, q: tuple
              ) -> tuple:
    """Return the time derivative of state ``s`` (a 14-tuple, see the module docstring).

    Written once for one robot and for four: every argument may instead be the four-double
    vector type of :mod:`ev3drive.model.lanes` (``F4``, a scalar then stands for every lane),
    and each lane's result is then, bit for bit, what floats give.

    Parameters
    ----------
    s : tuple of 14 float (or of 14 F4)
        State.
    duty_l, duty_r : float
        Signed PWM duty cycles in [-1, 1], held over the sample period.
    tq_l, tq_r : float
        Disturbance load torques on the wheels (N m), from :func:`disturbance_torque`.
    q : tuple of Q_SIZE float
        Derived coefficients, :func:`derive_coeffs` of the flat parameter vector.

    Returns
    -------
    tuple of 14 float
    """
    v_bus = q[Q_VOC] - q[Q_RB] * (duty_l * s[0] + duty_r * s[3])
    ql, qr = q[0:QM], q[QM:Q_VOC]  # each motor's block (constant slices: one specialisation)
    tg_l = _gear_torque(ql, s[1], s[6], s[2], s[8])
    tg_r = _gear_torque(qr, s[4], s[7], s[5], s[9])
    di_l, dw_l = _motor(ql, duty_l * v_bus, s[0], s[2], tg_l)
    di_r, dw_r = _motor(qr, duty_r * v_bus, s[3], s[5], tg_r)
    ww2 = q[Q_WWS2]
    f_l = tg_l - q[Q_ROLL] * s[8] / sqrt(s[8] * s[8] + ww2) + tq_l
    f_r = tg_r - q[Q_ROLL] * s[9] / sqrt(s[9] * s[9] + ww2) + tq_r
    # heading enters only through (cos psi, sin psi), carried as states 12-13 and rotated at
    # the yaw rate: the same ODE as v (cos psi, sin psi) without trigonometry in the hot loop
    yaw_rate = q[Q_PSI] * (s[9] - s[8])
    v = q[Q_V] * (s[8] + s[9])
    return (di_l, s[2], dw_l, di_r, s[5], dw_r, s[8], s[9],
            q[Q_MD] * f_l + q[Q_MO] * f_r, q[Q_MO] * f_l + q[Q_MD] * f_r,
            v * s[12], v * s[13], -s[13] * yaw_rate, s[12] * yaw_rate)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def axpy(s: tuple, a: float, k: tuple) -> tuple:
    """Return the state tuple ``s + a k`` (the RK4 stage update, without arrays)."""
    return (s[0] + a * k[0], s[1] + a * k[1], s[2] + a * k[2], s[3] + a * k[3],
            s[4] + a * k[4], s[5] + a * k[5], s[6] + a * k[6], s[7] + a * k[7],
            s[8] + a * k[8], s[9] + a * k[9], s[10] + a * k[10], s[11] + a * k[11],
            s[12] + a * k[12], s[13] + a * k[13])


#: Below this magnitude a current or speed is set to exactly 0 once per sample (A, rad/s). A
#: motor left unpowered decays towards rest exponentially; without this its current and speed
#: sink into subnormal floating-point numbers, on which each operation costs many times as
#: much, and some never leave them (the certificate benchmark, whose runs end in a hold at
#: rest, went from 755 to 1360 robots/s).
#: The bound keeps their squares (the friction smoothing's w^2) normal too; the states it
#: changes are some 1e140 times smaller than one encoder count's effect, so no recorded
#: channel moves.
TINY_RATE = 1e-150


@njit(cache=True, error_model="numpy")
def flush_tiny(s: tuple) -> tuple:
    """Return ``s`` with currents and speeds below :data:`TINY_RATE` in magnitude set to 0."""
    t = TINY_RATE
    return (select(fabs(s[0]) >= t, s[0], 0.0), s[1], select(fabs(s[2]) >= t, s[2], 0.0),
            select(fabs(s[3]) >= t, s[3], 0.0), s[4], select(fabs(s[5]) >= t, s[5], 0.0),
            s[6], s[7], select(fabs(s[8]) >= t, s[8], 0.0),
            select(fabs(s[9]) >= t, s[9], 0.0), s[10], s[11], s[12], s[13])


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def rk4_step(h: float, s: tuple, duty_l: float, duty_r: float, tq_l: float, tq_r: float,
             q: tuple) -> tuple:
    """One classical 4th-order Runge-Kutta step of length ``h`` with inputs held (on floats,
    or on four robots at once in ``F4``, :func:`robot_rhs`)."""
    k1 = robot_rhs(s, duty_l, duty_r, tq_l, tq_r, q)
    k2 = robot_rhs(axpy(s, 0.5 * h, k1), duty_l, duty_r, tq_l, tq_r, q)
    k3 = robot_rhs(axpy(s, 0.5 * h, k2), duty_l, duty_r, tq_l, tq_r, q)
    k4 = robot_rhs(axpy(s, h, k3), duty_l, duty_r, tq_l, tq_r, q)
    s = axpy(s, h / 6.0, k1)
    s = axpy(s, h / 3.0, k2)
    s = axpy(s, h / 3.0, k3)
    return axpy(s, h / 6.0, k4)


# --- stick-slip: a hybrid motor that the fixed-step integrator handles exactly ---
# A motor with static friction Ts > 0 is in one of three modes: stuck (0: speed held at 0 while
# the torque that drives it, Kt i - tau_g, stays within +/-Ts) or slipping forward (+1) or
# backward (-1), against the Stribeck friction
#     Tf(w) = (Tc + (Ts - Tc) exp(-(w/ws)^2)) mode + b w.
# The friction's sign is the mode's, not sign(w), so the right-hand side is smooth within a
# mode and an integrator never steps across its jump. The switch between modes is an event
# inside a sub-step: :func:`stick_slip_step` finds it by regula falsi on the sub-step's own RK4
# solution and restarts the step from it. Smoothing the friction curve instead would let a
# "stuck" motor creep at about ws T/Ts: degrees per second, not the 0.01 deg the issue asks for.

#: At most this many mode switches inside one sub-step; more is a chattering load and the rest
#: of the sub-step is integrated without looking for events.
MAX_EVENTS = 8
_EVENT_ITER = 8  # regula-falsi refinements of an event's instant within a sub-step
_EVENT_TOL = 1e-10  # the bracket on the step fraction at which the refinement stops


# --- locating an event inside a sub-step: the one refinement, for the motors and the body ---
# An event function g (< 0 before the event) is negative at the sub-step's start and >= 0 at its
# end; the instant is a fraction f of the step, found by regula falsi (Illinois) on the step's
# own RK4 solution. The state of the search is the tuple (f, a, g(a), b, g(b), side): the next
# fraction to try, the bracket, and which end moved last. Each integrator evaluates its own g at
# f; these functions hold the rule (numba cannot cache a caller that passes g as a function).


@njit(cache=True, error_model="numpy")
def event_bracket(g0: float, g1: float) -> tuple:
    """The refinement's start: the secant guess on the whole step ``(0, g0) .. (1, g1)``."""
    return (g0 / (g0 - g1), 0.0, g0, 1.0, g1, 0)


@njit(cache=True, error_model="numpy")
def refine_event(ev: tuple, gf: float) -> tuple:
    """The bracket after the event function's value ``gf`` at the fraction ``ev[0]``.

    The end on ``gf``'s side moves to ``ev[0]``; when the same end moves twice in a row, the
    other end's value is halved (Illinois), so the bracket shrinks from both sides.
    """
    f, a, ga, b, gb, side = ev
    if gf < 0.0:
        a, ga = f, gf
        if side == -1:
            gb *= 0.5
        side = -1
    else:
        b, gb = f, gf
        if side == 1:
            ga *= 0.5
        side = 1
    return (a + (b - a) * ga / (ga - gb), a, ga, b, gb, side)


@njit(cache=True, error_model="numpy")
def event_settled(ev: tuple) -> bool:
    """True once the bracket is narrower than :data:`_EVENT_TOL` of the step."""
    return ev[3] - ev[1] < _EVENT_TOL


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def drive_torque_j(m: tuple, i: float, tg: float) -> float:
    """Torque on a motor other than its friction, per unit inertia (rad/s^2), at zero speed.

    ``m`` is the motor's block of the coefficients (``q[0:QM]`` left, ``q[QM:Q_VOC]`` right):
    both motors pass a tuple of the same type, so numba compiles each helper once, where an
    offset argument gave a specialisation per literal offset.
    """
    return m[Q_KT_J] * i - m[Q_INV_J] * tg


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _motor_st(m: tuple, v_app: float, i: float, wm: float, tg: float, mode: float
              ) -> tuple[float, float]:
    di = (v_app - m[Q_R] * i - m[Q_KE] * wm) * m[Q_INV_L]
    if m[Q_ST_J] == 0.0:  # this motor has no stiction: the smoothed Coulomb law
        dw = (m[Q_KT_J] * i - m[Q_BV_J] * wm
              - m[Q_TC_J] * wm / math.sqrt(wm * wm + m[Q_WS2])
              - m[Q_INV_J] * tg)
        return di, dw
    if mode == 0.0:
        return di, 0.0
    fric = (m[Q_TC_J] + m[Q_EX_J] * math.exp(-wm * wm * m[Q_INV_VST2])) * mode
    return di, drive_torque_j(m, i, tg) - m[Q_BV_J] * wm - fric


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def robot_rhs_st(s: tuple, duty_l: float, duty_r: float, tq_l: float, tq_r: float, q: tuple,
                 mode_l: float, mode_r: float) -> tuple:
    """:func:`robot_rhs` with stick-slip motors in modes ``mode_l/r`` (0 stuck, +/-1 slipping).

    A copy of :func:`robot_rhs` rather than a shared body, so that the robot without stiction
    keeps its compiled arithmetic bit for bit.
    """
    v_bus = q[Q_VOC] - q[Q_RB] * (duty_l * s[0] + duty_r * s[3])
    ql, qr = q[0:QM], q[QM:Q_VOC]
    tg_l = _gear_torque(ql, s[1], s[6], s[2], s[8])
    tg_r = _gear_torque(qr, s[4], s[7], s[5], s[9])
    di_l, dw_l = _motor_st(ql, duty_l * v_bus, s[0], s[2], tg_l, mode_l)
    di_r, dw_r = _motor_st(qr, duty_r * v_bus, s[3], s[5], tg_r, mode_r)
    ww2 = q[Q_WWS2]
    f_l = tg_l - q[Q_ROLL] * s[8] / math.sqrt(s[8] * s[8] + ww2) + tq_l
    f_r = tg_r - q[Q_ROLL] * s[9] / math.sqrt(s[9] * s[9] + ww2) + tq_r
    yaw_rate = q[Q_PSI] * (s[9] - s[8])
    v = q[Q_V] * (s[8] + s[9])
    return (di_l, s[2], dw_l, di_r, s[5], dw_r, s[8], s[9],
            q[Q_MD] * f_l + q[Q_MO] * f_r, q[Q_MO] * f_l + q[Q_MD] * f_r,
            v * s[12], v * s[13], -s[13] * yaw_rate, s[12] * yaw_rate)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def rk4_step_st(h: float, s: tuple, duty_l: float, duty_r: float, tq_l: float, tq_r: float,
                q: tuple, mode_l: float, mode_r: float) -> tuple:
    """:func:`rk4_step` of :func:`robot_rhs_st` with the modes held over the step."""
    k1 = robot_rhs_st(s, duty_l, duty_r, tq_l, tq_r, q, mode_l, mode_r)
    k2 = robot_rhs_st(axpy(s, 0.5 * h, k1), duty_l, duty_r, tq_l, tq_r, q, mode_l, mode_r)
    k3 = robot_rhs_st(axpy(s, 0.5 * h, k2), duty_l, duty_r, tq_l, tq_r, q, mode_l, mode_r)
    k4 = robot_rhs_st(axpy(s, h, k3), duty_l, duty_r, tq_l, tq_r, q, mode_l, mode_r)
    s = axpy(s, h / 6.0, k1)
    s = axpy(s, h / 3.0, k2)
    s = axpy(s, h / 3.0, k3)
    return axpy(s, h / 6.0, k4)


@njit(cache=True, error_model="numpy")
def motor_drive_j(q: tuple, s: tuple, w: int) -> float:
    """:func:`drive_torque_j` of motor ``w`` (0 left, 1 right) in state ``s``."""
    if w == 0:
        ql = q[0:QM]
        return drive_torque_j(ql, s[0], _gear_torque(ql, s[1], s[6], s[2], s[8]))
    qr = q[QM:Q_VOC]
    return drive_torque_j(qr, s[3], _gear_torque(qr, s[4], s[7], s[5], s[9]))


@njit(cache=True, error_model="numpy")
def event_value(q: tuple, s: tuple, w: int, mode: float) -> float:
    """Motor ``w``'s event function in ``mode``: its next switch is where this reaches 0 from
    below (stuck: |drive| - Ts; slipping: minus the speed along the slip direction)."""
    if mode == 0.0:
        qb = 0 if w == 0 else QM
        return abs(motor_drive_j(q, s, w)) - q[qb + Q_ST_J]
    return -s[2 + 3 * w] * mode


@njit(cache=True, error_model="numpy")
def switch_mode(q: tuple, s: tuple, w: int, mode: float) -> tuple[tuple, float]:
    """The state and mode of motor ``w`` after its event (the rule both integrators use)."""
    if mode == 0.0:  # released: slips from zero speed the way the drive pushes
        return s, (1.0 if motor_drive_j(q, s, w) > 0.0 else -1.0)
    if w == 0:  # the speed reached zero: exactly zero, then stuck or slipping the other way
        s = (s[0], s[1], 0.0, s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11], s[12],
             s[13])
    else:
        s = (s[0], s[1], s[2], s[3], s[4], 0.0, s[6], s[7], s[8], s[9], s[10], s[11], s[12],
             s[13])
    qb = 0 if w == 0 else QM
    drive = motor_drive_j(q, s, w)
    if abs(drive) <= q[qb + Q_ST_J]:
        return s, 0.0
    return s, (1.0 if drive > 0.0 else -1.0)


@njit(cache=True, error_model="numpy")
def stick_slip_step(h: float, s: tuple, duty_l: float, duty_r: float, tq_l: float,
                    tq_r: float, q: tuple, mode_l: float, mode_r: float
                    ) -> tuple[tuple, float, float]:
    """One RK4 sub-step of length ``h`` of the robot with stick-slip motors, events included.

    Integrates with :func:`rk4_step_st`; where a motor's :func:`event_value` reaches zero
    within the step, the instant is found by regula falsi on the RK4 solution, the state is
    advanced to it, :func:`switch_mode` applies the switch, and the rest of the step is
    integrated from there.

    Returns
    -------
    (state, mode_l, mode_r)
    """
    rem = h
    modes = (mode_l, mode_r)
    for _ in range(MAX_EVENTS):
        s1 = rk4_step_st(rem, s, duty_l, duty_r, tq_l, tq_r, q, modes[0], modes[1])
        first = 2.0
        which = np.int64(-1)  # not the literal -1: numba would compile the callees for it too
        for w in range(2):
            qb = 0 if w == 0 else QM
            if q[qb + Q_ST_J] == 0.0:
                continue
            g1 = event_value(q, s1, w, modes[w])
            if g1 < 0.0:
                continue
            g0 = event_value(q, s, w, modes[w])
            if g0 >= 0.0:
                if g0 == 0.0 and modes[w] != 0.0:
                    continue  # slipping from zero speed (just released): not an event
                f = 0.0  # already due at the step's start (a release right after a stick)
            else:  # the event's instant, refined on this step's own RK4 solution
                ev = event_bracket(g0, g1)
                for _it in range(_EVENT_ITER):
                    ev = refine_event(ev, event_value(
                        q, rk4_step_st(ev[0] * rem, s, duty_l, duty_r, tq_l, tq_r, q,
                                       modes[0], modes[1]), w, modes[w]))
                    if event_settled(ev):
                        break
                f = ev[3]  # the first fraction known to have reached the event
            if f < first:
                first = f
                which = w
        if which < 0:
            return s1, modes[0], modes[1]
        if first > 0.0:
            s = rk4_step_st(first * rem, s, duty_l, duty_r, tq_l, tq_r, q, modes[0], modes[1])
        rem -= first * rem
        s, new = switch_mode(q, s, which, modes[which])
        modes = (new, modes[1]) if which == 0 else (modes[0], new)
        if rem <= 1e-12 * h:
            return s, modes[0], modes[1]
    s = rk4_step_st(rem, s, duty_l, duty_r, tq_l, tq_r, q, modes[0], modes[1])
    return s, modes[0], modes[1]
