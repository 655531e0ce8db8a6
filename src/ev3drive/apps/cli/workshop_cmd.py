"""``ev3drive workshop``: the whole lab on the built-in robot, every result under one folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ev3drive.apps.cli.app import (
    app,
    escape,
    handle_errors,
    note,
    out_console,
    print_json,
    progress,
)
from ev3drive.apps.cli.common import build_config
from ev3drive.apps.cli.options import (
    MAX_ROBOTS,
    PresetOpt,
    allow_implausible_opt,
    preset_name,
    whole,
)
from ev3drive.io.output import check_out_dir, staged_output


@app.command("workshop")
@handle_errors
def workshop_cmd(
    out: Annotated[str, typer.Option("--out", help="Output folder (checked before the run).")
                   ] = "out",
    params: Annotated[Path | None, typer.Option("--params", help="Parameter file (TOML, "
                      "sidecar JSON or Robot_model_param.m) for the robot and the lab.")] = None,
    preset: PresetOpt = None,
    seed: Annotated[int, typer.Option("--seed", parser=whole(0), help="Seed of the random "
                    "robots of the robustness study (>= 0).")] = 0,
    robots: Annotated[int, typer.Option("--robots", parser=whole(0, MAX_ROBOTS), help="Number "
                      "of random robots in the robustness study (plus 7 structured "
                      f"variations), 0 to {MAX_ROBOTS}.")] = 200,
    svg: Annotated[bool, typer.Option("--svg/--no-svg", help="Write the lab's figures as SVG "
                   "too (slower; the report uses PNG drawn at print size).")] = False,
    author: Annotated[str | None, typer.Option("--author", help="Report title block: "
                      "author name(s), several separated by ';'.")] = None,
    group: Annotated[str | None, typer.Option("--group", help="Report title block: group.")
                     ] = None,
    date: Annotated[str | None, typer.Option("--date", help="Report title block: date, "
                    "YYYY-MM-DD.")] = None,
    allow_implausible: Annotated[bool, allow_implausible_opt()] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print results.json on stdout.")
                        ] = False,
) -> None:
    """Run the whole lab on the built-in robot: identification (with the sweep), design of the
    open-loop and feedback controllers from the identified ranges, analysis, validation on the
    detailed robot, and the report. Everything goes under OUT (results.json, figures, CSV)."""
    from ev3drive.apps.workshop import STAGES, run_workshop  # heavy (sympy, control): only when run
    from ev3drive.report.build import check_report_meta

    out_path = check_out_dir("--out", out)
    config, notes = build_config(params, allow_implausible=allow_implausible,
                                 preset=preset_name(preset))
    for n in notes:
        note(n)
    meta: dict[str, str] = {}
    if params is not None and params.suffix.lower() == ".toml":
        from ev3drive.io.paramfile import load_param_file

        meta = check_report_meta(dict(load_param_file(params).data).get("report", {}),
                                 f"{params} [report]")
    meta.update(check_report_meta({"author": author, "group": group, "date": date}))
    formats = ("png", "svg") if svg else ("png",)
    n_stages = len(STAGES)
    with staged_output(out_path, owner="workshop") as stage, \
            progress("workshop", n_stages) as update:
        from ev3drive.validate.population import robustness_population

        outcome = run_workshop(
            stage, robot=config.robot, lab=config.lab, seed=seed, n_robots=robots,
            population=robustness_population(preset_name(preset)),
            formats=formats, meta=meta,
            progress=lambda name: update(STAGES.index(name), name,
                                         step=STAGES.index(name) + 1))
    res = outcome.results
    if json_out:
        print_json(res)
        return
    d = res["design"]["interval"]
    v = res["validation"]["closed-loop"]
    say = out_console.print
    say(f"[bold]workshop done[/] in {escape(str(out_path))}/: Km0 = "
        f"{res['sweep']['design']['ranges']['km0']:.3f}, "
        f"Tm0 = {res['sweep']['design']['ranges']['tm0_s']:.4f} s; feasible Kc "
        + (f"({d['kc_min']:.3g}, {d['kc_max']:.3g}), recommended {d['recommended_kc']:.3g}"
           if d["feasible"] else f"none ({escape(str(d['conflict']))})"), soft_wrap=True)
    verdict = "[green]PASS[/]" if outcome.passed else "[red]FAIL[/]"
    say(f"feedback on the detailed robot: {verdict} (nominal "
        f"{v['nominal']['passed']}, disturbance {v['disturbance']['passed']}, "
        f"{v['robustness']['robots']} robots: {v['robustness']['failed']} failed)",
        soft_wrap=True)
    if not outcome.passed:
        raise typer.Exit(code=1)
