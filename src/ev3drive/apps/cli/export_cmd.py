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
    MaxFileMbOpt,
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


class Polarity(StrEnum):
    """A motor's direction."""

    normal = "normal"
    inversed = "inversed"


class MotorKind(StrEnum):
    """The motor type a program opens."""

    large = "large"
    medium = "medium"
    auto = "auto"


class RefKind(StrEnum):
    """The control loop's reference."""

    triangle = "triangle"
    triangle_hold = "triangle-hold"
    ramp = "ramp"


def _positive(option: str, value: float | None) -> float | None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ParameterError(option, value, "must be finite and > 0")
    return value


Opt = typer.Option


def design_and_run(config: Any, params: Path | None, *, reference: Any) -> dict[str, Any]:
    """The run settings of ``simulate --params`` a program carries (command limit, the
    synchronisation layer, the reference), or a refusal naming one it cannot carry (the
    file's key). The controller is the resolution's (:func:`ev3drive.lab.resolve`)."""
    f = config.robot.firmware
    if not f.integer_command:
        raise ParameterError("robot.firmware.integer_command", False, "the brick's duty is an "
                             "integer percent: a program cannot run without the rounding")
    if config.timing is not None and not config.timing.is_fixed:
        raise ParameterError("sim.timing", config.timing.describe(), "a program runs on the "
                             "brick's own clock: remove the timing from the parameter file")
    out: dict[str, Any] = {"command_limit_pct": f.command_limit_pct,
                           "sync_kp": config.sync_kp, "sync_ki": config.sync_ki}
    if config.reference is not None:
        left, right = config.references()
        if left != right:
            raise ParameterError("signals.reference_right", right.kind, "the programs run one "
                                 "reference on both wheels: give the same reference_left")
        if reference is not None:
            raise ParameterError("--reference", reference.value, f"{params} gives the "
                                 "reference (signals.reference_left): give one of the two")
        out["reference"] = left
    if config.test_signal is not None:
        raise ParameterError("signals.test_left", config.test_signals()[0].kind, "the "
                             "identification program runs the lab's square wave (--Vm, "
                             "--SqWaveFreq): remove the test signal from the parameter file")
    return out


def _triangle_hold_length(ts: float | None, freq: float | None, params: Path | None
                          ) -> float | None:
    """The length of verify's triangle run at the given Ts and SqWaveFreq (None: a parameter
    file's sim.duration_s, or the default when the file has none, stays as it is)."""
    if params is not None:
        return None
    from ev3drive.model.params import LabParams
    from ev3drive.validate.verify import triangle_run

    lab = LabParams()
    lab = LabParams(ts_s=ts if ts is not None else lab.ts_s,
                    sq_wave_freq_hz=freq if freq is not None else lab.sq_wave_freq_hz)
    return triangle_run(lab)[1]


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
    reference: Annotated[RefKind | None, Opt("--reference", help="Control loop reference: the "
                         "lab's triangle, triangle-hold (verify's run: two periods, then held "
                         "still; --duration defaults to its length, so `verify --log` judges "
                         "all three specs) or a ramp. (default: the parameter file's "
                         "reference, else triangle)")] = None,
    duration: Annotated[float | None, Opt("--duration", parser=number, help="Length of the "
                        "control run and of the identification test, s. (default: the "
                        "parameter file's sim.duration_s, else 10)")] = None,
    delay: Annotated[int | None, Opt("--delay", parser=whole(0, 1), help="Apply the command "
                     "one sample later (0 or 1), as the simulator's --delay. (default: the "
                     "parameter file's sim.delay_samples, else 0)")] = None,
    sync: Annotated[str | None, Opt("--sync", help="Wheel synchronisation layer, as simulate's "
                    "--sync: GAIN (kp, %/deg) or auto. (default: the parameter file's "
                    "sim.sync_kp / sim.sync_ki, else off)")] = None,
    left_polarity: Annotated[Polarity, Opt("--left-polarity", help="Direction of the left "
                             "motor (inversed: a motor mounted mirrored).")] = Polarity.normal,
    right_polarity: Annotated[Polarity, Opt("--right-polarity", help="Direction of the right "
                              "motor.")] = Polarity.normal,
    motor: Annotated[MotorKind, Opt("--motor", help="Motor type the programs open: large, "
                     "medium, or auto (any tacho motor).")] = MotorKind.large,
    wheel_diameter: Annotated[float | None, Opt("--wheel-diameter", parser=number, help="Wheel "
                              "diameter, mm, for the header's distance. (default: twice "
                              "robot.body.wheel_radius_m)")] = None,
    start_delay: Annotated[float, Opt("--start-delay", parser=number, help="Countdown before "
                           "the motors move, s.")] = 3.0,
    start_button: Annotated[bool, Opt("--start-button", help="Wait for a press of a brick "
                            "button before the countdown.")] = False,
    min_battery: Annotated[float, Opt("--min-battery", parser=number, help="Refuse to start "
                           "below this battery voltage, V (0: no check).")] = 6.5,
    abort_error: Annotated[float, Opt("--abort-error", parser=number, help="Abort when a "
                           "wheel's |error| stays above this, deg (0: off).")] = 90.0,
    abort_command: Annotated[float | None, Opt("--abort-command", parser=number, help="Abort "
                             "when a wheel's |command| stays at or above this, % (0: off). "
                             "(default: the command limit)")] = None,
    abort_after: Annotated[float, Opt("--abort-after", parser=number, help="How long a bound "
                           "may be exceeded before the abort, s.")] = 0.5,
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
    timing_check: Annotated[bool, Opt("--timing-check/--no-timing-check", help="Check the "
                            "controller under on-brick loop timing (verify's jitter with "
                            "gaps) and note a Ts or gain that passes when it fails.")] = True,
    max_file_mb: MaxFileMbOpt = None,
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
                   ("--ThDotRef", thdot_ref), ("--duration", duration),
                   ("--wheel-diameter", wheel_diameter)):
        _positive(opt, v)
    if num is not None and den is None:
        raise ParameterError("--num", num, "needs --den as well")
    if den is not None and num is None:
        raise ParameterError("--den", den, "needs --num as well")
    num_v = number_list("--num", num, "coefficient")
    den_v = number_list("--den", den, "coefficient")
    from ev3drive.lab import resolve

    left_port, right_port = left_port.upper(), right_port.upper()
    if reference is RefKind.triangle_hold and duration is None:
        duration = _triangle_hold_length(ts_v, freq_v, params)
    # the one resolution: the controller from an option, --params ([controllers], [lab]),
    # --design, the lab or the default; a family design's Ts is the default Ts
    r = resolve(None if controller is None else controller.value, kc=kc, num=num_v,
                den=den_v, km0=km0, tm0_s=tm0, to_s=to,
                conditions={"ts_s": ts_v, "vm_pct": vm, "sq_wave_freq_hz": freq_v,
                            "thdot_ref_deg_s": thdot_ref},
                params=params, design=design, lab=lab, use_cwd_lab=True,
                config={"sim": {"duration_s": duration, "delay_samples": delay}},
                allow_implausible=allow_implausible, uses="controller")
    for n in r.notes:
        note(n)
    config = r.config
    if reference is RefKind.triangle_hold:
        from ev3drive.specs.judge import HOLD_S
        from ev3drive.validate.verify import triangle_run

        need = triangle_run(config.lab)[1]
        if config.duration_s < need - 1e-9:
            note(f"the run of {config.duration_s:g} s ends before the hold of triangle-hold has "
                 f"lasted its {HOLD_S:g} s: `verify --log` cannot judge spec 1 (give --duration "
                 f"{need:g})")
    carried = design_and_run(config, params, reference=reference)
    if sync is not None:
        from ev3drive.validate.straight import sync_gain

        kp, _ = sync_gain(sync, config.replace(mode="closed-loop"))
        carried["sync_kp"], carried["sync_ki"] = kp, 0.0
    ref = carried.pop("reference", None)
    c = r.controller.value
    spec = build_spec(controller=r.kind, kc=c.kc if c.form == "p" else None,
                      num=list(c.num) if c.form == "tf" and not c.ff_num else None,
                      den=list(c.den) if c.form == "tf" and not c.ff_num else None,
                      lab=config.lab, reference=ref if ref is not None
                      else (reference or RefKind.triangle).value,
                      family=c.family if c.form == "family" else (
                          _tf_family(c, config.lab.ts_s) if c.form == "tf" and c.ff_num
                          else None),
                      left_port=left_port, right_port=right_port,
                      duration_s=config.duration_s, ident_duration_s=config.duration_s,
                      delay_samples=config.delay_samples,
                      left_polarity=left_polarity.value, right_polarity=right_polarity.value,
                      motor=motor.value, wheel_diameter_mm=wheel_diameter if wheel_diameter
                      is not None else 2000.0 * config.robot.body.wheel_radius_m,
                      start_delay_s=start_delay, start_button=start_button,
                      min_battery_v=min_battery, abort_error_deg=abort_error,
                      abort_command_pct=abort_command, abort_after_s=abort_after, **carried)
    if timing_check and spec.controller.input in ("error", "reference"):
        from ev3drive.export.timing_check import on_brick_check

        chk = on_brick_check(spec, config.robot)
        if not chk.passed:
            note(chk.text())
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
