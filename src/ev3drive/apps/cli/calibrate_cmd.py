"""``ev3drive calibrate --log FILE``: the detailed robot's motor fitted to a real log.

Writes ``calibrated.toml`` (a parameter file every command reads with ``--params``: the
preset's robot with the fitted motor and driver offset) and ``calibration.json`` (estimates,
95 % intervals, fit figures before and after, the pairs the data do not separate, what was
held and why); :mod:`ev3drive.ident.calibrate` has the method.
"""

from __future__ import annotations

from typing import Annotated

import typer
from rich.table import Table

from ev3drive.apps.cli.app import app, escape, handle_errors, note, out_console, print_json
from ev3drive.apps.cli.options import (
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
    out: Annotated[str, Opt("--out", help="Folder for calibrated.toml and calibration.json "
                   "(checked before the fit).")] = "out/calibrate",
    json_out: Annotated[bool, Opt("--json", help="Print calibration.json on stdout.")
                        ] = False,
) -> None:
    """Fit the detailed robot's motor parameters to a real log, driving the simulator with the
    log's own commands and time stamps, and write them as a parameter file.

    Fits Ke, inertia, Coulomb and static friction, the driver's duty offset and the reverse
    gain as far as the log supports them (one command level: Ke and inertia only), with 95 %
    intervals and the fit figure before and after; exits 2 on bad input without writing."""
    from ev3drive.ident.calibrate import calibrate_log
    from ev3drive.ident.logs import read_log
    from ev3drive.model.presets import preset as named_robot

    out_path = check_out_dir("--out", out)
    cols = [c.strip() for c in columns.split(",")] if columns else None
    data = read_log(log, columns=cols, command=command)
    name = preset_name(preset) or "lab"
    if data.angle_deg.shape[1] > 1:
        note(f"the log has {data.angle_deg.shape[1]} wheels: fitting the first "
             f"({data.wheels[0]}), both motors get its parameters")
    cal = calibrate_log(data, named_robot(name), preset=name)
    doc = {"kind": "ev3drive.calibrate", "versions": versions(), **cal.to_dict(),
           "files": ["calibrated.toml", "calibration.json"]}
    with staged_output(out_path, owner="calibrate") as stage:
        (stage / "calibrated.toml").write_text(cal.param_file(), encoding="utf-8")
        write_json(stage / "calibration.json", doc)
    if json_out:
        print_json(doc)
        return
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
