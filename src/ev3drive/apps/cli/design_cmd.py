"""The ``design`` and ``analyze`` commands (handout section 3).

``ev3drive design`` certifies proportional feedback over a (Km, Tm) box: the feasible Kc interval
with its binding corners, a recommendation, margins, the Ts study, the controller coefficients,
and the figures. ``ev3drive analyze open-loop|closed-loop`` prints the symbolic derivations and
writes their figures. Both write ``<out>/<name>.json`` with the library versions.
"""

from __future__ import annotations

import dataclasses
import math
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ev3drive.apps.cli.app import app, escape, handle_errors, out_console, print_json
from ev3drive.apps.cli.common import print_sources
from ev3drive.apps.cli.options import LabOpt, MaxFileMbOpt, number, thdot_ref_opt, whole
from ev3drive.design.families import FAMILIES
from ev3drive.design.proportional import delay_assumption
from ev3drive.display import headroom_text
from ev3drive.errors import ParameterError, check_positive
from ev3drive.io.output import check_out_dir, staged_output, versions, write_json
from ev3drive.model.params import LAB_MODEL_BOX, MAX_DELAY_SAMPLES, LabParams, ModelRanges
from ev3drive.specs.judge import SCOPE_NOTE

_LAB = LabParams()
_DEFAULT_KM_RANGE = (LAB_MODEL_BOX.km_min, LAB_MODEL_BOX.km_max)
_DEFAULT_TM_RANGE = (LAB_MODEL_BOX.tm_min_s, LAB_MODEL_BOX.tm_max_s)

# Shared option declarations (the lab's names are accepted as aliases).
_RANGES = typer.Option(None, "--ranges", help="ranges.json written by `ev3drive identify` "
                       "(km0, tm0_s, km_min, km_max, tm_min_s, tm_max_s); excludes --km-range/"
                       "--tm-range.")
# (Parentheses, not brackets, in help texts: typer renders them with rich markup.)
_KM_RANGE = typer.Option(None, "--km-range", parser=number, help="Km box MIN MAX, deg/(s %) "
                         f"(default {_DEFAULT_KM_RANGE[0]} {_DEFAULT_KM_RANGE[1]}).")
_TM_RANGE = typer.Option(None, "--tm-range", parser=number, help="Tm box MIN MAX, s "
                         f"(default {_DEFAULT_TM_RANGE[0]} {_DEFAULT_TM_RANGE[1]}).")
_KM0 = typer.Option(None, "--km0", "--Km0", parser=number, help="Nominal Km0, deg/(s %) "
                    f"(default from --ranges, else {_LAB.km0}).")
_TM0 = typer.Option(None, "--tm0", "--Tm0", parser=number, help="Nominal Tm0, s (default from "
                    f"--ranges, else {_LAB.tm0_s}).")
_TO = typer.Option(None, "--to", "--To", parser=number,
                   help="Open-loop roll-off time constant To, s (> 0); with --controller 2dof "
                   f"the feedforward's. (default: the lab's choice, else {_LAB.to_s})")
_KC = typer.Option(None, "--kc", "--Kc", parser=number,
                   help="Proportional gain Kc to study, %/deg (> 0); with --controller 2dof "
                   "the feedback's gain. (default: the lab's chosen Kc, else the "
                   "recommended one)")
_TS = typer.Option(None, "--ts", "--Ts", parser=number,
                   help=f"Sampling period Ts, s (> 0, < To). (default {_LAB.ts_s})")
# FeedbackSpecs' range of delays: the parser says so before anything runs
_DELAY = typer.Option(0, "--delay", parser=whole(0, MAX_DELAY_SAMPLES),
                      help="Controller computation delay, whole samples from 0 to "
                           f"{MAX_DELAY_SAMPLES}.")
_FREQ = typer.Option(None, "--freq", "--SqWaveFreq", parser=number,
                     help="Triangle reference frequency SqWaveFreq, Hz (fractions such as 1/6 "
                          "accepted). (default 1/6)")
_SAVE = typer.Option(False, "--save", help="Record this design in the lab (lab.toml): the "
                     "studied Kc (yours, else the recommended one) and C_OL, or the family "
                     "design. Without --save nothing in the lab changes.")
_JSON = typer.Option(False, "--json", help="Print the results as JSON on stdout.")


#: Controller families ``design --controller`` knows: design.families' own list (a member's
#: name is its value, but ``two_dof`` for ``2dof``)
Family = StrEnum("Family", {("two_dof" if f == "2dof" else f): f for f in FAMILIES})


class Metric(StrEnum):
    """What ``--optimise`` minimises (tracking, push) or maximises (margin) over the box."""

    tracking_rms = "tracking_rms"
    push = "push"
    margin = "margin"


_CONTROLLER = typer.Option(Family.p, "--controller", help="Controller family: p (the "
                           "handout's Kc, with its feasible interval), lead, lag, pi (with "
                           "anti-windup), pid (filtered derivative) or 2dof (C_OL feedforward "
                           "+ P feedback).")
_OPTIMISE = typer.Option(None, "--optimise", help="Search the family's parameters for the "
                         "best worst case over the box of tracking_rms, push or margin, "
                         "subject to the three specs with --min-headroom.")
_MIN_HEADROOM = typer.Option(0.05, "--min-headroom", parser=number, help="With --optimise: "
                             "the smallest normalised headroom every spec must keep over the "
                             "box (fraction, 0.05 = 5 %).")
_EVALS = typer.Option(120, "--evals", parser=whole(1, 10000), help="With --optimise: "
                      "certificates the search may compute.")
_FIGS = typer.Option(True, "--figures/--no-figures", help="Write the PNG figures.")
_REGION = typer.Option(False, "--region", help="With a two-parameter family (lead, lag, pi, "
                       "pid, 2dof): certify the box over a grid of its two parameters and "
                       "write the feasible-region map (region.png, the binding spec on each "
                       "edge) and its data (region.json).")
_GRID = typer.Option(None, "--grid", parser=whole(2, 60), help="With --region: grid points "
                     "per parameter, 2 to 60. (default 12)")
_OUT_DESIGN = typer.Option(None, "--out", help="Folder for design.json and the "
                           "figures (written atomically; checked before the run). (default: "
                           "LAB/design in a lab, else out/design)")
_OUT_ANALYSIS = typer.Option(None, "--out", help="Folder for the JSON and the "
                             "figures (written atomically; checked before the run). (default: "
                             "LAB/analysis in a lab, else out/analysis)")


def _resolve(lab: Path | None, ranges_file: Path | None,
             km_range: tuple[float, float] | None, tm_range: tuple[float, float] | None,
             km0: float | None, tm0: float | None, to: float | None, kc: float | None,
             ts: float | None, speed: float | None = None, freq: float | None = None,
             config: dict[str, Any] | None = None) -> Any:
    """The one resolution (:func:`ev3drive.lab.resolve`) of the box, the gain, C_OL and the
    conditions of ``design``, ``analyze`` and ``compare-designs`` (with ``config``, the robot
    too)."""
    from ev3drive.lab import resolve

    return resolve("closed-loop", kc=kc, km0=km0, tm0_s=tm0, to_s=to, km_range=km_range,
                   tm_range=tm_range, ranges=ranges_file, lab=lab, use_cwd_lab=True,
                   default_feedback=False, config=config,
                   conditions={"ts_s": ts, "thdot_ref_deg_s": speed, "sq_wave_freq_hz": freq})


def _out(out: str | None, r: Any, stage: str) -> Path:
    if out is not None:
        return check_out_dir("--out", out)
    return check_out_dir("--out", r.lab.root / stage if r.lab is not None else f"out/{stage}")


def _check_common(kc: float | None, to: float, ts: float, delay: int) -> None:
    if kc is not None:
        check_positive("--kc", kc)
    check_positive("--to", to)
    check_positive("--ts", ts)
    if ts >= to:
        raise ParameterError("--ts", ts, f"must be < --to = {to} s (sample faster than To)")
    if delay < 0:
        raise ParameterError("--delay", delay, "must be >= 0 samples")


def _fmt(v: float | None, spec: str = ".4g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def _say(text: str) -> None:
    """Print a result line on stdout; ``text`` is rich markup with its data already escaped."""
    out_console.print(text, soft_wrap=True, highlight=False)


def _report_design(res: Any) -> None:
    iv = res.interval
    r = iv.ranges
    _say(f"[bold]Box[/] Km in \\[{r.km_min:g}, {r.km_max:g}] deg/(s %), Tm in \\[{r.tm_min_s:g}, "
         f"{r.tm_max_s:g}] s; nominal Km0={r.km0:g}, Tm0={r.tm0_s:g} s")
    _say("[bold]Scope:[/] worst case over this box on the linear sampled-data model, assuming "
         + escape(delay_assumption(iv.specs)) + ".")
    t = Table(title="Feasible Kc interval (%/deg)")
    for col in ("bound", "spec", "Kc", "binding point"):
        t.add_column(col)
    t.add_row("lower", escape(iv.lower.spec), _fmt(iv.lower.kc), escape(iv.lower.where))
    for b in (iv.upper_saturation, iv.upper_stability):
        mark = " (binds)" if b is iv.upper else ""
        t.add_row("upper" + mark, escape(b.spec), _fmt(b.kc), escape(b.where))
    out_console.print(t)
    if iv.feasible:
        h = iv.headroom
        _say(f"[green]feasible:[/] Kc in ({iv.kc_min:.4g}, {iv.kc_max:.4g}); recommended "
             f"Kc = {_fmt(iv.recommended_kc)}: headroom over the box {100 * h.ramp:.1f} % on "
             f"the ramp error, {100 * h.saturation:.1f} % on saturation, "
             f"{100 * h.stability:.1f} % on stability (rule: max-min headroom; smallest: "
             f"{h.smallest[0]})")
    else:
        _say(f"[red]infeasible:[/] {escape(str(iv.conflict))}")
    c = res.kc_check
    ws = c.worst_stability
    if ws.max_pole_radius >= 1.0:  # ramp error and peak |u| of a diverging loop: no numbers
        _say(f"Kc = {res.kc:g}: [red]fails[/] the specs over the box: unstable at "
             f"{escape(ws.where)} (max |z| {ws.max_pole_radius:.4f}); ramp error and peak "
             "controller output unstable (unbounded)")
    else:
        # |u| of the linear loop is the controller output: no clamp in the model that certifies
        _say(f"Kc = {res.kc:g}: {'meets' if c.ok else '[red]fails[/]'} the specs over the box; "
             f"worst ramp error {c.worst_ramp.ramp_error_deg:.3g} deg (limit "
             f"{iv.specs.ramp_error_limit_deg:g}) at {escape(c.worst_ramp.where)}, worst peak "
             f"controller output |u| {c.worst_saturation.peak_u_pct:.1f} % at "
             f"{escape(c.worst_saturation.where)}")
    mt = Table(title="Margins (nominal plant, and the corner with the least phase margin)")
    for col in ("Kc", "loop", "GM (dB)", "PM (deg)", "w_gc (rad/s)", "w_pc (rad/s)",
                "BW (rad/s)", "max|S|"):
        mt.add_column(col)
    rows = [(res.nominal, "")]
    if res.recommended is not None and res.recommended.kc != res.nominal.kc:
        rows.append((res.recommended, " (recommended)"))
    if res.worst_corner is not None:
        rows.append((res.worst_corner, f" at (Km={res.worst_corner.km:g}, "
                     f"Tm={res.worst_corner.tm_s:g}), the worst corner"))
    for a, where in rows:
        for name, mg in (("continuous", a.margins), ("sampled", a.margins_d)):
            # a margin of an unstable loop reads as a distance to instability: say unstable
            bad = not (a.stable if name == "continuous" else a.stable_d)
            mt.add_row(f"{a.kc:.4g}", name + where,
                       "unstable" if bad else _fmt(mg.gain_margin_db, ".2f"),
                       "unstable" if bad else _fmt(mg.phase_margin_deg, ".2f"),
                       _fmt(mg.gain_crossover_rad_s, ".3g"),
                       _fmt(mg.phase_crossover_rad_s, ".3g"), _fmt(mg.bandwidth_rad_s, ".3g"),
                       _fmt(mg.peak_sensitivity, ".3g"))
    out_console.print(mt)
    tt = Table(title=f"Sampled-data loop vs Ts (Kc = {res.ts_study_kc:.4g}"
               + (", the recommended" if res.interval.recommended_kc is not None else "")
               + ", nominal plant)")
    for col in ("Ts (ms)", "delay", "GM (dB)", "PM (deg)", "max stable Kc",
                "peak controller output |u| (%)", "Kc_max over box"):
        tt.add_column(col)
    for row in res.ts_rows:
        tt.add_row(f"{1e3 * row.ts_s:g}", str(row.delay_samples),
                   _fmt(row.margins.gain_margin_db, ".2f"),
                   _fmt(row.margins.phase_margin_deg, ".2f"),
                   _fmt(row.stability_limit_kc), _fmt(row.peak_u_pct, ".1f"),
                   _fmt(row.kc_max_box))
    out_console.print(tt)
    _say(f"[dim]{escape(SCOPE_NOTE)}[/]")
    ol = res.open_loop
    d = iv.specs.delay_samples
    _say(escape(
        f"C_OL Tustin (Ts={ol.ts_s:g} s), powers of z^-1: num = "
        f"[{', '.join(f'{v:.10g}' for v in ol.num_z)}], den = "
        f"[{', '.join(f'{v:.10g}' for v in ol.den_z)}]; P controller: u[k] = Kc e[k"
        f"{'-' + str(d) if d else ''}]"))


@app.command("design")
@handle_errors
def design_command(
    ranges: Path | None = _RANGES,
    km_range: tuple[float, float] | None = _KM_RANGE,
    tm_range: tuple[float, float] | None = _TM_RANGE,
    km0: float | None = _KM0,
    tm0: float | None = _TM0,
    to: float | None = _TO,
    kc: float | None = _KC,
    ts: float | None = _TS,
    delay: int = _DELAY,
    speed: Annotated[float | None, thdot_ref_opt("Ramp/triangle reference speed ThDotRef, "
                                                 "deg/s. (default 210)", "--speed")] = None,
    freq: float | None = _FREQ,
    out: str | None = _OUT_DESIGN,
    as_json: bool = _JSON,
    figures: bool = _FIGS,
    controller: Family = _CONTROLLER,
    optimise: Metric | None = _OPTIMISE,
    min_headroom: float = _MIN_HEADROOM,
    evals: int = _EVALS,
    region: bool = _REGION,
    grid: int | None = _GRID,
    lab: LabOpt = None,
    save: bool = _SAVE,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Certify a controller over a (Km, Tm) box: Kc (handout 3.2) or a family beyond P."""
    from ev3drive.model.params import FeedbackSpecs

    r = _resolve(lab, ranges, km_range, tm_range, km0, tm0, to, kc, ts, speed, freq)
    out_path = _out(out, r, "design")
    if save and r.lab is None:
        raise ParameterError("--save", True, "needs a lab: give --lab DIR (start one with "
                             "`ev3drive lab init DIR`)")
    cond = r.conditions.value
    to_v, ts_v = r.open_loop.value.to_s, cond["ts_s"]
    fb = r.feedback.value
    kc_v = fb.kc if fb is not None and fb.form == "p" else None
    _check_common(kc_v, to_v, ts_v, delay)
    if not 0.0 <= min_headroom < 1.0:
        raise ParameterError("--min-headroom", min_headroom, "must be a fraction in [0, 1)")
    box = r.model.value
    if region and controller is Family.p:
        raise ParameterError("--controller", controller.value, "has one free parameter: its "
                             "feasible region is the Kc interval `ev3drive design` prints; "
                             "--region maps lead, lag, pi, pid and 2dof")
    specs = FeedbackSpecs(speed_deg_s=cond["thdot_ref_deg_s"],
                          sq_wave_freq_hz=cond["sq_wave_freq_hz"], ts_s=ts_v,
                          delay_samples=delay)
    if controller is not Family.p or optimise is not None:
        # an option the family does not take is refused, never dropped: the 2DOF family takes
        # its feedback gain (--kc) and its feedforward's roll-off (--to); the others neither
        for opt, v in (("--kc", kc), ("--to", to)):
            if v is not None and (controller is not Family.two_dof or optimise is not None):
                why = ("--optimise searches the family's parameters itself" if optimise
                       is not None else f"the {controller.value} family's rule sets its own "
                       "parameters; --kc and --to are taken by p and 2dof")
                raise ParameterError(opt, v, f"conflicts with --controller "
                                     f"{controller.value}: {why}")
        _design_family(controller.value, None if optimise is None else optimise.value, box,
                       specs, out_path, as_json, min_headroom, evals,
                       region_grid=(12 if grid is None else grid) if region else None,
                       figures=figures, resolution=r, save=save,
                       given={"kc": kc, "to_s": to})
        return
    from ev3drive.design.proportional import feasible_kc_interval

    interval = feasible_kc_interval(box, specs)
    # the gain studied is the user's (option, file or lab); without one, the recommendation
    study = kc_v if kc_v is not None else (interval.recommended_kc or _LAB.kc)
    if figures:  # the Bode family and the root locus need python-control and sympy
        from ev3drive.analysis.derivations import design_bundle

        bundle = design_bundle(box, specs, kc=study, to_s=to_v, interval=interval)
        res = bundle.result
    else:
        from ev3drive.design.proportional import design_feedback

        res = design_feedback(box, specs, kc=study, to_s=to_v, interval=interval)
    lines = r.lines(controllers="both")
    if kc_v is None:
        lines[1] = (f"controller: Kc = {study:.4g} (" + (
            "the recommended one: no Kc chosen" if interval.recommended_kc is not None
            else "the lab script's: no Kc chosen and none is feasible") + ")")
    data = res.to_dict() | {"command": "design", "versions": versions(),
                            "sources": r.to_dict() | {"lines": lines}}
    with staged_output(out_path, owner="design") as stage:
        written = []
        if figures:
            from ev3drive.plots.design import write_design_figures

            written = [p.name for p in write_design_figures(res, bundle.root, bundle.family,
                                                            stage)]
        data["figures"] = written
        write_json(stage / "design.json", data)
    saved = None
    if save:
        saved = _save_p(r, box, study, to_v, "recommended" if kc_v is None else "chosen")
    if as_json:
        print_json(data)
    else:
        print_sources(lines)
        _report_design(res)
        _say(f"wrote {out_path / 'design.json'} and {len(written)} figures")
        if saved:
            _say(escape(saved))


def _save_p(r: Any, box: ModelRanges, kc: float, to_s: float, how: str) -> str:
    """``design --save``: the gain and C_OL into the lab, on the box's digest."""
    from ev3drive.lab.recording import record_p_design

    record_p_design(r.lab.root, box, kc=kc, to_s=to_s, set_by="design --save")
    return (f"saved in {r.lab.file}: Kc = {kc:.4g} ({how}), C_OL Km0 = {box.km0:.4g}, "
            f"Tm0 = {box.tm0_s:.4g} s, To = {to_s:g} s")


def _cert_line(c: Any) -> str:
    s = c.summary()
    return (f"Ts {1e3 * c.specs.ts_s:g} ms, delay {c.specs.delay_samples}: "
            + ("[green]passes[/]" if c.passed else "[red]fails[/]")
            + f" the box; smallest headroom "
            f"{headroom_text(c.min_headroom, c.worst.unstable, 3)} ({c.binding}, "
            f"{escape(c.worst.where)}); worst PM {_fmt(s['phase_margin_deg'], '.1f')} deg; "
            + "; ".join(f"{k} headroom {escape(c.headroom_text(k))}"
                        for k in ("ramp", "saturation", "stability"))
            + "; tracking peak/RMS "
            f"{_fmt(s['tracking_peak_deg'], '.3g')}/{_fmt(s['tracking_rms_deg'], '.3g')} deg, "
            f"push peak {_fmt(s['push_peak_deg'], '.3g')} deg settling "
            f"{_fmt(s['push_settle_s'], '.3g')} s, straight-run path error "
            f"{_fmt(s['path_error_mm'], '.3g')} mm")


def _lab_robot(resolution: Any) -> Any:
    """The lab's robot (its parameter file, its calibration) for a family's certificate (the
    push and the straight run), or None for the built-in one."""
    if resolution is None or resolution.robot.level == "default":
        return None
    from ev3drive.lab import resolve

    return resolve(lab=resolution.lab, config={}).config.robot


def _design_family(family: str, metric: str | None, box: ModelRanges, specs: Any,
                   out_path: Path, as_json: bool, min_headroom: float, evals: int, *,
                   region_grid: int | None = None, figures: bool = True,
                   resolution: Any = None, save: bool = False,
                   given: dict[str, float | None] | None = None) -> None:
    """``design --controller FAMILY [--optimise METRIC] [--region]``: rule or optimum,
    certified; with ``--region`` the feasible-region map around it."""
    from ev3drive.design.certify import certify_box
    from ev3drive.design.families import family_from_box
    from ev3drive.design.optimise import optimise_family

    delayed = dataclasses.replace(specs, delay_samples=specs.delay_samples + 1)
    robot = _lab_robot(resolution) if metric is None else None
    if metric is None:
        design = family_from_box(family, box, specs)
        chosen = {k: v for k, v in (given or {}).items() if v is not None}
        if chosen:  # the 2DOF family's gain and roll-off, as the user gave them
            design = design.with_params(**chosen)
        certs = (certify_box(design, box, specs, robot=robot),)
        extra = (certify_box(design, box, delayed, robot=robot),)
        data: dict[str, Any] = {"design": design.to_dict(), "optimise": None}
    else:
        opt = optimise_family(family, box, (specs,), metric=metric,
                              min_headroom=min_headroom, max_evals=evals)
        design, certs, extra = opt.design, opt.certificates, opt.delayed
        data = {"design": design.to_dict(), "optimise": opt.to_dict()}
    data |= {"command": "design", "controller": family,
             "certificate": certs[0].to_dict(), "one_more_delay": extra[0].summary(),
             "scope": "worst case over the (Km, Tm) box on the linear sampled-data model",
             "versions": versions()}
    how_text = "designed by the family's rule" + (
        " with " + ", ".join(f"{'Kc' if k == 'kc' else 'To'} = {v:g} as given"
                             for k, v in (given or {}).items() if v is not None)
        if any(v is not None for v in (given or {}).values()) else "")
    lines = [] if resolution is None else resolution.lines(controllers="none",
                                                           robot=robot is not None)
    lines.insert(2 if robot is not None else 1 if lines else 0,
                 f"controller: {design.family} ({how_text})"
                 if metric is None else f"controller: {design.family} (optimised here)")
    if resolution is not None:
        data["sources"] = resolution.to_dict() | {"lines": lines}
    reg = None
    if region_grid is not None:
        from ev3drive.design.region import feasible_region

        reg = feasible_region(design, box, specs, grid=region_grid)
        data["region"] = {"file": "region.json", "figure": "region.png" if figures else None,
                          "feasible_points": int(reg.feasible.sum()),
                          "points": int(reg.feasible.size),
                          "edges": {s: len(e) for s, e in reg.edges().items()},
                          "best": reg.to_dict()["best"]}
    data["figures"] = ["region.png"] if reg is not None and figures else []
    with staged_output(out_path, owner="design") as stage:
        write_json(stage / "design.json", data)
        if reg is not None:
            write_json(stage / "region.json", reg.to_dict() | {"versions": versions()})
            if figures:
                from ev3drive.plots.common import save_figure
                from ev3drive.plots.region import fig_feasible_region

                save_figure(fig_feasible_region(reg), stage / "region.png")
    saved = _save_family(resolution, box, design, data) if save else None
    if as_json:
        print_json(data)
        return
    print_sources(lines)
    r = box
    _say(f"[bold]Box[/] Km in \\[{r.km_min:g}, {r.km_max:g}] deg/(s %), Tm in "
         f"\\[{r.tm_min_s:g}, {r.tm_max_s:g}] s; nominal Km0={r.km0:g}, Tm0={r.tm0_s:g} s")
    label = getattr(design, "kind", design.family)
    how = how_text
    if metric is not None:
        o = data["optimise"]
        found = "feasible" if o["feasible"] else "no feasible point found"
        how = (f"optimised for the worst {metric} ({found} with {100 * min_headroom:g} % "
               f"headroom, {o['evaluations']} certificates; worst {metric} {o['value']:.4g})")
    _say(f"[bold]{escape(label)}[/]: {escape(design.describe())}; {escape(how)}")
    _say(escape(f"C(z) {design.difference_equation()}"))
    _say(_cert_line(certs[0]))
    _say("one more sample of delay: " + _cert_line(extra[0]))
    if reg is not None:
        _say(_region_lines(reg))
    _say(f"[dim]{escape(SCOPE_NOTE)}[/]")
    extra_files = (" and region.json" + (", region.png" if figures else "")
                   if reg is not None else "")
    _say(escape(f"wrote {out_path / 'design.json'}{extra_files}"))
    if saved:
        _say(escape(saved))


def _save_family(r: Any, box: ModelRanges, design: Any, data: dict[str, Any]) -> str:
    """``design --controller FAMILY --save``: the design.json into the lab (family.json) and
    its record in lab.toml."""
    from ev3drive.lab.state import record_choice

    write_json(r.lab.root / "family.json", data)  # written whole, then recorded
    record_choice(r.lab.root, {"family": {"file": "family.json", "name": design.family}},
                  set_by="design --save", model=box)
    return f"saved in {r.lab.file}: the {design.family} design ({r.lab.root / 'family.json'})"


def _region_lines(reg: Any) -> str:
    """The region's summary: size, best point, which spec closes each stretch of its edge."""
    bx, by, bh = reg.best()
    ok = reg.feasible
    edges = {s: len(e) for s, e in reg.edges().items() if e}
    where = ", ".join(f"{s} on {n} grid edges" for s, n in edges.items()) or (
        "no edge inside the grid")
    return escape(
        f"Feasible region over {reg.x_name} x {reg.y_name} ({reg.x.size} x {reg.y.size} grid, "
        f"{reg.x_name} {reg.x[0]:.4g}..{reg.x[-1]:.4g}, {reg.y_name} {reg.y[0]:.4g}.."
        f"{reg.y[-1]:.4g}): every spec holds over the box at {int(ok.sum())} of {ok.size} "
        f"points; the region ends at {where}; best grid point {reg.x_name} {bx:.4g}, "
        f"{reg.y_name} {by:.4g} with {100 * bh:.1f} % headroom (the design: "
        f"{reg.x_name} {reg.base_xy[0]:.4g}, {reg.y_name} {reg.base_xy[1]:.4g})")


class Which(StrEnum):
    """Which part of the handout's section 3 to derive."""

    open_loop = "open-loop"
    closed_loop = "closed-loop"


_WHICH = typer.Argument(..., help="open-loop (handout 3.1) or closed-loop (3.2).")


def _formula_lines(title: str, formulas: dict[str, dict[str, str]]) -> list[str]:
    lines = [f"[bold]{escape(title)}[/]"]
    for name, f in formulas.items():
        lines.append(escape(f"  {name} = {f['expr']}"))
        lines.append(f"    [dim]{escape('LaTeX: ' + f['latex'])}[/]")
    return lines


@app.command("analyze")
@handle_errors
def analyze_command(
    which: Which = _WHICH,
    ranges: Path | None = _RANGES,
    km_range: tuple[float, float] | None = _KM_RANGE,
    tm_range: tuple[float, float] | None = _TM_RANGE,
    km0: float | None = _KM0,
    tm0: float | None = _TM0,
    to: float | None = _TO,
    kc: float | None = _KC,
    ts: float | None = _TS,
    out: str | None = _OUT_ANALYSIS,
    as_json: bool = _JSON,
    figures: bool = _FIGS,
    lab: LabOpt = None,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Print the symbolic derivations (formulas, LaTeX) and write their figures."""
    r = _resolve(lab, ranges, km_range, tm_range, km0, tm0, to, kc, ts)
    out_path = _out(out, r, "analysis")
    # imported once the command line is checked: sympy's import is most of a refusal's cost
    from ev3drive.analysis.derivations import closed_loop_derivation, open_loop_derivation
    box = r.model.value
    to, ts = r.open_loop.value.to_s, r.conditions.value["ts_s"]
    fb = r.feedback.value
    kc_v = fb.kc if fb is not None and fb.form == "p" else None
    _check_common(kc_v, to, ts, 0)
    lines = r.lines(controllers="both")
    if kc_v is None:
        from ev3drive.design.proportional import feasible_kc_interval
        from ev3drive.model.params import FeedbackSpecs

        rec = feasible_kc_interval(box, FeedbackSpecs(ts_s=ts)).recommended_kc
        kc_v = rec if rec is not None else _LAB.kc
        lines[1] = (f"controller: Kc = {kc_v:.4g} (" + (
            "the recommended one: no Kc chosen" if rec is not None
            else "the lab script's: no Kc chosen and none is feasible") + ")")
    kc = kc_v
    # the report is printed after the files are in place, so a failed write prints no results
    if which is Which.open_loop:
        der = open_loop_derivation(box, to, ts, kc)
        out_lines = _formula_lines("Open-loop control (handout 3.1)", der.formulas)
        tustin = der.data["tustin"]
        out_lines.append(escape(f"C_OL Tustin num (z^-1) = {tustin['num_z']}, den = "
                            f"{tustin['den_z']}"))
        for c in der.figures["family"].cases:
            out_lines.append(f"  Km={c.km:g} Tm={c.tm_s:g}: y(inf) = Km/Km0 = "
                         f"{c.final_value:.4f}; simulated {c.simulated[-1]:.4f}, sampled "
                         f"{c.sampled[-1]:.4f}, |closed form - sim| <= {c.max_abs_diff:.1e}")
    else:
        der = closed_loop_derivation(box, to, ts, kc)
        out_lines = _formula_lines("Proportional feedback (handout 3.2)", der.formulas)
        nom = der.data["nominal"]
        out_lines.append(escape(f"ratio == S0 exactly: {der.data['ratio_equals_sensitivity']}"))
        m, md = nom["margins"], nom["margins_sampled"]
        out_lines.append(
            f"Kc={kc:g} on the nominal plant: PM {m['phase_margin_deg']:.2f} deg at "
            f"{m['gain_crossover_rad_s']:.3g} rad/s, GM inf (continuous) / "
            f"{md['gain_margin_db']:.2f} dB (sampled at {ts:g} s), bandwidth "
            f"{m['bandwidth_rad_s']:.3g} rad/s, ramp error {nom['ramp_error_deg']:.3g} deg")
        iv = der.data["interval"]
        out_lines.append(f"feasible Kc over the box (Ts={ts:g} s): "
                     + (f"({iv['kc_min']:.4g}, {iv['kc_max']:.4g})" if iv["feasible"]
                        else escape(str(iv["conflict"]))))
    figs = der.figures
    data: dict[str, Any] = {"command": f"analyze {which.value}", "versions": versions(),
                            **der.data, "sources": r.to_dict() | {"lines": lines}}
    with staged_output(out_path, owner="analyze") as stage:
        written = []
        if figures:
            from ev3drive.plots.design import write_analysis_figures

            written = [p.name for p in write_analysis_figures(which.value, stage, **figs)]
        data["figures"] = written
        write_json(stage / f"analyze_{which.value.replace('-', '_')}.json", data)
    if not as_json:
        print_sources(lines)
        for line in out_lines:
            _say(line)
        _say(escape(f"wrote {len(written)} figures and the JSON into {out_path}"))
    if as_json:
        print_json(data)
