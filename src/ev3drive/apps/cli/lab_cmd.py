"""``ev3drive lab``: one student's lab folder (``lab.toml``): start it, show it, set a choice.

``ev3drive lab`` alone prints the path through the lab: handout section, the command, the file
to look at.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from ev3drive.apps.cli.app import app, escape, handle_errors, out_console, print_json
from ev3drive.apps.cli.options import LabOpt, MaxFileMbOpt, PresetOpt, number, preset_name
from ev3drive.errors import ParameterError

lab_app = typer.Typer(name="lab", help="Your lab: one folder (lab.toml) that every command "
                      "reads; start it, show it, set a choice.", invoke_without_command=True,
                      no_args_is_help=False)
app.add_typer(lab_app)

#: The one-screen path through the lab: handout section, command, file to look at.
LAB_PATH: tuple[tuple[str, str, str], ...] = (
    ("start", "ev3drive lab init mylab [--params robot.toml]", "mylab/lab.toml"),
    ("2.2 identification", "ev3drive identify --sweep --lab mylab",
     "mylab/identify/ranges.json, sweep.png"),
    ("3.1 open-loop C_OL", "ev3drive analyze open-loop --lab mylab",
     "mylab/analysis/analyze_open_loop.json"),
    ("3.2 feedback Kc", "ev3drive design --lab mylab [--kc 3.8 --save]",
     "mylab/design/design.json, lab.toml"),
    ("3.2 sensitivities", "ev3drive analyze closed-loop --lab mylab",
     "mylab/analysis/*.png"),
    ("3.1/3.2 simulation", "ev3drive simulate --mode closed-loop --lab mylab",
     "out/closed-loop.csv, *_xy.png"),
    ("4 IV validation", "ev3drive verify --lab mylab --robots 50", "the PASS/FAIL table"),
    ("deploy", "ev3drive export --target pybricks --lab mylab", "out/export-pybricks/"),
    ("report", "ev3drive workshop --out mylab", "mylab/report/report.pdf"),
    ("report, your text", "ev3drive report --lab mylab",
     "mylab/report/templates/"),
)

#: ``lab set KEY VALUE``: key -> (table, field, kind of value).
SET_KEYS: dict[str, tuple[str, str, str]] = {
    "kc": ("controller", "kc", "number"),
    "km0": ("open_loop", "km0", "number"),
    "tm0": ("open_loop", "tm0_s", "number"),
    "to": ("open_loop", "to_s", "number"),
    "ts": ("conditions", "ts_s", "number"),
    "thdot-ref": ("conditions", "thdot_ref_deg_s", "number"),
    "freq": ("conditions", "sq_wave_freq_hz", "number"),
    "vm": ("conditions", "vm_pct", "number"),
    "author": ("report", "author", "text"),
    "group": ("report", "group", "text"),
    "date": ("report", "date", "text"),
}


def _print_path() -> None:
    from rich.table import Table

    t = Table(title="Your lab, step by step (every command takes --lab DIR; in the lab's "
              "folder it is found by itself)")
    for col in ("handout", "command", "look at"):
        t.add_column(col, overflow="fold")
    for row in LAB_PATH:
        t.add_row(*(escape(c) for c in row))
    out_console.print(t)
    out_console.print("Each command prints first which model, controller and conditions it "
                      "used and where they came from (option > file > lab > built-in "
                      "default). Only what identifies (identify, brick identify, workshop), "
                      "calibrate, design --save, lab set and the studio's Save change the "
                      "lab.", highlight=False)


@lab_app.callback()
def lab_command(ctx: typer.Context) -> None:
    """Your lab: one folder (lab.toml) that every command reads; start it, show it, set a
    choice. Alone: the path through the lab (handout section -> command -> file)."""
    if ctx.invoked_subcommand is None:
        _print_path()


@lab_app.command("init")
@handle_errors
def lab_init(
    folder: Annotated[Path, typer.Argument(help="The lab folder (created).")],
    params: Annotated[Path | None, typer.Option("--params", help="Your robot's parameter "
                      "file (TOML, sidecar JSON or Robot_model_param.m); copied into the "
                      "lab.")] = None,
    preset: PresetOpt = None,
    author: Annotated[str | None, typer.Option("--author", help="Report title block: "
                      "author(s), separated by ';'.")] = None,
    group: Annotated[str | None, typer.Option("--group", help="Report title block: group.")
                     ] = None,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Start an empty lab in FOLDER: the robot (built-in, or --params) and the report's
    title block; identify, design --save and lab set fill it."""
    from ev3drive.io.paramfile import load_param_file
    from ev3drive.io.title_block import check_report_meta
    from ev3drive.lab import init_lab

    check_report_meta({"author": author, "group": group}, "--author/--group")
    if params is not None:
        load_param_file(params)  # refused now, not when a command first reads the lab
    state = init_lab(folder, robot_params=params, preset=preset_name(preset),
                     report={"author": author or "", "group": group or ""})
    out_console.print(f"started the lab {escape(str(state.file))}; next: ev3drive identify "
                      f"--sweep --lab {escape(str(folder))}", soft_wrap=True, highlight=False)


def _show_lines(state: Any) -> list[str]:
    from ev3drive.lab import resolve

    r = resolve(lab=state)
    lines = [f"lab {state.root} (schema {state.data.get('schema_version')}, created "
             f"{state.data.get('created', '?')})"]
    lines += r.lines(controllers="both", robot=True)
    rep = state.table("report")
    lines.append("report: " + (", ".join(f"{k} {v}" for k, v in rep.items()) or
                               "no title block (lab set author NAME)"))
    lines += _target_lines(state.table("targets"))
    for t in ("controller", "open_loop", "family"):
        if state.stale(t):
            lines.append(f"stale: [{t}] was chosen on an earlier model; design again and "
                         "--save, or keep it knowingly")
    lines += _stage_lines(state, r)
    return lines


def _target_lines(targets: dict[str, Any]) -> list[str]:
    """The margin targets ``[targets]`` (saved with a design from the studio), if any."""
    from ev3drive.lab.state import TARGET_KEYS

    words = {"gain_margin_db": ("gain margin", "dB"), "phase_margin_deg": ("phase margin", "deg")}
    given = [f"{words[k][0]} at least {targets[k]:g} {words[k][1]}" for k in TARGET_KEYS
             if isinstance(targets.get(k), (int, float))]
    if not given:
        return []
    by = ", ".join(str(targets[k]) for k in ("set_by", "date") if targets.get(k))
    return ["targets: " + ", ".join(given) + (f" (set by {by})" if by else "")]


def _stage_lines(state: Any, r: Any) -> list[str]:
    """Each stage's results beside lab.toml, marked stale when they were computed on another
    model than the lab's (identification ran again after them)."""
    import json

    digest = r.to_dict()["model"]["digest"]
    out = []
    for f in sorted(state.root.glob("*/*.json")):
        try:
            doc = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        used = ((doc.get("sources") or {}).get("model") or {}).get("digest") \
            if isinstance(doc, dict) else None
        if used is None:
            continue
        rel = f.relative_to(state.root)
        out.append(f"results: {rel}" + ("" if used == digest else
                                        " (stale: computed on another model; run it again)"))
    return out


@lab_app.command("show")
@handle_errors
def lab_show(
    lab: LabOpt = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print lab.toml's tables and the "
                        "resolution as JSON.")] = False,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Print what the lab holds: robot, model with its provenance, chosen designs, report."""
    from ev3drive.lab import find_lab, resolve

    state = find_lab(lab)
    if state is None:
        raise ParameterError("--lab", str(Path.cwd()), "holds no lab.toml: give --lab DIR "
                             "(start one with `ev3drive lab init DIR`)")
    if json_out:
        print_json({"lab": dict(state.data), "sources": resolve(lab=state).to_dict()})
        return
    for line in _show_lines(state):
        out_console.print(line, markup=False, highlight=False, soft_wrap=True)


@lab_app.command("set")
@handle_errors
def lab_set(
    key: Annotated[str, typer.Argument(help="What to set: " + ", ".join(SET_KEYS) + ".")],
    value: Annotated[str, typer.Argument(help="Its value (numbers in the commands' units).")],
    lab: LabOpt = None,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Record a choice in the lab: `lab set kc 3.8`, `lab set to 0.03`, `lab set author
    NAME`. Every command then uses it (an option on the command line still wins)."""
    from ev3drive.lab import find_lab, update_lab
    from ev3drive.model.params import LAB_MODEL_BOX

    if key not in SET_KEYS:
        raise ParameterError("KEY", key, f"unknown; one of {', '.join(SET_KEYS)}")
    table, name, kind = SET_KEYS[key]
    state = find_lab(lab)
    if state is None:
        raise ParameterError("--lab", str(Path.cwd()), "holds no lab.toml: give --lab DIR")
    v: Any = value
    if kind == "number":
        try:
            v = number(value)
        except typer.BadParameter as exc:
            raise ParameterError("VALUE", value, exc.message) from None
        if not v > 0:
            raise ParameterError("VALUE", value, f"{key} must be > 0")
    if key == "date":
        from ev3drive.io.title_block import check_report_meta

        check_report_meta({"date": value})
    if table in ("controller", "open_loop"):
        from ev3drive.lab.state import record_choice

        # the model in effect when it was chosen (the built-in box before identification)
        record_choice(state.root, {table: {name: v}}, set_by="lab set",
                      model=state.model if state.model is not None else LAB_MODEL_BOX)
    else:
        def change(doc: dict[str, Any]) -> None:
            doc[table] = {**dict(doc.get(table) or {}), name: v}

        update_lab(state.root, change)
    out_console.print(f"{escape(str(state.file))}: {key} = {escape(str(v))}", soft_wrap=True,
                      highlight=False)
