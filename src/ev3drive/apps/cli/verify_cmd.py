"""``ev3drive verify``: a controller on the detailed robot against the three specs."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ev3drive.apps.cli.app import app, escape, handle_errors, out_console, print_json, status
from ev3drive.apps.cli.common import build_config
from ev3drive.apps.cli.options import (
    MAX_ROBOTS,
    allow_implausible_opt,
    number,
    number_list,
    whole,
)
from ev3drive.io.output import check_out_dir, staged_output, versions, write_json
from ev3drive.specs.judge import SCOPE_NOTE


class Kind(StrEnum):
    """Where the controller sits."""

    open_loop = "open-loop"
    closed_loop = "closed-loop"


Opt = typer.Option


@app.command("verify")
@handle_errors
def verify_cmd(
    controller: Annotated[Kind, Opt("--controller", help="open-loop (on the reference) or "
                          "closed-loop (on the angle error).")] = Kind.closed_loop,
    kc: Annotated[float | None, Opt("--kc", "--Kc", parser=number, help="Proportional gain "
                  "Kc, %/deg (closed-loop). (default: the lab's 4)")] = None,
    num: Annotated[str | None, Opt("--num", help="Discrete controller numerator in powers of "
                   "z^-1, e.g. '27.7 -54.0 26.3' (with --den).")] = None,
    den: Annotated[str | None, Opt("--den", help="Discrete controller denominator in powers of "
                   "z^-1, den[0] != 0.")] = None,
    km0: Annotated[float | None, Opt("--km0", "--Km0", parser=number,
                   help="Km0 of C_OL, deg/(s %).")] = None,
    tm0: Annotated[float | None, Opt("--tm0", "--Tm0", parser=number, help="Tm0 of C_OL, s.")
                   ] = None,
    to: Annotated[float | None, Opt("--to", "--To", parser=number, help="To of C_OL, s.")
                  ] = None,
    ts: Annotated[float | None, Opt("--ts", "--Ts", parser=number, help="Sample period Ts, s.")
                  ] = None,
    delay: Annotated[int, Opt("--delay", parser=whole(0, 1), help="Computation delay, samples "
                     "(0 or 1).")] = 0,
    disturbance: Annotated[bool, Opt("--disturbance", help="Check with the wheel pushes on "
                           "(SW5).")] = False,
    robots: Annotated[int, Opt("--robots", parser=whole(0, MAX_ROBOTS), help="Also check N "
                      "random robots (plus 7 structured variations: battery, mass, motor "
                      f"spread), 0 to {MAX_ROBOTS}.")] = 0,
    seed: Annotated[int, Opt("--seed", parser=whole(0), help="Seed of the random robots "
                    "(>= 0).")] = 0,
    timing: Annotated[str, Opt("--timing", help="When the controller runs: 'fixed' (every Ts), "
                      "'jitter:MEAN,SD,GAP_PROB,GAP_MS' (loop intervals in ms, normal, with gaps "
                      "of GAP_MS at probability GAP_PROB; seeded by --seed) or 'replay:LOG' (the "
                      "sample times of a real log).")] = "fixed",
    params: Annotated[Path | None, Opt("--params", help="Parameter file (TOML, sidecar JSON "
                      "or Robot_model_param.m).")] = None,
    out: Annotated[str | None, Opt("--out", help="Write verify.json and the runs' CSV here "
                   "(checked before the runs).")] = None,
    allow_implausible: Annotated[bool, allow_implausible_opt()] = False,
    json_out: Annotated[bool, Opt("--json", help="Print the results as JSON on stdout.")
                        ] = False,
) -> None:
    """Run a controller on the detailed nonlinear robot and check: stable (bounded error),
    ramp error < 5 % of ThDotRef x 1 s, no saturation on the 210 deg/s, 1/6 Hz triangle.

    Prints a pass/fail table per wheel with the measured value and the margin; exits 1 when a
    spec fails (2 on bad input)."""
    from ev3drive.validate.verify import make_controller, verify, verify_robustness

    out_path = check_out_dir("--out", out) if out is not None else None
    config, _ = build_config(params, lab={"km0": km0, "tm0_s": tm0, "to_s": to, "ts_s": ts},
                             allow_implausible=allow_implausible)
    lab = config.lab
    ctrl = make_controller(controller.value, lab, kc=kc,
                           num=number_list("--num", num, "coefficient"),
                           den=number_list("--den", den, "coefficient"))
    sched = _timing(timing, seed)
    res = verify(controller.value, robot=config.robot, lab=lab, controller=ctrl,
                 delay_samples=delay, disturbance=disturbance, timing=sched)
    doc = {"kind": "ev3drive.verify", "versions": versions(), **res.to_dict(),
           "timing": _timing_summary(sched, res.triangle.time_s)}
    rob = None
    if robots > 0:
        with status(f"checking {robots + 7} robots"):
            rob = verify_robustness(controller.value, n_robots=robots, seed=seed,
                                    robot=config.robot, lab=lab, controller=ctrl,
                                    delay_samples=delay, disturbance=disturbance,
                                    timing=sched)
        doc["robustness"] = rob.to_dict()
    passed = res.passed and (rob is None or rob.passed)
    doc["passed"] = passed
    if out_path is not None:
        with staged_output(out_path) as stage:
            res.triangle.write_csv(stage / "verify_triangle.csv")
            res.ramp.write_csv(stage / "verify_ramp.csv")
            write_json(stage / "verify.json", doc)
    if json_out:
        print_json(doc)
    else:
        t = Table(title=f"{controller.value} on the detailed robot")
        for c in ("spec", "wheel", "measured", "limit", "margin", "result", "detail"):
            t.add_column(c)
        for c in res.checks:
            t.add_row(escape(c.spec), c.wheel, f"{c.measured:.2f} {c.unit}",
                      f"{c.limit:.4g} {c.unit}", f"{c.margin:+.2f}",
                      "[green]PASS[/]" if c.passed else "[red]FAIL[/]", escape(c.detail))
        out_console.print(t)
        out_console.print(f"timing: {escape(doc['timing']['text'])}", soft_wrap=True)
        out_console.print("[bold]Scope:[/] the detailed robot(s) simulated here, not a worst "
                          f"case over a model box. [dim]{escape(SCOPE_NOTE)}[/]", soft_wrap=True)
        if rob is not None:
            out_console.print(f"{len(rob.variants)} robots: {rob.n_failed} failed")
            for spec, (c, v) in rob.worst().items():
                out_console.print(escape(f"  worst {spec}: {c.measured:.2f} {c.unit} (limit "
                                         f"{c.limit:.4g}) on {v.label}, {c.wheel} wheel"),
                                  soft_wrap=True)
    if not passed:
        raise typer.Exit(code=1)


def _timing(text: str, seed: int) -> Any:
    """``--timing`` as a :class:`~ev3drive.sim.timing.Timing` (a replay reads the log's time
    stamps with the identification reader, so any log ``identify --log`` reads will do)."""
    from ev3drive.sim.timing import parse_timing

    def read_times(path: str) -> Any:
        from ev3drive.ident.logs import read_log

        return read_log(path).time_s

    return parse_timing(text, seed=seed, read_times=read_times)


def _timing_summary(sched: Any, t: Any) -> dict[str, Any]:
    """The schedule the triangle run used: its description and interval statistics."""
    import numpy as np

    dt = np.diff(np.asarray(t)) * 1e3
    text = (f"{sched.describe()}: {dt.size} intervals, median {np.median(dt):.2f} ms, "
            f"max {dt.max():.1f} ms")
    return {**sched.to_dict(), "text": text, "n_intervals": int(dt.size),
            "median_interval_ms": float(np.median(dt)), "max_interval_ms": float(dt.max())}
