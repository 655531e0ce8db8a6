"""``ev3drive calibrate --log FILE``: the detailed robot's motor fitted to a real log.

Writes ``calibrated.toml`` (a parameter file every command reads with ``--params``: the
preset's robot with the fitted motor and driver offset) and ``calibration.json`` (estimates,
95 % intervals, fit figures before and after, the pairs the data do not separate, what was
held and why); :mod:`ev3drive.ident.calibrate` has the method. In a lab the fit starts from
the lab's robot and the calibrated robot is recorded in ``lab.toml`` (``[calibration]``, with
the log's digest): every command in the lab then simulates it.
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
    LogFileOpt,
    PresetOpt,
    preset_name,
)
from ev3drive.io.output import check_out_dir, staged_output, versions, write_json

Opt = typer.Option


@app.command("calibrate")
@handle_errors
def calibrate_cmd(
    log: LogFileOpt,
    columns: LogColumnsOpt = None,
    command: LogCommandOpt = None,
    preset: PresetOpt = None,
    out: Annotated[str | None, Opt("--out", help="Folder for calibrated.toml and "
                   "calibration.json (checked before the fit). (default: LAB/calibrate in a "
                   "lab, else out/calibrate)")] = None,
    json_out: Annotated[bool, Opt("--json", help="Print calibration.json on stdout.")
                        ] = False,
    lab: LabOpt = None,
) -> None:
    """Fit the detailed robot's motor parameters to a real log, driving the simulator with the
    log's own commands and time stamps, and write them as a parameter file.

    Fits Ke, inertia, Coulomb and static friction, the driver's duty offset and the reverse
    gain as far as the log supports them (one command level: Ke and inertia only), with 95 %
    intervals and the fit figure before and after; exits 2 on bad input without writing.
    In a lab (--lab, or the current folder's) it starts from the lab's robot and records the
    calibrated robot in lab.toml."""
    from ev3drive.ident.calibrate import calibrate_log
    from ev3drive.ident.logs import read_log
    from ev3drive.lab import find_lab, resolve

    state = find_lab(lab)
    out_path = check_out_dir("--out", out if out is not None else (
        state.root / "calibrate" if state is not None else "out/calibrate"))
    cols = [c.strip() for c in columns.split(",")] if columns else None
    data = read_log(log, columns=cols, command=command)
    # the fit starts from the lab's robot without an earlier calibration, so that running it
    # again on the same log gives the same robot
    below = None if state is None else dataclasses.replace(
        state, data={k: v for k, v in state.data.items() if k != "calibration"})
    r = resolve(lab=below, config={"preset": preset_name(preset)})
    name = preset_name(preset) or _preset_of(below) or "lab"
    if data.angle_deg.shape[1] > 1:
        note(f"the log has {data.angle_deg.shape[1]} wheels: fitting the first "
             f"({data.wheels[0]}), both motors get its parameters")
    cal = calibrate_log(data, r.config.robot, preset=name)
    doc = {"kind": "ev3drive.calibrate", "versions": versions(), **cal.to_dict(),
           "files": ["calibrated.toml", "calibration.json"],
           "sources": {"robot": {"robot": r.robot.value, **r.robot.to_dict()}}}
    with staged_output(out_path, owner="calibrate") as stage:
        (stage / "calibrated.toml").write_text(cal.param_file(), encoding="utf-8")
        write_json(stage / "calibration.json", doc)
    if state is not None:
        note(record_calibration(state, out_path / "calibrated.toml", log, name,
                                cal.fit_after_pct))
    if json_out:
        print_json(doc)
        return
    print_sources(r.lines(model=False, controllers="none", conditions=False, robot=True))
    t = Table(title=f"calibrated on {escape(str(log))} (from preset {name})")
    for c in ("parameter", "preset", "fitted", "95 % interval", "at bound"):
        t.add_column(c)
    for p in cal.parameters:
        t.add_row(p.name, f"{p.start:.4g}", f"{p.value:.4g}",
                  f"[{p.ci95[0]:.4g}, {p.ci95[1]:.4g}]", "yes" if p.at_bound else "")
    out_console.print(t)
    out_console.print(f"fit figure {cal.fit_before_pct:.2f} % -> {cal.fit_after_pct:.2f} %; "
                      f"RMS {cal.rms_before_deg:.2f} -> {cal.rms_after_deg:.2f} deg",
                      soft_wrap=True)
    for a, b, c in cal.correlated:
        out_console.print(escape(f"not separated by these data: {a} and {b} (correlation "
                                 f"{c:+.3f})"), soft_wrap=True)
    for k, why in cal.held.items():
        out_console.print(escape(f"held: {k}: {why}"), soft_wrap=True)
    out_console.print(f"wrote {escape(str(out_path / 'calibrated.toml'))} (use it with "
                      "--params) and calibration.json", soft_wrap=True)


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


def record_calibration(state: Any, path: Path, log: Path, preset: str, fit_pct: float) -> str:
    """Record the calibrated robot ``path`` in the lab with the digest of the log it was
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
                              "logs": [str(Path(log).resolve())],
                              "log_digests": [file_digest(log)], "fit_pct": float(fit_pct),
                              "digest": digest, "set_by": "calibrate", "date": when}
        stages = dict(doc.get("stages") or {})
        stages["calibrate"] = {"digest": digest, "date": when}
        doc["stages"] = stages

    new = update_lab(state.root, change)
    return (f"recorded the calibrated robot in {state.file}: every command in the lab "
            "simulates it" + ("; the lab's model was identified on the robot before it: "
                              "identify again" if new.model_on_other_robot() else ""))
