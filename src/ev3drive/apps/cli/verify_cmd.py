"""``ev3drive verify``: a controller on the detailed robot against the three specs."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ev3drive.apps.cli.app import app, err_console, handle_errors, out_console, print_json
from ev3drive.apps.cli.common import build_config, parse_number
from ev3drive.errors import ParameterError
from ev3drive.io.output import staged_output, versions, write_json
from ev3drive.specs.judge import SCOPE_NOTE


class Kind(StrEnum):
    """Where the controller sits."""

    open_loop = "open-loop"
    closed_loop = "closed-loop"


def _coeffs(name: str, text: str | None) -> list[float] | None:
    if text is None:
        return None
    parts = [p for p in text.replace(",", " ").split() if p]
    if not parts:
        raise ParameterError(name, text, "needs at least one coefficient")
    return [parse_number(name, p) for p in parts]


Opt = typer.Option


@app.command("verify")
@handle_errors
def verify_cmd(
    controller: Annotated[Kind, Opt("--controller", help="open-loop (on the reference) or "
                          "closed-loop (on the angle error).")] = Kind.closed_loop,
    kc: Annotated[float | None, Opt("--kc", "--Kc", help="Proportional gain Kc, %/deg "
                  "(closed-loop). [default: the lab's 4]")] = None,
    num: Annotated[str | None, Opt("--num", help="Discrete controller numerator in powers of "
                   "z^-1, e.g. '27.7 -54.0 26.3' (with --den).")] = None,
    den: Annotated[str | None, Opt("--den", help="Discrete controller denominator in powers of "
                   "z^-1, den[0] != 0.")] = None,
    km0: Annotated[float | None, Opt("--km0", "--Km0", help="Km0 of C_OL, deg/(s %).")] = None,
    tm0: Annotated[float | None, Opt("--tm0", "--Tm0", help="Tm0 of C_OL, s.")] = None,
    to: Annotated[float | None, Opt("--to", "--To", help="To of C_OL, s.")] = None,
    ts: Annotated[str | None, Opt("--ts", "--Ts", help="Sample period Ts, s.")] = None,
    delay: Annotated[int, Opt("--delay", help="Computation delay, samples (0 or 1).")] = 0,
    disturbance: Annotated[bool, Opt("--disturbance", help="Check with the wheel pushes on "
                           "(SW5).")] = False,
    robots: Annotated[int, Opt("--robots", help="Also check N random robots (plus 7 "
                      "structured variations: battery, mass, motor spread).")] = 0,
    seed: Annotated[int, Opt("--seed", help="Seed of the random robots.")] = 0,
    params: Annotated[Path | None, Opt("--params", help="Parameter file (TOML, sidecar JSON "
                      "or Robot_model_param.m).")] = None,
    out: Annotated[Path | None, Opt("--out", help="Write verify.json and the runs' CSV here.")
                   ] = None,
    json_out: Annotated[bool, Opt("--json", help="Print the results as JSON on stdout.")
                        ] = False,
) -> None:
    """Run a controller on the detailed nonlinear robot and check: stable (bounded error),
    ramp error < 5 % of ThDotRef x 1 s, no saturation on the 210 deg/s, 1/6 Hz triangle.

    Prints a pass/fail table per wheel with the measured value and the margin; exits 1 when a
    spec fails (2 on bad input)."""
    from ev3drive.validate.verify import make_controller, verify, verify_robustness

    config, _ = build_config(params, lab={"km0": km0, "tm0_s": tm0, "to_s": to,
                                           "ts_s": parse_number("--ts", ts)})
    lab = config.lab
    ctrl = make_controller(controller.value, lab, kc=kc, num=_coeffs("--num", num),
                           den=_coeffs("--den", den))
    res = verify(controller.value, robot=config.robot, lab=lab, controller=ctrl,
                 delay_samples=delay, disturbance=disturbance)
    doc = {"kind": "ev3drive.verify", "versions": versions(), **res.to_dict()}
    rob = None
    if robots > 0:
        with err_console.status(f"checking {robots + 7} robots"):
            rob = verify_robustness(controller.value, n_robots=robots, seed=seed,
                                    robot=config.robot, lab=lab, controller=ctrl,
                                    delay_samples=delay, disturbance=disturbance)
        doc["robustness"] = rob.to_dict()
    passed = res.passed and (rob is None or rob.passed)
    doc["passed"] = passed
    if out is not None:
        with staged_output(out) as stage:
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
            t.add_row(c.spec, c.wheel, f"{c.measured:.2f} {c.unit}", f"{c.limit:.4g} {c.unit}",
                      f"{c.margin:+.2f}", "[green]PASS[/]" if c.passed else "[red]FAIL[/]",
                      c.detail)
        out_console.print(t)
        err_console.print("[bold]Scope:[/] the detailed robot(s) simulated here, not a worst "
                          f"case over a model box. [dim]{SCOPE_NOTE}[/]")
        if rob is not None:
            out_console.print(f"{len(rob.variants)} robots: {rob.n_failed} failed")
            for spec, (c, v) in rob.worst().items():
                out_console.print(f"  worst {spec}: {c.measured:.2f} {c.unit} (limit "
                                  f"{c.limit:.4g}) on {v.label}, {c.wheel} wheel")
    if not passed:
        raise typer.Exit(code=1)
