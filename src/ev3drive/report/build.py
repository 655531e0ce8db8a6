"""Write the report (HTML and PDF) from a results document: the workshop's last stage, and
``ev3drive report --from results.json`` on its own.

Rebuilding from a results file needs only that file and the figures it names (the paths in
``results["figures"]`` are relative to the file's folder): no simulation is rerun, so a student
can edit the section templates (:mod:`ev3drive.report.templates`) and see the report again in
seconds.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ev3drive.errors import Ev3DriveError
from ev3drive.io.title_block import REPORT_META_KEYS, check_report_meta

__all__ = ["LabReport", "build_lab_report", "rebuild_report", "write_report", "load_results",
           "load_compare", "load_map", "check_report_meta",
           "section_lengths", "REPORT_META_KEYS", "MAP_FIGURE", "PAGE_LIMIT"]

#: The handout's page limit.
PAGE_LIMIT = 6
#: Where ``ev3drive report --map`` draws the map's figure (relative to the results' folder).
MAP_FIGURE = "report/figures/map.png"


def load_results(path: str | Path, option: str = "--from") -> dict[str, Any]:
    """Read a workshop ``results.json`` by its schema (:func:`ev3drive.io.results.read_results`),
    refusing anything else with a message naming ``option``, the file and the entry."""
    from ev3drive.io.results import read_results

    return read_results(path, option=option, kinds=("ev3drive.workshop",))


def _compare_problem(doc: Any) -> str | None:
    """What is missing from a compare-designs document (None: it has what the report reads)."""
    if not isinstance(doc, dict) or doc.get("command") != "compare-designs":
        got = doc.get("command") if isinstance(doc, dict) else type(doc).__name__
        return (f"not an `ev3drive compare-designs --json` file (its \"command\" is {got!r}, "
                "expected 'compare-designs')")
    for key in ("designs", "timings", "ranges", "headline", "metric", "min_headroom"):
        if key not in doc:
            return f"has no {key!r}"
    if len(doc["timings"]) != 2 or not doc["designs"]:
        return "needs two timings and at least one design"
    for i, d in enumerate(doc["designs"]):
        try:
            certs = d["optimum"]["certificates"]
            if len(certs) != 2 or len(d["detailed"]) != 2 or "family" not in d:
                return f"design {i} needs a family, two certificates and two detailed runs"
            for c in certs:
                for k in ("min_headroom", "tracking_rms_deg"):
                    c[k]  # noqa: B018 - presence check
        except (KeyError, TypeError) as exc:
            return f"design {i} has no {exc}"
    return None


def _read_option_json(option: str, p: Path, what: str) -> Any:
    """The JSON document of file ``p`` given to ``option``; a missing, unreadable or non-JSON
    file is refused naming the option, the file and ``what`` to give instead."""
    from ev3drive.io.files import read_user_bytes

    if not p.exists():
        raise Ev3DriveError(f"{option} {p}: no such file (give {what})")
    raw = read_user_bytes(p, option=option, kind="results file")  # a pipe or device: refused
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise Ev3DriveError(f"{option} {p}: not JSON ({exc})") from None


def load_compare(path: str | Path) -> dict[str, Any]:
    """Read the output of ``ev3drive compare-designs --json`` (or its ``compare.json``) for
    ``ev3drive report --compare``, refusing anything else with a message naming it."""
    p = Path(path)
    doc = _read_option_json("--compare", p, "the output of `ev3drive compare-designs --json`")
    problem = _compare_problem(doc)
    if problem is not None:
        raise Ev3DriveError(f"--compare {p}: {problem}")
    return doc


def load_map(path: str | Path, results: dict[str, Any]) -> dict[str, Any]:
    """Read the ``map.json`` of ``ev3drive map --out DIR`` for ``ev3drive report --map``,
    refusing anything else with a message naming it.

    Parameters
    ----------
    path : str or Path
        The map file.
    results : dict
        The workshop's results: the design placed on the map is their recommended gain
        (``None`` when no gain was feasible) at the lab's sample period.

    Returns
    -------
    dict
        What the report reads (``results["pass_rate_map"]``): ``file`` (the map's name),
        ``figure`` (:data:`MAP_FIGURE`), ``summary``
        (:meth:`~ev3drive.validate.passmap.PassRateMap.summary` at the design) and ``map``
        (the validated map, :meth:`~ev3drive.validate.passmap.PassRateMap.to_dict`).

    Raises
    ------
    Ev3DriveError
        Naming ``--map`` and the file: missing, unreadable, not JSON, or a document
        :meth:`~ev3drive.validate.passmap.PassRateMap.from_dict` refuses (another kind,
        a missing field, arrays of the wrong shape...) or whose axes do not increase.
    """
    from ev3drive.validate.passmap import PassRateMap

    p = Path(path)
    data = _read_option_json("--map", p, "the map.json of `ev3drive map --out DIR`")
    try:
        m = PassRateMap.from_dict(data, "map")
        m.require_increasing_axes("map")
    except Ev3DriveError as exc:
        raise Ev3DriveError(f"--map {p}: {exc}") from None
    kc = results["design"]["interval"]["recommended_kc"]
    return {"file": p.name, "figure": MAP_FIGURE,
            "summary": m.summary(kc, results["lab"]["ts_s"]), "map": m.to_dict()}


def section_lengths(doc: Any) -> list[tuple[str, int, int]]:
    """``(section, words, figures)`` of every section, longest first: what a warning about
    the page limit names."""
    from ev3drive.report.document import BulletList, Figure, Paragraph, Table, roman

    rows = []
    for i, sec in enumerate(doc.sections, start=1):
        words = 0
        for b in sec.blocks:
            texts = ([b.text] if isinstance(b, Paragraph) else list(b.items)
                     if isinstance(b, BulletList) else [b.caption]
                     if isinstance(b, Figure | Table) else [])
            words += sum(len(t.split()) for t in texts)
        figs = sum(isinstance(b, Figure) for b in sec.blocks)
        rows.append((f"{roman(i)} {sec.title}", words, figs))
    return sorted(rows, key=lambda r: -r[1])


def write_report(results: dict[str, Any], out_dir: str | Path,
                 meta: dict[str, str] | None = None, *,
                 templates: str | Path | None = None) -> dict[str, Any]:
    """Render ``out_dir/report/report.html`` and ``report.pdf`` and check them.

    Parameters
    ----------
    results : dict
        The workshop's results document (figure paths relative to ``out_dir``); with a
        ``pass_rate_map`` entry (:func:`load_map`) the map's figure is drawn first, as
        ``out_dir/`` :data:`MAP_FIGURE`. The lab's newest run that ``ev3drive brick verify``
        judged joins it as ``brick_run`` (:func:`ev3drive.lab.runs.latest_verified_run`):
        section IV then carries the real run beside the simulated one.
    out_dir : str or Path
        The workshop's output folder (the lab).
    meta : dict, optional
        ``author``, ``group``, ``date`` for the title block (see
        :func:`ev3drive.report.content.build_report`).
    templates : str or Path, optional
        The lab's template folder (``LAB/report/templates``); without it (or for a section
        whose file is not there) the reference text.

    Returns
    -------
    dict
        ``html``, ``pdf`` (relative paths), ``pdf_pages``, ``figures``, ``edited`` (the
        sections whose template differs from the reference) and ``warnings``.

    Raises
    ------
    PageLimitError
        If the reference text is longer than 6 pages (:func:`ev3drive.report.pdf.render_pdf`);
        then neither file is written, nor the map's figure. A report that the student's
        edited templates make longer is written, with a warning naming its page count and the
        longest sections.
    TemplateError
        A template that cannot be rendered (naming its file and line); nothing is written.
    Ev3DriveError
        If a figure is missing or any text or figure would print below 7 pt
        (:func:`ev3drive.report.checks.check_report`).
    """
    from ev3drive.report.checks import check_report
    from ev3drive.report.content import build_report
    from ev3drive.report.html import render_html
    from ev3drive.report.pdf import render_pdf

    out = Path(out_dir)
    if "brick_run" not in results:
        from ev3drive.lab.runs import latest_verified_run

        brick = latest_verified_run(out)  # the lab's real run, beside the simulated one
        if brick is not None:
            results = {**results, "brick_run": brick}
    for key, rel in results["report_figures"].items():
        if not (out / rel).is_file():
            raise Ev3DriveError(f"report figure {key!r} missing: {out / rel}")
    pm = results.get("pass_rate_map")
    drawn: Path | None = None
    if pm is not None:  # ev3drive report --map: the figure is drawn from the map itself
        from ev3drive.plots.paper import write_pass_rate_map
        from ev3drive.validate.passmap import PassRateMap

        m = PassRateMap.from_dict(pm["map"], "map")
        drawn = write_pass_rate_map(out / pm["figure"], m, pm["summary"]["design_kc"],
                                    pm["summary"]["design_ts_s"])
    from ev3drive.report.templates import load_templates

    doc = build_report(results, out, meta, templates=None if templates is None
                       else Path(templates))
    edited = [t.key for t in load_templates(templates) if t.edited]
    rdir = out / "report"
    try:
        # The PDF first: it refuses a report over the page limit before writing anything, so
        # a refused rebuild (report --compare/--map) leaves the previous HTML and PDF as they
        # were. Formula images go to the user's cache (keyed by content): a rerun draws none.
        # a real run adds to the reference text, which fills the handout's pages: written
        # with a warning, as an edited report is, for the student to shorten
        pages = render_pdf(doc, rdir / "report.pdf",
                           over_limit=bool(edited) or "brick_run" in results)
        html = render_html(doc, rdir / "report.html")
    except Ev3DriveError:
        if drawn is not None:
            drawn.unlink(missing_ok=True)  # the map's figure belongs to the refused report
        raise
    figures = [f.path for f in doc.figures()]
    warnings = []
    if pages > PAGE_LIMIT:
        longest = "; ".join(f"{name} ({words} words, {_figs(n)})"
                            for name, words, n in section_lengths(doc)[:2])
        warnings.append(f"the report has {pages} pages, more than the handout's limit of "
                        f"{PAGE_LIMIT}: the longest sections are {longest}"
                        + ("; the run on the brick adds a paragraph and a figure to section IV "
                           "(report/templates/4-testing.md.j2)" if "brick_run" in results
                           else ""))
    problems = check_report(html, rdir / "report.pdf", figures,
                            max_pages=max(pages, PAGE_LIMIT))
    if problems:
        raise Ev3DriveError("the report failed its checks: " + "; ".join(problems))
    return {"html": "report/report.html", "pdf": "report/report.pdf", "pdf_pages": pages,
            "figures": [str(Path(p).relative_to(out)) for p in figures],
            "edited": edited, "warnings": warnings}


def _figs(n: int) -> str:
    return f"{n} figure" + ("" if n == 1 else "s")


def rebuild_report(results: dict[str, Any], folder: Path, *, lab: Any = None,
                   meta: dict[str, str] | None = None, reset: Sequence[str] = (),
                   say: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Rebuild the report in ``folder`` from ``results`` and the lab's templates, as
    ``ev3drive report`` does (no simulation is rerun).

    The title block is the results', then the lab's ``[report]``, then ``meta`` (already
    checked); the sections named in ``reset`` get their reference text back; a missing
    template is written (the student's to edit); then :func:`write_report`.

    Parameters
    ----------
    results : dict
        The results document, its digest verified by the caller.
    folder : Path
        The results' folder (the lab); the report goes to ``folder/report/``.
    lab : LabState, optional
        The lab, whose ``[report]`` table fills the title block.
    meta : dict, optional
        Title-block values the user gave (they win).
    reset : sequence of str
        Sections whose template to restore (``I``-``V``, ``1``-``5``, a name, or ``all``).
    say : callable, optional
        Called with a note for each template restored or written.

    Returns
    -------
    dict
        What :func:`write_report` returns.
    """
    from ev3drive.report.templates import TEMPLATE_DIR, ensure_templates, reset_templates

    title = dict(results.get("report_meta") or {})
    if lab is not None:
        title.update(check_report_meta(lab.table("report"), f"{lab.file} [report]"))
    title.update(meta or {})
    note = say or (lambda _text: None)
    for p in reset_templates(folder, list(reset)) if reset else []:
        note(f"restored the reference text: {p}")
    for p in ensure_templates(folder):
        note(f"wrote the template {p} (yours to edit)")
    return write_report(results, folder, title, templates=folder / TEMPLATE_DIR)


@dataclass(frozen=True)
class LabReport:
    """A lab's report as :func:`build_lab_report` wrote it.

    Attributes
    ----------
    pdf, html : Path
        The report's two files (``LAB/report/report.pdf`` and ``report.html``).
    pages : int
        The PDF's page count.
    templates : Path
        The section templates it was written from (``LAB/report/templates``; edit them and
        build again).
    edited : tuple of str
        The sections whose template differs from the reference text.
    warnings : tuple of str
        What the build warns about (a report over the handout's 6 pages).
    """

    pdf: Path
    html: Path
    pages: int
    templates: Path
    edited: tuple[str, ...]
    warnings: tuple[str, ...]


def build_lab_report(lab: Any, *, author: str | None = None, group: str | None = None,
                     date: str | None = None, reset: Sequence[str] = ()) -> LabReport:
    """Rebuild a lab's report from its results and its section templates, as
    ``ev3drive report --lab LAB``: in seconds, no simulation rerun; the student's edited
    templates are kept.

    Parameters
    ----------
    lab : LabState or path
        The lab (``ev3drive.open_lab``); it must hold the workshop's ``results.json``
        (``ev3drive workshop --out LAB`` writes it, validating the lab's chosen Kc).
    author, group, date : str, optional
        The title block (default: the lab's ``[report]`` table); ``date`` as YYYY-MM-DD.
    reset : sequence of str
        Sections whose template gets its reference text back first (``I``-``V``, ``1``-``5``,
        a name such as ``conclusions``, or ``all``).

    Returns
    -------
    LabReport

    Raises
    ------
    ParameterError
        No results in the lab yet, an unknown section, or a bad title block.
    TemplateError
        A template that names a missing result (its file and line); nothing is written.
    """
    from ev3drive.errors import ParameterError
    from ev3drive.io.digest import verify_results_digest
    from ev3drive.lab.state import LabState, load_lab
    from ev3drive.report.templates import TEMPLATE_DIR, section_key

    state = lab if isinstance(lab, LabState) else load_lab(os.fspath(lab))
    results_path = state.root / "results.json"
    if not results_path.is_file():
        raise ParameterError("lab", str(state.root), "holds no results.json yet: run "
                             f"`ev3drive workshop --out {state.root}` first")
    for name in reset:
        if name.strip().lower() != "all":
            section_key(name)  # refuse a bad name before anything is read or written
    meta = check_report_meta({"author": author, "group": group, "date": date},
                             "author/group/date")
    res = load_results(results_path)
    verify_results_digest(res, results_path)
    written = rebuild_report(res, state.root, lab=state, meta=meta, reset=reset)
    return LabReport(pdf=state.root / written["pdf"], html=state.root / written["html"],
                     pages=int(written["pdf_pages"]), templates=state.root / TEMPLATE_DIR,
                     edited=tuple(written["edited"]), warnings=tuple(written["warnings"]))
