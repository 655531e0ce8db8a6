"""``ev3drive calibrate --log FILE [--log FILE ...]``: the detailed robot's motor fitted to
real logs of one motor.

Writes ``calibrated.toml`` (a parameter file every command reads with ``--params``: the
preset's robot with the fitted motor and driver offset), ``calibration.json`` (estimates,
95 % intervals and what they are conditional on, fit figures before and after per log, the
pairs the data do not separate, what was held and why, the leave-one-out predictions) and
``calibration.png`` (the fit figures per log, in-sample and left out);
:mod:`ev3drive.ident.calibrate` and :mod:`ev3drive.ident.crossval` have the method. In a lab
the fit starts from the lab's robot and the calibrated robot is recorded in ``lab.toml``
(``[calibration]``, with the logs' digests): every command in the lab then simulates it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ev3drive.apps.cli.app import app, escape, handle_errors, note, out_console, print_json
from ev3drive.apps.cli.common import print_sources
from ev3drive.apps.cli.options import (
    LabOpt,
    LogColumnsOpt,
    LogCommandOpt,
    MaxFileMbOpt,
    PresetOpt,
    number_list,
    preset_name,
)
from ev3drive.errors import ParameterError
from ev3drive.io.output import check_out_dir, staged_output, versions, write_json

Opt = typer.Option


@app.command("calibrate")
@handle_errors
def calibrate_cmd(
    logs: Annotated[list[Path], Opt("--log", help="A real EV3 log of the motor (as identify "
                    "--log reads it: time, command in %, encoder angle in deg); repeat it for "
                    "several logs of one motor, fitted jointly (each its own experiment, "
                    "each weighing the same).")],
    battery_v: Annotated[str | None, Opt("--battery-v", help="Battery open-circuit voltage "
                         "of the logs, V: one value for all, or a comma list with one per "
                         "--log in order. (default: the robot's)")] = None,
    cross_validate: Annotated[bool, Opt("--cross-validate/--no-cross-validate", help="With "
                              "several logs, refit leaving each out and replay it "
                              "(leave-one-out: one more fit per log).")] = True,
    columns: LogColumnsOpt = None,
    command: LogCommandOpt = None,
    preset: PresetOpt = None,
    out: Annotated[str | None, Opt("--out", help="Folder for calibrated.toml and "
                   "calibration.json (checked before the fit). (default: LAB/calibrate in a "
                   "lab, else out/calibrate)")] = None,
    json_out: Annotated[bool, Opt("--json", help="Print calibration.json on stdout.")
                        ] = False,
    lab: LabOpt = None,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Fit the detailed robot's motor parameters to one or several real logs of one motor,
    driving the simulator with each log's own commands and time stamps, and write them as a
    parameter file.

    Fits Ke, inertia, Coulomb and static friction, the driver's duty offset and the reverse
    gain as far as the logs support them (friction only with low-speed or reversal data: two
    command levels or more, or a reversal), with 95 % intervals conditional on the held
    parameters, and the angle fit before and after per log; with several logs, the
    leave-one-out prediction of each. Exits 2 on bad input without writing. In a lab (--lab,
    or the current folder's) it starts from the lab's robot and records the calibrated robot
    in lab.toml."""
    from ev3drive.ident.calibrate import GAMMA_MAX
    from ev3drive.ident.crossval import calibrate_and_cross_validate
    from ev3drive.ident.logs import read_log
    from ev3drive.lab import find_lab, resolve
    from ev3drive.lab.state import file_digest

    state = find_lab(lab)
    out_path = check_out_dir("--out", out if out is not None else (
        state.root / "calibrate" if state is not None else "out/calibrate"))
    cols = [c.strip() for c in columns.split(",")] if columns else None
    volts: list[float | None] = [None] * len(logs)
    if battery_v is not None:
        given = number_list("--battery-v", battery_v, "voltage") or []
        if len(given) not in (1, len(logs)):
            raise ParameterError("--battery-v", battery_v, f"give one value or one per --log "
                                 f"({len(logs)})")
        if any(v <= 0 for v in given):
            raise ParameterError("--battery-v", battery_v, "voltages must be > 0")
        volts = list(given) * len(logs) if len(given) == 1 else list(given)
    datas = [read_log(lg, columns=cols, command=command) for lg in logs]
    # the fit starts from the lab's robot without an earlier calibration, so that running it
    # again on the same log gives the same robot
    below = None if state is None else dataclasses.replace(
        state, data={k: v for k, v in state.data.items() if k != "calibration"})
    r = resolve(lab=below, config={"preset": preset_name(preset)})
    name = preset_name(preset) or _preset_of(below) or "lab"
    for lg, data in zip(logs, datas, strict=True):
        if data.angle_deg.shape[1] > 1:
            note(f"{lg} has {data.angle_deg.shape[1]} wheels: fitting the first "
                 f"({data.wheels[0]}), both motors get its parameters")
    if len(logs) > 1 and cross_validate:
        note(f"fitting {len(logs)} logs jointly, then {len(logs)} leave-one-out fits"
             + (f" and {len(logs)} single fits" if len(logs) >= 3 else ""))
    elif cross_validate and len(datas[0].parts) > 1:
        k = len(datas[0].parts)
        note(f"{logs[0]} holds {k} tests: {k} leave-one-part-out fits"
             + (f" and {k} single fits" if k >= 3 else ""))
    cv = calibrate_and_cross_validate(datas, r.config.robot, battery_v=volts, preset=name,
                                      cross_validate=cross_validate)
    cal = cv.calibration
    doc = {"kind": "ev3drive.calibrate", "versions": versions(), **cv.to_dict(),
           "files": ["calibrated.toml", "calibration.json", "calibration.png"],
           "log_files": [str(lg) for lg in logs],
           "log_digests": [file_digest(lg) for lg in logs],
           "sources": {"robot": {"robot": r.robot.value, **r.robot.to_dict()}}}
    from ev3drive.plots.common import save_figure
    from ev3drive.plots.ident import plot_cross_validation

    with staged_output(out_path, owner="calibrate") as stage:
        (stage / "calibrated.toml").write_text(cal.param_file(), encoding="utf-8")
        write_json(stage / "calibration.json", doc)
        save_figure(plot_cross_validation(cv), stage / "calibration", ("png",))
    if state is not None:
        note(record_calibration(state, out_path / "calibrated.toml", logs, name,
                                cal.fit_after_pct))
    if json_out:
        print_json(doc)
        return
    print_sources(r.lines(model=False, controllers="none", conditions=False, robot=True))
    shown = ", ".join(Path(lg).name for lg in logs)
    t = Table(title=f"calibrated on {escape(shown)} (from preset {name})")
    for c in ("parameter", "preset", "fitted", "95 % interval"):
        t.add_column(c)
    for p in cal.parameters:
        t.add_row(p.name, f"{p.start:.4g}", f"{p.value:.4g}", p.interval_text())
    out_console.print(t)
    out_console.print(escape("intervals " + cal.conditional_text()), soft_wrap=True)
    out_console.print(f"fit figure {cal.fit_before_pct:.2f} % -> {cal.fit_after_pct:.2f} %"
                      + (" (mean over the logs)" if len(logs) > 1 else "")
                      + f"; RMS {cal.rms_before_deg:.2f} -> {cal.rms_after_deg:.2f} deg",
                      soft_wrap=True)
    _print_replays(cv, logs)
    for a, b, c in cal.correlated:
        out_console.print(escape(f"not separated by these data: {a} and {b} (correlation "
                                 f"{c:+.3f})"), soft_wrap=True)
    if cal.unidentifiable:
        out_console.print(f"collinearity index of the fitted set {cal.collinearity_index:.3g}"
                          f" (at most {GAMMA_MAX:g}: the logs tell the fitted parameters "
                          "apart)", soft_wrap=True)
    for k, why in cal.held.items():
        out_console.print(escape(f"held: {k}: {why}"), soft_wrap=True)
    out_console.print(f"wrote {escape(str(out_path / 'calibrated.toml'))} (use it with "
                      "--params), calibration.json and calibration.png", soft_wrap=True)


def _print_replays(cv: Any, logs: list[Path]) -> None:
    """The table of each log's (or part's) angle and speed fit, in-sample and left out."""
    parts = cv.method == "leave-one-part-out"
    t = Table(title="replayed: fit figure of angle / speed, %")
    t.add_column("part" if parts else "log")
    if not parts:
        t.add_column("weight")  # relative: the mean is 1
    t.add_column("fitted on all")
    if cv.left_out:
        t.add_column("left out (predicted)")
    outs = {p.source: p for p in cv.left_out}
    mean_w = sum(lf.weight for lf in cv.calibration.logs) / len(cv.calibration.logs)
    weights = {lf.source: lf.weight / mean_w for lf in cv.calibration.logs}
    for i, p in enumerate(cv.in_sample):
        label = (p.source.rpartition(" part ")[2] if parts else
                 Path(logs[i]).name if i < len(logs) else p.source)
        row = [escape(label)] + ([] if parts else [f"{weights.get(p.source, 1.0):.2f}"])
        row.append(f"{p.angle_fit_pct:.2f} / {p.speed_fit_pct:.2f}")
        if cv.left_out:
            q = outs[p.source]
            row.append(f"{q.angle_fit_pct:.2f} / {q.speed_fit_pct:.2f}")
        t.add_row(*row)
    out_console.print(t)
    if parts:
        out_console.print("cross-validation part by part: each part of the log left out in "
                          "turn, the others fitted as the whole log is, the part replayed "
                          "from rest", soft_wrap=True)
    elif len(logs) > 1:
        out_console.print("weighting: each log's angle residual divided by the spread of its "
                          "measured angle (weight, relative to the mean), so every log weighs "
                          "the same whatever its length", soft_wrap=True)
    for line in cv.notes():
        out_console.print(escape(f"joint against single: {line}"), soft_wrap=True)
    for p in (*cv.left_out, *cv.single):
        if p.extrapolation:
            on = ", ".join(Path(f).name for f in p.fitted_on)
            out_console.print(escape(f"extrapolating: {Path(p.source).name} predicted from "
                                     f"{on} at {p.angle_fit_pct:.2f} %: {p.extrapolation}"),
                              soft_wrap=True)
    if cv.note:
        out_console.print(escape(f"cross-validation: {cv.note}"), soft_wrap=True)


def _preset_of(state: Any) -> str | None:
    """The named robot the lab's robot starts from (its ``[robot]`` preset, or its parameter
    file's ``robot.preset``)."""
    if state is None:
        return None
    t = state.table("robot")
    if t.get("preset"):
        return str(t["preset"])
    if t.get("source") == "file":
        from ev3drive.io.paramfile import load_param_file

        p = (load_param_file(state.path(t["params"])).data.get("robot") or {}).get("preset")
        return str(p) if p else None
    return None


def record_calibration(state: Any, path: Path, logs: list[Path], preset: str,
                       fit_pct: float) -> str:
    """Record the calibrated robot ``path`` in the lab with the digests of the logs it was
    fitted to; the one writer of the lab's ``[calibration]``."""
    from ev3drive.lab.state import file_digest, now_text, update_lab

    try:
        rel = str(path.resolve().relative_to(state.root.resolve()))
    except ValueError:
        rel = str(path.resolve())
    digest = file_digest(path)
    when = now_text()

    def change(doc: dict[str, Any]) -> None:
        doc["calibration"] = {"file": rel, "preset": preset,
                              "logs": [str(Path(lg).resolve()) for lg in logs],
                              "log_digests": [file_digest(lg) for lg in logs],
                              "fit_pct": float(fit_pct),
                              "digest": digest, "set_by": "calibrate", "date": when}
        stages = dict(doc.get("stages") or {})
        stages["calibrate"] = {"digest": digest, "date": when}
        doc["stages"] = stages

    new = update_lab(state.root, change)
    return (f"recorded the calibrated robot in {state.file}: every command in the lab "
            "simulates it" + ("; the lab's model was identified on the robot before it: "
                              "identify again" if new.model_on_other_robot() else ""))
