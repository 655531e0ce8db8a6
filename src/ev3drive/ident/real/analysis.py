"""The analysis of a real log, wheel by wheel: the Hammerstein fit, its intervals, and every flag
(:func:`analyse_log`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from ev3drive.ident.data import IdentData, command_segments
from ev3drive.ident.fit import _newey_west_cov, _quantisation_cov
from ev3drive.ident.real.evidence import (
    _breakaway,
    _net_travel,
    _reversals,
    _stuck_and_saturated,
    reversal_lag,
)
from ev3drive.ident.real.flags import (
    _ci_u,
    _dead_zone_notes,
    _delay_findings,
    _fmt,
    _inseparable,
    _param_flags,
    _segment_flags,
)
from ev3drive.ident.real.hammerstein import (
    _BOUND_RTOL,
    TM_BOUNDS_S,
    U0_BOUNDS_PCT,
    _fit_segment,
    _Hammerstein,
    _profile_ci,
    _tq,
    _u0_combos,
)
from ev3drive.ident.real.results import (
    DirectionFit,
    Flag,
    LogAnalysis,
    ReversalLag,
    WheelAnalysis,
)
from ev3drive.ident.response import _frozen, fit_percent

_MIN_REVERSALS = 2
#: Shortest window after a reversal in which its lag is measured, s (a gear play is crossed
#: within it at any speed the lab uses).
_LAG_WINDOW_S = 0.1



def _fit_wheel(data: IdentData, i: int, fit_delay: bool, max_delay_s: float
               ) -> WheelAnalysis:
    t, u, y = data.time_s, data.command_pct[:, i], data.angle_deg[:, i]
    w = data.wheels[i]
    segs = command_segments(t, u, data.restarts)
    seg0 = data.segment_start
    flags, used, left_out = _stuck_and_saturated(data, i, segs)
    dirs: list[float] = []
    fit_u0: list[bool] = []
    levels: list[tuple[float, float]] = []
    never: list[tuple[float, float, float]] = []
    for s in (1.0, -1.0):
        sel = (np.sign(u) == s) & used
        if np.count_nonzero(sel) < 10:
            continue
        a = np.abs(u[sel])
        # the net travel along this direction over each stretch it is commanded (encoder
        # jitter cancels; a coast-down from the other direction runs against it, counts 0)
        travel = _net_travel(y, sel, s, data.restarts)
        if travel < 5.0:
            never.append((s, float(a.max()), travel))
            continue
        dirs.append(s)
        levels.append((float(a.min()), float(a.max())))
        # a dead zone is separable from Km only with levels that differ (by 2 % or more)
        fit_u0.append(float(a.max() - a.min()) >= 2.0)
    for s, amax, travel in never:
        flags.append(Flag(w, f"direction {'+' if s > 0 else '-'}", "never_leaves_dead_zone",
                          f"the command never leaves the dead zone in this direction (|u| <= "
                          f"{amax:g} %, travel along it {travel:g} deg < 5 deg): no Km"))
    prob = _Hammerstein(data, i, used, dirs, fit_u0, fit_delay)
    ts = data.ts_s
    tms = np.geomspace(max(2 * TM_BOUNDS_S[0], 0.5 * ts), 1.0, 10)
    delays = [0.0, 2.0 * ts, 6.0 * ts] if fit_delay else [0.0]
    delays = [min(d, 0.5 * max_delay_s) for d in delays]
    u0_grid = [0.0, 3.0, 8.0]
    best: tuple[float, float, float, list[float], np.ndarray] = (
        math.inf, 0.1, 0.0, [0.0] * len(dirs), np.ones(len(dirs)))
    for tm in tms:
        for d in delays:
            for combo in _u0_combos(fit_u0, u0_grid):
                cost, km = prob.profile(float(tm), d, combo)
                if cost < best[0] and np.all(km > 0):
                    best = (cost, float(tm), d, combo, km)
    _, tm0, d0, u00, km0 = best
    p0 = list(np.maximum(km0, 1e-3)) + [tm0] + ([max(d0, 1e-6)] if fit_delay else []) + [
        z for z, f in zip(u00, fit_u0, strict=True) if f]
    nd = len(dirs)
    lo = [0.0] * nd + [TM_BOUNDS_S[0]] + ([0.0] if fit_delay else []) + [
        U0_BOUNDS_PCT[0]] * sum(fit_u0)
    hi = [200.0] * nd + [TM_BOUNDS_S[1]] + ([max_delay_s] if fit_delay else []) + [
        U0_BOUNDS_PCT[1]] * sum(fit_u0)
    p0 = np.clip(np.array(p0, float), np.array(lo) + 1e-9, np.array(hi) - 1e-9)
    sol = optimize.least_squares(prob.residual, p0, bounds=(lo, hi), method="trf",
                                 x_scale="jac", diff_step=1e-4, max_nfev=300)
    p = sol.x
    r = prob.residual(p)
    n = r.size
    # the covariance with the offsets' columns too, which the profile hides
    jac = np.column_stack([sol.jac, prob.nuisance(float(p[len(dirs)]))[used]])
    tq = _tq(n, jac.shape[1])
    dof = max(n - jac.shape[1], 1)
    se = np.full(p.size, math.nan)
    se_ols = np.full(p.size, math.nan)
    corr = np.full((p.size, p.size), math.nan)
    try:
        cov = _newey_west_cov(jac, r, dof)[:p.size, :p.size]
        var = np.diag(cov)
        if np.all(y[used] == np.round(y[used])):
            # whole-degree counts: the rounding is no white noise but a pattern fixed by
            # the angle itself, which the residual's autocovariance under-counts; its own
            # share of each variance is added (the spread of the estimates over the
            # encoder's unknown sub-count phase); the correlations stay the data's
            var = var + np.diag(_quantisation_cov(jac, r + y[used], p.size))
        se = np.sqrt(np.clip(var, 0, None))
        se_nw = np.sqrt(np.clip(np.diag(cov), 0, None))
        ols = np.diag(np.linalg.pinv(jac.T @ jac))[:p.size] * float(r @ r) / dof
        se_ols = np.sqrt(np.clip(ols, 0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(se_nw, se_nw)
    except np.linalg.LinAlgError:  # pragma: no cover - pinv converges for finite input
        pass
    # at a bound: within 0.1 % of the parameter's range from it
    at_bound = [min(abs(p[k] - lo[k]), abs(p[k] - hi[k])) <= _BOUND_RTOL * (hi[k] - lo[k])
                for k in range(p.size)]
    names = [f"Km{'+' if s > 0 else '-'}" for s in dirs] + ["Tm"] + (
        ["delay"] if fit_delay else []) + [
        f"u0{'+' if s > 0 else '-'}" for s, f in zip(dirs, fit_u0, strict=True) if f]
    units = ["deg/(s %)"] * nd + ["s"] + (["s"] if fit_delay else []) + ["%"] * sum(fit_u0)
    pairs = _inseparable(names, corr, data, i, segs)
    cis: dict[int, tuple[float, float]] = {}
    # profile intervals where a Wald interval cannot mean what it says: a pair the test cannot
    # separate, a dead time (bounded at 0), a parameter at a bound
    profiled = sorted(({names.index(a) for a, _, _ in pairs}
                       | {names.index(b) for _, b, _ in pairs}
                       | ({nd + 1} if fit_delay else set())) - {
        k for k in range(p.size) if at_bound[k] and not (fit_delay and k == nd + 1)})
    cost0 = float(r @ r)
    for k in profiled:
        # the Newey-West inflation of the variance scales the threshold, so that the profile
        # interval of a linear problem is the Wald one
        ok = math.isfinite(se[k]) and se_ols[k] > 0
        kappa = max((se[k] / se_ols[k]) ** 2, 1.0) if ok else 1.0
        step = se[k] if ok and se[k] > 0 else 0.02 * (hi[k] - lo[k])
        cis[k] = _profile_ci(prob, p, k, lo, hi, cost0, tq ** 2 * cost0 / dof * kappa, step)

    def ci(k: int) -> tuple[float, float]:
        if k in cis:
            return cis[k]
        if at_bound[k] or not math.isfinite(se[k]) or se[k] == 0:
            return (math.nan, math.nan)
        return (float(p[k] - tq * se[k]), float(p[k] + tq * se[k]))

    notes: list[Flag] = []
    for k, name in enumerate(names):
        if name == "delay":
            found, noted = _delay_findings(w, "delay", float(p[k]), ci(k), lo[k], hi[k])
            flags += found
            notes += noted
            continue
        found = _param_flags(w, name, float(p[k]), ci(k), at_bound[k], lo[k], hi[k], units[k])
        if name.startswith("u0"):
            j = dirs.index(1.0 if name.endswith("+") else -1.0)  # the dead zone's direction
            found, noted = _dead_zone_notes(found, ci(j), at_bound[j])
            notes += noted
        flags += found
    def est(k: int) -> str:
        # an estimate at a bound is named as the bound, never as a value with an interval
        if at_bound[k] and not (names[k] == "delay" and abs(p[k] - lo[k]) <= abs(p[k] - hi[k])):
            b = lo[k] if abs(p[k] - lo[k]) <= abs(p[k] - hi[k]) else hi[k]
            return f"{names[k]} at the fitter's bound {_fmt(b, units[k])} (not estimated)"
        return f"{names[k]} = {_fmt(p[k], units[k])} {_ci_u(ci(k), units[k])}"

    for a_, b_, why in pairs:
        ka, kb = names.index(a_), names.index(b_)
        flags.append(Flag(w, f"{a_} with {b_}", "not_separable",
                          f"{a_} and {b_} are not separable by this test ({why}; correlation "
                          f"of the estimates {corr[ka, kb]:+.2f}): {est(ka)}, {est(kb)} "
                          "(profile intervals); the data trade one for the other"))
    km, tm, d, u0 = prob.split(p)
    yhat = prob.model(p)
    fitp = fit_percent(y[used], yhat[used])
    directions = []
    k_u0 = nd + 1 + fit_delay
    for j, s in enumerate(dirs):
        brk, nst, held = _breakaway(t, u, y, s, used, seg0)
        if fit_u0[j]:
            u0ci, k_u0 = ci(k_u0), k_u0 + 1
        else:
            u0ci = (math.nan, math.nan)
        directions.append(DirectionFit("+" if s > 0 else "-", int(np.count_nonzero(
            (np.sign(u) == s) & used)), levels[j], float(km[j]), ci(j),
            float(u0[j]) if fit_u0[j] else math.nan, u0ci, fit_u0[j], brk, nst, held))
    nrev = _reversals(u)
    if len(dirs) == 2 and nrev < _MIN_REVERSALS:
        notes.append(Flag(w, "reversals", "too_few_reversals",
                          f"{nrev} reversal of the command (need >= {_MIN_REVERSALS}): the "
                          "reversal effects (backlash, friction changing sign) are not "
                          "estimated from this test (the model has none; no estimate "
                          "depends on them)"))
    # the lag after reversals in this model's residual (friction fitted per direction), against
    # the starts that keep the direction: only a reversal lag beyond theirs is gear play
    resid = np.where(used, y - yhat, np.nan)
    rl = reversal_lag(t, u, resid, data.part_index, max(3.0 * tm, 5.0 * ts, _LAG_WINDOW_S))
    notes += _reversal_notes(w, rl)
    seg_fits = tuple(_fit_segment(data, i, n_, a, b, d, n_ in left_out)
                     for n_, (a, b) in enumerate(segs))
    for sf in seg_fits:
        if sf.excluded or np.sign(sf.command_pct) not in dirs:
            continue  # a direction that never moves is flagged once, above
        flags += _segment_flags(w, sf)
    # the estimates at a fitter bound, with the bound (a dead time at 0 is no measurable dead
    # time, reported as such, not a bound)
    bounds = tuple((name, float(lo[k] if abs(p[k] - lo[k]) <= abs(p[k] - hi[k]) else hi[k]))
                   for k, name in enumerate(names)
                   if at_bound[k] and not (name == "delay" and abs(p[k] - lo[k]) <= abs(
                       p[k] - hi[k])))
    if fit_delay and "delay" not in dict(bounds) and any(
            f.subject == "delay" and f.reason == "at_bound" for f in flags):
        bounds += (("delay", float(hi[nd + 1])),)  # its interval reaches the upper bound
    tm_ci = ci(nd)
    d_ci = ci(nd + 1) if fit_delay else (0.0, 0.0)
    return WheelAnalysis(w, tuple(directions), tm, tm_ci, d, d_ci, fitp,
                         float(np.sqrt(np.mean(r ** 2))), nrev, seg_fits, tuple(flags),
                         _frozen(yhat), _frozen_bool(used), tuple(notes), rl, bounds)



def _reversal_notes(w: str, rl: ReversalLag) -> list[Flag]:
    """The gear-play finding, with its numbers: a note (the model has no gear play; no
    estimate is refused for it, but each absorbs some of it)."""
    if rl.verdict not in ("gear_play", "start_lag"):
        return []
    lr, ls = rl.mean("reversal"), rl.mean("same")
    head = (f"after the {len(rl.after_reversal)} reversals the angle ends {lr:+.1f} deg (along "
            f"the new direction) from the dead-zone model within {rl.window_s:.2f} s, after the "
            f"{len(rl.after_same)} starts that keep the direction {ls:+.1f} deg")
    if rl.verdict == "gear_play":
        se = (f" +- {2 * rl.excess_se_deg:.1f}" if math.isfinite(rl.excess_se_deg) else "")
        return [Flag(w, "reversals", "gear_play",
                     f"{head}: gear play of about {rl.play_deg:.1f}{se} deg, crossed at each "
                     "reversal (the model has none; its estimates absorb it)")]
    return [Flag(w, "reversals", "not_gear_play",
                 f"{head}: the same lag after both (excess {rl.excess_deg:+.1f} deg per "
                 "direction), so not gear play: every start lags alike (static friction, or a "
                 "dead zone the model does not hold)")]



def _frozen_bool(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=bool, copy=True)
    out.flags.writeable = False
    return out



def analyse_log(data: IdentData, *, fit_delay: bool = True, max_delay_s: float = 0.2
                ) -> LogAnalysis:
    """Fit every wheel of a real test and flag what the data cannot support.

    Parameters
    ----------
    data : IdentData
        The test (any command that is not zero throughout; a constant one is a step from rest).
    fit_delay : bool
        Estimate a dead time in ``[0, max_delay_s]`` (otherwise 0).
    max_delay_s : float
        Upper bound of the dead time, s.

    Returns
    -------
    LogAnalysis
        Per wheel and direction Km, the running dead zone and the breakaway command; Tm and the
        dead time; per segment Km and Tm; every :class:`Flag`.
    """
    wheels = tuple(_fit_wheel(data, i, fit_delay, max_delay_s)
                   for i in range(len(data.wheels)))
    return LogAnalysis(data, wheels)
