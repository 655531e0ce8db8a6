"""The ``compare-designs`` command: the controller families side by side over one box.

For each family: its rule from the box, optimised for the worst case of ``--metric`` subject to
the three specs with ``--min-headroom`` under *both* timings (Ts = ``--ts`` without delay, and
Ts = 10 ms with one sample of delay: the same continuous controller, discretised at each); the
box certificate under each timing; and, unless ``--robots 0``, the nominal detailed robot and
``--robots`` sampled robots under each timing (:func:`ev3drive.validate.verify.verify`,
:func:`~ev3drive.validate.verify.verify_robustness`). The headline line names the designs
that beat the best Kc on margin and tracking while staying feasible at 10 ms with a delay, or
says that none does, with the numbers. Writes ``<out>/compare.json``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import typer
from rich.table import Table

from ev3drive.apps.cli.app import app, escape, handle_errors, note, out_console, print_json
from ev3drive.apps.cli.common import print_sources
from ev3drive.apps.cli.design_cmd import (  # the box options are the same as design's
    _KM0,
    _KM_RANGE,
    _RANGES,
    _TM0,
    _TM_RANGE,
    _TS,
    Metric,
    _fmt,
    _out,
    _resolve,
    _say,
)
from ev3drive.apps.cli.options import LabOpt, PresetOpt, number, preset_name, whole
from ev3drive.errors import ParameterError, check_positive
from ev3drive.io.output import staged_output, versions, write_json

_FAMILIES = typer.Option("p,lead,lag,pi,pid,2dof", "--families",
                         help="Comma-separated families to compare (p, lead, lag, pi, pid, "
                              "2dof).")
_METRIC = typer.Option(Metric.tracking_rms, "--metric", help="What each family is optimised "
                       "for: tracking_rms, push or margin.")
_ROBOTS = typer.Option(200, "--robots", parser=whole(0, 5000), help="Sampled detailed robots "
                       "per design and timing (0: skip the detailed robot).")
_MIN_HEADROOM = typer.Option(0.05, "--min-headroom", parser=number, help="Headroom every "
                             "spec must keep over the box under both timings (fraction).")
_EVALS = typer.Option(120, "--evals", parser=whole(1, 10000),
                      help="Certificates each family's search may compute.")
_OUT = typer.Option(None, "--out", help="Folder for compare.json (written "
                    "atomically; checked before the run). (default: LAB/compare in a lab, "
                    "else out/compare)")
_JSON = typer.Option(False, "--json", help="Print the results as JSON on stdout.")
#: The second timing every design must survive: the EV3's loop at 10 ms, one sample late.
SLOW_TS_S = 0.010


def _verify(design: Any, specs: Any, robots: int, preset: str | None = None,
            robot: Any = None) -> dict[str, Any]:
    from ev3drive.model.params import LabParams
    from ev3drive.model.presets import preset as named_robot
    from ev3drive.validate.population import robustness_population
    from ev3drive.validate.verify import verify_controller, verify_robustness

    robot = robot if robot is not None else named_robot(preset or "lab")
    # the lab's sampled robots are sample_robots' own; another preset's come from its
    # population (bench: the motor speed spread)
    pop = robustness_population(preset)

    lab = dataclasses.replace(LabParams(), ts_s=specs.ts_s,
                              sq_wave_freq_hz=specs.sq_wave_freq_hz,
                              thdot_ref_deg_s=specs.speed_deg_s)
    c = design.at_ts(specs.ts_s).controller()
    v = verify_controller("closed-loop", robot=robot, lab=lab, controller=c,
                          delay_samples=specs.delay_samples)
    out: dict[str, Any] = {"nominal_passed": v.passed,
                           "nominal": [ch.to_dict() for ch in v.checks]}
    if robots:
        r = verify_robustness("closed-loop", n_robots=robots, seed=0, robot=robot, lab=lab,
                              controller=c, delay_samples=specs.delay_samples,
                              population=pop)
        out |= {"robots": len(r.variants), "robots_failed": r.n_failed}
    return out


@app.command("compare-designs")
@handle_errors
def compare_command(
    ranges: Any = _RANGES,
    km_range: tuple[float, float] | None = _KM_RANGE,
    tm_range: tuple[float, float] | None = _TM_RANGE,
    km0: float | None = _KM0,
    tm0: float | None = _TM0,
    ts: float | None = _TS,
    families: str = _FAMILIES,
    metric: Metric = _METRIC,
    robots: int = _ROBOTS,
    preset: PresetOpt = None,
    min_headroom: float = _MIN_HEADROOM,
    evals: int = _EVALS,
    out: str | None = _OUT,
    as_json: bool = _JSON,
    lab: LabOpt = None,
) -> None:
    """Put the controller families side by side: certificates, detailed robots, headline."""
    from ev3drive.design.families import FAMILIES
    from ev3drive.design.optimise import optimise
    from ev3drive.model.params import FeedbackSpecs

    # the box, the conditions and the robot (the lab's, calibrated when calibrate ran)
    res = _resolve(lab, ranges, km_range, tm_range, km0, tm0, None, None, ts,
                   config={"preset": preset_name(preset)})
    out_path = _out(out, res, "compare")
    ts = res.conditions.value["ts_s"]
    check_positive("--ts", ts)
    names = [f.strip() for f in families.split(",") if f.strip()]
    bad = [f for f in names if f not in FAMILIES]
    if bad or not names:
        raise ParameterError("--families", families, f"must name some of {list(FAMILIES)}")
    if not 0.0 <= min_headroom < 1.0:
        raise ParameterError("--min-headroom", min_headroom, "must be a fraction in [0, 1)")
    box = res.model.value
    lines = res.lines(controllers="none", robot=True)
    robot = res.config.robot
    cond = res.conditions.value
    conds = tuple(FeedbackSpecs(speed_deg_s=cond["thdot_ref_deg_s"],
                                sq_wave_freq_hz=cond["sq_wave_freq_hz"], ts_s=t,
                                delay_samples=d) for t, d in ((ts, 0), (SLOW_TS_S, 1)))
    rows: list[dict[str, Any]] = []
    for name in names:
        if name == "p":
            # the yardstick: the best Kc (max-min headroom) at each timing on its own, not
            # one gain for both (that would hand P a handicap the others do not have)
            row = _best_kc(box, conds)
        else:
            note(f"optimising {name} ...")
            opt = optimise(name, box, conds, metric=metric.value, min_headroom=min_headroom,
                           max_evals=evals)
            row = {"family": getattr(opt.design, "kind", name), "optimum": opt.to_dict(),
                   "designs": [opt.design.at_ts(sp.ts_s) for sp in conds]}
        # the nominal robot always (two runs); the sampled ones only with --robots
        row["detailed"] = [_verify(d, sp, robots, preset_name(preset), robot)
                           for d, sp in zip(row.pop("designs"), conds, strict=True)]
        rows.append(row)
    data = {"command": "compare-designs", "metric": metric.value,
            "min_headroom": min_headroom,
            "ranges": {k: getattr(box, k) for k in
                       ("km0", "tm0_s", "km_min", "km_max", "tm_min_s", "tm_max_s")},
            "timings": [{"ts_s": c.ts_s, "delay_samples": c.delay_samples} for c in conds],
            "designs": rows, "headline": _headline(rows), "versions": versions(),
            "sources": res.to_dict() | {"lines": lines}}
    with staged_output(out_path, owner="compare-designs") as stage:
        write_json(stage / "compare.json", data)
    if as_json:
        print_json(data)
        return
    print_sources(lines)
    _table(rows, conds)
    _say(escape(data["headline"]))
    _say(f"wrote {out_path / 'compare.json'}")


def _best_kc(box: Any, conds: Any) -> dict[str, Any]:
    """The P row: :meth:`ProportionalDesign.from_box` (the recommendation) at each timing."""
    from ev3drive.design.certify import certify_box
    from ev3drive.design.families import ProportionalDesign

    designs = [ProportionalDesign.from_box(box, sp) for sp in conds]
    certs = [certify_box(d, box, sp) for d, sp in zip(designs, conds, strict=True)]
    later = [certify_box(d, box, dataclasses.replace(sp, delay_samples=sp.delay_samples + 1))
             for d, sp in zip(designs, conds, strict=True)]
    opt = {"metric": None, "design": designs[0].to_dict(),
           "designs_per_timing": [d.to_dict() for d in designs],
           "certificates": [{"ts_s": c.specs.ts_s, "delay_samples": c.specs.delay_samples,
                             **c.summary()} for c in certs],
           "one_more_delay": [{"ts_s": c.specs.ts_s, "delay_samples": c.specs.delay_samples,
                               **c.summary()} for c in later]}
    return {"family": "p", "optimum": opt, "designs": designs}


def _cell(c: dict[str, Any]) -> tuple[str, ...]:
    h = c["min_headroom"]
    return (("pass" if c["passed"] else "FAIL"),
            "unstable" if c.get("unstable") else
            (f"{100 * h:.1f} {c['binding'][:4]}" if h is not None else "-inf"),
            _fmt(c["phase_margin_deg"], ".1f"), _fmt(c["tracking_rms_deg"], ".3g"),
            _fmt(c["push_peak_deg"], ".3g"))


def _table(rows: list[dict[str, Any]], conds: Any) -> None:
    t = Table(title="Box certificate (worst case, linear) and detailed robot")
    for col in ("design", "Ts/d", "box", "head%", "PM", "RMS", "push", "+1d", "robot",
                "failed"):
        t.add_column(col, overflow="fold")
    for r in rows:
        o = r["optimum"]
        for i, c in enumerate(o["certificates"]):
            d = r["detailed"][i]
            extra = o["one_more_delay"][i]
            t.add_row(r["family"] if i == 0 else "",
                      f"{1e3 * c['ts_s']:g}/{c['delay_samples']}", *_cell(c),
                      "pass" if extra["passed"] else "FAIL",
                      "pass" if d["nominal_passed"] else "FAIL",
                      f"{d['robots_failed']}/{d['robots']}" if "robots" in d else "-")
    out_console.print(t)
    _say("[dim]head%: smallest normalised spec headroom over the box (binding spec); PM: "
         "worst phase margin, deg; RMS: worst triangle tracking RMS, deg; push: worst peak "
         "deviation after the largest SW5 push, deg; +1d: the box with one more sample of "
         "delay; robot: the nominal detailed robot; failed: sampled robots failing a spec[/]")
    for r in rows:
        o = r["optimum"]
        per = o.get("designs_per_timing")
        txt = ("; ".join(_params(d) for d in per) + " (the recommendation at each timing)"
               if per else _params(o["design"]))
        _say(escape(f"{r['family']}: {txt}"))


def _params(d: dict[str, Any]) -> str:
    return ", ".join(f"{k} {v:.4g}" for k, v in d["parameters"].items()
                     if k not in ("n_filter", "aw_beta", "km0", "tm0_s"))


def _headline(rows: list[dict[str, Any]]) -> str:
    """Which designs beat the best Kc on margin and tracking, feasible at both timings."""
    p = next((r for r in rows if r["family"] == "p"), None)
    if p is None:
        return "no P design in the comparison: nothing to measure the others against"
    pc = p["optimum"]["certificates"]
    ph, pt = pc[0]["min_headroom"], pc[0]["tracking_rms_deg"]
    wins = []
    for r in rows:
        if r is p:
            continue
        cs = r["optimum"]["certificates"]
        if (all(c["passed"] for c in cs) and cs[0]["min_headroom"] > ph
                and cs[0]["tracking_rms_deg"] < pt and cs[1]["min_headroom"] > 0):
            p1 = pc[1]["min_headroom"]
            robot = "; detailed robot: " + ", ".join(
                ("nominal pass" if d["nominal_passed"] else "nominal FAIL")
                + (f" {d['robots_failed']}/{d['robots']} failed" if "robots" in d else "")
                for d in r["detailed"])
            wins.append(f"{r['family']} (headroom {100 * cs[0]['min_headroom']:.1f} % vs "
                        f"{100 * ph:.1f} %, tracking RMS {cs[0]['tracking_rms_deg']:.2f} vs "
                        f"{pt:.2f} deg; at 10 ms with a delay headroom "
                        f"{100 * cs[1]['min_headroom']:.1f} % vs "
                        + ("no feasible Kc" if p1 is None or p1 < 0 else f"{100 * p1:.1f} %")
                        + robot + ")")
    if not wins:
        return (f"no design beats the best Kc (headroom {100 * ph:.1f} %, tracking RMS "
                f"{pt:.2f} deg) on margin and tracking while feasible at both timings")
    return "beats the best Kc on the box (linear certificate): " + "; ".join(wins)
