"""``ev3drive report --from results.json``: rebuild the report without rerunning the lab."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ev3drive.apps.cli.app import app, handle_errors, out_console, print_json


@app.command("report")
@handle_errors
def report_cmd(
    from_: Annotated[Path, typer.Option("--from", help="The workshop's results.json; the "
                     "report is written beside it, in report/.")],
    author: Annotated[str | None, typer.Option("--author", help="Title block: author "
                      "name(s), several separated by ';' (default: the workshop's).")] = None,
    group: Annotated[str | None, typer.Option("--group", help="Title block: group.")] = None,
    date: Annotated[str | None, typer.Option("--date", help="Title block: date, YYYY-MM-DD."
                                             )] = None,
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
) -> None:
    """Rebuild report/report.html and report/report.pdf from an existing results file and its
    figures, in seconds (no simulation is rerun): edit the prose layer, run this, read again."""
    from ev3drive.io.digest import verify_results_digest
    from ev3drive.report.build import check_report_meta, load_results, write_report
    from ev3drive.report.pdf import PageLimitError

    res = load_results(from_)
    verify_results_digest(res, f"--from {from_}")
    if compare is not None:
        from ev3drive.report.build import load_compare

        # the comparison joins the results the report reads (not the results file itself)
        res = {**res, "comparison": load_compare(compare)}
    if map_ is not None:
        from ev3drive.report.build import load_map

        res = {**res, "pass_rate_map": load_map(map_, res)}
    if handout:
        from ev3drive.report.content import build_report, handout_map

        rows = handout_map(build_report(res, from_.parent))
        lines = ["| handout item | where in the report |", "|---|---|"]
        lines += [f"| {item} | {where} |" for item, where in rows]
        typer.echo("\n".join(lines))
        return
    meta = dict(res.get("report_meta") or {})
    meta.update(check_report_meta({"author": author, "group": group, "date": date}))
    try:
        written = write_report(res, from_.parent, meta)
    except PageLimitError as exc:
        added = [opt for opt, given in (("--compare", compare), ("--map", map_)) if given]
        if not added:
            raise
        # name the options whose parts the 6 pages could not take
        what = ("The parts these options add do not fit together: give one of them"
                if len(added) > 1 else "The part this option adds does not fit")
        raise PageLimitError(f"{' and '.join(added)}: {exc}. {what} (nothing was "
                             "written).") from None
    if json_out:
        print_json(written)
        return
    out_console.print(f"report written: {from_.parent / written['pdf']} "
                      f"({written['pdf_pages']} pages) and {from_.parent / written['html']}",
                      markup=False, highlight=False)
