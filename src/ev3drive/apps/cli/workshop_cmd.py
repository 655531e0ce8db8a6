"""``ev3drive workshop``: the whole lab on the built-in robot, every result under one folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from ev3drive.apps.cli.app import app, err_console, handle_errors, print_json
from ev3drive.apps.cli.common import build_config
from ev3drive.io.output import staged_output


@app.command("workshop")
@handle_errors
def workshop_cmd(
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("out"),
    params: Annotated[Path | None, typer.Option("--params", help="Parameter file (TOML, "
                      "sidecar JSON or Robot_model_param.m) for the robot and the lab.")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the random robots of the "
                    "robustness study.")] = 0,
    robots: Annotated[int, typer.Option("--robots", help="Number of random robots in the "
                      "robustness study (plus 7 structured variations).")] = 200,
    svg: Annotated[bool, typer.Option("--svg/--no-svg", help="Write the lab's figures as SVG "
                   "too (slower; the report uses PNG drawn at print size).")] = False,
    author: Annotated[str | None, typer.Option("--author", help="Report title block: "
                      "author name(s), several separated by ';'.")] = None,
    group: Annotated[str | None, typer.Option("--group", help="Report title block: group.")
                     ] = None,
    date: Annotated[str | None, typer.Option("--date", help="Report title block: date, "
                    "YYYY-MM-DD.")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print results.json on stdout.")
                        ] = False,
) -> None:
    """Run the whole lab on the built-in robot: identification (with the sweep), design of the
    open-loop and feedback controllers from the identified ranges, analysis, validation on the
    detailed robot, and the report. Everything goes under OUT (results.json, figures, CSV)."""
    from ev3drive.apps.workshop import STAGES, run_workshop  # heavy (sympy, control): only when run
    from ev3drive.report.build import check_report_meta

    config, notes = build_config(params)
    for n in notes:
        err_console.print(f"[dim]{n}[/]")
    meta: dict[str, str] = {}
    if params is not None and params.suffix.lower() == ".toml":
        from ev3drive.io.paramfile import load_param_file

        meta = check_report_meta(dict(load_param_file(params).data).get("report", {}),
                                 f"{params} [report]")
    meta.update(check_report_meta({"author": author, "group": group, "date": date}))
    formats = ("png", "svg") if svg else ("png",)
    cols = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/"
            "{task.total}"), TimeElapsedColumn())
    with staged_output(out) as stage, Progress(*cols, console=err_console,
                                               transient=True) as bar:
        task = bar.add_task("workshop", total=len(STAGES))

        def progress(stage_name: str) -> None:
            bar.update(task, completed=STAGES.index(stage_name), description=stage_name)

        outcome = run_workshop(stage, robot=config.robot, lab=config.lab, seed=seed,
                               n_robots=robots, formats=formats, meta=meta,
                               progress=progress)
        bar.update(task, completed=len(STAGES))
    res = outcome.results
    if json_out:
        print_json(res)
        return
    d = res["design"]["interval"]
    v = res["validation"]["closed-loop"]
    err_console.print(
        f"[bold]workshop done[/] in {out}/: Km0 = {res['sweep']['design']['ranges']['km0']:.3f}, "
        f"Tm0 = {res['sweep']['design']['ranges']['tm0_s']:.4f} s; feasible Kc "
        + (f"({d['kc_min']:.3g}, {d['kc_max']:.3g}), recommended {d['recommended_kc']:.3g}"
           if d["feasible"] else f"none ({d['conflict']})"))
    verdict = "[green]PASS[/]" if outcome.passed else "[red]FAIL[/]"
    err_console.print(f"feedback on the detailed robot: {verdict} (nominal "
                      f"{v['nominal']['passed']}, disturbance {v['disturbance']['passed']}, "
                      f"{v['robustness']['robots']} robots: {v['robustness']['failed']} failed)")
    if not outcome.passed:
        raise typer.Exit(code=1)
