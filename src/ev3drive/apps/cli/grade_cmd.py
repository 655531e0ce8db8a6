"""``ev3drive grade DIR``: grade a class folder under the instructor's conditions.

The reading, grading, clustering and tables are :mod:`ev3drive.lab.grading`'s; this shell
parses the options, prints and writes.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ev3drive.apps.cli.app import app, escape, handle_errors, note, out_console, print_json
from ev3drive.apps.cli.options import (
    MaxFileMbOpt,
    PresetOpt,
    number,
    preset_name,
    scheduler_address,
    whole,
)
from ev3drive.apps.cli.verify_cmd import BoundKind
from ev3drive.errors import ParameterError
from ev3drive.io.output import check_out_dir, staged_output, versions, write_json
from ev3drive.validate.runner import DEFAULT_CHUNK

Opt = typer.Option


def _html(doc: dict[str, Any], figure: str) -> str:
    """grade.html: the conditions, the summary and its figure, the table, the feedback."""
    from ev3drive.lab.grading import CSV_COLUMNS

    e = html.escape
    rows = doc["rows"]
    head = "".join(f"<th>{e(c)}</th>" for c in ("group", "file", "status", "controller",
                                                 "failing", "deviations", "copies"))
    body = []
    for r in rows:
        cls = {"pass": "ok", "fail": "bad"}.get(r["status"], "unread")
        ctrl = (r["controller"] or {}).get("text", "") if r["controller"] else r["reason"]
        cells = [r["group"], r["file"], r["status"], ctrl, r["failing_text"],
                 "; ".join(r["deviations"]),
                 (r["copy_kind"] + ": " + ", ".join(r["copies"])) if r["copies"] else ""]
        body.append(f'<tr class="{cls}">' + "".join(f"<td>{e(str(c))}</td>" for c in cells)
                    + "</tr>")
    fb = "".join(f"<h3>{e(r['group'])}: {e(r['file'])}</h3><p>{e(r['feedback'])}</p>"
                 for r in rows)
    s = doc["summary"]
    cond = "".join(f"<li>{e(line)}</li>" for line in doc["condition_lines"])
    return ("<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>ev3drive grade"
            "</title><style>body{font-family:sans-serif;max-width:70em}"
            "table{border-collapse:collapse}td,th{border:1px solid #999;padding:2px 6px}"
            "tr.ok{background:#e6f4e6}tr.bad{background:#fbe3e3}tr.unread{background:#eee}"
            "</style></head><body>"
            f"<h1>ev3drive grade: {e(doc['folder'])}</h1><ul>{cond}</ul>"
            f"<h2>Summary</h2><p>{e(doc['counts'])}; marks out of {s['out_of']:g}.</p>"
            f'<img src="{e(figure)}" alt="Kc choices and margins" width="800">'
            f"<h2>Submissions</h2><table><tr>{head}</tr>\n" + "\n".join(body)
            + "\n</table><h2>Feedback</h2>" + fb
            + f"<p><small>grade.csv columns: {e(', '.join(CSV_COLUMNS))}</small></p>"
            "</body></html>\n")


@app.command("grade")
@handle_errors
def grade_cmd(
    folder: Annotated[Path, typer.Argument(help="The class folder: one folder per group (as "
                      "an LMS exports it) or design files; studio saves, parameter files, "
                      ".m scripts, design.json, coefficient JSON, export.json, results.json, "
                      "lab folders.")],
    conditions: Annotated[Path | None, Opt("--conditions", help="The instructor's conditions "
                          "(TOML/JSON: seed, Ts, ThDotRef, SqWaveFreq, delay, disturbance, "
                          "preset, population, epsilon, delta, bound, rubric); they override "
                          "every submission. (default: the lab's defaults)")] = None,
    seed: Annotated[int | None, Opt("--seed", parser=whole(0), help="The instructor's seed "
                    "of the robot population (>= 0); required here or in --conditions.")
                    ] = None,
    epsilon: Annotated[float | None, Opt("--epsilon", parser=number, help="Certificate's "
                       "epsilon, in (0, 1). (default: 0.05)")] = None,
    delta: Annotated[float | None, Opt("--delta", parser=number, help="Certificate's delta "
                     "(one minus its confidence), in (0, 1). (default: 1e-3)")] = None,
    bound: Annotated[BoundKind | None, Opt("--bound", help="worst-case or estimate. "
                     "(default: worst-case)")] = None,
    population: Annotated[Path | None, Opt("--population", help="Robot population file "
                          "(TOML/JSON). (default: the preset's robots)")] = None,
    preset: PresetOpt = None,
    roster: Annotated[Path | None, Opt("--roster", help="CSV naming the groups: columns "
                      "'folder' (or 'file') and 'group'.")] = None,
    chunk_size: Annotated[int, Opt("--chunk-size", parser=whole(1, 1_000_000),
                          help="Robots per chunk.")] = DEFAULT_CHUNK,
    workers: Annotated[int | None, Opt("--workers", parser=whole(1, 64), help="Run the "
                       "certificates on a local Dask cluster of N worker processes.")] = None,
    scheduler: Annotated[str | None, Opt("--scheduler", parser=scheduler_address,
                         help="Run the certificates on an "
                         "existing Dask cluster, e.g. tcp://host:8786.")] = None,
    store: Annotated[str | None, Opt("--store", help="Keep each design's chunks (Parquet) "
                     "here; a rerun resumes from them.")] = None,
    out: Annotated[str, Opt("--out", help="Write grade.csv, marks.csv, grade.html, "
                   "grade.json and summary.png here (checked before the runs).")
                   ] = "out/grade",
    json_out: Annotated[bool, Opt("--json", help="Print grade.json on stdout.")] = False,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Grade every submission of FOLDER under the instructor's conditions: the controller
    graded, each spec's verdict and margin over the same hidden-seed robots, the box
    certificate, feedback, marks and copies flagged.

    Exits 2 when any submission could not be read, else 1 when any design fails, else 0."""
    from ev3drive.io.digest import stamp_digest
    from ev3drive.lab.grading import find_submissions, grade_class, store_key, write_tables
    from ev3drive.plots.common import save_figure
    from ev3drive.plots.grading import plot_grade_summary
    from ev3drive.validate.certificate import certify_population
    from ev3drive.validate.runner import open_client

    if workers is not None and scheduler is not None:
        raise ParameterError("--workers", workers, "give --workers or --scheduler, not both")
    from ev3drive.lab.grading import load_conditions

    cond = load_conditions(conditions, seed=seed, epsilon=epsilon, delta=delta,
                           bound=None if bound is None else bound.value,
                           population=population, preset=preset_name(preset))
    out_path = check_out_dir("--out", out)
    store_path = check_out_dir("--store", store) if store is not None else None
    subs, skipped = find_submissions(folder, roster)
    if not subs:
        raise ParameterError("DIR", str(folder), "holds no submissions (design files "
                             ".toml/.json/.m or lab folders)")
    for line in skipped:
        note(line)

    def run(design: Any, client: Any, threads: int | None) -> Any:
        return certify_population(design, epsilon=cond.plan.epsilon, delta=cond.plan.delta,
                                  bound=cond.plan.bound, population=cond.population,
                                  seed=cond.seed, chunk_size=chunk_size, client=client,
                                  threads=threads,
                                  store=None if store_path is None
                                  else store_path / store_key(design))

    with open_client(workers, scheduler) as (client, threads):
        grade = grade_class(subs, cond, skipped=skipped,
                            run=lambda d: run(d, client, threads),
                            on_row=lambda i, n, s: note(f"[{i}/{n}] {s.file}"))
    doc = {**grade.to_dict(), "versions": versions(), "folder": str(folder),
           "condition_lines": cond.lines(), "counts": grade.counts_line(),
           "exit_code": grade.exit_code}
    doc = stamp_digest(doc)
    with staged_output(out_path, owner="grade") as stage:
        write_json(stage / "grade.json", doc)
        write_tables(grade, stage)
        save_figure(plot_grade_summary(grade.summary), stage / "summary")
        (stage / "grade.html").write_text(_html(doc, "summary.png"), encoding="utf-8")
    if json_out:
        print_json(doc)
    else:
        for line in cond.lines():
            out_console.print(escape(line), soft_wrap=True, highlight=False)
        t = Table(title=f"{len(grade.rows)} submissions, {cond.plan.n_robots} robots each")
        for col in ("group", "file", "controller", "result", "failing", "box", "copy"):
            t.add_column(col, overflow="fold")
        for r in grade.rows:
            ctrl = r.design.controller.describe() if r.design is not None else ""
            box = "" if r.box is None else ("holds" if r.box["passed"] else "fails")
            t.add_row(escape(r.submission.group), escape(r.submission.file), escape(ctrl),
                      {"pass": "[green]pass[/]", "fail": "[red]fail[/]"}.get(
                          r.status, "[yellow]unreadable[/]"),
                      escape(r.failing_text or ("see below" if r.reason else "")), box,
                      "yes" if r.copies else "")
        out_console.print(t)
        for r in grade.rows:
            if r.status == "unreadable":
                out_console.print(escape(f"unreadable: {r.submission.file}: {r.reason}"),
                                  soft_wrap=True, highlight=False)
        devs = [(r.submission.file, d) for r in grade.rows if r.design is not None
                for d in r.design.deviations]
        for f, d in devs:
            out_console.print(escape(f"deviation, not applied: {f}: {d}"), soft_wrap=True,
                              highlight=False)
        clusters = grade.summary["cluster_files"]
        for c in clusters:
            out_console.print(escape(f"same controller: {', '.join(c)}"), soft_wrap=True,
                              highlight=False)
        out_console.print(escape(grade.counts_line()), soft_wrap=True, highlight=False)
        out_console.print(f"wrote {escape(str(out_path / 'grade.csv'))}, marks.csv, "
                          "grade.html, grade.json, summary.png", soft_wrap=True)
    if grade.exit_code:
        raise typer.Exit(code=grade.exit_code)
