"""The ``compare-designs`` command: the controller families side by side over one box.

For each family: its rule from the box, optimised for the worst case of ``--metric`` subject to
the three specs with ``--min-headroom`` under *both* timings (Ts = ``--ts`` without delay, and
Ts = 10 ms with one sample of delay: the same continuous controller, discretised at each); the
box certificate under each timing; and, unless ``--robots 0``, the nominal detailed robot and
``--robots`` sampled robots under each timing. The headline line names the designs that beat
the best Kc on margin and tracking while staying feasible at 10 ms with a delay, or says that
none does, with the numbers. Writes ``<out>/compare.json``. The comparison and its verdict are
the library's (:func:`ev3drive.validate.comparison.compare_designs`, the rules in
:mod:`ev3drive.design.comparison`); this module parses the options and prints.
"""

from __future__ import annotations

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
from ev3drive.apps.cli.options import LabOpt, MaxFileMbOpt, PresetOpt, number, preset_name, whole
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
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Put the controller families side by side: certificates, detailed robots, headline."""
    from ev3drive.design.comparison import comparison_timings
    from ev3drive.design.families import FAMILIES
    from ev3drive.model.params import FeedbackSpecs
    from ev3drive.validate.comparison import compare_designs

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
    cond = res.conditions.value
    conds = comparison_timings(FeedbackSpecs(speed_deg_s=cond["thdot_ref_deg_s"],
                                             sq_wave_freq_hz=cond["sq_wave_freq_hz"], ts_s=ts))
    # the nominal robot always (two runs); the sampled ones only with --robots
    cmp = compare_designs(box, conds, names, metric=metric.value, min_headroom=min_headroom,
                          max_evals=evals, robots=robots, preset=preset_name(preset),
                          robot=res.config.robot, progress=note)
    data = {"command": "compare-designs", **cmp.to_dict(), "versions": versions(),
            "sources": res.to_dict() | {"lines": lines}}
    with staged_output(out_path, owner="compare-designs") as stage:
        write_json(stage / "compare.json", data)
    if as_json:
        print_json(data)
        return
    print_sources(lines)
    _table(data["designs"])
    _say(escape(cmp.headline))
    _say(f"wrote {out_path / 'compare.json'}")


def _cell(c: dict[str, Any]) -> tuple[str, ...]:
    h = c["min_headroom"]
    return (("pass" if c["passed"] else "FAIL"),
            "unstable" if c.get("unstable") else
            (f"{100 * h:.1f} {c['binding'][:4]}" if h is not None else "-inf"),
            _fmt(c["phase_margin_deg"], ".1f"), _fmt(c["tracking_rms_deg"], ".3g"),
            _fmt(c["push_peak_deg"], ".3g"))


def _table(rows: list[dict[str, Any]]) -> None:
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
