"""``ev3drive verify --log control.csv``: a real run's log judged, the simulation beside it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from ev3drive.apps.cli.app import escape, note, out_console, print_json
from ev3drive.display import num
from ev3drive.errors import ParameterError
from ev3drive.io.output import versions
from ev3drive.specs.judge import SPEC_TITLES


def refuse_with_log(given: dict[str, Any]) -> None:
    """Refuse, by name, an option the log's program fixes."""
    for opt, v in given.items():
        if v not in (None, False, 0, "fixed"):
            raise ParameterError(opt, v, "not with --log: the program that wrote the log "
                                 "carries its controller and run (read from its export.json)")


def verify_log(log: Path, *, export: Path | None, config: Any, json_out: bool,
               out_path: Path | None) -> None:
    """Judge ``log`` and print the table (or JSON); exit 1 when a judged spec fails or the
    program aborted."""
    from ev3drive.export.runlog import judge_log, read_control_log, read_manifest

    run_log = read_control_log(log)
    if export is None and (log.parent / "export.json").is_file():
        export = log.parent / "export.json"
    manifest = read_manifest(export) if export is not None else None
    if manifest is None:
        note("no export.json beside the log: the specs are judged on the lab's Ts and "
             "reference, and nothing is simulated beside (give --export)")
    res = judge_log(run_log, lab=config.lab, manifest=manifest, robot=config.robot)
    doc = {"kind": "ev3drive.verify.log", "versions": versions(),
           "export": None if manifest is None else manifest.source, **res.to_dict()}
    if out_path is not None:
        from ev3drive.io.output import staged_output, write_json

        with staged_output(out_path, owner="verify") as stage:
            write_json(stage / "verify_log.json", doc)
    if json_out:
        print_json(doc)
    else:
        _table(res)
    if not res.passed:
        raise typer.Exit(code=1)


def _table(res: Any) -> None:
    out_console.print(escape(f"{Path(res.source).name}: the real run, reference "
                             f"{res.reference}"), highlight=False)
    t = Table()
    for c in ("spec", "wheel", "log", "simulated", "limit", "result"):
        t.add_column(c)
    for c in res.checks:
        s = res.sim_check(c)
        t.add_row(SPEC_TITLES[c.spec], c.wheel, num(c.measured),
                  "-" if s is None else num(s.measured) + ("" if s.passed else " FAIL"),
                  f"{num(c.limit)} {c.unit}",
                  "[green]PASS[/]" if c.passed else
                  ("[red]FAIL[/]" if c.status == "fail" else "[red]not meaningful[/]"))
    out_console.print(t)
    shown: set[str] = set()
    for c in res.checks:
        if c.spec in shown:
            continue
        shown.add(c.spec)
        out_console.print(escape(f"{SPEC_TITLES[c.spec]}: {c.detail}"), soft_wrap=False,
                          highlight=False)
    for spec, why in res.not_judged.items():
        out_console.print(escape(f"{SPEC_TITLES[spec]}: not judged by this log: {why}"),
                          highlight=False)
    out_console.print(escape(f"simulated: {res.sim_note}"), highlight=False)
    out_console.print(escape(f"timing: {res.timing.text()}"), highlight=False)
    end = res.end or "no end line (the log stops mid-run)"
    out_console.print(escape(f"end: {end}"), highlight=False)
    out_console.print("verdict: " + ("[green]PASS[/]" if res.passed else "[red]FAIL[/]")
                      + ("" if res.outcome in ("completed", "cut", "interrupted") else
                         escape(f" (the program {res.outcome})")))
