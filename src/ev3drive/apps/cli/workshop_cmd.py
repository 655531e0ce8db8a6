"""``ev3drive workshop``: the whole lab on the built-in robot, every result under one folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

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
from ev3drive.apps.cli.common import print_sources
from ev3drive.apps.cli.options import (
    MAX_ROBOTS,
    KcOpt,
    MaxFileMbOpt,
    PresetOpt,
    allow_implausible_opt,
    preset_name,
    whole,
)
from ev3drive.errors import ParameterError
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
    kc: KcOpt = None,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Run the whole lab on the built-in robot: identification (with the sweep), design of the
    open-loop and feedback controllers from the identified ranges, analysis, validation on the
    detailed robot, and the report. Everything goes under OUT (results.json, figures, CSV)."""
    from ev3drive.apps.workshop import (  # heavy (sympy, control): only when run
        STAGES,
        record_workshop_lab,
        run_workshop,
    )
    from ev3drive.io.title_block import check_report_meta
    from ev3drive.lab import find_lab, resolve
    from ev3drive.report.templates import TEMPLATE_DIR, ensure_templates

    out_path = check_out_dir("--out", out)
    # OUT is the lab: an existing one is read (its robot, its chosen Kc, its title block);
    # else one is started there once the run succeeded
    state = find_lab(out_path) if (out_path / "lab.toml").is_file() else None
    r = resolve(kc=kc, params=params, lab=state, config={"preset": preset_name(preset)},
                allow_implausible=allow_implausible)
    config = r.config
    for n in r.notes:
        note(n)
    fb = r.feedback
    if fb.value is not None and fb.value.form != "p":
        raise ParameterError("--params" if fb.level == "file" else "--lab", fb.source,
                             f"the workshop designs and validates a proportional gain; "
                             f"{fb.value.describe()} is checked with `ev3drive verify`")
    chosen = fb.value.kc if fb.level != "default" and fb.value is not None else None
    meta: dict[str, str] = dict(state.table("report")) if state is not None else {}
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
            formats=formats, meta=meta, kc=chosen, kc_source=fb.source,
            templates=out_path / TEMPLATE_DIR,
            progress=lambda name: update(STAGES.index(name), name,
                                         step=STAGES.index(name) + 1))
    res = outcome.results
    replaced = record_workshop_lab(out_path, state, res, params, preset_name(preset), meta)
    if replaced:
        note(replaced)
    # the report's templates are the student's: written once, outside the staged output (no
    # manifest lists them, so no rerun removes or replaces them)
    ensure_templates(out_path)
    for w in res["report"].get("warnings", ()):
        note(f"warning: {w}")
    if json_out:
        print_json(res)
        return
    d = res["design"]["interval"]
    v = res["validation"]["closed-loop"]
    say = out_console.print
    print_sources(r.lines(model=False, robot=True, conditions=False)
                  if chosen is not None else r.lines(model=False, robot=True,
                                                     controllers="none", conditions=False))
    say(f"[bold]workshop done[/] in {escape(str(out_path))}/: Km0 = "
        f"{res['sweep']['design']['ranges']['km0']:.3f}, "
        f"Tm0 = {res['sweep']['design']['ranges']['tm0_s']:.4f} s; feasible Kc "
        + (f"({d['kc_min']:.3g}, {d['kc_max']:.3g}), recommended {d['recommended_kc']:.3g}"
           if d["feasible"] else f"none ({escape(str(d['conflict']))})"), soft_wrap=True)
    verdict = "[green]PASS[/]" if outcome.passed else "[red]FAIL[/]"
    ch = res["design"]["chosen"]
    say(f"feedback Kc = {ch['kc']:.4g} (" + ("your choice" if ch["users_choice"] else
                                             escape(ch["source"])) + f") on the detailed robot: "
        f"{verdict} (nominal "
        f"{v['nominal']['passed']}, disturbance {v['disturbance']['passed']}, "
        f"{v['robustness']['robots']} robots: {v['robustness']['failed']} failed)",
        soft_wrap=True)
    for line in _where_lines(out_path, res):
        say(line, markup=False, highlight=False, soft_wrap=True)
    if not outcome.passed:
        raise typer.Exit(code=1)


def _where_lines(out: Path, res: dict[str, Any]) -> list[str]:
    """Where the run's files are and what to do next: the workshop's last lines."""
    rep = res["report"]
    here = out.resolve() == Path.cwd().resolve()
    return [
        f"report:  {out / rep['pdf']} ({rep['pdf_pages']} pages) and {out / rep['html']}",
        f"figures: {out / 'report' / 'figures'}/ (the report's), and each stage's folder",
        f"results: {out / 'results.json'} (every number the report prints)",
        f"your text: {out / 'report' / 'templates'}/ (edit, then `ev3drive report --lab {out}`)",
        "studio:  ev3drive studio " + ("" if here else f"--lab {out} ")
        + "--open (the design studio, in your browser)",
    ]
