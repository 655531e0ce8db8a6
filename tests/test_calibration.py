"""The built-in robot reproduces the lab: Km, Tm bands of the foundation issue.

The fit here is deliberately independent of ``ev3drive.ident``: python-control's exact ZOH
discretisation of G(s) = Km/(s(Tm s+1)) and ``forced_response`` on the applied command, fitted
to the encoder angles with scipy's ``least_squares``.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy.optimize import least_squares

from ev3drive.model.params import LabParams
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate


def _fit(time_s: np.ndarray, u: np.ndarray, y: np.ndarray, ts: float) -> tuple[float, float]:
    def resid(x):
        g = control.c2d(control.tf([x[0]], [x[1], 1, 0]), ts, "zoh")
        return control.forced_response(g, T=time_s, U=u).outputs - y

    sol = least_squares(resid, [7.0, 0.1], bounds=([0.1, 1e-3], [50, 2]))
    return float(sol.x[0]), float(sol.x[1])


def _fits(vm: float) -> list[tuple[float, float]]:
    r = simulate(SimConfig(mode="identify", lab=LabParams(vm_pct=vm)))
    return [_fit(r.time_s, r.command_pct[:, w], r.angle_deg[:, w], r.config.lab.ts_s)
            for w in range(2)]


@pytest.fixture(scope="module")
def at30():
    return _fits(30.0)


def test_km_and_tm_in_the_lab_bands_at_30_percent(at30):
    for km, tm in at30:
        assert 6.5 <= km <= 7.5
        assert 0.08 <= tm <= 0.12


def test_left_and_right_differ_by_2_to_8_percent(at30):
    (kl, _), (kr, _) = at30
    assert 0.02 <= abs(kl - kr) / min(kl, kr) <= 0.08


def test_km_at_15_percent_is_at_least_10_percent_below_km_at_60():
    low, high = _fits(15.0), _fits(60.0)
    for w in range(2):
        assert low[w][0] <= 0.9 * high[w][0], (low[w], high[w])
