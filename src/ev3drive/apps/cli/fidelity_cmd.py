"""``ev3drive fidelity --log FILE``: how closely the detailed robot reproduces a real log.

Replays the log's commands between its own time stamps on the lifted robot of ``--preset`` (or
of a ``--params`` file, such as ``calibrate``'s ``calibrated.toml``) and reports MATLAB
``compare``'s fit figure of the angle and of the speed, per segment, with what the residual
says the model misses; :mod:`ev3drive.ident.fidelity` has the method.
"""

from __future__ import annotations

import math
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
    MaxFileMbOpt,
    PresetOpt,
    number,
    preset_name,
)
from ev3drive.errors import ParameterError
from ev3drive.io.output import check_out_dir, staged_output, versions, write_json

Opt = typer.Option


@app.command("fidelity")
@handle_errors
def fidelity_cmd(
    log: LogFileOpt,
    columns: LogColumnsOpt = None,
    command: LogCommandOpt = None,
    preset: PresetOpt = None,
    params: Annotated[Path | None, Opt("--params", help="Parameter file of the robot to judge "
                      "(TOML, JSON or .m; e.g. calibrate's calibrated.toml).")] = None,
    wheel: Annotated[int, Opt("--wheel", help="Angle column of the log to compare (0 = the "
                     "first).")] = 0,
    window: Annotated[float | None, Opt("--window", parser=number, help="Cut the log into "
                      "windows of this many seconds for the segment table, instead of "
                      "constant-command levels or half-cycles of the command.")] = None,
    min_fit: Annotated[float | None, Opt("--min-fit", parser=number, help="Exit 1 when the "
                       "angle's fit figure is below this, % (a check for scripts).")] = None,
    out: Annotated[str | None, Opt("--out", help="Folder for fidelity.json and fidelity.png "
                   "(checked before the run; nothing written without it).")] = None,
    json_out: Annotated[bool, Opt("--json", help="Print fidelity.json on stdout (no table).")
                        ] = False,
    lab: LabOpt = None,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Replay a real log's commands on the simulator and compare: the fit figure (MATLAB
    compare) of the angle and the speed (deg/s, from a +/-25 ms difference of both angles), per
    segment (constant-command levels; a sine's half-cycles; or --window seconds), with the
    speed ratio, start transient vs rest, and what the model misses where; when the log
    cannot be segmented it says why.

    Exits 1 with --min-fit when the angle's fit figure is below it, 2 on bad input. In a lab
    (--lab, or the current folder's) it judges the lab's robot, the calibrated one when
    calibrate recorded it; --params and --preset win."""
    from ev3drive.ident.fidelity import replay_fidelity
    from ev3drive.ident.logs import read_log
    from ev3drive.lab import resolve

    out_path = check_out_dir("--out", out) if out is not None else None
    if wheel < 0:
        raise ParameterError("--wheel", wheel, "must be >= 0")
    if window is not None and not (math.isfinite(window) and window > 0):
        raise ParameterError("--window", window, "must be a positive number of seconds")
    if min_fit is not None and not (math.isfinite(min_fit) and min_fit <= 100):
        raise ParameterError("--min-fit", min_fit, "must be a number <= 100 (%)")
    # the one resolution of the robot: --preset > --params > the lab's > built-in
    r = resolve(params=params, lab=lab, use_cwd_lab=True,
                config={"preset": preset_name(preset)})
    cfg = r.config
    for n in r.notes:
        note(n)
    cols = [c.strip() for c in columns.split(",")] if columns else None
    data = read_log(log, columns=cols, command=command)
    if wheel >= data.angle_deg.shape[1]:
        raise ParameterError("--wheel", wheel,
                             f"the log has {data.angle_deg.shape[1]} angle column(s)")
    fid = replay_fidelity(data, cfg.robot, wheel=wheel, window_s=window)
    robot_from = f"robot {r.robot.value}" if (params or r.robot.level == "lab") else \
        f"preset {preset_name(preset) or 'lab'}"
    seen = _calibrated_on(params, r, lab)
    beyond = ""
    if seen is not None:
        from ev3drive.lab.state import file_digest

        inside = file_digest(log) in seen
        why = ("in-sample: the robot was calibrated on this log (what the calibration explains, "
               "not what it predicts)" if inside else
               "a prediction: the robot was calibrated on other logs, not this one")
        content = _fitted_content(params) if not inside else None
        if content is not None:
            from ev3drive.ident.crossval import extrapolation_beyond

            beyond = extrapolation_beyond(data, content[0], content[1], wheel)
    doc = {"kind": "ev3drive.fidelity", "versions": versions(), "robot": robot_from,
           "sources": {"robot": {"robot": r.robot.value, **r.robot.to_dict()}},
           **fid.to_dict()}
    if seen is not None:
        doc["calibrated_on_this_log"] = inside
        doc["extrapolation"] = beyond
    if out_path is not None:
        from ev3drive.plots.common import save_figure
        from ev3drive.plots.ident import plot_fidelity

        with staged_output(out_path, owner="fidelity") as stage:
            doc["files"] = ["fidelity.json", "fidelity.png"]
            save_figure(plot_fidelity(fid), stage / "fidelity", ("png",))
            write_json(stage / "fidelity.json", doc)
    if json_out:
        print_json(doc)
    else:
        print_sources(r.lines(model=False, controllers="none", conditions=False, robot=True))
        t = Table(title=f"{escape(str(log))} ({data.wheels[wheel]}) against the {robot_from}")
        for c in ("segment", "s", "command %", "speed meas.", "speed sim.", "ratio",
                  "start RMS", "rest RMS"):
            t.add_column(c)
        for sg in fid.segments:
            t.add_row(sg.kind, f"{sg.start_s:.2f}-{sg.end_s:.2f}", f"{sg.command_pct:+g}",
                      f"{sg.speed_measured_deg_s:.1f}", f"{sg.speed_simulated_deg_s:.1f}",
                      f"{sg.speed_ratio:.3f}", f"{sg.transient_rms_deg_s:.1f}",
                      f"{sg.steady_rms_deg_s:.1f}")
        out_console.print(t)
        if fid.segment_note:
            out_console.print(escape(f"segments: {fid.segment_note}"), soft_wrap=True)
        out_console.print(f"fit figure: angle {fid.angle_fit_pct:.2f} %, speed "
                          f"{fid.speed_fit_pct:.2f} %; RMS {fid.angle_rms_deg:.2f} deg, "
                          f"{fid.speed_rms_deg_s:.1f} deg/s; drift {fid.final_drift_deg:+.1f} deg",
                          soft_wrap=True)
        for m in fid.misses:
            out_console.print(escape(f"misses: {m}"), soft_wrap=True)
        if seen is not None:
            out_console.print(why, soft_wrap=True)
        if beyond:
            out_console.print(escape(f"extrapolating: {beyond}"), soft_wrap=True)
    if min_fit is not None and fid.angle_fit_pct < min_fit:
        note(f"angle fit {fid.angle_fit_pct:.2f} % is below --min-fit {min_fit:g} %")
        raise typer.Exit(1)


def _fitted_content(params: Path | None) -> tuple[list[str], float] | None:
    """What calibrate's calibration.json beside ``params`` recorded of its logs' content (the
    parameters held for want of data, the largest command), or None."""
    import json

    if params is None:
        return None
    try:
        doc = json.loads((Path(params).parent / "calibration.json").read_text(encoding="utf-8"))
        content = doc["fitted_content"]
        top = content["command_max_pct"]
        return ([str(n) for n in content["held_for_want_of_data"]],
                math.nan if top is None else float(top))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _calibrated_on(params: Path | None, r: Any, lab: Any) -> list[str] | None:
    """The digests of the logs the judged robot was calibrated on, when it is calibrate's
    (a --params file with calibrate's calibration.json beside it, or the lab's calibration),
    else None."""
    import json

    if params is not None:
        if r.robot.level == "option":  # --preset over the file: not the calibrated robot
            return None
        doc_path = Path(params).parent / "calibration.json"
        try:
            doc = json.loads(doc_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if doc.get("kind") != "ev3drive.calibrate" or Path(params).name not in (
                doc.get("files") or ()):
            return None
        return [str(d) for d in doc.get("log_digests") or ()] or None
    if r.robot.level != "lab" or not str(r.robot.value).startswith("calibrated on"):
        return None
    from ev3drive.lab import find_lab

    state = find_lab(lab)
    if state is None:
        return None
    return [str(d) for d in state.table("calibration").get("log_digests") or ()] or None
