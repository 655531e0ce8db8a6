"""``ev3drive check FILE``: rerun what a results file claims (:mod:`ev3drive.lab.recheck`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ev3drive.apps.cli.app import app, escape, handle_errors, note, out_console, print_json
from ev3drive.apps.cli.options import MaxFileMbOpt


@app.command("check")
@handle_errors
def check_cmd(
    file: Annotated[Path, typer.Argument(help="A results file: a workshop's results.json or "
                    "the grade.json of `ev3drive grade`.")],
    json_out: Annotated[bool, typer.Option("--json", help="Print the check as JSON.")
                        ] = False,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Check a results file's digest and rerun what it claims, naming every number that does
    not reproduce; exits 1 when the digest or any number does not match."""
    from ev3drive.lab.recheck import check_results, load_results_file

    doc = load_results_file(file)
    note(f"rerunning the claims of {file} ({doc.get('kind')})")
    res = check_results(doc, str(file))
    if json_out:
        print_json(res.to_dict())
    else:
        for line in res.lines():
            out_console.print(escape(line), soft_wrap=True, highlight=False)
        out_console.print("[green]reproduces[/]" if res.passed else "[red]does not reproduce"
                          "[/]")
    if not res.passed:
        raise typer.Exit(code=1)
