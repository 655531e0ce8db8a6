"""The studio's views, computed from the public API as JSON-ready dicts (the page draws them).

One call of :func:`update_views` runs the library's verification of the current design on the
detailed robot (:func:`ev3drive.validate.verify.verify`: the triangle-then-hold and ramp tests),
a step response and the identification test, each a few milliseconds, and evaluates the linear
sampled-data loop :class:`ev3drive.model.loop.SampledLoop` (G discretised by ZOH at ``Ts``, exact
at the samples). Margins, poles, responses and every spec verdict come from the library (the
loop and :mod:`ev3drive.specs.judge`, the one judge ``design``, ``verify`` and the report use);
the studio only shapes them for the page (:mod:`ev3drive.apps.studio.payload`). The Bode,
Nyquist and sensitivity curves come from
:func:`ev3drive.analysis.frequency.loop_frequency_curves`, the root locus from
:func:`ev3drive.analysis.locus.locus_branches` and the step characteristics from
:func:`ev3drive.analysis.step.step_characteristics`. The slow feasible-interval certification
over the model box is cached per ``(box, specs)`` and served by :func:`interval_view`
separately, so moving a control never waits for it. The auto-fit of the identification view is
:mod:`ev3drive.apps.studio.autofit`.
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

from ev3drive.analysis.frequency import (
    loop_frequency_curves,
    ramp_error_bound,
    relative_sensitivity_db,
)
from ev3drive.analysis.locus import locus_branches
from ev3drive.analysis.schedule import interval_stats
from ev3drive.analysis.step import step_characteristics, step_reference
from ev3drive.apps.studio.controls import LAB_RUN_S, Controls, run_length_s
from ev3drive.apps.studio.payload import arr as _arr
from ev3drive.apps.studio.payload import num as _num
from ev3drive.apps.studio.payload import points
from ev3drive.apps.studio.payload import stride as _stride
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
from ev3drive.specs.judge import (
    SPEC_TITLES,
    SpecCheck,
    judge_linear,
    judge_margin_targets,
    worst_by_spec,
)
from ev3drive.validate.verify import verify_controller

__all__ = ["update_views", "interval_view", "cached_interval", "ident_run", "warm_up",
           "linear_loop", "timing_view", "family_view"]

STEP_START_S = 0.1  # the step comes a little after 0 so the plot shows the edge
# The default disturbance (SW5) pushes the wheels at 2, 5 and 8 s for 0.5 s: the runs end so that
# their "steady state" window, the last WINDOW_S, falls between pushes.
STEP_RUN_S = 4.5
_N_BODE = 300
_N_LOCUS = 240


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


def _bode(c: Controls, lin: SampledLoop, targets: dict[str, float | None]) -> dict[str, Any]:
    # the feedback view, in both modes; the open-loop series' L beside it in open loop
    f = loop_frequency_curves(c.kc, c.km, c.tm_s, c.ts_s, _N_BODE,
                              series=lin if c.mode == "open-loop" else None)
    m, mc = f.margins, f.continuous_margins
    specs = c.specs()
    # the P loop's velocity constant Kc Km: the ramp spec as a bound on |L| below 0 dB
    rb = ramp_error_bound(c.kc * c.km, specs.speed_deg_s, specs.ramp_error_limit_deg,
                          f.w_rad_s)
    out: dict[str, Any] = {
        "w": _arr(f.w_rad_s, decimals=5), "nyquist_rad_s": _num(f.nyquist_rad_s),
        # the closed loop's sensitivity S = 1/(1+L) and complementary T = L/(1+L), sampled and
        # continuous, from the same SampledLoop.frequency_response
        "s_mag_db": _arr(f.s_mag_db, decimals=3), "t_mag_db": _arr(f.t_mag_db, decimals=3),
        "sc_mag_db": _arr(f.sc_mag_db, decimals=3),
        "tc_mag_db": _arr(f.tc_mag_db, decimals=3),
        # Nyquist: L(e^{jwTs}) from 0+ to the Nyquist frequency (the mirror half is the conjugate)
        "ld_re": _arr(f.ld.real, decimals=4), "ld_im": _arr(f.ld.imag, decimals=4),
        "lc_mag_db": _arr(f.lc_mag_db, decimals=3),
        "lc_phase_deg": _arr(f.lc_phase_deg, decimals=3),
        "ld_mag_db": _arr(f.ld_mag_db, decimals=3),
        "ld_phase_deg": _arr(f.ld_phase_deg, decimals=3),
    }
    if f.tol_mag_db is not None and f.tol_phase_deg is not None:
        out["tol_mag_db"] = _arr(f.tol_mag_db, decimals=3)
        out["tol_phase_deg"] = _arr(f.tol_phase_deg, decimals=3)
    # margins of the sampled loop (the continuous one has an infinite gain margin)
    out["margins"] = {
        "gain_margin": _num(m.gain_margin), "gain_margin_db": _num(m.gain_margin_db),
        "phase_crossover_rad_s": _num(m.phase_crossover_rad_s),
        "phase_margin_deg": _num(m.phase_margin_deg),
        "gain_crossover_rad_s": _num(m.gain_crossover_rad_s),
        "kc_stability_limit": _num(f.kc_stability_limit),
        "phase_margin_continuous_deg": _num(mc.phase_margin_deg),
        "gain_crossover_continuous_rad_s": _num(mc.gain_crossover_rad_s),
        "peak_sensitivity": _num(m.peak_sensitivity),
        # the page prints "unstable" instead of these margins (they are then past instability)
        "unstable": not f.stable,
    }
    out["ramp_bound"] = {"w": _arr(rb.w_rad_s, decimals=5), "db": _arr(rb.bound_db, decimals=3),
                         "kv_min": _num(rb.kv_min), "kv": _num(rb.kv), "met": rb.met}
    out["targets"] = [ch.to_dict() for ch in judge_margin_targets(
        m, f.stable, gain_margin_db=targets.get("gain_margin_db"),
        phase_margin_deg=targets.get("phase_margin_deg"))]
    out["relative_sensitivity"] = _relative_sensitivity(c, f.w_rad_s)
    return out


def _relative_sensitivity(c: Controls, w: Any) -> dict[str, Any]:
    """``|(p/T) dT/dp|`` for ``p`` = Km, Tm of the open-loop series and of the closed loop, at
    the model point (:func:`ev3drive.analysis.frequency.relative_sensitivity_db`: the handout's
    formulas, derived symbolically and compiled once; ``cl = S0 ol``). Continuous time, in dB."""
    from ev3drive.analysis.openloop import relative_sensitivity_latex

    rs = relative_sensitivity_db(c.km, c.tm_s, c.to_s, c.kc, w)
    latex = relative_sensitivity_latex()
    return {f"{k}_db": _arr(rs[k], decimals=3) for k in ("ol_km", "ol_tm", "cl_km", "cl_tm")} | {
        "latex": {k: latex[k] for k in ("cl_Km", "cl_Tm", "ratio")}}


def _root_locus(c: Controls) -> dict[str, Any]:
    rl = locus_branches(c.kc, c.km, c.tm_s, c.ts_s, _N_LOCUS)
    xmin, xmax, ymax = rl.extent

    def branch(z: Any, decimals: int = 3) -> dict[str, list[float | None]]:
        return {"re": _arr(z.real, decimals=decimals), "im": _arr(z.imag, decimals=decimals)}

    return {
        "gains": _arr(rl.gains, decimals=5), "kc": c.kc,
        "kc_stability_limit": _num(rl.kc_stability_limit),
        "continuous": [branch(z) for z in rl.continuous],
        "sampled": [branch(z) for z in rl.sampled_s],
        "poles_continuous": points(rl.poles_continuous),
        "poles_sampled": points(rl.poles_sampled_s),
        "poles_sampled_z": points(rl.poles_sampled_z),
        "sampled_z": [branch(z, 5) for z in rl.sampled_z],
        # open-loop poles of Kc G: s = 0 and -1/Tm; of the ZOH plant: roots of its denominator
        "open_loop_poles": [[0.0, 0.0], [_num(-1.0 / c.tm_s), 0.0]],
        "open_loop_poles_z": points(rl.open_loop_poles_z),
        "view": {"xmin": xmin, "xmax": xmax, "ymin": -ymax, "ymax": ymax},
    }


def _response(res: SimResult, lin: SampledLoop) -> tuple[dict[str, Any], Any]:
    r = res.ref_deg[:, 0]
    u, y = lin.respond(r)
    st = _stride(r.size)
    ang = res.angle_deg
    view = {"t": _arr(res.time_s, st), "ref": _arr(r, st), "linear": _arr(y, st),
            "robot_left": _arr(ang[:, 0], st), "robot_right": _arr(ang[:, 1], st)}
    return view, u


def _step_info(t: list[float | None], y: list[float | None], final: float,
               start_s: float) -> dict[str, Any]:
    """Overshoot, rise, settling time and steady-state error of one step trace as the page
    shows it (:func:`ev3drive.analysis.step.step_characteristics` of the trace after the step:
    2 % settling, 10-90 % rise)."""
    sc = step_characteristics(t, y, final, start_s)
    if sc.diverged:
        return {"diverged": True}
    return {"diverged": False, "overshoot_pct": _num(sc.overshoot_pct, 4),
            "rise_s": _num(sc.rise_s, 4), "settling_s": _num(sc.settling_s, 4),
            "peak_deg": _num(sc.peak, 5), "final_error_deg": _num(sc.final_error, 4)}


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


def update_views(c: Controls, have: dict[str, str] | None = None,
                 targets: dict[str, float | None] | None = None) -> dict[str, Any]:
    """Compute every view of the page for the controls ``c``.

    Parameters
    ----------
    c : Controls
    have : dict, optional
        ``{"ident": key}``: the page already holds the identification view of that key; if it
        is still current it is answered as ``{"key": key, "same": True}`` instead of resent
        (a Kc, Ts... change leaves the open-loop test alone: a fifth of the answer's bytes).
    targets : dict, optional
        ``gain_margin_db`` and ``phase_margin_deg``: margin targets judged on the sampled loop
        (:func:`ev3drive.specs.judge.judge_margin_targets`), answered in ``bode.targets``.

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
        "bode": _bode(c, lin, targets or {}),
        "root_locus": _root_locus(c),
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


def _schedule(timing: Timing, t: Any) -> dict[str, Any]:
    # the intervals the triangle run used, as `ev3drive verify --timing` prints them
    st = interval_stats(t)
    return {**timing.to_dict(), "describe": timing.describe(), "n_intervals": st.n_intervals,
            "median_interval_ms": _num(st.median_interval_ms, 4),
            "max_interval_ms": _num(st.max_interval_ms, 4)}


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
    t_step, r_step = step_reference(c.step_deg, STEP_START_S, ts, STEP_RUN_S)
    t_tri, r_tri = triangle_reference(ts, c.thdot_ref_deg_s, c.sq_wave_freq_hz)
    out: dict[str, Any] = {
        # to_dict names a lead-lag design by its kind ("lag" when the pole is below the zero)
        "family": design.to_dict()["family"], "parameters": design.parameters(),
        # the zeros and poles of C(s) the page draws on the root locus and the z-plane (at
        # exp(s Ts)) and lets one drag
        "singularities": [sg.to_dict(design.ts_s) for sg in design.singularities()],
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
