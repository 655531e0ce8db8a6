"""The detailed robot driven by a recorded command sequence (for grey-box calibration).

The engine (:mod:`ev3drive.sim.engine`) runs a controller or a parametric test signal; a real
log's command is an arbitrary sequence held between its own time stamps. :func:`replay_commands`
integrates the plant of :mod:`ev3drive.model.plant` (with stick-slip motors where they have
static friction) through those intervals: at each time stamp it records the motor angles, then
applies the log's command through the firmware's duty map (integer rounding, limit, offset and
slope, reverse gain) and integrates to the next time stamp in RK4 sub-steps no longer than
``h_max``. The body of :mod:`ev3drive.model.body` is not integrated: a calibration lifts the
robot (:func:`ev3drive.ident.bench.free_motor_robot`), whose body has none of its effects on.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ev3drive import _jitcache  # the cache keyed by the compiled sources
from ev3drive.model.controllers import round_half_away
from ev3drive.model.layout import F_INT, F_LIM, F_OFF, F_SLOPE, LEFT, M_REV, M_TS, RIGHT
from ev3drive.model.plant import (
    INITIAL_STATE,
    derive_coeffs,
    flush_tiny,
    rk4_step,
    stick_slip_step,
)

__all__ = ["replay_commands", "warm_replay"]

_round_half_away = njit(cache=True, error_model="numpy")(round_half_away)

_RAD2DEG = 180.0 / math.pi


@njit(cache=True, error_model="numpy")
def _duty(p: np.ndarray, u: float, rev: float) -> float:
    lim = p[F_LIM]
    if p[F_INT] != 0.0:
        u = _round_half_away(u)
    a = min(max(u, -lim), lim)
    if a == 0.0:
        return 0.0
    d = math.copysign(p[F_OFF] + p[F_SLOPE] * abs(a), a) / 100.0
    return d * rev if d < 0.0 else d


def replay_commands(p: np.ndarray, time_s: np.ndarray, command_pct: np.ndarray,
                    h_max: float) -> np.ndarray:
    """Motor angles (deg, columns left and right) at ``time_s`` under the recorded commands.

    See :func:`_replay` (compiled; in numba's cache before its first call here, so a first run
    gives the bytes of every later one: :func:`ev3drive._jitcache.ensure_cached`).
    """
    _jitcache.ensure_cached(_replay, "replay", "from ev3drive.sim.replay import warm_replay; "
                            "warm_replay()", fork=True)
    return _replay(p, np.ascontiguousarray(time_s, dtype=float),
                   np.ascontiguousarray(command_pct, dtype=float), float(h_max))


def warm_replay() -> None:
    """Compile :func:`_replay` into numba's cache with a short replay (the child process of
    :func:`replay_commands` on a cold cache)."""
    from ev3drive.sim.config import SimConfig
    from ev3drive.sim.packing import pack_params

    p = pack_params(SimConfig())
    t = np.linspace(0.0, 0.05, 11)
    _replay(p, t, np.full((t.size, 2), 30.0), 0.625e-3)


@njit(cache=True, error_model="numpy")
def _replay(p: np.ndarray, time_s: np.ndarray, command_pct: np.ndarray,
            h_max: float) -> np.ndarray:
    """Motor angles (deg, columns left and right) at ``time_s`` under the recorded commands.

    Parameters
    ----------
    p : ndarray
        Flat parameter vector (:func:`ev3drive.sim.packing.pack_params`).
    time_s : ndarray, shape (K,)
        Strictly increasing time stamps, s; the robot is at rest at ``time_s[0]``.
    command_pct : ndarray, shape (K, 2)
        Each motor's command, %, held from ``time_s[k]`` to ``time_s[k + 1]``.
    h_max : float
        Longest RK4 sub-step, s.

    Returns
    -------
    ndarray, shape (K, 2)
    """
    q = derive_coeffs(p)
    stick_on = p[LEFT + M_TS] > 0.0 or p[RIGHT + M_TS] > 0.0
    mode_l = 0.0
    mode_r = 0.0
    s = INITIAL_STATE
    n = time_s.size
    out = np.empty((n, 2))
    for k in range(n):
        out[k, 0] = s[1] * _RAD2DEG
        out[k, 1] = s[4] * _RAD2DEG
        if k == n - 1:
            break
        dl = _duty(p, command_pct[k, 0], p[LEFT + M_REV])
        dr = _duty(p, command_pct[k, 1], p[RIGHT + M_REV])
        dt = time_s[k + 1] - time_s[k]
        m = max(1, int(math.ceil(dt / h_max - 1e-9)))
        hs = dt / m
        for _ in range(m):
            if stick_on:
                s, mode_l, mode_r = stick_slip_step(hs, s, dl, dr, 0.0, 0.0, q, mode_l, mode_r)
            else:
                s = rk4_step(hs, s, dl, dr, 0.0, 0.0, q)
        s = flush_tiny(s)  # a log's rest must not decay into subnormals (plant.TINY_RATE)
    return out
