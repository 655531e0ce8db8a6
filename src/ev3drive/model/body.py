"""The robot's body with a centre-of-mass offset, caster friction and tyre slip.

The built-in body (:mod:`ev3drive.model.plant`) has its centre of mass on the axle and wheels
that never slip, so two wheel angles are its only coordinates. Here the ground motion is its own
state, carried beside the plant's 14 states as ``sb = (v, w, psi)``: the forward speed of the
axle's midpoint (m/s), the yaw rate (rad/s) and the heading (rad).

Geometry (body frame: ``e1`` forward along the heading, ``e2`` to the left): the centre of mass
sits at ``(dx, dy) = d (cos a, sin a)`` from the axle's midpoint (``com_offset_m`` d,
``com_angle_rad`` a), the caster at ``(lc, 0)`` (``caster_distance_m``), the left wheel at
``+b e2`` and the right at ``-b e2``. The axle's midpoint cannot move sideways. Newton's law
for the body and the moments about the axle's midpoint (``r_AC x m a_C + Ic dw/dt``) give::

    m dv/dt - m dy dw/dt   = F_L + F_R + m dx w^2             + Fc1
    -m dy dv/dt + IA dw/dt = b (F_R - F_L) - m dx w v         + Mc        IA = Iz + m d^2

with ``Iz`` (``yaw_inertia_kg_m2``) about the centre of mass, ``F_L``, ``F_R`` the tyres'
forward traction on the body, and the caster's friction, a Coulomb force ``Fcast`` against its
contact point's velocity ``(v, w lc)`` (smoothed over :data:`CASTER_SMOOTHING_M_S`)::

    Fc1 = -Fcast v / s,   Mc = -Fcast lc^2 w / s,   s = sqrt(v^2 + (w lc)^2 + vs^2).

Each wheel: ``Jw dww/dt = tau - r F`` with ``tau`` the plant's wheel torque (gear, rolling load,
disturbance). A gripping tyre holds ``r ww_L = v - b w`` (``r ww_R = v + b w``), which fixes
its traction ``F`` by a 2x2 (or 1x1) linear solve; a slipping tyre (``tyre_friction_coeff`` mu
> 0 and the traction needed above ``mu N``) transmits ``F = mu N sign(slip)``, slip =
``r ww - v_ground``, and its wheel turns on its own. ``N`` is the wheel's static load: the
caster carries ``m g dx / lc``, and ``dy`` shifts ``m g dy / (2 b)`` from the right wheel to
the left. Grip and slip are modes switched by events located inside the RK4 sub-step, as the
stick-slip motors' are (:func:`ev3drive.model.plant.stick_slip_step`), so that below the limit
the run is exactly the gripping one.

With ``d = 0``, no caster and no slip these equations are the plant's (its wheel mass matrix
is ``T^T diag(m, Iz) T + Jw I``, ``T`` the map from wheel speeds to ``(v, w)``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ev3drive import _jitcache  # noqa: F401  (cache keyed by the compiled sources)
from ev3drive.model.layout import _OFFSET as _P
from ev3drive.model.layout import BD_B, BD_IZ, BD_JW, BD_M, BD_RW
from ev3drive.model.plant import (
    _EVENT_ITER,
    _FAST,
    MAX_EVENTS,
    Q_RB,
    Q_ROLL,
    Q_ST_J,
    Q_VOC,
    Q_WWS2,
    QM,
    TINY_RATE,
    _gear_torque,
    _motor_st,
    axpy,
    event_bracket,
    event_settled,
    event_value,
    refine_event,
    switch_mode,
)

__all__ = ["BODY_INITIAL", "CASTER_SMOOTHING_M_S", "GRAVITY_M_S2", "body_on", "body_rhs",
           "body_step", "derive_body", "flush_tiny_ground", "slip_speed", "traction"]

#: Standard gravity, for the static wheel loads.
GRAVITY_M_S2 = 9.81
#: Speed of the caster's contact below which its Coulomb friction is smoothed (m/s): small
#: against the robot's 0.2 m/s, large enough that RK4 at Ts/4 stays far inside its stability
#: limit (slope Fcast / vs over the robot's mass).
CASTER_SMOOTHING_M_S = 5e-3
#: ``(v, w, psi)`` of a robot at rest heading along x.
BODY_INITIAL = (0.0, 0.0, 0.0)

BD_COM = _P["robot.body.com_offset_m"]
BD_COMA = _P["robot.body.com_angle_rad"]
BD_LC = _P["robot.body.caster_distance_m"]
BD_FC = _P["robot.body.caster_friction_n"]
BD_MU = _P["robot.body.tyre_friction_coeff"]

# the body's derived coefficients (a tuple, like plant.derive_coeffs)
(C_M, C_DX, C_DY, C_BI00, C_BI01, C_BI11, C_FC, C_LC, C_VS2, C_R, C_B, C_INVJW, C_R2JW,
 C_KLL, C_KRR, C_KLR, C_AI00, C_AI01, C_AI11, C_MUN_L, C_MUN_R, C_SLIP) = range(22)
C_SIZE = 22


@njit(cache=True, error_model="numpy")
def body_on(p: np.ndarray) -> bool:
    """Whether the flat parameter vector ``p`` switches on any effect of this module."""
    return p[BD_COM] > 0.0 or p[BD_FC] > 0.0 or p[BD_MU] > 0.0


@njit(cache=True, error_model="numpy")
def derive_body(p: np.ndarray) -> tuple:
    """The body's coefficients: inverse body inertia, constraint matrices, traction limits."""
    m = p[BD_M]
    d = p[BD_COM]
    dx = d * math.cos(p[BD_COMA])
    dy = d * math.sin(p[BD_COMA])
    r = p[BD_RW]
    b = p[BD_B]
    ia = p[BD_IZ] + m * d * d
    det = m * ia - (m * dy) ** 2
    bi00, bi01, bi11 = ia / det, m * dy / det, m / det  # inverse of [[m, -m dy], [-m dy, IA]]
    jw = p[BD_JW]
    r2jw = r * r / jw
    # K = E^T B^-1 E with E = [[1, 1], [-b, b]]: ground acceleration under each wheel per
    # newton of traction at either wheel
    kll = bi00 - 2.0 * b * bi01 + b * b * bi11
    krr = bi00 + 2.0 * b * bi01 + b * b * bi11
    klr = bi00 - b * b * bi11
    a00, a11, a01 = r2jw + kll, r2jw + krr, klr
    adet = a00 * a11 - a01 * a01
    lc = p[BD_LC]
    mg = m * GRAVITY_M_S2
    n_caster = mg * dx / lc if d > 0.0 else 0.0
    shift = mg * dy / (2.0 * b)
    mu = p[BD_MU]
    n_l = 0.5 * (mg - n_caster) + shift
    n_r = 0.5 * (mg - n_caster) - shift
    return (m, dx, dy, bi00, bi01, bi11, p[BD_FC], lc, CASTER_SMOOTHING_M_S ** 2, r, b,
            1.0 / jw, r2jw, kll, krr, klr, a11 / adet, -a01 / adet, a00 / adet, mu * n_l,
            mu * n_r, 1.0 if mu > 0.0 else 0.0)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _body_accel_free(c: tuple, v: float, w: float) -> tuple[float, float]:
    """``B^-1 g``: the body's acceleration from everything but the tyres (CoM and caster)."""
    g0 = c[C_M] * c[C_DX] * w * w
    g1 = -c[C_M] * c[C_DX] * w * v
    if c[C_FC] > 0.0:
        wl = w * c[C_LC]
        inv = c[C_FC] / math.sqrt(v * v + wl * wl + c[C_VS2])
        g0 -= inv * v
        g1 -= inv * c[C_LC] * wl
    return c[C_BI00] * g0 + c[C_BI01] * g1, c[C_BI01] * g0 + c[C_BI11] * g1


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def traction(c: tuple, tau_l: float, tau_r: float, ag0: float, ag1: float, grip_l: float,
             grip_r: float) -> tuple[float, float]:
    """The tyres' forward traction on the body (N) in grip modes ``grip_l/r``.

    0: gripping (the traction the no-slip constraint needs); +/-1: slipping forward/backward
    (``+/- mu N``). ``tau``: wheel torques; ``(ag0, ag1)``: :func:`_body_accel_free`.
    """
    b = c[C_B]
    rhs_l = c[C_R] * tau_l * c[C_INVJW] - (ag0 - b * ag1)
    rhs_r = c[C_R] * tau_r * c[C_INVJW] - (ag0 + b * ag1)
    if grip_l == 0.0 and grip_r == 0.0:
        return (c[C_AI00] * rhs_l + c[C_AI01] * rhs_r, c[C_AI01] * rhs_l + c[C_AI11] * rhs_r)
    if grip_l == 0.0:
        f_r = c[C_MUN_R] * grip_r
        return (rhs_l - c[C_KLR] * f_r) / (c[C_R2JW] + c[C_KLL]), f_r
    if grip_r == 0.0:
        f_l = c[C_MUN_L] * grip_l
        return f_l, (rhs_r - c[C_KLR] * f_l) / (c[C_R2JW] + c[C_KRR])
    return c[C_MUN_L] * grip_l, c[C_MUN_R] * grip_r


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _wheel_torques(s: tuple, q: tuple, tg_l: float, tg_r: float, tq_l: float, tq_r: float
                   ) -> tuple[float, float]:
    ww2 = q[Q_WWS2]
    return (tg_l - q[Q_ROLL] * s[8] / math.sqrt(s[8] * s[8] + ww2) + tq_l,
            tg_r - q[Q_ROLL] * s[9] / math.sqrt(s[9] * s[9] + ww2) + tq_r)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def body_rhs(s: tuple, sb: tuple, duty_l: float, duty_r: float, tq_l: float, tq_r: float,
             q: tuple, c: tuple, modes: tuple) -> tuple[tuple, tuple]:
    """Time derivatives of the plant's state ``s`` and the body's ``sb = (v, w, psi)``.

    Parameters
    ----------
    s : tuple of 14 float
        The plant's state (:mod:`ev3drive.model.plant`); its position and heading entries are
        driven by ``sb`` here.
    sb : tuple of 3 float
        Forward speed (m/s), yaw rate (rad/s), heading (rad).
    duty_l, duty_r, tq_l, tq_r : float
        PWM duties and disturbance torques, as :func:`ev3drive.model.plant.robot_rhs`.
    q, c : tuple
        :func:`ev3drive.model.plant.derive_coeffs` and :func:`derive_body`.
    modes : tuple of 4 float
        Stick-slip modes of the motors (left, right; 0 stuck, +/-1 slipping) and grip modes of
        the tyres (left, right; 0 gripping, +/-1 slipping).

    Returns
    -------
    (tuple of 14 float, tuple of 3 float)
    """
    v_bus = q[Q_VOC] - q[Q_RB] * (duty_l * s[0] + duty_r * s[3])
    ql, qr = q[0:QM], q[QM:Q_VOC]  # each motor's block (plant.robot_rhs)
    tg_l = _gear_torque(ql, s[1], s[6], s[2], s[8])
    tg_r = _gear_torque(qr, s[4], s[7], s[5], s[9])
    di_l, dw_l = _motor_st(ql, duty_l * v_bus, s[0], s[2], tg_l, modes[0])
    di_r, dw_r = _motor_st(qr, duty_r * v_bus, s[3], s[5], tg_r, modes[1])
    tau_l, tau_r = _wheel_torques(s, q, tg_l, tg_r, tq_l, tq_r)
    v, w = sb[0], sb[1]
    ag0, ag1 = _body_accel_free(c, v, w)
    f_l, f_r = traction(c, tau_l, tau_r, ag0, ag1, modes[2], modes[3])
    b = c[C_B]
    fs = f_l + f_r
    fd = b * (f_r - f_l)
    dv = ag0 + c[C_BI00] * fs + c[C_BI01] * fd
    dw = ag1 + c[C_BI01] * fs + c[C_BI11] * fd
    ds = (di_l, s[2], dw_l, di_r, s[5], dw_r, s[8], s[9],
          (tau_l - c[C_R] * f_l) * c[C_INVJW], (tau_r - c[C_R] * f_r) * c[C_INVJW],
          v * s[12], v * s[13], -s[13] * w, s[12] * w)
    return ds, (dv, dw, w)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _axpy3(s: tuple, a: float, k: tuple) -> tuple:
    return (s[0] + a * k[0], s[1] + a * k[1], s[2] + a * k[2])


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _rk4(h: float, s: tuple, sb: tuple, duty_l: float, duty_r: float, tq_l: float,
         tq_r: float, q: tuple, c: tuple, modes: tuple) -> tuple[tuple, tuple]:
    k1, l1 = body_rhs(s, sb, duty_l, duty_r, tq_l, tq_r, q, c, modes)
    k2, l2 = body_rhs(axpy(s, 0.5 * h, k1), _axpy3(sb, 0.5 * h, l1), duty_l, duty_r, tq_l,
                      tq_r, q, c, modes)
    k3, l3 = body_rhs(axpy(s, 0.5 * h, k2), _axpy3(sb, 0.5 * h, l2), duty_l, duty_r, tq_l,
                      tq_r, q, c, modes)
    k4, l4 = body_rhs(axpy(s, h, k3), _axpy3(sb, h, l3), duty_l, duty_r, tq_l, tq_r, q, c,
                      modes)
    s = axpy(axpy(axpy(axpy(s, h / 6.0, k1), h / 3.0, k2), h / 3.0, k3), h / 6.0, k4)
    sb = _axpy3(_axpy3(_axpy3(_axpy3(sb, h / 6.0, l1), h / 3.0, l2), h / 3.0, l3), h / 6.0, l4)
    return s, sb


@njit(cache=True, error_model="numpy")
def _traction_now(s: tuple, sb: tuple, tq_l: float, tq_r: float, q: tuple, c: tuple,
                  grip_l: float, grip_r: float) -> tuple[float, float]:
    tg_l = _gear_torque(q[0:QM], s[1], s[6], s[2], s[8])
    tg_r = _gear_torque(q[QM:Q_VOC], s[4], s[7], s[5], s[9])
    tau_l, tau_r = _wheel_torques(s, q, tg_l, tg_r, tq_l, tq_r)
    ag0, ag1 = _body_accel_free(c, sb[0], sb[1])
    return traction(c, tau_l, tau_r, ag0, ag1, grip_l, grip_r)


@njit(cache=True, error_model="numpy")
def slip_speed(s: tuple, sb: tuple, c: tuple, w: int) -> float:
    """Tyre ``w``'s (0 left, 1 right) slip: wheel rim speed minus ground speed (m/s)."""
    if w == 0:
        return c[C_R] * s[8] - (sb[0] - c[C_B] * sb[1])
    return c[C_R] * s[9] - (sb[0] + c[C_B] * sb[1])


@njit(cache=True, error_model="numpy")
def _event(s: tuple, sb: tuple, tq_l: float, tq_r: float, q: tuple, c: tuple, modes: tuple,
           k: int) -> float:
    """Switch ``k``'s event function (0/1: the motors', 2/3: the tyres'); 0 from below."""
    if k < 2:
        return event_value(q, s, k, modes[k])
    w = k - 2
    if modes[k] == 0.0:  # gripping: the traction needed against the limit
        f_l, f_r = _traction_now(s, sb, tq_l, tq_r, q, c, modes[2], modes[3])
        return abs(f_l if w == 0 else f_r) - (c[C_MUN_L] if w == 0 else c[C_MUN_R])
    return -slip_speed(s, sb, c, w) * modes[k]


@njit(cache=True, error_model="numpy")
def _switch(s: tuple, sb: tuple, tq_l: float, tq_r: float, q: tuple, c: tuple, modes: tuple,
            k: int) -> tuple[tuple, tuple]:
    """State and modes after switch ``k``'s event."""
    if k < 2:
        s, new = switch_mode(q, s, k, modes[k])
        return s, (new, modes[1], modes[2], modes[3]) if k == 0 else (modes[0], new,
                                                                      modes[2], modes[3])
    w = k - 2
    if modes[k] != 0.0:  # the slip reached zero: the rim moves exactly with the ground
        if w == 0:
            ww = (sb[0] - c[C_B] * sb[1]) / c[C_R]
            s = (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], ww, s[9], s[10], s[11],
                 s[12], s[13])
        else:
            ww = (sb[0] + c[C_B] * sb[1]) / c[C_R]
            s = (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], ww, s[10], s[11],
                 s[12], s[13])
    grips = (0.0, modes[3]) if w == 0 else (modes[2], 0.0)
    f_l, f_r = _traction_now(s, sb, tq_l, tq_r, q, c, grips[0], grips[1])
    f = f_l if w == 0 else f_r
    lim = c[C_MUN_L] if w == 0 else c[C_MUN_R]
    new = 0.0 if (modes[k] != 0.0 and abs(f) <= lim) else (1.0 if f > 0.0 else -1.0)
    if w == 0:
        return s, (modes[0], modes[1], new, modes[3])
    return s, (modes[0], modes[1], modes[2], new)


@njit(cache=True, error_model="numpy")
def flush_tiny_ground(sb: tuple) -> tuple:
    """Return ``sb`` with the ground speeds below :data:`~ev3drive.model.plant.TINY_RATE` set
    to 0 (the body's share of :func:`~ev3drive.model.plant.flush_tiny`)."""
    t = TINY_RATE
    return (sb[0] if abs(sb[0]) >= t else 0.0, sb[1] if abs(sb[1]) >= t else 0.0, sb[2])


@njit(cache=True, error_model="numpy")
def body_step(h: float, s: tuple, sb: tuple, duty_l: float, duty_r: float, tq_l: float,
              tq_r: float, q: tuple, c: tuple, modes: tuple) -> tuple[tuple, tuple, tuple]:
    """One RK4 sub-step of the robot with this module's body, mode switches included.

    The switches are the stick-slip motors' (where a motor has static friction) and the
    tyres' (where ``tyre_friction_coeff`` > 0); each event's instant is found by the motors'
    regula falsi (:func:`ev3drive.model.plant.refine_event`) on the sub-step's own RK4
    solution, the step is restarted from it, as in :func:`ev3drive.model.plant.stick_slip_step`.

    Returns
    -------
    (s, sb, modes)
    """
    rem = h
    for _ in range(2 * MAX_EVENTS):
        s1, sb1 = _rk4(rem, s, sb, duty_l, duty_r, tq_l, tq_r, q, c, modes)
        first = 2.0
        which = np.int64(-1)  # not the literal -1: numba would compile the callees for it too
        for k in range(4):
            if k < 2:
                if q[(0 if k == 0 else QM) + Q_ST_J] == 0.0:
                    continue
            elif c[C_SLIP] == 0.0:
                continue
            g1 = _event(s1, sb1, tq_l, tq_r, q, c, modes, k)
            if g1 < 0.0:
                continue
            g0 = _event(s, sb, tq_l, tq_r, q, c, modes, k)
            if g0 >= 0.0:
                if g0 == 0.0 and modes[k] != 0.0:
                    continue  # slipping from zero (just released): not an event
                f = 0.0
            else:  # the motors' refinement (plant.refine_event) on this step's solution
                ev = event_bracket(g0, g1)
                for _it in range(_EVENT_ITER):
                    sf, sbf = _rk4(ev[0] * rem, s, sb, duty_l, duty_r, tq_l, tq_r, q, c, modes)
                    ev = refine_event(ev, _event(sf, sbf, tq_l, tq_r, q, c, modes, k))
                    if event_settled(ev):
                        break
                f = ev[3]
            if f < first:
                first = f
                which = k
        if which < 0:
            return s1, sb1, modes
        if first > 0.0:
            s, sb = _rk4(first * rem, s, sb, duty_l, duty_r, tq_l, tq_r, q, c, modes)
        rem -= first * rem
        s, modes = _switch(s, sb, tq_l, tq_r, q, c, modes, which)
        if rem <= 1e-12 * h:
            return s, sb, modes
    s, sb = _rk4(rem, s, sb, duty_l, duty_r, tq_l, tq_r, q, c, modes)
    return s, sb, modes
