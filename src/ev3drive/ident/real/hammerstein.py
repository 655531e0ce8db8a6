"""The Hammerstein model of one wheel (a dead zone per direction, then Km/(s(Tm s+1)) with a dead
time): its residual with the encoder offsets profiled out, the fitter's bounds, profile
intervals, and the fit of one constant-command segment.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import (
    _newey_west_cov,
    part_nuisance,
    part_response,
    t_quantile_975,
)
from ev3drive.ident.real.results import SegmentFit

#: Bounds of Tm in the fits, s (a value on a bound is flagged).
TM_BOUNDS_S = (1e-3, 5.0)


#: Bounds of the running dead zone, % (negative: the firmware offset outweighs friction).
U0_BOUNDS_PCT = (-20.0, 60.0)


_BOUND_RTOL = 1e-3



def _lstsq(a: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares by the column-scaled normal equations (a few well-scaled columns: far
    cheaper than an SVD on a busy machine), the SVD where they are singular."""
    nrm = np.linalg.norm(a, axis=0)
    nrm[nrm == 0] = 1.0
    b = a / nrm
    try:
        return np.linalg.solve(b.T @ b, b.T @ y) / nrm
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(a, y, rcond=None)[0]



class _Hammerstein:
    """Residual over p = [Km per direction, Tm, (delay), (u0 per fitted direction)] with the
    encoder offsets (one per block between left-out segments) profiled out."""

    def __init__(self, data: IdentData, i: int, used: np.ndarray, dirs: list[float],
                 fit_u0: list[bool], fit_delay: bool) -> None:
        self.t = np.asarray(data.time_s)
        self.u = np.asarray(data.command_pct[:, i])
        self.y = np.asarray(data.angle_deg[:, i])
        self.ts, self.uniform = data.ts_s, data.uniform
        self.used = used
        self.dirs = dirs
        self.fit_u0 = fit_u0
        self.fit_delay = fit_delay
        self.data, self.i = data, i

    def split(self, p: np.ndarray) -> tuple[np.ndarray, float, float, list[float]]:
        nd = len(self.dirs)
        km = p[:nd]
        tm = float(p[nd])
        k = nd + 1
        d = float(p[k]) if self.fit_delay else 0.0
        k += self.fit_delay
        u0 = []
        for f in self.fit_u0:
            u0.append(float(p[k]) if f else 0.0)
            k += f
        return km, tm, d, u0

    def inputs(self, u0: list[float]) -> list[np.ndarray]:
        out = []
        for s, z in zip(self.dirs, u0, strict=True):
            a = s * self.u  # |u| in this direction
            out.append(np.where(a > z, s * (a - z), 0.0) * (a > 0))
        return out

    def basis(self, tm: float, d: float, u0: list[float]) -> np.ndarray:
        cols = [part_response(self.data, ue, tm, d) for ue in self.inputs(u0)]
        return np.column_stack(cols)

    def nuisance(self, tm: float) -> np.ndarray:
        """The profiled-out columns: each part's own start state (an encoder offset, a fresh
        one after a stretch left out, and an initial speed where it starts in motion)."""
        return part_nuisance(self.data, self.i, tm, rows=self.used)[0]

    def model(self, p: np.ndarray) -> np.ndarray:
        km, tm, d, u0 = self.split(p)
        s = self.basis(tm, d, u0) @ km
        nui = self.nuisance(tm)
        off = _lstsq(nui[self.used], (self.y - s)[self.used])
        return s + nui @ off

    def residual(self, p: np.ndarray) -> np.ndarray:
        return (self.model(p) - self.y)[self.used]

    def profile(self, tm: float, d: float, u0: list[float]) -> tuple[float, np.ndarray]:
        a = np.column_stack([self.basis(tm, d, u0), self.nuisance(tm)])[self.used]
        coef = _lstsq(a, self.y[self.used])
        r = a @ coef - self.y[self.used]
        return float(r @ r), coef[:len(self.dirs)]



def _tq(n: int, npar: int) -> float:
    return t_quantile_975(n - npar)



def _u0_combos(fit_u0: list[bool], grid: list[float]) -> list[list[float]]:
    combos: list[list[float]] = [[]]
    for f in fit_u0:
        combos = [c + [z] for c in combos for z in (grid if f else [0.0])]
    return combos



def _profile_ci(prob: _Hammerstein, p: np.ndarray, k: int, lo: list[float], hi: list[float],
                cost0: float, thresh: float, step: float) -> tuple[float, float]:
    """95 % profile interval of parameter ``k``: the values for which the squared residual,
    the other parameters re-fitted, rises by at most ``thresh``; an end at a fitter bound is
    the bound (the data do not close the interval there)."""
    free = [j for j in range(p.size) if j != k]
    lo_f = np.array([lo[j] for j in free])
    hi_f = np.array([hi[j] for j in free])

    def prof(v: float, start: np.ndarray) -> tuple[float, np.ndarray]:
        x = start.copy()
        x[k] = v

        def res(z: np.ndarray) -> np.ndarray:
            x[free] = z
            return prob.residual(x)

        z0 = np.clip(start[free], lo_f + 1e-9, hi_f - 1e-9)
        sol = optimize.least_squares(res, z0, bounds=(lo_f, hi_f), x_scale="jac",
                                     diff_step=1e-4, max_nfev=12)
        x[free] = sol.x
        return 2.0 * float(sol.cost), x.copy()

    ends = []
    for sgn, bound in ((-1.0, lo[k]), (1.0, hi[k])):
        prev_v, prev_c, start = float(p[k]), cost0, p.copy()
        h = 1.5 * step
        end = math.nan
        for _ in range(10):
            v = prev_v + sgn * h
            if (v - bound) * sgn >= 0:
                v = bound
            c, x = prof(v, start)
            if c - cost0 > thresh:
                a_, b_ = prev_v, v  # crossed between: two bisections, then interpolate
                ca, cb = prev_c, c
                for _ in range(2):
                    m_ = 0.5 * (a_ + b_)
                    cm, xm = prof(m_, start)
                    if cm - cost0 > thresh:
                        b_, cb = m_, cm
                    else:
                        a_, ca, start = m_, cm, xm
                frac = (thresh - (ca - cost0)) / max(cb - ca, 1e-300)
                end = a_ + min(max(frac, 0.0), 1.0) * (b_ - a_)
                break
            if v == bound:
                end = bound
                break
            prev_v, prev_c, start = v, max(c, cost0), x
            h *= 2.0
        ends.append(float(end))
    return ends[0], ends[1]



def _fit_segment(data: IdentData, i: int, n: int, a: int, b: int, delay: float,
                 excluded: bool) -> SegmentFit:
    """Km, Tm of one constant-command stretch: a step from the state at its start (angle and
    speed fitted, the whole fit's dead time held)."""
    t = np.asarray(data.time_s[a:b]) - float(data.time_s[a])
    y = np.asarray(data.angle_deg[a:b, i])
    uc = float(data.command_pct[a, i])
    nan2 = (math.nan, math.nan)
    if excluded:
        return SegmentFit(n, float(data.time_s[a]), float(data.time_s[b - 1]), uc, b - a,
                          math.nan, nan2, math.nan, nan2, math.nan, True)
    tau = np.clip(t - delay, 0.0, None)

    def basis(tm: float) -> np.ndarray:
        e = -np.expm1(-tau / tm)
        # theta0, initial speed w0 (decays with Tm), final speed v
        return np.column_stack([np.ones_like(t), tm * (-np.expm1(-t / tm)), tau - tm * e])

    def cost(log_tm: float) -> float:
        a_ = basis(math.exp(log_tm))
        c, *_ = np.linalg.lstsq(a_, y, rcond=None)
        r = a_ @ c - y
        return float(r @ r)

    lo, hi = math.log(TM_BOUNDS_S[0]), math.log(min(TM_BOUNDS_S[1], max(t[-1], 2e-3)))
    grid = np.linspace(lo, hi, 25)
    g0 = float(grid[int(np.argmin([cost(g) for g in grid]))])
    sol = optimize.minimize_scalar(cost, bounds=(max(lo, g0 - 0.3), min(hi, g0 + 0.3)),
                                   method="bounded", options={"xatol": 1e-6})
    tm = math.exp(float(sol.x))
    a_ = basis(tm)
    coef, *_ = np.linalg.lstsq(a_, y, rcond=None)
    r = a_ @ coef - y
    km = float(coef[2] / uc)
    h = 1e-4 * tm
    dtm = (basis(tm + h) - basis(tm - h)) / (2 * h) @ coef
    jac = np.column_stack([a_, dtm])
    nn = r.size
    tq = _tq(nn, 4)
    at_b = tm <= TM_BOUNDS_S[0] * (1 + _BOUND_RTOL) or tm >= math.exp(hi) * (1 - _BOUND_RTOL)
    try:
        cov = _newey_west_cov(jac, r, nn - 4)
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:  # pragma: no cover
        se = np.full(4, math.nan)
    kse = float(se[2] / abs(uc))
    km_ci = (km - tq * kse, km + tq * kse) if kse > 0 else nan2
    tm_ci = nan2 if at_b or not se[3] > 0 else (tm - tq * float(se[3]), tm + tq * float(se[3]))
    den = float(np.linalg.norm(y - y.mean()))
    fitp = 100.0 * (1 - float(np.linalg.norm(r)) / den) if den > 0 else math.nan
    return SegmentFit(n, float(data.time_s[a]), float(data.time_s[b - 1]), uc, b - a, km,
                      km_ci, tm, tm_ci, fitp, False)
