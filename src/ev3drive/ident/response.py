"""The simplified model G(s) = Km / (s (Tm s + 1)) driven by a logged command.

The command is held constant between samples (zero-order hold), so the exact discretisation at
the data's sample period ``Ts`` is, with ``a = exp(-Ts/Tm)``,

.. math::

    H(z) = K_m \\frac{(T_s - T_m(1-a)) z + (T_m(1-a) - a T_s)}{(z-1)(z-a)},

which equals ``control.c2d(G, Ts, 'zoh')``. A transport delay is exact too (a fractional delay
splits each hold interval in two); logs whose time stamps jitter are simulated step by step with
the actual intervals (the ZOH coefficients are :func:`ev3drive.model.motor.zoh_coefficients`).
Used by :mod:`ev3drive.ident.fit` for fitting and by the studio.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ev3drive.errors import Ev3DriveError
from ev3drive.ident.data import _UNIFORM_RTOL  # the same test of uniform sampling as the logs'
from ev3drive.model._filter import lfilter
from ev3drive.model.motor import zoh_coefficients

__all__ = ["simulate_model", "fit_percent"]


def _frozen(a: Any) -> np.ndarray:
    arr = np.array(a, dtype=float, copy=True)
    arr.flags.writeable = False
    return arr


def _unit_response(t: np.ndarray, u: np.ndarray, tm: float, delay: float, ts: float,
                   uniform: bool) -> np.ndarray:
    """Response to ``u`` of G with Km = 1 and zero initial state."""
    if uniform:
        b, a = zoh_coefficients(1.0, tm, ts, delay)
        return lfilter(b, a, u)
    from ev3drive.ident._events import events_kernel  # numba: only for jittery time stamps

    out = np.empty(t.size)
    events_kernel(t, u, 1.0, tm, delay, 0.0, 0.0, out)
    return out


def simulate_model(time_s: np.ndarray, command_pct: np.ndarray, km: float, tm_s: float, *,
                   delay_s: float = 0.0, theta0_deg: float = 0.0,
                   speed0_deg_s: float = 0.0) -> np.ndarray:
    """Return the angle of G(s) = Km/(s(Tm s+1)) driven by a held command, at the sample times.

    Exact for any time stamps: uniform ones use the ZOH transfer function
    (:func:`zoh_coefficients`), jittery ones propagate the state over each actual interval.
    The command before the first sample is taken as 0 (robot at rest).

    Parameters
    ----------
    time_s : ndarray, shape (K,)
        Sample times, s, strictly increasing.
    command_pct : ndarray, shape (K,)
        Command held over ``[t_k, t_{k+1})``, %.
    km, tm_s : float
        Model gain deg/(s %) and time constant s.
    delay_s : float
        Input delay, s.
    theta0_deg, speed0_deg_s : float
        Initial angle (deg) and speed (deg/s).

    Returns
    -------
    ndarray, shape (K,)
        Model angle, deg.
    """
    t = np.asarray(time_s, dtype=float)
    u = np.asarray(command_pct, dtype=float)
    dt = np.diff(t)
    ts = float(np.median(dt))
    uniform = bool(np.max(np.abs(dt - ts)) <= _UNIFORM_RTOL * ts)
    y = km * _unit_response(t, u, tm_s, delay_s, ts, uniform) + theta0_deg
    if speed0_deg_s:
        y = y + speed0_deg_s * tm_s * -np.expm1(-(t - t[0]) / tm_s)
    return y


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """Return MATLAB ``compare``'s fit figure ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``, %."""
    y = np.asarray(y, dtype=float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0.0:
        raise Ev3DriveError("fit figure undefined: the measured angle is constant")
    return 100.0 * (1.0 - float(np.linalg.norm(y - np.asarray(yhat))) / den)
