"""``ev3drive report``: rebuild the report from the lab's results and its section templates,
without rerunning the lab."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ev3drive.apps.cli.app import app, handle_errors, note, out_console, print_json
from ev3drive.apps.cli.options import LabOpt, MaxFileMbOpt
from ev3drive.errors import ParameterError


def _results_file(from_: Path | None, lab: Path | None) -> tuple[Path, object]:
    """The results file and the lab (or None) a build reads."""
    from ev3drive.lab import find_lab

    if lab is not None:
        state = find_lab(lab)
        results = state.root / "results.json"
        if from_ is not None and from_.resolve() != results.resolve():
            raise ParameterError("--from", str(from_), f"is not the results of --lab {lab} "
                                 f"({results}): give one of them")
        if from_ is None and not results.is_file():
            raise ParameterError("--lab", str(lab), "holds no results.json yet: run "
                                 f"`ev3drive workshop --out {lab}` first")
        return results, state
    if from_ is not None:
        folder = from_.parent
        state = find_lab(folder) if (folder / "lab.toml").is_file() else None
        return from_, state
    state = find_lab(None)
    if state is None:
        raise ParameterError("--lab", str(Path.cwd()), "holds no lab.toml: give --lab DIR "
                             "(a folder `ev3drive workshop --out DIR` wrote) or --from "
                             "results.json")
    return state.root / "results.json", state


@app.command("report")
@handle_errors
def report_cmd(
    from_: Annotated[Path | None, typer.Option("--from", help="The workshop's results.json; "
                     "the report is written beside it, in report/ (default: the lab's).")
                     ] = None,
    lab: LabOpt = None,
    author: Annotated[str | None, typer.Option("--author", help="Title block: author "
                      "name(s), several separated by ';' (default: the lab's).")] = None,
    group: Annotated[str | None, typer.Option("--group", help="Title block: group.")] = None,
    date: Annotated[str | None, typer.Option("--date", help="Title block: date, YYYY-MM-DD."
                                             )] = None,
    reset: Annotated[list[str] | None, typer.Option("--reset", help="Restore the reference "
                     "text of a section's template (I-V, 1-5, a name such as conclusions, or "
                     "all; repeat for several), then build.")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print what was written as JSON.")
                        ] = False,
    handout: Annotated[bool, typer.Option("--handout-map", help="Print, as a Markdown table, "
                       "where the report answers each item of the handout (no files "
                       "written).")] = False,
    compare: Annotated[Path | None, typer.Option("--compare", help="The output of "
                       "`ev3drive compare-designs --json` (or its compare.json): adds the "
                       "'Beyond proportional control' comparison to section V.")] = None,
    map_: Annotated[Path | None, typer.Option("--map", help="The map.json of `ev3drive map "
                    "--out DIR`: adds the pass-rate map (figure and paragraph) to section "
                    "IV.")] = None,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Rebuild report/report.html and report/report.pdf from the lab's results, its figures
    and its section templates (report/templates/*.md.j2, written on the first build), in
    seconds (no simulation is rerun): edit a template, run this, read again. Your edits are
    never overwritten; --reset SECTION restores the reference text."""
    from ev3drive.io.digest import verify_results_digest
    from ev3drive.report.build import check_report_meta, load_results, rebuild_report
    from ev3drive.report.pdf import PageLimitError
    from ev3drive.report.templates import TEMPLATE_DIR, section_key

    results_path, state = _results_file(from_, lab)
    for name in reset or ():
        if name.strip().lower() != "all":
            section_key(name)  # refuse a bad name before anything is read or written
    meta_given = check_report_meta({"author": author, "group": group, "date": date})
    option = "--from" if from_ is not None else "--lab"
    res = load_results(results_path, option)  # its schema first: then its digest
    verify_results_digest(res, f"{option} {results_path}")
    folder = results_path.parent
    if compare is not None:
        from ev3drive.report.build import load_compare

        # the comparison joins the results the report reads (not the results file itself)
        res = {**res, "comparison": load_compare(compare)}
    if map_ is not None:
        from ev3drive.report.build import load_map

        res = {**res, "pass_rate_map": load_map(map_, res)}
    templates = folder / TEMPLATE_DIR
    if handout:
        from ev3drive.report.content import build_report, handout_map

        rows = handout_map(build_report(res, folder, templates=templates))
        lines = ["| handout item | where in the report |", "|---|---|"]
        lines += [f"| {item} | {where} |" for item, where in rows]
        typer.echo("\n".join(lines))
        return
    lines = _source_lines(state, res, results_path, templates)
    try:
        written = rebuild_report(res, folder, lab=state, meta=meta_given, reset=reset or (),
                                 say=note)
    except (KeyError, TypeError, IndexError) as exc:
        # the schema holds what every section reads at its top; an entry deeper down that is
        # missing or of another type is still the file's fault, not the tool's
        from ev3drive.io.results import ResultsFileError

        raise ResultsFileError.about(f"{option} {results_path}", "an entry the report reads is "
                             f"missing or malformed ({type(exc).__name__}: {exc}); rerun "
                             "`ev3drive workshop`") from None
    except PageLimitError as exc:
        added = [opt for opt, given in (("--compare", compare), ("--map", map_)) if given]
        if not added:
            raise
        # name the options whose parts the 6 pages could not take
        what = ("The parts these options add do not fit together: give one of them"
                if len(added) > 1 else "The part this option adds does not fit")
        raise PageLimitError(f"{' and '.join(added)}: {exc}. {what} (nothing was "
                             "written).") from None
    for w in written["warnings"]:
        note(f"warning: {w}")
    if json_out:
        print_json({**written, "sources": {"results": str(results_path),
                                           "templates": str(templates),
                                           "lab": None if state is None else str(state.root),
                                           "lines": lines}})
        return
    from ev3drive.apps.cli.common import print_sources

    print_sources(lines)
    out_console.print(f"report written: {folder / written['pdf']} "
                      f"({written['pdf_pages']} pages) and {folder / written['html']}",
                      markup=False, highlight=False)


def _source_lines(state: object, res: dict, results: Path, templates: Path) -> list[str]:
    """Where the build's inputs come from: the lab's resolution (robot, model), the gain the
    results validated, the results file and the templates (which sections are the
    student's)."""
    from ev3drive.report.templates import load_templates

    lines = []
    if state is not None:
        from ev3drive.lab import resolve

        lines += resolve(lab=state).lines(controllers="none", conditions=False, robot=True)
    ch = res["design"].get("chosen") or {}
    if "kc" in ch:
        lines.append(f"controller: Kc = {ch['kc']:.4g} ({ch.get('source', 'the results')}), "
                     "as the results validated it")
    lines.append(f"results: {results}")
    edited = [t.key for t in load_templates(templates) if t.edited]
    lines.append(f"templates: {templates} (" + (f"edited: {', '.join(edited)}" if edited
                                                else "the reference text") + ")")
    return lines
