"""The model the lab's scope shows best: the (Km, Tm) whose green block, from rest, matches the
worse wheel of a square-wave test.

The lab's model block starts from rest at 0 with no delay, so the fit figure it shows beside the
measured angle is ``100 (1 - ||y - Km s(Tm)|| / ||y - mean y||)``. :func:`best_scope_pair`
maximises the worse wheel's figure: for fixed Tm each wheel's squared error is a parabola in Km
(the response is linear in Km), so the minimax over Km is exact
(:func:`ev3drive.ident.fit.minimax_km`); Tm comes from a bounded search on ``log Tm``.
"""

from __future__ import annotations

import math

import numpy as np

from ev3drive.ident.fit import minimax_km
from ev3drive.sim.results import SimResult

__all__ = ["best_scope_pair"]


def best_scope_pair(res: SimResult, tm_guess_s: float) -> tuple[float, float]:
    """The (Km, Tm) whose green block matches the worse wheel of ``res`` best, as the scope
    shows it.

    Parameters
    ----------
    res : SimResult
        A square-wave test (two wheels: ``time_s``, ``command_pct``, ``angle_deg``).
    tm_guess_s : float
        Where the search on Tm starts: it looks within a factor 5 either side.

    Returns
    -------
    km : float
        deg/(s %).
    tm_s : float
        s.
    """
    from scipy.optimize import minimize_scalar

    from ev3drive.ident.response import simulate_model

    t, u, y = res.time_s, res.command_pct, res.angle_deg
    norms = [float(np.sum((y[:, i] - y[:, i].mean()) ** 2)) for i in range(2)]

    def inner(log_tm: float) -> tuple[float, float]:
        quads = []
        for i in range(2):
            unit = simulate_model(t, u[:, i], 1.0, math.exp(log_tm))
            quads.append((float(unit @ unit) / norms[i], float(unit @ y[:, i]) / norms[i],
                          float(y[:, i] @ y[:, i]) / norms[i]))
        return minimax_km(quads)

    g = math.log(tm_guess_s)
    sol = minimize_scalar(lambda x: inner(x)[1], bounds=(g - math.log(5), g + math.log(5)),
                          method="bounded", options={"xatol": 1e-6})
    km, _ = inner(float(sol.x))
    return km, math.exp(float(sol.x))
