"""The studio's views, computed from the public API as JSON-ready dicts (the page draws them).

One call of :func:`update_views` runs the library's verification of the current design on the
detailed robot (:func:`ev3drive.validate.verify.verify`: the triangle-then-hold and ramp tests),
a step response and the identification test, each a few milliseconds, and evaluates the linear
sampled-data loop :class:`ev3drive.model.loop.SampledLoop` (G discretised by ZOH at ``Ts``, exact
at the samples). Margins, poles, responses and every spec verdict come from the library (the
loop and :mod:`ev3drive.specs.judge`, the one judge ``design``, ``verify`` and the report use);
the studio only shapes them for the page. Bode and root-locus arrays are evaluated with numpy in
closed form. The slow feasible-interval certification over the model box is cached per
``(box, specs)`` and served by :func:`interval_view` separately, so moving a control never waits
for it. The auto-fit of the identification view is :mod:`ev3drive.apps.studio.autofit`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import threading
import time
from collections import OrderedDict
from typing import Any

import numpy as np

from ev3drive.apps.studio.controls import LAB_RUN_S, Controls, run_length_s
from ev3drive.design.proportional import (
    feasible_kc_interval,
    saturation_limit_kc,
    spec_headroom,
)
from ev3drive.display import headroom_text
from ev3drive.errors import Ev3DriveError
from ev3drive.model.controllers import open_loop_inverse
from ev3drive.model.loop import SampledLoop, stability_limit_kc
from ev3drive.model.params import FeedbackSpecs
from ev3drive.model.signals import step
from ev3drive.sim.results import SimResult
from ev3drive.sim.run import simulate
from ev3drive.sim.timing import Timing
from ev3drive.specs.judge import SPEC_TITLES, SpecCheck, judge_linear, worst_by_spec
from ev3drive.validate.verify import verify_controller

__all__ = ["update_views", "interval_view", "cached_interval", "ident_run", "warm_up",
           "linear_loop", "timing_view", "family_view"]

STEP_START_S = 0.1  # the step comes a little after 0 so the plot shows the edge
# The default disturbance (SW5) pushes the wheels at 2, 5 and 8 s for 0.5 s: the runs end so that
# their "steady state" window, the last WINDOW_S, falls between pushes.
STEP_RUN_S = 4.5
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
def _saturation_limit(km: float, tm_s: float, specs: FeedbackSpecs) -> float:
    # a bisection of simulations: cached per plant, unlike the pole-based stability limit,
    # which the loop caches itself
    return saturation_limit_kc(km, tm_s, specs)


def linear_loop(c: Controls) -> SampledLoop:
    """The linear sampled-data loop of the current design (the one the library certifies)."""
    if c.mode == "closed-loop":
        return SampledLoop.proportional(c.kc, c.km, c.tm_s, c.ts_s)
    return SampledLoop(open_loop_inverse(c.km0, c.tm0_s, c.to_s, c.ts_s), c.km, c.tm_s, c.ts_s)


# --- views -------------------------------------------------------------------------------------


def _bode(c: Controls, lin: SampledLoop) -> dict[str, Any]:
    km, tm, ts, kc = c.km, c.tm_s, c.ts_s, c.kc
    p_loop = SampledLoop.proportional(kc, km, tm, ts)  # the feedback view, in both modes
    m, mc = p_loop.margins(), p_loop.continuous_margins()
    w_nyq = math.pi / ts
    w = np.geomspace(min(0.1, 0.1 * mc.gain_crossover_rad_s, 0.1 / tm), 0.999 * w_nyq, _N_BODE)
    resp = p_loop.frequency_response(w)
    lc, ld = resp["Lc"], resp["L"]
    ph_d = np.degrees(np.unwrap(np.angle(ld)))
    if ph_d[0] > 0:
        ph_d -= 360.0
    s_d, t_d = resp["S"], resp["T"]
    with np.errstate(divide="ignore"):
        db = lambda x: 20 * np.log10(np.abs(x))  # noqa: E731 - a one-line unit conversion
    out: dict[str, Any] = {
        "w": _arr(w, decimals=5), "nyquist_rad_s": _num(w_nyq),
        # the closed loop's sensitivity S = 1/(1+L) and complementary T = L/(1+L), sampled and
        # continuous, from the same SampledLoop.frequency_response
        "s_mag_db": _arr(db(s_d), decimals=3), "t_mag_db": _arr(db(t_d), decimals=3),
        "sc_mag_db": _arr(db(resp["Sc"]), decimals=3),
        "tc_mag_db": _arr(db(resp["Tc"]), decimals=3),
        # Nyquist: L(e^{jwTs}) from 0+ to the Nyquist frequency (the mirror half is the conjugate)
        "ld_re": _arr(ld.real, decimals=4), "ld_im": _arr(ld.imag, decimals=4),
        "lc_mag_db": _arr(20 * np.log10(np.abs(lc)), decimals=3),
        "lc_phase_deg": _arr(np.degrees(np.unwrap(np.angle(lc))), decimals=3),
        "ld_mag_db": _arr(20 * np.log10(np.abs(ld)), decimals=3),
        "ld_phase_deg": _arr(ph_d, decimals=3),
    }
    if c.mode == "open-loop":
        tol = lin.loop_at(w)
        out["tol_mag_db"] = _arr(20 * np.log10(np.abs(tol)), decimals=3)
        out["tol_phase_deg"] = _arr(np.degrees(np.unwrap(np.angle(tol))), decimals=3)
    # margins of the sampled loop (the continuous one has an infinite gain margin)
    out["margins"] = {
        "gain_margin": _num(m.gain_margin), "gain_margin_db": _num(m.gain_margin_db),
        "phase_crossover_rad_s": _num(m.phase_crossover_rad_s),
        "phase_margin_deg": _num(m.phase_margin_deg),
        "gain_crossover_rad_s": _num(m.gain_crossover_rad_s),
        "kc_stability_limit": _num(kc * p_loop.gain_limit),
        "phase_margin_continuous_deg": _num(mc.phase_margin_deg),
        "gain_crossover_continuous_rad_s": _num(mc.gain_crossover_rad_s),
        "peak_sensitivity": _num(m.peak_sensitivity),
        # the page prints "unstable" instead of these margins (they are then past instability)
        "unstable": not p_loop.stable,
    }
    out["relative_sensitivity"] = _relative_sensitivity(c, w)
    return out


def _relative_sensitivity(c: Controls, w: np.ndarray) -> dict[str, Any]:
    """``|(p/T) dT/dp|`` for ``p`` = Km, Tm of the open-loop series and of the closed loop, at
    the model point, from :func:`ev3drive.analysis.openloop.relative_sensitivity_response` (the
    handout's formulas, derived symbolically and compiled once; ``cl = S0 ol``). Continuous
    time, in dB."""
    from ev3drive.analysis.openloop import (
        relative_sensitivity_latex,
        relative_sensitivity_response,
    )

    rs = relative_sensitivity_response(c.km, c.tm_s, c.to_s, c.kc, w)
    latex = relative_sensitivity_latex()

    def db(resp: np.ndarray, scale: float) -> list[float | None]:
        with np.errstate(divide="ignore"):
            return _arr(20 * np.log10(np.abs(scale * resp)), decimals=3)

    return {"ol_km_db": db(rs["ol_km"], c.km), "ol_tm_db": db(rs["ol_tm"], c.tm_s),
            "cl_km_db": db(rs["cl_km"], c.km), "cl_tm_db": db(rs["cl_tm"], c.tm_s),
            "latex": {k: latex[k] for k in ("cl_Km", "cl_Tm", "ratio")}}


def _root_locus(c: Controls, lin: SampledLoop) -> dict[str, Any]:
    km, tm, ts = c.km, c.tm_s, c.ts_s
    p_loop = SampledLoop.proportional(c.kc, km, tm, ts)
    kc_lim = c.kc * p_loop.gain_limit
    top = max(1.5 * kc_lim, 1.2 * c.kc)
    k = np.geomspace(top * 1e-3, top, _N_LOCUS)
    # continuous: Tm s^2 + s + K Km = 0
    root = np.sqrt(1.0 - 4.0 * tm * k * km + 0j)
    cont = [(-1.0 + root) / (2 * tm), (-1.0 - root) / (2 * tm)]
    # sampled: z^2 + (a1 + K b1) z + (a2 + K b2) = 0, shown in the s-plane as s = ln(z) / Ts
    b, a = lin.plant_z
    p = a[1] + k * b[1]
    q = a[2] + k * b[2]
    disc = np.sqrt(p * p - 4 * q + 0j)
    with np.errstate(divide="ignore", invalid="ignore"):
        samp = [np.log((-p + disc) / 2) / ts, np.log((-p - disc) / 2) / ts]
    pc = np.roots([tm, 1.0, c.kc * km])
    with np.errstate(divide="ignore"):
        pd = np.log(p_loop.poles) / ts
    pts = np.concatenate([*cont, *samp, pc, pd])
    vis = pts[np.isfinite(pts) & (np.abs(pts.imag) < 0.9 * math.pi / ts)]
    xmin = min(-1.2 / tm, float(vis.real.min()) * 1.1)
    xmax = max(0.25 / tm, float(vis.real.max()) * 1.1)
    ymax = max(float(np.abs(vis.imag).max()) * 1.1, 0.5 / tm)

    def branch(z: np.ndarray) -> dict[str, list[float | None]]:
        return {"re": _arr(z.real, decimals=3), "im": _arr(z.imag, decimals=3)}

    zb = [(-p + disc) / 2, (-p - disc) / 2]  # the same roots in the z-plane
    b_z, a_z = lin.plant_z

    return {
        "gains": _arr(k, decimals=5), "kc": c.kc, "kc_stability_limit": _num(kc_lim),
        "continuous": [branch(z) for z in cont], "sampled": [branch(z) for z in samp],
        "poles_continuous": [[_num(z.real), _num(z.imag)] for z in pc],
        "poles_sampled": [[_num(z.real), _num(z.imag)] for z in pd],
        "poles_sampled_z": [[_num(z.real), _num(z.imag)] for z in p_loop.poles],
        "sampled_z": [{"re": _arr(z.real, decimals=5), "im": _arr(z.imag, decimals=5)}
                      for z in zb],
        # open-loop poles of Kc G: s = 0 and -1/Tm; of the ZOH plant: roots of its denominator
        "open_loop_poles": [[0.0, 0.0], [_num(-1.0 / tm), 0.0]],
        "open_loop_poles_z": [[_num(z.real), _num(z.imag)] for z in np.roots(a_z)],
        "view": {"xmin": xmin, "xmax": xmax, "ymin": -ymax, "ymax": ymax},
    }


def _response(res: SimResult, lin: SampledLoop) -> tuple[dict[str, Any], np.ndarray]:
    r = res.ref_deg[:, 0]
    u, y = lin.respond(r)
    st = _stride(r.size)
    ang = res.angle_deg
    view = {"t": _arr(res.time_s, st), "ref": _arr(r, st), "linear": _arr(y, st),
            "robot_left": _arr(ang[:, 0], st), "robot_right": _arr(ang[:, 1], st)}
    return view, u


def _step_info(t: list[float | None], y: list[float | None], final: float,
               start_s: float) -> dict[str, Any]:
    """Overshoot, rise, settling time and steady-state error of one step trace, by
    :func:`control.step_info` (2 % settling, 10-90 % rise) on the trace after the step."""
    import control

    tt = np.array([np.nan if v is None else v for v in t], dtype=float)
    yy = np.array([np.nan if v is None else v for v in y], dtype=float)
    keep = tt >= start_s
    tt, yy = tt[keep] - start_s, yy[keep]
    if tt.size < 3 or not np.all(np.isfinite(yy)) or np.max(np.abs(yy)) > 1e3 * final:
        return {"diverged": True}
    try:
        info = control.step_info(yy, T=tt, yfinal=final)
    except IndexError:  # python-control: the trace never reaches 90 % of the step
        return {"diverged": False, "overshoot_pct": None, "rise_s": None, "settling_s": None,
                "peak_deg": _num(float(np.max(yy)), 5),
                "final_error_deg": _num(final - float(yy[-1]), 4)}
    return {"diverged": False, "overshoot_pct": _num(info["Overshoot"], 4),
            "rise_s": _num(info["RiseTime"], 4), "settling_s": _num(info["SettlingTime"], 4),
            "peak_deg": _num(info["Peak"], 5), "final_error_deg": _num(final - float(yy[-1]), 4)}


def _result(check: SpecCheck) -> dict[str, Any]:
    return {"ok": check.passed, "status": check.status, "value": _num(check.measured),
            "margin": _num(check.margin), "unit": check.unit, "text": check.detail}


_ROWS = (("stability", "stable"), ("ramp", "ramp_error"), ("saturation", "no_saturation"))


def _specs(c: Controls, lin: SampledLoop, robot: list[SpecCheck]) -> list[dict[str, Any]]:
    """Both models' verdicts from the library's one judge (the robot: the worse wheel)."""
    linear = {ch.spec: ch for ch in judge_linear(lin, c.specs())}
    worst = worst_by_spec(robot)
    rows = []
    for key, spec in _ROWS:
        lin_row = _result(linear[spec])
        if spec == "no_saturation" and c.mode == "closed-loop" and lin.stable:
            ksat = _saturation_limit(c.km, c.tm_s, c.specs())
            if math.isfinite(ksat):
                lin_row["text"] += f"; saturates for Kc > {ksat:.4g}"
        rows.append({"key": key, "name": SPEC_TITLES[spec], "linear": lin_row,
                     "robot": _result(worst[spec])})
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


def _ident_inputs(c: Controls) -> Controls:
    # the square-wave test is open loop at Vm: the feedback gain and the mode play no part
    # (tests/test_studio_api.py checks that the view is the same for two gains)
    return dataclasses.replace(c, kc=Controls.kc, mode="closed-loop")


@functools.lru_cache(maxsize=32)
def _ident_view(key: Controls) -> dict[str, Any]:
    view = _ident(key, ident_run(key))
    view["key"] = hashlib.sha256(repr(key).encode()).hexdigest()[:16]
    return view


def update_views(c: Controls, have: dict[str, str] | None = None) -> dict[str, Any]:
    """Compute every view of the page for the controls ``c``.

    Parameters
    ----------
    c : Controls
    have : dict, optional
        ``{"ident": key}``: the page already holds the identification view of that key; if it
        is still current it is answered as ``{"key": key, "same": True}`` instead of resent
        (a Kc, Ts... change leaves the open-loop test alone: a fifth of the answer's bytes).

    Returns
    -------
    dict
        ``bode``, ``root_locus``, ``step``, ``triangle``, ``command``, ``xy``, ``specs``,
        ``ident`` (with its ``key``), ``kc_limits`` (the linear point model's saturation and
        stability bounds), ``interval`` (the feasible-Kc interval if already computed for this
        box and specs, else ``None``: fetch it with :func:`interval_view`) and ``server_ms``.
    """
    t0 = time.perf_counter()
    lin = linear_loop(c)
    ts = c.ts_s
    cfg = c.sim_config()
    ver = verify_controller(c.mode, robot=cfg.robot, lab=cfg.lab, disturbance=cfg.disturbance,
                            controller=cfg.controllers()[0])
    tri = ver.triangle
    stp = simulate(c.sim_config(duration_s=round(STEP_RUN_S / ts) * ts,
                                reference=step(c.step_deg, STEP_START_S)))
    tri_view, u_lin = _response(tri, lin)
    step_view, _ = _response(stp, lin)
    st = _stride(tri.time_s.size)
    ctrl = tri.controller_pct
    specs = c.specs()
    step_view["start_s"], step_view["final_deg"] = STEP_START_S, c.step_deg
    step_view["info"] = {
        k: _step_info(step_view["t"], step_view[k], c.step_deg, STEP_START_S)
        for k in ("linear", "robot_left", "robot_right")}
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
        "specs": _specs(c, lin, list(ver.checks)),
        "ident": _ident_or_same(c, have),
        "kc_limits": {"saturation": _num(_saturation_limit(c.km, c.tm_s, specs)),
                      "stability": _num(stability_limit_kc(c.km, c.tm_s, ts))},
        "interval": cached_interval(c),
        "interval_key": _key_text(c),
        "limits": {"ramp_error_deg": specs.ramp_error_limit_deg, "u_pct": specs.u_limit_pct},
        "headroom": _headroom(c),
    }
    out["server_ms"] = round((time.perf_counter() - t0) * 1e3, 2)
    return out


def _ident_or_same(c: Controls, have: dict[str, str] | None) -> dict[str, Any]:
    view = _ident_view(_ident_inputs(c))
    if have and have.get("ident") == view["key"]:
        return {"key": view["key"], "same": True}
    return view


@functools.lru_cache(maxsize=256)
def _headroom_cached(kc: float, ranges: Any, specs: FeedbackSpecs) -> dict[str, Any]:
    return spec_headroom(kc, ranges, specs).to_dict()


def _headroom(c: Controls) -> dict[str, Any] | None:
    """Each spec's headroom at the current Kc over the model box
    (:func:`ev3drive.design.proportional.spec_headroom`; closed loop only)."""
    if c.mode != "closed-loop":
        return None
    return _headroom_cached(c.kc, c.ranges(), c.specs())


# --- the on-brick timing check ------------------------------------------------------------------


def _robot_rows(checks: list[SpecCheck]) -> list[dict[str, Any]]:
    worst = worst_by_spec(checks)
    return [{"key": key, "name": SPEC_TITLES[spec], "robot": _result(worst[spec])}
            for key, spec in _ROWS]


def _trace(res: SimResult) -> dict[str, Any]:
    st = _stride(res.time_s.size)
    return {"t": _arr(res.time_s, st), "ref": _arr(res.ref_deg[:, 0], st),
            "robot_left": _arr(res.angle_deg[:, 0], st),
            "robot_right": _arr(res.angle_deg[:, 1], st)}


def _schedule(timing: Timing, t: np.ndarray) -> dict[str, Any]:
    # the intervals the triangle run used, as `ev3drive verify --timing` prints them
    dt = np.diff(np.asarray(t)) * 1e3
    return {**timing.to_dict(), "describe": timing.describe(), "n_intervals": int(dt.size),
            "median_interval_ms": _num(float(np.median(dt)), 4),
            "max_interval_ms": _num(float(dt.max()), 4)}


def timing_view(c: Controls, timing: Timing, delay: int) -> dict[str, Any]:
    """The detailed robot's verification under a timing model beside the fixed-Ts one.

    Both are :func:`ev3drive.validate.verify.verify` (the triangle-then-hold and ramp tests,
    the same as ``ev3drive verify --timing ... --delay ...``) with the design's controller and
    the computation delay ``delay``; the first at fixed ``Ts``, the second with the controller
    at the instants of ``timing`` (:mod:`ev3drive.sim.timing`).

    Returns
    -------
    dict
        ``fixed`` and ``timed``, each with ``passed``, ``specs`` (the worse wheel's verdict per
        spec) and ``triangle`` (its traces; under jitter the time axis is the controller's
        instants), and ``schedule`` (the timing and its interval statistics).
    """
    cfg = c.sim_config()
    ctrl = cfg.controllers()[0]
    out: dict[str, Any] = {"delay": delay, "ts_s": c.ts_s, "kc": c.kc, "mode": c.mode}
    # under fixed timing the two columns are one run: computed once (a verification is two
    # thirds of an update's server time)
    runs = (("fixed", None),) if timing.is_fixed else (("fixed", None), ("timed", timing))
    for name, sched in runs:
        ver = verify_controller(c.mode, robot=cfg.robot, lab=cfg.lab, disturbance=cfg.disturbance,
                                controller=ctrl, delay_samples=delay, timing=sched)
        out[name] = {"passed": ver.passed, "specs": _robot_rows(list(ver.checks)),
                     "triangle": _trace(ver.triangle)}
        out["schedule"] = _schedule(sched or timing, ver.triangle.time_s)
    out.setdefault("timed", out["fixed"])
    return out


# --- controller families  ------------------------------------------------------

#: The certificate's rows the page shows, in order: (summary key, label, unit).
FAMILY_ROWS = (
    ("headroom_stability", "stability headroom", "%"),
    ("headroom_ramp", "ramp-error headroom", "%"),
    ("headroom_saturation", "saturation headroom", "%"),
    ("tracking_peak_deg", "triangle tracking error, peak", "deg"),
    ("tracking_rms_deg", "triangle tracking error, RMS", "deg"),
    ("push_peak_deg", "SW5 push, peak deviation", "deg"),
    ("push_settle_s", "SW5 push, settling time", "s"),
    ("path_error_mm", "straight run (Km 5 % apart), path error", "mm"),
    ("phase_margin_deg", "phase margin (smallest)", "deg"),
    ("gain_margin_db", "gain margin (smallest)", "dB"),
)


def family_view(c: Controls, design: Any) -> dict[str, Any]:
    """A controller family's design, its certificate over the box and its linear responses.

    The certificate is :func:`ev3drive.design.certify.certify` over the studio's model box
    with its specs (5 x 5 grid, refined, every metric), the responses those of the linear
    sampled loop :class:`~ev3drive.model.loop.SampledLoop` at the model point (Km, Tm): the
    step of the step view and the specs' triangle (:func:`~ev3drive.model.loop.
    triangle_reference`), each with the P loop at the studio's Kc for comparison.

    Returns
    -------
    dict
        ``design`` (:meth:`FamilyDesign.to_dict`: parameters, coefficients, difference
        equation), ``certificate`` (``passed``, ``binding``, ``worst_where`` and ``rows``:
        value and where per :data:`FAMILY_ROWS`, headrooms in %), ``step`` and ``triangle``
        (``t``, ``ref``, ``linear``, ``command``, ``p_linear``) and ``step_info``.
    """
    from ev3drive.design.certify import certify_box
    from ev3drive.model.loop import triangle_reference

    cert = certify_box(design, c.ranges(), c.specs())
    summ = cert.summary()
    rows = []
    for key, label, unit in FAMILY_ROWS:
        v = summ.get(key)
        pct = unit == "%"
        if pct:
            # the library's own wording: "x % at where", or "unstable at where" where the
            # loop diverges (no headroom number exists there)
            text = cert.headroom_text(key[len("headroom_"):])
        else:
            text = "none (the loop diverges)" if v is None else ""
        rows.append({"key": key, "label": label, "unit": unit,
                     "value": _num(100 * v if pct and v is not None else v, 4),
                     "where": summ.get(f"{key}_where"), "text": text,
                     # a spec holds over the box where its smallest headroom is >= 0; an
                     # unstable point has no headroom and fails every spec
                     "ok": (v is not None and v >= 0) if pct else None})
    min_h = summ["min_headroom"]
    loop = SampledLoop(design.controller(), c.km, c.tm_s, c.ts_s)
    p_loop = SampledLoop.proportional(c.kc, c.km, c.tm_s, c.ts_s)
    ts = c.ts_s
    t_step = np.arange(round(STEP_RUN_S / ts) + 1) * ts
    r_step = step(c.step_deg, STEP_START_S)(t_step)
    t_tri, r_tri = triangle_reference(ts, c.thdot_ref_deg_s, c.sq_wave_freq_hz)
    out: dict[str, Any] = {
        # to_dict names a lead-lag design by its kind ("lag" when the pole is below the zero)
        "family": design.to_dict()["family"], "parameters": design.parameters(),
        "design": design.to_dict(),
        "certificate": {"passed": cert.passed, "unstable": cert.unstable,
                        "binding": summ["binding"], "worst_where": summ["worst_where"],
                        "min_headroom_pct": None if min_h is None else _num(100 * min_h, 4),
                        "min_headroom_text": headroom_text(cert.min_headroom,
                                                           cert.worst.unstable),
                        "box": {"km_min": c.km_min, "km_max": c.km_max,
                                "tm_min_s": c.tm_min_s, "tm_max_s": c.tm_max_s},
                        "points": len(cert.points), "rows": rows},
        "p_kc": c.kc}
    for name, t, r in (("step", t_step, r_step), ("triangle", t_tri, r_tri)):
        u, y = loop.respond(r)
        _, y_p = p_loop.respond(r)
        st = _stride(t.size)
        out[name] = {"t": _arr(t, st), "ref": _arr(r, st), "linear": _arr(y, st),
                     "command": _arr(u, st), "p_linear": _arr(y_p, st)}
    out["step_info"] = _step_info(out["step"]["t"], out["step"]["linear"], c.step_deg,
                                  STEP_START_S)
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
