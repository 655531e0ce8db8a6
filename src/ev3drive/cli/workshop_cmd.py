"""``ev3drive workshop``: the whole lab on the built-in robot, every result under one folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress

from ..output import staged_output, versions, write_json
from ..sim import simulate
from .app import app, err_console, handle_errors, print_json
from .common import build_config
from .sim_cmd import run_stem, write_run


@app.command("workshop")
@handle_errors
def workshop_cmd(
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("out"),
    params: Annotated[Path | None, typer.Option("--params", help="Parameter file (TOML, "
                      "sidecar JSON or Robot_model_param.m) for the robot and the lab.")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
) -> None:
    """Run the lab on the built-in robot: the three scenarios, with and without disturbance.

    Writes under OUT/simulate/ one CSV, sidecar and scope figures per run, and OUT/workshop.json
    with every run's summary and the library versions.
    """
    base, notes = build_config(params)
    for n in notes:
        err_console.print(f"[dim]{n}[/]")
    runs = [(m, d) for m in ("identify", "open-loop", "closed-loop") for d in (False, True)]
    summary: dict[str, dict[str, float | None]] = {}
    with staged_output(out) as stage, Progress(console=err_console, transient=True) as bar:
        task = bar.add_task("simulating the three scenarios", total=len(runs))
        for mode, dist in runs:
            result = simulate(base.replace(mode=mode, disturbance=dist))
            write_run(result, stage / "simulate")
            summary[run_stem(result)] = {k: (None if v != v else v)
                                         for k, v in result.summary.items()}
            bar.advance(task)
        write_json(stage / "workshop.json", {"runs": summary, "versions": versions()})
    if json_out:
        print_json({"runs": summary})
        return
    err_console.print(f"[bold green]workshop done[/]: {len(runs)} runs written under {out}/")
