"""``ev3drive export``: programs for the real EV3 (identification test and control loop)."""

from __future__ import annotations

import math
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from ev3drive.apps.cli.app import app, handle_errors, note, out_console, print_json
from ev3drive.apps.cli.common import print_sources
from ev3drive.apps.cli.options import (
    DenOpt,
    KcOpt,
    Km0Opt,
    LabOpt,
    NumOpt,
    Tm0Opt,
    ToOpt,
    allow_implausible_opt,
    number,
    number_list,
    thdot_ref_opt,
    whole,
)
from ev3drive.errors import ParameterError
from ev3drive.io.output import check_out_dir


class Target(StrEnum):
    """What runs on the brick."""

    pybricks = "pybricks"
    ev3dev = "ev3dev"
    c = "c"


class Kind(StrEnum):
    """Where the controller sits."""

    open_loop = "open-loop"
    closed_loop = "closed-loop"


class RefKind(StrEnum):
    """The control loop's reference."""

    triangle = "triangle"
    ramp = "ramp"


def _positive(option: str, value: float | None) -> float | None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ParameterError(option, value, "must be finite and > 0")
    return value


Opt = typer.Option


@app.command("export")
@handle_errors
def export_cmd(
    target: Annotated[Target, Opt("--target", help="pybricks (Pybricks MicroPython), ev3dev "
                      "(ev3dev2 Python) or c (C over ev3dev's sysfs tacho-motor interface).")],
    controller: Annotated[Kind | None, Opt("--controller", help="closed-loop (on the angle "
                          "error) or open-loop (C_OL on the reference). (default: the kind of "
                          "the --params file's [controllers] section, else closed-loop)")
                          ] = None,
    kc: KcOpt = None,
    num: NumOpt = None,
    den: DenOpt = None,
    km0: Km0Opt = None,
    tm0: Tm0Opt = None,
    to: ToOpt = None,
    ts: Annotated[float | None, Opt("--ts", "--Ts", parser=number, help="Sample period Ts, s. "
                  "(default 0.005)")] = None,
    vm: Annotated[float | None, Opt("--vm", "--Vm", parser=number, help="Identification test "
                  "voltage, %. (default 30)")] = None,
    freq: Annotated[float | None, Opt("--freq", "--SqWaveFreq", parser=number, help="Square "
                    "wave / triangle frequency, Hz (1/6 accepted). (default 1/6)")] = None,
    thdot_ref: Annotated[float | None, thdot_ref_opt("Reference speed (triangle) or ramp slope, "
                         "deg/s. (default 210)")] = None,
    reference: Annotated[RefKind, Opt("--reference", help="Control loop reference: the lab's "
                         "triangle or a ramp.")] = RefKind.triangle,
    duration: Annotated[float, Opt("--duration", parser=number, help="Length of the control "
                        "run and of the identification test, s.")] = 10.0,
    delay: Annotated[int, Opt("--delay", parser=whole(0, 1), help="Apply the command one "
                     "sample later (0 or 1), as the simulator's --delay.")] = 0,
    left_port: Annotated[str, Opt("--left-port", help="Output port of the left motor.")] = "B",
    right_port: Annotated[str, Opt("--right-port", help="Output port of the right motor.")
                          ] = "C",
    params: Annotated[Path | None, Opt("--params", help="Parameter file (TOML, sidecar JSON "
                      "or Robot_model_param.m).")] = None,
    design: Annotated[Path | None, Opt("--design", help="design.json of `ev3drive design` "
                      "(its Kc) or of `ev3drive design --controller FAMILY` (lead, lag, pi, "
                      "pid, 2dof): exports its coefficients exactly, with the 2DOF "
                      "feedforward and the anti-windup; Ts defaults to the design's.")] = None,
    lab: LabOpt = None,
    out: Annotated[str | None, Opt("--out", help="Folder to write the programs into (checked "
                   "before anything is built). (default out/export-TARGET)")] = None,
    allow_implausible: Annotated[bool, allow_implausible_opt()] = False,
    json_out: Annotated[bool, Opt("--json", help="Print the manifest (provenance, files) as "
                        "JSON on stdout.")] = False,
) -> None:
    """Write a self-contained program set for the brick: ident_test (square wave, logs a CSV
    that `identify --log` reads) and control_loop (the controller at Ts with the simulator's
    int8 rounding and +/-100 saturation, loop-time measurement and a full log).

    Prints a summary line, then the files written (one per line); exits 2 on bad input without
    writing anything."""
    import json

    from ev3drive.export import MANIFEST, build_spec, write_programs

    out_dir = check_out_dir("--out", out if out is not None
                            else Path("out") / f"export-{target.value}")
    ts_v = _positive("--Ts", ts)
    freq_v = _positive("--SqWaveFreq", freq)
    for opt, v in (("--kc", kc), ("--Km0", km0), ("--Tm0", tm0), ("--To", to), ("--Vm", vm),
                   ("--ThDotRef", thdot_ref), ("--duration", duration)):
        _positive(opt, v)
    if num is not None and den is None:
        raise ParameterError("--num", num, "needs --den as well")
    if den is not None and num is None:
        raise ParameterError("--den", den, "needs --num as well")
    num_v = number_list("--num", num, "coefficient")
    den_v = number_list("--den", den, "coefficient")
    from ev3drive.lab import resolve

    left_port, right_port = left_port.upper(), right_port.upper()
    # the one resolution: the controller from an option, --params ([controllers], [lab]),
    # --design, the lab or the default; a family design's Ts is the default Ts
    r = resolve(None if controller is None else controller.value, kc=kc, num=num_v,
                den=den_v, km0=km0, tm0_s=tm0, to_s=to,
                conditions={"ts_s": ts_v, "vm_pct": vm, "sq_wave_freq_hz": freq_v,
                            "thdot_ref_deg_s": thdot_ref},
                params=params, design=design, lab=lab, use_cwd_lab=True, config={},
                allow_implausible=allow_implausible)
    for n in r.notes:
        note(n)
    c = r.controller.value
    spec = build_spec(controller=r.kind, kc=c.kc if c.form == "p" else None,
                      num=list(c.num) if c.form == "tf" and not c.ff_num else None,
                      den=list(c.den) if c.form == "tf" and not c.ff_num else None,
                      lab=r.config.lab, reference=reference.value,
                      family=c.family if c.form == "family" else (
                          _tf_family(c, r.config.lab.ts_s) if c.form == "tf" and c.ff_num
                          else None),
                      left_port=left_port, right_port=right_port, duration_s=duration,
                      ident_duration_s=duration, delay_samples=delay)
    paths = write_programs(spec, target.value, out_dir)
    if json_out:
        manifest = json.loads((out_dir / MANIFEST).read_text())
        print_json({**manifest, "out": str(out_dir), "paths": [str(p) for p in paths],
                    "sources": r.to_dict()})
    else:
        print_sources(r.lines())
        # the summary names what was built; then the paths, one a line, for scripts
        # (`ev3drive export ... | tail -n +2`)
        out_console.print(f"{target.value}: {spec.design['name']}; {len(paths)} files in "
                          f"{out_dir}", markup=False, highlight=False, soft_wrap=True)
        for p in paths:
            typer.echo(str(p))


def _tf_family(c: Any, ts_s: float) -> dict[str, Any]:
    """A [controllers] section with a feedforward (a 2DOF run's sidecar) as the family record
    ``build_spec`` exports exactly."""
    return {"family": "2dof", "num_z": list(c.num), "den_z": list(c.den),
            "ff_num_z": list(c.ff_num), "aw_beta": c.aw_beta, "ts_s": ts_s,
            "method": "as given in the parameter file"}
