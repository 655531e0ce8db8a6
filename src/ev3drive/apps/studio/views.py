"""The studio's views, computed from the public API as JSON-ready dicts (the page draws them).

One call of :func:`update_views` re-simulates the detailed robot four times (triangle, step and
ramp references in the chosen mode, and the identification test), each about a millisecond, and
evaluates the linear sampled-data model ``G(s) = Km/(s(Tm s+1))`` with ``G`` discretised by ZOH at
``Ts`` (exact at the samples, the view :mod:`ev3drive.feedback` certifies). Bode and root-locus
arrays are evaluated with numpy in closed form, because python-control's generic routines take
tens of milliseconds; the slow feasible-interval certification over the model box is cached per
``(box, specs)`` and served by :func:`interval_view` separately, so moving a control never waits
for it. The auto-fit of the identification view is :mod:`ev3drive.apps.studio.autofit`.

How each spec is judged (``shared/workshop3-handout.txt`` section 3):

=================  ==========================================  ===================================
spec               linear model (Km, Tm)                       detailed robot
=================  ==========================================  ===================================
1 stability        poles of the sampled loop inside |z| = 1;   the step response settles: its
                   margin = gain margin Kc_limit / Kc          error moves by at most 2 encoder
                                                               counts over the last second
2 ramp error       exact steady state (final-value theorem     mean error over the last second of
                   on the sampled loop) < 5 % of ThDotRef x    a 5 s ramp, and not drifting by
                   1 s; unbounded if T(1) != 1 (open loop,     more than the limit per 10 s
                   Km != Km0)
3 no saturation    max |u| on two periods of the triangle      max |controller output| (before
                   reference from rest <= 100 %                the +/-100 % clamp) of the run
=================  ==========================================  ===================================
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections import OrderedDict
from typing import Any

import numpy as np
from scipy.optimize import brentq
from scipy.signal import lfilter

from ev3drive.apps.studio.controls import LAB_RUN_S, Controls, run_length_s
from ev3drive.design.proportional import feasible_kc_interval
from ev3drive.errors import Ev3DriveError
from ev3drive.model.controllers import open_loop_inverse
from ev3drive.model.loop import (
    FeedbackSpecs,
    peak_command_pct,
    plant_zoh,
    saturation_limit_kc,
    stability_limit_kc,
    triangle_reference,
)
from ev3drive.model.signals import ramp, step
from ev3drive.sim.results import SimResult
from ev3drive.sim.run import simulate

__all__ = ["update_views", "interval_view", "cached_interval", "ident_run", "warm_up",
           "ramp_error_ss", "STABLE_PP_DEG"]

STEP_START_S = 0.1  # the step comes a little after 0 so the plot shows the edge
# The default disturbance (SW5) pushes the wheels at 2, 5 and 8 s for 0.5 s: the runs end so that
# their "steady state" window, the last WINDOW_S, falls between pushes.
STEP_RUN_S = 4.5
RAMP_RUN_S = 5.0
WINDOW_S = 1.0
#: A settled servo dithers by one encoder count either way; more is a limit cycle.
STABLE_PP_DEG = 2.0
MAX_POINTS = 1200  # per trace sent to the page (a plot is narrower than that in pixels)
_N_BODE = 300
_N_LOCUS = 240


# --- small helpers ---------------------------------------------------------------------------


def _num(v: float | None, digits: int = 6) -> float | None:
    """A JSON-safe number: ``None`` for inf/nan, rounded to ``digits`` significant digits."""
    if v is None or not math.isfinite(v):
        return None
    return float(f"{v:.{digits}g}")


_SHOWN_MAX = 1e9  # beyond this a trace has diverged; the page gets a gap, not 1e300


def _arr(a: np.ndarray, stride: int = 1, decimals: int = 4) -> list[float | None]:
    """A trace for the page: every ``stride``-th sample, rounded, diverged values as ``None``."""
    x = np.asarray(a, dtype=float)[::stride]
    bad = ~(np.abs(x) <= _SHOWN_MAX)  # also catches nan and inf
    if not bad.any():
        return np.round(x, decimals).tolist()
    out = np.round(np.where(bad, 0.0, x), decimals).tolist()
    return [None if b else v for v, b in zip(out, bad.tolist(), strict=True)]


def _stride(n: int) -> int:
    return max(1, math.ceil(n / MAX_POINTS))


@functools.lru_cache(maxsize=256)
def _zoh(km: float, tm_s: float, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``Gd(z) = B/A`` of ``G`` by ZOH, both in powers of ``z^-1`` with 3 coefficients."""
    gd = plant_zoh(km, tm_s, ts_s)
    num = np.asarray(gd.num[0][0], dtype=float)
    den = np.asarray(gd.den[0][0], dtype=float)
    b = np.zeros(3)
    b[3 - num.size:] = num  # strictly proper: the command acts one sample later
    b.flags.writeable = False
    den.flags.writeable = False
    return b, den


@functools.lru_cache(maxsize=256)
def _stability_limit(km: float, tm_s: float, ts_s: float) -> float:
    return stability_limit_kc(km, tm_s, ts_s)


@functools.lru_cache(maxsize=256)
def _saturation_limit(km: float, tm_s: float, specs: FeedbackSpecs) -> float:
    return saturation_limit_kc(km, tm_s, specs, kc_stability=_stability_limit(km, tm_s, specs.ts_s))


def _polyval1(p: np.ndarray) -> float:
    return float(np.sum(p))  # p(1) for coefficients in descending powers


def _drop_root_at_one(p: np.ndarray) -> np.ndarray:
    q, _ = np.polydiv(p, np.array([1.0, -1.0]))
    return q


def ramp_error_ss(num: np.ndarray, den: np.ndarray, speed_deg_s: float, ts_s: float
                  ) -> tuple[float, float]:
    """Steady ramp error of a sampled loop ``T(z) = num/den`` by the final-value theorem.

    ``e = (1 - T) R`` with ``R(z) = speed Ts z / (z - 1)^2``, so ``e_ss = speed Ts
    lim (1 - T(z)) / (z - 1)``: finite only if ``T(1) = 1``. Common ``z = 1`` factors (the open
    loop's zero of C_OL cancelling the integrator of G) are removed first.

    Parameters
    ----------
    num, den : ndarray
        Coefficients in powers of ``z^-1`` (equal length after padding).
    speed_deg_s, ts_s : float
        Ramp speed and sampling period.

    Returns
    -------
    e_ss_deg : float
        ``inf`` if the error grows without bound or ``T`` is unstable.
    t_at_1 : float
        ``T(1)``, the loop's DC gain (1 for a type-1 feedback loop, Km/Km0 in open loop).
    """
    n = max(num.size, den.size)
    nt = np.zeros(n)
    dt = np.zeros(n)
    nt[:num.size] = num
    dt[:den.size] = den
    tol = 1e-9
    while (abs(_polyval1(dt)) <= tol * np.abs(dt).sum()
           and abs(_polyval1(nt)) <= tol * max(np.abs(nt).sum(), 1e-300) and dt.size > 1):
        dt, nt = _drop_root_at_one(dt), _drop_root_at_one(nt)
    d1 = _polyval1(dt)
    if dt.size > 1 and np.max(np.abs(np.roots(dt))) >= 1.0:
        return math.inf, math.nan
    if d1 == 0.0:
        return math.inf, math.inf
    t1 = _polyval1(nt) / d1
    if abs(1.0 - t1) > tol:
        return math.inf, t1
    err = _drop_root_at_one(dt - nt)
    return abs(speed_deg_s * ts_s * _polyval1(err) / d1), t1


# --- the linear model --------------------------------------------------------------------------


class _Linear:
    """The linear sampled-data model of the current design: r -> u and r -> theta."""

    def __init__(self, c: Controls) -> None:
        self.c = c
        b, a = _zoh(c.km, c.tm_s, c.ts_s)
        self.b, self.a = b, a
        if c.mode == "closed-loop":
            den = a + c.kc * b
            self.ru = (c.kc * a, den)
            self.ry = (c.kc * b, den)
            self.poles = np.roots(den)
        else:
            ol = open_loop_inverse(c.km0, c.tm0_s, c.to_s, c.ts_s)
            n, d = np.asarray(ol.num), np.asarray(ol.den)
            self.ru = (n, d)
            self.ry = (np.convolve(n, b), np.convolve(d, a))
            # C_OL's zero at z = 1 cancels G's integrator: the series' poles are C_OL's and a.
            self.poles = np.concatenate([np.roots(d), [a[2]]])
        self.radius = float(np.max(np.abs(self.poles)))

    def respond(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(u_pct, theta_deg)`` for the reference samples ``r`` from rest."""
        with np.errstate(over="ignore", invalid="ignore"):
            return lfilter(*self.ru, r), lfilter(*self.ry, r)


# --- views -------------------------------------------------------------------------------------


def _bode(c: Controls, lin: _Linear) -> dict[str, Any]:
    km, tm, ts, kc = c.km, c.tm_s, c.ts_s, c.kc
    kv = kc * km
    wgc_c = math.sqrt((-1.0 + math.sqrt(1.0 + 4.0 * tm * tm * kv * kv)) / (2.0 * tm * tm))
    w_nyq = math.pi / ts
    w = np.geomspace(min(0.1, 0.1 * wgc_c, 0.1 / tm), 0.999 * w_nyq, _N_BODE)
    s = 1j * w
    lc = kv / (s * (tm * s + 1.0))
    b, a = lin.b, lin.a

    def ld_at(x: np.ndarray | float) -> np.ndarray:
        zi = np.exp(-1j * np.asarray(x) * ts)
        return kc * (b[1] * zi + b[2] * zi * zi) / (a[0] + a[1] * zi + a[2] * zi * zi)

    ld = ld_at(w)
    ph_d = np.degrees(np.unwrap(np.angle(ld)))
    if ph_d[0] > 0:
        ph_d -= 360.0
    out: dict[str, Any] = {
        "w": _arr(w, decimals=5), "nyquist_rad_s": _num(w_nyq),
        "lc_mag_db": _arr(20 * np.log10(np.abs(lc)), decimals=3),
        "lc_phase_deg": _arr(np.degrees(np.unwrap(np.angle(lc))), decimals=3),
        "ld_mag_db": _arr(20 * np.log10(np.abs(ld)), decimals=3),
        "ld_phase_deg": _arr(ph_d, decimals=3),
    }
    if c.mode == "open-loop":
        n, d = lin.ru
        zi = np.exp(-1j * w * ts)
        cz = np.polyval(n[::-1], zi) / np.polyval(d[::-1], zi)
        tol = cz * ld / kc
        out["tol_mag_db"] = _arr(20 * np.log10(np.abs(tol)), decimals=3)
        out["tol_phase_deg"] = _arr(np.degrees(np.unwrap(np.angle(tol))), decimals=3)
    # Margins of the sampled loop (the continuous one has an infinite gain margin).
    kc_lim = _stability_limit(km, tm, ts)
    gm = kc_lim / kc
    below = np.flatnonzero(ph_d <= -180.0)
    w_pc = float(np.interp(-180.0, ph_d[::-1], w[::-1])) if below.size else math.nan
    mag = np.abs(ld)
    cross = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    pm = w_gc = math.nan
    if cross.size:
        i = int(cross[0])
        w_gc = float(brentq(lambda x: abs(complex(ld_at(x))) - 1.0, w[i], w[i + 1], xtol=1e-9))
        ph = math.degrees(np.angle(complex(ld_at(w_gc))))
        pm = 180.0 + (ph - 360.0 if ph > 0 else ph)
    out["margins"] = {
        "gain_margin": _num(gm), "gain_margin_db": _num(20 * math.log10(gm)),
        "phase_crossover_rad_s": _num(w_pc), "phase_margin_deg": _num(pm),
        "gain_crossover_rad_s": _num(w_gc), "kc_stability_limit": _num(kc_lim),
        "phase_margin_continuous_deg": _num(90.0 - math.degrees(math.atan(wgc_c * tm))),
        "gain_crossover_continuous_rad_s": _num(wgc_c),
    }
    return out


def _root_locus(c: Controls, lin: _Linear) -> dict[str, Any]:
    km, tm, ts = c.km, c.tm_s, c.ts_s
    kc_lim = _stability_limit(km, tm, ts)
    top = max(1.5 * kc_lim, 1.2 * c.kc)
    k = np.geomspace(top * 1e-3, top, _N_LOCUS)
    # continuous: Tm s^2 + s + K Km = 0
    root = np.sqrt(1.0 - 4.0 * tm * k * km + 0j)
    cont = [(-1.0 + root) / (2 * tm), (-1.0 - root) / (2 * tm)]
    # sampled: z^2 + (a1 + K b1) z + (a2 + K b2) = 0, shown in the s-plane as s = ln(z) / Ts
    b, a = lin.b, lin.a
    p = a[1] + k * b[1]
    q = a[2] + k * b[2]
    disc = np.sqrt(p * p - 4 * q + 0j)
    with np.errstate(divide="ignore", invalid="ignore"):
        samp = [np.log((-p + disc) / 2) / ts, np.log((-p - disc) / 2) / ts]
    pc = np.roots([tm, 1.0, c.kc * km])
    with np.errstate(divide="ignore"):
        pd = np.log(np.roots(a + c.kc * b).astype(complex)) / ts
    pts = np.concatenate([*cont, *samp, pc, pd])
    vis = pts[np.isfinite(pts) & (np.abs(pts.imag) < 0.9 * math.pi / ts)]
    xmin = min(-1.2 / tm, float(vis.real.min()) * 1.1)
    xmax = max(0.25 / tm, float(vis.real.max()) * 1.1)
    ymax = max(float(np.abs(vis.imag).max()) * 1.1, 0.5 / tm)

    def branch(z: np.ndarray) -> dict[str, list[float | None]]:
        return {"re": _arr(z.real, decimals=3), "im": _arr(z.imag, decimals=3)}

    return {
        "gains": _arr(k, decimals=5), "kc": c.kc, "kc_stability_limit": _num(kc_lim),
        "continuous": [branch(z) for z in cont], "sampled": [branch(z) for z in samp],
        "poles_continuous": [[_num(z.real), _num(z.imag)] for z in pc],
        "poles_sampled": [[_num(z.real), _num(z.imag)] for z in pd],
        "poles_sampled_z": [[_num(z.real), _num(z.imag)] for z in np.roots(a + c.kc * b)],
        "view": {"xmin": xmin, "xmax": xmax, "ymin": -ymax, "ymax": ymax},
    }


def _response(res: SimResult, lin: _Linear) -> tuple[dict[str, Any], np.ndarray]:
    r = res.ref_deg[:, 0]
    u, y = lin.respond(r)
    st = _stride(r.size)
    ang = res.angle_deg
    view = {"t": _arr(res.time_s, st), "ref": _arr(r, st), "linear": _arr(y, st),
            "robot_left": _arr(ang[:, 0], st), "robot_right": _arr(ang[:, 1], st)}
    return view, u


def _result(ok: bool, value: float, text: str, margin: float | None, unit: str
            ) -> dict[str, Any]:
    return {"ok": bool(ok), "value": _num(value), "margin": _num(margin), "unit": unit,
            "text": text}


def _specs(c: Controls, lin: _Linear, tri: SimResult, stp: SimResult, rmp: SimResult
           ) -> list[dict[str, Any]]:
    specs = c.specs()
    limit = specs.ramp_error_limit_deg
    n_w = max(2, round(WINDOW_S / c.ts_s))
    closed = c.mode == "closed-loop"
    rows = []

    # 1 stability
    if closed:
        kc_lim = _stability_limit(c.km, c.tm_s, c.ts_s)
        gm = kc_lim / c.kc
        lin_st = _result(lin.radius < 1.0, lin.radius,
                         f"max |z| = {lin.radius:.4f}; gain margin x{gm:.3g} "
                         f"({20 * math.log10(gm):+.1f} dB), stable for Kc < {kc_lim:.4g}",
                         gm, "x")
    else:
        lin_st = _result(lin.radius < 1.0, lin.radius,
                         f"max |z| = {lin.radius:.4f}: poles of C_OL and of G (C_OL's zero at "
                         "z = 1 cancels the integrator)", 1.0 - lin.radius, "")
    e = stp.ref_deg - stp.angle_deg
    pp = float(np.max(np.ptp(e[-n_w:], axis=0)))
    diverged = any(r.summary.get("diverged", 0.0) for r in (tri, stp, rmp))
    ok = (not diverged) and pp <= STABLE_PP_DEG
    txt = ("diverged" if diverged else
           f"step error moves {pp:.0f} deg over the last {WINDOW_S:g} s "
           f"(settled: <= {STABLE_PP_DEG:g} deg, one encoder count either way)")
    rows.append({"key": "stability", "name": "1 stability", "linear": lin_st,
                 "robot": _result(ok, pp, txt, STABLE_PP_DEG - pp, "deg")})

    # 2 ramp error
    e_ss, t1 = ramp_error_ss(*lin.ry, c.thdot_ref_deg_s, c.ts_s)
    if math.isfinite(e_ss):
        txt = f"steady error {e_ss:.3g} deg (limit {limit:.3g} deg)"
    elif math.isfinite(t1):
        txt = f"grows without bound: T(1) = {t1:.4g} != 1 (Km/Km0 = {c.km / c.km0:.4g})"
    else:
        txt = "unbounded: the loop is unstable"
    lin_ramp = _result(e_ss < limit, e_ss, txt, limit - e_ss, "deg")
    er = rmp.ref_deg - rmp.angle_deg
    mean = er[-n_w:].mean(axis=0)
    worst = int(np.argmax(np.abs(mean)))
    t_fit = rmp.time_s[-2 * n_w:]
    slope = float(np.polyfit(t_fit - t_fit[0], er[-2 * n_w:, worst], 1)[0])
    drifting = abs(slope) * LAB_RUN_S > limit
    e_r = float(abs(mean[worst]))
    wheel = ("left", "right")[worst]
    txt = (f"{e_r:.3g} deg ({wheel}) over the last {WINDOW_S:g} s of a {RAMP_RUN_S:g} s ramp"
           + (f"; still drifting {slope:+.3g} deg/s" if drifting else ""))
    rows.append({"key": "ramp", "name": "2 ramp error", "linear": lin_ramp,
                 "robot": _result(e_r < limit and not drifting, e_r, txt, limit - e_r, "deg")})

    # 3 no saturation
    lim_u = specs.u_limit_pct
    if closed:
        peak = (peak_command_pct(c.kc, c.km, c.tm_s, specs) if lin.radius < 1.0 else math.inf)
        ksat = _saturation_limit(c.km, c.tm_s, specs)
        extra = f"; saturates for Kc > {ksat:.4g}" if math.isfinite(ksat) else ""
    else:
        r2 = triangle_reference(c.ts_s, c.thdot_ref_deg_s, c.sq_wave_freq_hz, specs.periods)[1]
        peak = float(np.max(np.abs(lfilter(*lin.ru, r2))))
        extra = ""
    lin_sat = _result(peak <= lim_u, peak, f"max |u| {peak:.1f} % on {specs.periods} periods "
                      f"(limit {lim_u:g} %){extra}", lim_u - peak, "%")
    s = tri.summary
    peak_r = max(s["max_abs_controller_left_pct"], s["max_abs_controller_right_pct"])
    first = [s[f"first_saturation_{w}_s"] for w in ("left", "right")]
    first = [f for f in first if math.isfinite(f)]
    txt = (f"max |controller output| {peak_r:.1f} % over {tri.time_s[-1]:g} s"
           + (f"; clamped from t = {min(first):.2f} s" if first else ""))
    rows.append({"key": "saturation", "name": "3 no saturation", "linear": lin_sat,
                 "robot": _result(peak_r <= lim_u, peak_r, txt, lim_u - peak_r, "%")})
    return rows


def _ident(c: Controls, res: SimResult) -> dict[str, Any]:
    from ev3drive.ident.response import (
        fit_percent,  # imported here: the studio's other views do not need it
    )

    st = _stride(res.time_s.size)
    y, m = res.angle_deg, res.model_angle_deg
    fits: dict[str, float | None] = {}
    for i, w in enumerate(("left", "right")):
        try:
            fits[w] = _num(fit_percent(y[:, i], m[:, i]), 4)
        except Ev3DriveError:  # the wheel did not move (Vm below the friction threshold)
            fits[w] = None
    return {"t": _arr(res.time_s, st), "measured_left": _arr(y[:, 0], st),
            "measured_right": _arr(y[:, 1], st), "model_left": _arr(m[:, 0], st),
            "model_right": _arr(m[:, 1], st), "command": _arr(res.command_pct[:, 0], st),
            "fit_pct": fits, "km": c.km, "tm_s": c.tm_s, "vm_pct": c.vm_pct,
            "disturbance": c.disturbance}


def ident_run(c: Controls) -> SimResult:
    """The identification test on the detailed robot: the square wave (Vm, SqWaveFreq)."""
    return simulate(c.sim_config(mode="identify", duration_s=run_length_s(c, LAB_RUN_S)))


def update_views(c: Controls) -> dict[str, Any]:
    """Compute every view of the page for the controls ``c``.

    Returns
    -------
    dict
        ``bode``, ``root_locus``, ``step``, ``triangle``, ``command``, ``xy``, ``specs``,
        ``ident``, ``kc_limits`` (the linear point model's saturation and stability bounds),
        ``interval`` (the feasible-Kc interval if already computed for this box and specs,
        else ``None``: fetch it with :func:`interval_view`) and ``server_ms``.
    """
    t0 = time.perf_counter()
    lin = _Linear(c)
    ts = c.ts_s
    tri = simulate(c.sim_config())
    stp = simulate(c.sim_config(duration_s=round(STEP_RUN_S / ts) * ts,
                                reference=step(c.step_deg, STEP_START_S)))
    rmp = simulate(c.sim_config(duration_s=round(RAMP_RUN_S / ts) * ts,
                                reference=ramp(c.thdot_ref_deg_s)))
    ide = ident_run(c)
    tri_view, u_lin = _response(tri, lin)
    step_view, _ = _response(stp, lin)
    st = _stride(tri.time_s.size)
    ctrl = tri.controller_pct
    specs = c.specs()
    out = {
        "mode": c.mode,
        "bode": _bode(c, lin),
        "root_locus": _root_locus(c, lin),
        "step": step_view,
        "triangle": tri_view,
        "command": {"t": tri_view["t"], "linear": _arr(u_lin, st),
                    "robot_left": _arr(ctrl[:, 0], st), "robot_right": _arr(ctrl[:, 1], st),
                    "limit_pct": specs.u_limit_pct},
        "xy": {"x_cm": _arr(100 * tri.x_m, st, 2), "y_cm": _arr(100 * tri.y_m, st, 2),
               "final_heading_deg": _num(tri.summary["final_heading_deg"], 4)},
        "specs": _specs(c, lin, tri, stp, rmp),
        "ident": _ident(c, ide),
        "kc_limits": {"saturation": _num(_saturation_limit(c.km, c.tm_s, specs)),
                      "stability": _num(_stability_limit(c.km, c.tm_s, ts))},
        "interval": cached_interval(c),
        "interval_key": _key_text(c),
    }
    out["server_ms"] = round((time.perf_counter() - t0) * 1e3, 2)
    return out


# --- the feasible Kc interval (slow: cached) ----------------------------------------------------

_INTERVALS: OrderedDict[tuple[Any, ...], dict[str, Any]] = OrderedDict()
_LOCK = threading.Lock()
_MAX_CACHED = 64


def _key(c: Controls) -> tuple[Any, ...]:
    return (c.km_min, c.km_max, c.tm_min_s, c.tm_max_s, c.specs())


def _key_text(c: Controls) -> str:
    s = c.specs()
    return (f"{c.km_min!r}|{c.km_max!r}|{c.tm_min_s!r}|{c.tm_max_s!r}|{s.speed_deg_s!r}|"
            f"{s.sq_wave_freq_hz!r}|{s.ts_s!r}")


def cached_interval(c: Controls) -> dict[str, Any] | None:
    """Return the feasible-Kc interval of ``c``'s box and specs if computed already, else None."""
    with _LOCK:
        return _INTERVALS.get(_key(c))


def interval_view(c: Controls) -> dict[str, Any]:
    """Compute (or fetch from the cache) the feasible-Kc interval over ``c``'s model box.

    :func:`ev3drive.design.feasible_kc_interval` on a 5 x 5 grid verified on 9 x 9, about
    0.2 s; cached per ``(box, specs)``.
    """
    key = _key(c)
    hit = cached_interval(c)
    if hit is not None:
        return hit
    iv = feasible_kc_interval(c.ranges(), c.specs())
    d = iv.to_dict()
    view = {
        "key": _key_text(c), "feasible": iv.feasible, "kc_min": _num(iv.kc_min),
        "kc_max": _num(iv.kc_max), "recommended_kc": _num(iv.recommended_kc),
        "lower": {k: d["lower"][k] for k in ("spec", "kc", "where")},
        "upper": {k: d["upper"][k] for k in ("spec", "kc", "where")},
        "upper_saturation_kc": d["upper_saturation"]["kc"],
        "upper_stability_kc": d["upper_stability"]["kc"],
        "conflict": iv.conflict, "points_checked": iv.points_checked,
        "box": {k: d["ranges"][k] for k in ("km_min", "km_max", "tm_min_s", "tm_max_s")},
    }
    with _LOCK:
        _INTERVALS[key] = view
        while len(_INTERVALS) > _MAX_CACHED:
            _INTERVALS.popitem(last=False)
    return view


def warm_up() -> None:
    """Compute the default views once: loads the compiled simulator and python-control and
    fills the caches, so the page's first answer is as quick as the others."""
    c = Controls()
    update_views(c)
    update_views(Controls(mode="open-loop"))
    interval_view(c)
