"""``ev3drive grade DIR``: certify a folder of designs on one hidden-seed robot population.

Each file of DIR (not its subfolders) is one design, or two:

* a parameter file (``.toml`` as the studio saves it, ``.json`` sidecar, ``.m`` script): its
  ``[controllers]`` if it has them, else the lab's controller of its ``sim.mode`` (Kc for
  closed-loop, C_OL for open-loop) with its lab values;
* a coefficients file (``.json``): ``{"num_z": [...], "den_z": [...], "input": "error" |
  "reference", "ts_s": ...}``, or the studio's export (its ``feedback`` and ``open_loop``
  entries, graded as two designs).

A file that cannot be read is a row saying why; the class is still graded. Every design runs on
the same robots (``--seed`` is the instructor's hidden seed), so the rows compare designs only.
"""

from __future__ import annotations

import csv
import html
import json
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ev3drive.apps.cli.app import app, escape, handle_errors, note, out_console, print_json
from ev3drive.apps.cli.common import build_config
from ev3drive.apps.cli.options import PresetOpt, number, preset_name, whole
from ev3drive.apps.cli.verify_cmd import BoundKind
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.io.output import check_out_dir, staged_output, versions, write_json
from ev3drive.validate.certificate import DEFAULT_CHUNK

Opt = typer.Option
#: File types graded; anything else in the folder is listed as skipped.
SUFFIXES = (".toml", ".json", ".m")
#: Columns of grade.csv and grade.html.
COLUMNS = ("file", "design", "controller", "nominal", "robots", "failed", "pass_rate",
           "worst_ramp_error_deg", "ramp_margin_deg", "worst_peak_output_pct",
           "output_margin_pct", "worst_reversals", "certificate", "statement")


def _coefficients(path: Path, data: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    """(design name, kind, entry) of a coefficients JSON, or [] when it is not one."""
    if "num_z" in data and "den_z" in data:
        kind = "open-loop" if data.get("input") == "reference" else "closed-loop"
        return [(path.stem, kind, data)]
    if isinstance(data.get("feedback"), dict) and isinstance(data.get("open_loop"), dict):
        return [(f"{path.stem}:feedback", "closed-loop", {**data["feedback"],
                                                         "ts_s": data.get("ts_s")}),
                (f"{path.stem}:open_loop", "open-loop", {**data["open_loop"],
                                                        "ts_s": data.get("ts_s")})]
    return []


def load_designs(path: Path, base_params: Path | None, preset: str | None = None
                 ) -> list[tuple[str, Any]]:
    """The designs of one file: ``(name, Design)`` pairs (``preset``: the named robot the
    files' robot entries modify, ``--preset``).

    Raises
    ------
    Ev3DriveError
        The file is neither a parameter file nor a coefficients file.
    """
    from ev3drive.model.controllers import discrete_tf
    from ev3drive.validate.certificate import Design
    from ev3drive.validate.verify import make_controller

    if path.suffix.lower() == ".json":
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise Ev3DriveError(f"not readable JSON ({exc})") from None
        entries = _coefficients(path, data) if isinstance(data, dict) else []
        if entries:
            config, _ = build_config(base_params, preset=preset)
            out = []
            for name, kind, e in entries:
                lab = config.lab if e.get("ts_s") is None else replace(
                    config.lab, ts_s=number(e["ts_s"]))
                try:
                    num = [number(v) for v in e["num_z"]]
                    den = [number(v) for v in e["den_z"]]
                except (typer.BadParameter, TypeError) as exc:
                    raise Ev3DriveError(f"bad coefficients ({exc})") from None
                ctrl = discrete_tf(num, den, on="reference" if kind == "open-loop" else "error")
                out.append((name, Design(kind, ctrl, lab, config.robot)))
            return out
    config, _ = build_config(path, preset=preset)
    if config.mode not in ("closed-loop", "open-loop"):
        raise Ev3DriveError(f"sim.mode = {config.mode!r} is not a controller design")
    ctrl = config.controller_left or make_controller(config.mode, config.lab)
    return [(path.stem, Design(config.mode, ctrl, config.lab, config.robot, 0,
                               config.disturbance))]


def _html(rows: list[dict[str, Any]], title: str) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in COLUMNS)
    body = []
    for r in rows:
        cls = "ok" if r["certificate"] == "holds" else "bad"
        cells = "".join(f"<td>{html.escape(str(r.get(c, '')))}</td>" for c in COLUMNS)
        body.append(f'<tr class="{cls}">{cells}</tr>')
    return ("<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>"
            f"{html.escape(title)}</title><style>body{{font-family:sans-serif}}"
            "table{border-collapse:collapse}td,th{border:1px solid #999;padding:2px 6px}"
            "tr.ok{background:#e6f4e6}tr.bad{background:#fbe3e3}</style></head><body>"
            f"<h1>{html.escape(title)}</h1><table><tr>{head}</tr>\n" + "\n".join(body)
            + "\n</table></body></html>\n")


@app.command("grade")
@handle_errors
def grade_cmd(
    folder: Annotated[Path, typer.Argument(help="Folder of designs: studio TOML, parameter "
                      "files, coefficient JSON.")],
    epsilon: Annotated[float, Opt("--epsilon", parser=number, help="Certificate's epsilon, "
                       "in (0, 1).")] = 0.05,
    delta: Annotated[float, Opt("--delta", parser=number, help="Certificate's delta (one "
                     "minus its confidence), in (0, 1).")] = 1e-3,
    bound: Annotated[BoundKind, Opt("--bound", help="worst-case or estimate.")
                     ] = BoundKind.worst_case,
    seed: Annotated[int, Opt("--seed", parser=whole(0), help="The hidden seed of the robot "
                    "population (>= 0).")] = 0,
    chunk_size: Annotated[int, Opt("--chunk-size", parser=whole(1, 1_000_000),
                          help="Robots per chunk.")] = DEFAULT_CHUNK,
    population: Annotated[Path | None, Opt("--population", help="Robot population file "
                          "(TOML/JSON).")] = None,
    params: Annotated[Path | None, Opt("--params", help="Parameter file the coefficient "
                      "files run with (robot and lab).")] = None,
    preset: PresetOpt = None,
    out: Annotated[str, Opt("--out", help="Write grade.csv, grade.html and grade.json here "
                   "(checked before the runs).")] = "out/grade",
    json_out: Annotated[bool, Opt("--json", help="Print the table as JSON on stdout.")
                        ] = False,
) -> None:
    """Certify every design of FOLDER on the same hidden-seed robot population and write a
    table (CSV and HTML) of verdicts, margins and certificates."""
    from ev3drive.validate.certificate import CertificatePlan, certify
    from ev3drive.validate.population import load_population, preset_population
    from ev3drive.validate.verify import verify

    if not folder.is_dir():
        raise ParameterError("DIR", str(folder), "is not a folder")
    plan = CertificatePlan.make(bound.value, epsilon, delta)
    pop = (load_population(population) if population is not None
           else preset_population(preset_name(preset) or "lab"))
    out_path = check_out_dir("--out", out)
    files = sorted(p for p in folder.iterdir() if p.is_file())
    graded = [p for p in files if p.suffix.lower() in SUFFIXES]
    if not graded:
        raise ParameterError("DIR", str(folder), f"holds no design files {list(SUFFIXES)}")
    for p in files:
        if p not in graded:
            note(f"skipped {p.name} (not {'/'.join(SUFFIXES)})")
    rows: list[dict[str, Any]] = []
    for i, p in enumerate(graded, 1):
        note(f"[{i}/{len(graded)}] {p.name}")
        try:
            designs = load_designs(p, params, preset_name(preset))
        except Ev3DriveError as exc:
            rows.append({"file": p.name, "design": "", "controller": "", "nominal": "",
                         "certificate": "unreadable", "statement": str(exc)})
            continue
        for name, d in designs:
            nominal = verify(d.kind, robot=d.robot, lab=d.lab, controller=d.controller,
                             delay_samples=d.delay_samples, disturbance=d.disturbance)
            c = certify(d, epsilon=epsilon, delta=delta, bound=bound.value, population=pop,
                        seed=seed, chunk_size=chunk_size)
            w = c.worst
            rows.append({
                "file": p.name, "design": name, "controller": d.kind,
                "nominal": "PASS" if nominal.passed else "FAIL", "robots": c.n_robots,
                "failed": c.n_failed, "pass_rate": round(1 - c.failure_rate, 6),
                "worst_ramp_error_deg": round(w["ramp_error"]["measured"], 4),
                "ramp_margin_deg": round(w["ramp_error"]["limit"]
                                         - w["ramp_error"]["measured"], 4),
                "worst_peak_output_pct": round(w["no_saturation"]["measured"], 4),
                "output_margin_pct": round(w["no_saturation"]["limit"]
                                           - w["no_saturation"]["measured"], 4),
                "worst_reversals": w["stable"]["measured"],
                "certificate": "holds" if c.holds and c.passed and nominal.passed
                else "fails", "statement": c.statement()})
    doc = {"kind": "ev3drive.grade", "versions": versions(), "plan": plan.to_dict(),
           "population": pop.to_dict(), "seed": seed, "rows": rows}
    with staged_output(out_path, owner="grade") as stage:
        write_json(stage / "grade.json", doc)
        with open(stage / "grade.csv", "w", newline="", encoding="utf-8") as f:
            wr = csv.DictWriter(f, fieldnames=list(COLUMNS), restval="")
            wr.writeheader()
            wr.writerows(rows)
        (stage / "grade.html").write_text(_html(rows, f"ev3drive grade {folder.name}: "
                                                 f"{plan.statement()}"), encoding="utf-8")
    if json_out:
        print_json(doc)
        return
    t = Table(title=f"{len(rows)} designs, {plan.n_robots} robots each ({plan.bound}, "
                    f"epsilon {epsilon:g}, delta {delta:g})")
    for col in ("file", "design", "nominal", "failed", "ramp margin", "output margin",
                "certificate"):
        t.add_column(col)
    for r in rows:
        t.add_row(escape(r["file"]), escape(r["design"]), r["nominal"], str(r.get("failed", "")),
                  str(r.get("ramp_margin_deg", "")), str(r.get("output_margin_pct", "")),
                  escape(r["certificate"]))
    out_console.print(t)
    out_console.print(f"wrote {escape(str(out_path / 'grade.csv'))}, grade.html, grade.json",
                      soft_wrap=True)
