"""The whole lab in one command: verdicts read from results.json, files, reproducibility.

The workshop runs in subprocesses (two in all, under different PYTHONHASHSEED values: the
suite's shared run of tests/conftest.py and one here), so the reproducibility test compares two
processes, as a grader re-running the command would: a run in the same process as the first
cannot see anything that follows the hash seed (the sympy text of y(t) did, before the formulas
were canonical). The second process runs the same command with the same options but draws
only the report's figures (``run_workshop(lab_figures=False)``, a fifth of the figures' cost):
every number, the report's figures (inside the HTML and the PDF) and its formulas are what it
compares; the stage figures' bytes are the figure processes' own case
(tests/test_figure_worker.py).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app

runner = CliRunner()


def _env(hash_seed: str) -> dict[str, str]:
    return {**os.environ, "PYTHONHASHSEED": hash_seed, "MPLBACKEND": "Agg"}


# The console entry with the workshop drawing only the report's figures: the same command,
# options and output folder otherwise (the option is the library's, the command has none).
_REPORT_FIGURES_ONLY = """
import functools, sys
import ev3drive.apps.workshop as w
w.run_workshop = functools.partial(w.run_workshop, lab_figures=False)
sys.argv = ["ev3drive", "workshop", *sys.argv[1:]]
from ev3drive.__main__ import main
main()
"""


@pytest.fixture(scope="module")
def workshop(finished_workshop: Path, workshop_args: tuple[str, ...], tmp_path_factory
             ) -> Path:
    # The first process is the suite's shared workshop (tests/conftest.py: hash seed 0, the
    # simulator compiled before it); the second process of the reproducibility test runs here,
    # under another hash seed and with an empty formula cache, so it draws every formula itself
    # (the stage figures it leaves out are not what it compares).
    base = tmp_path_factory.mktemp("ws")
    again = base / "again"
    cmd = [sys.executable, "-c", _REPORT_FIGURES_ONLY, "--out", str(again), *workshop_args]
    env = _env("5") | {"EV3DRIVE_CACHE_DIR": str(base / "fresh-cache")}
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          env=env, timeout=900)
    assert proc.returncode == 0, proc.stdout
    _AGAIN[finished_workshop] = again
    _OUTPUT[finished_workshop] = (finished_workshop.parent / "stdout.txt").read_text()
    return finished_workshop


_AGAIN: dict[Path, Path] = {}
_OUTPUT: dict[Path, str] = {}


def test_the_last_lines_say_where_everything_is_and_how_to_start_the_studio(workshop):
    # what `make demo` ends with: each line names a file or folder that exists, from the
    # folder the command ran in (here --out is absolute, so the paths are too)
    last = _OUTPUT[workshop].rstrip("\n").splitlines()[-5:]
    assert [ln.split(":")[0] for ln in last] == ["report", "figures", "results", "your text",
                                                "studio"]
    pdf, html = re.match(r"report:\s+(\S+) \((\d) pages\) and (\S+)$", last[0]).group(1, 3)
    assert Path(pdf) == workshop / "report" / "report.pdf" and Path(pdf).is_file()
    assert Path(html) == workshop / "report" / "report.html" and Path(html).is_file()
    assert re.match(r"figures:\s+(\S+)/ ", last[1]).group(1) == str(workshop / "report" /
                                                                        "figures")
    assert any((workshop / "report" / "figures").glob("*.png"))
    assert re.match(r"results:\s+(\S+) ", last[2]).group(1) == str(workshop / "results.json")
    assert f"`ev3drive report --lab {workshop}`" in last[3]
    assert any((workshop / "report" / "templates").glob("*.md.j2"))
    # the studio's command is the one to type from that folder: it names the lab
    assert last[4] == (f"studio:  ev3drive studio --lab {workshop} --open (the design studio, "
                       "in your browser)")


def _results(out: Path) -> dict:
    return json.loads((out / "results.json").read_text())


def test_recommended_feedback_passes_every_spec_per_results_file(workshop):
    r = _results(workshop)
    assert r["passed"] is True
    iv = r["design"]["interval"]
    assert iv["feasible"] and iv["kc_min"] < iv["recommended_kc"] < iv["kc_max"]
    cl = r["validation"]["closed-loop"]
    for part in ("nominal", "disturbance"):
        checks = cl[part]["checks"]
        assert len(checks) == 6 and all(c["passed"] for c in checks)
        kc = cl[part]["controller_left"]["num"][0]
        assert kc == pytest.approx(iv["recommended_kc"])
    assert cl["robustness"]["failed"] == 0 and cl["robustness"]["robots"] == 207


def test_identified_ranges_feed_the_design(workshop):
    r = _results(workshop)
    rg = r["sweep"]["design"]["ranges"]
    assert 6.0 < rg["km_min"] < rg["km0"] < rg["km_max"] < 8.5
    assert 0.07 < rg["tm_min_s"] < rg["tm0_s"] < rg["tm_max_s"] < 0.12
    assert r["design"]["interval"]["lower"]["kc"] == pytest.approx(20.0 / rg["km_min"])
    ranges_file = json.loads((workshop / "identify" / "ranges.json").read_text())
    assert ranges_file["ranges"] == rg
    # the open-loop scheme is not robust: it fails the ramp spec on the detailed robot
    ol = r["validation"]["open-loop"]["nominal"]
    assert not ol["passed"]
    assert {c["spec"] for c in ol["checks"] if not c["passed"]} == {"ramp_error"}


def test_every_named_figure_and_data_file_exists(workshop):
    data = _results(workshop)["data"]
    assert "identify/test.csv" in data and "validation/closed-loop_ramp.csv" in data
    for p in data:
        assert (workshop / p).is_file(), p
    figs = _results(workshop)["figures"]
    names = [p for paths in figs.values() for p in paths]
    assert len(names) >= 20
    for p in names:
        assert (workshop / p).is_file(), p


def test_report_fits_the_page_limit_and_is_offline(workshop):
    from pypdf import PdfReader

    from ev3drive.report.html import network_references

    rep = _results(workshop)["report"]
    pdf = workshop / rep["pdf"]
    pages = len(PdfReader(pdf).pages)  # read back from the file, not from the renderer
    assert 1 <= pages <= 6 and pages == rep["pdf_pages"]
    text = " ".join(p.extract_text() for p in PdfReader(pdf).pages)
    for title in ("Introduction", "System modelling", "Control design",
                  "Implementation and testing", "Conclusions"):
        assert title in text
    for fig in rep["figures"]:
        assert (workshop / fig).is_file(), fig
    html = (workshop / rep["html"]).read_text()
    assert network_references(html) == []
    assert html.count("<img") + html.count("<svg") >= len(rep["figures"])
    # a number in the text comes from the results: the recommended gain, formatted
    kc = _results(workshop)["design"]["interval"]["recommended_kc"]
    assert f"{kc:.3g}" in text


def test_same_seed_gives_identical_results(workshop, tmp_path):
    # another process, another hash seed, formulas drawn afresh: the same results.json, HTML
    # and PDF bytes (the report's figures are inside both)
    from ev3drive.io.digest import stamp_digest
    from ev3drive.io.output import write_json

    again = _AGAIN[workshop]
    assert any((again.parent / "fresh-cache" / "math").glob("*.png"))  # it drew its formulas
    for name in ("identify/ranges.json", "report/report.html", "report/report.pdf"):
        assert (again / name).read_bytes() == (workshop / name).read_bytes(), name
    # results.json: byte for byte the first run's, but for the list of stage figures the
    # second did not draw (and so the digest over it)
    assert _results(again)["figures"] == {} and _results(workshop)["figures"]
    write_json(tmp_path / "results.json", stamp_digest({**_results(workshop), "figures": {}}))
    assert (again / "results.json").read_bytes() == (tmp_path / "results.json").read_bytes()


def test_bad_parameter_file_leaves_nothing(tmp_path):
    bad = tmp_path / "p.toml"
    bad.write_text("[lab]\nTm = -1\n")
    out = tmp_path / "never"
    res = runner.invoke(app, ["workshop", "--params", str(bad), "--out", str(out)])
    assert res.exit_code == 2
    assert not out.exists()


# --- the report an instructor would mark full ------------------------------------------

_NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?![\w.])")
#: Numbers the prose may state as definitions rather than results: spec and section numbers
#: (1-3), "95 %" intervals, the fit figure's 0 % and 100 %, the "-180 deg" of a phase margin,
#: the handout's "times 1 s".
_DEFINITIONS = {"0", "1", "2", "3", "95", "100", "-180"}


def _doc(out: Path):
    from ev3drive.report.content import build_report

    return build_report(_results(out), out)


def test_every_number_the_report_prints_comes_from_the_results(workshop):
    from ev3drive.report.document import parse_inline

    doc = _doc(workshop)
    sourced = [text for _, text in doc.sources]
    assert len(sourced) > 100
    unsourced = []
    for text in doc.texts():
        for sp in parse_inline(text):
            if sp.kind != "text":
                continue  # formulas are sympy's; refs are numbered by the renderer
            for tok in _NUMBER.findall(sp.text.replace("\u00a0", " ")):
                if tok not in _DEFINITIONS and not any(tok in s for s in sourced):
                    unsourced.append((tok, sp.text[:60]))
    assert unsourced == []
    # and the sources are the results' values: spot-check three of them by key
    keys = dict(doc.sources)
    r = _results(workshop)
    kc = r["design"]["interval"]["recommended_kc"]
    assert keys["design/interval/recommended_kc"] == f"{kc:.3g}"
    assert "design/headroom/1/saturation" in keys and "protocol/ramp_window_s" in keys


def test_report_covers_every_handout_item(workshop):
    from ev3drive.report.content import HANDOUT_ITEMS, handout_map

    doc = _doc(workshop)
    rows = handout_map(doc)
    assert len(rows) == len(HANDOUT_ITEMS) >= 16
    assert all(where for _, where in rows)
    labels = {b.label for s in doc.sections for b in s.blocks if getattr(b, "label", None)}
    # the items the issue named as missing are now there
    for lab in ("fig:rl", "eq:cltm", "fig:cllin", "fig:verify", "fig:cmp", "fig:sens",
                "fig:bode", "tab:head"):
        assert lab in labels, lab


def test_the_guide_maps_the_handout_as_the_report_does(workshop):
    from ev3drive.report.content import handout_map

    guide = (Path(__file__).resolve().parents[1] / "docs" / "guide" / "report.md").read_text()
    for item, where in handout_map(_doc(workshop)):
        assert f"| {item} | {where} |" in guide, item


def test_report_prints_nothing_below_seven_points(workshop):
    from pypdf import PdfReader

    from ev3drive.report.checks import MIN_PRINT_PT, pdf_print_sizes

    r = _results(workshop)
    pdf = workshop / r["report"]["pdf"]
    figs = [workshop / p for p in r["report_figures"].values()]
    sizes = pdf_print_sizes(pdf, figs)
    placed = [s for s in sizes if s.kind == "figure"]
    assert len(placed) == len(figs) == 11  # every report figure found in the PDF, measured
    assert min(s.size_pt for s in placed) >= MIN_PRINT_PT
    assert min(s.size_pt for s in sizes if s.kind == "text") >= 9.0  # footer 9, body 11
    # rendered page by page (pdfium, not the writer's own reader): as many pages, none blank
    import numpy as np
    import pypdfium2

    pages = pypdfium2.PdfDocument(str(pdf))
    assert len(pages) == len(PdfReader(pdf).pages) == r["report"]["pdf_pages"] <= 6
    for i in range(len(pages)):
        ink = np.asarray(pages[i].render(scale=0.5).to_pil().convert("L")) < 128
        assert ink.mean() > 0.003, f"page {i + 1} is blank"  # the page number alone: 0.0002


def test_the_legibility_check_catches_a_shrunk_figure(workshop, tmp_path):
    # A figure drawn for 6.7 in and placed at about half that width prints its 7.5 pt labels
    # at under 4 pt.
    from ev3drive.report.checks import check_report
    from ev3drive.report.document import Document, Figure, Section
    from ev3drive.report.pdf import render_pdf

    r = _results(workshop)
    big = workshop / r["report_figures"]["bode"]
    doc = Document("t", (Section("s", (Figure(big, "x", 0.5),)),))
    import ev3drive.report.pdf as pdfmod

    # place it as an ordinary (scaled) figure, not at its print size
    orig = pdfmod.print_width_pt
    pdfmod.print_width_pt = lambda _p: None
    try:
        render_pdf(doc, tmp_path / "r.pdf")
    finally:
        pdfmod.print_width_pt = orig
    problems = check_report(None, tmp_path / "r.pdf", [big])
    assert any(re.search(r"figure 'bode.png' prints at [1-6]\.\d pt, below 7 pt", p)
               for p in problems), problems


def test_ts_table_and_conclusions_state_the_infeasible_loops(workshop):
    r = _results(workshop)
    d = r["design"]
    assert d["ts_study_kc"] == d["interval"]["recommended_kc"]
    bad = [row for row in d["ts_study"] if row["kc_max_box"] <= d["interval"]["kc_min"]]
    from pypdf import PdfReader

    text = " ".join(p.extract_text() for p in PdfReader(workshop / r["report"]["pdf"]).pages)
    text = " ".join(text.split())
    assert bad, "the identified box has no feasible Kc at 10 ms with a sample of delay"
    assert "A slow or late loop has no feasible gain at all" in text
    from ev3drive.report.document import fmt

    for row in bad:
        ms = fmt(1e3 * row["ts_s"], "ms").replace("\u00a0", " ")
        assert f"{ms} with {row['delay_samples']} sample" in text


def test_feedback_is_checked_under_on_brick_timing_and_the_report_says_so(workshop):
    # the Ts study includes the timing model (passes of 6 +/- 1 ms, 1 % 150 ms gaps; a pass
    # that overruns skips to the next grid sample, as the exported programs do): the verdict is
    # verify's under that schedule, and the report's sentence says it with its numbers
    from pypdf import PdfReader

    from ev3drive.apps.workshop import ON_BRICK_TIMING

    r = _results(workshop)
    ob = r["validation"]["closed-loop"]["on_brick_timing"]
    assert ob["timing"] == {"kind": "jitter", "seed": 7, **ON_BRICK_TIMING}
    assert ob["passed"] is all(c["status"] == "pass" for c in ob["checks"])
    text = " ".join(p.extract_text() for p in PdfReader(workshop / r["report"]["pdf"]).pages)
    text = " ".join(text.split())
    head = "1 % of them 150 ms gaps) the recommended gain "
    if ob["passed"]:
        assert head + "passes every specification: ramp error" in text
    else:
        assert head + "fails" in text and "while the reference moves, a gap" in text


def test_report_from_results_rebuilds_the_same_pdf_and_takes_a_title_block(workshop, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(workshop, copy)
    (copy / "report" / "report.pdf").unlink()
    res = runner.invoke(app, ["report", "--from", str(copy / "results.json"), "--json"])
    assert res.exit_code == 0, res.output
    assert (copy / "report" / "report.pdf").read_bytes() == \
        (workshop / "report" / "report.pdf").read_bytes()
    res = runner.invoke(app, ["report", "--from", str(copy / "results.json"), "--author",
                              "A. Student; B. Student", "--group", "Tue-3", "--date",
                              "2026-12-16"])
    assert res.exit_code == 0, res.output
    from pypdf import PdfReader

    first = PdfReader(copy / "report" / "report.pdf").pages[0].extract_text()
    assert "Group Tue-3 · 2026-12-16" in first and "A. Student, B. Student" in first
    assert "reference solution" not in first


@pytest.mark.parametrize(("args", "message"), [
    (["--date", "2026-13-45"], "report date = '2026-13-45' is not a date YYYY-MM-DD"),
    (["--group", "x" * 201], "must be one line of 1 to 200 characters"),
])
def test_bad_title_block_is_refused_before_anything_runs(args, message, tmp_path):
    out = tmp_path / "never"
    res = runner.invoke(app, ["workshop", "--out", str(out), *args])
    assert res.exit_code == 2
    assert message in " ".join(res.output.split())
    assert not out.exists()


def test_report_from_a_file_that_is_not_results(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text('{"kind": "something"}')
    res = runner.invoke(app, ["report", "--from", str(bad)])
    assert res.exit_code == 2
    assert res.stderr.strip() == (f"error: --from {bad}: kind = 'something': is not a results "
                                  "file ev3drive reads (expected 'ev3drive.workshop' or "
                                  "'ev3drive.grade')")
    res = runner.invoke(app, ["report", "--from", str(tmp_path / "none.json")])
    assert res.exit_code == 2
    assert res.stderr.strip() == f"error: --from = {str(tmp_path / 'none.json')!r}: no such file"


def test_report_repeats_no_sentence_and_starts_none_with_an_identifier(workshop):
    from ev3drive.report.document import parse_inline

    doc = _doc(workshop)
    plain = " ".join("".join(sp.text for sp in parse_inline(t)) for t in doc.texts())
    sentences = [s.strip() for s in re.split(r"(?<=[.;:])\s+", plain) if len(s.strip()) > 40]
    repeated = sorted({s for s in sentences if sentences.count(s) > 1})
    assert repeated == []
    # no raw result keys ("open-loop-disturbance:") or "+0 / +0" offsets in the prose
    assert "-disturbance" not in plain and "+0 / +0" not in plain


def test_title_block_from_a_params_toml(tmp_path):
    # the [report] table of a parameter file is read by the workshop only; bad keys refused
    bad = tmp_path / "p.toml"
    bad.write_text('[report]\nauthor = "A"\nteacher = "B"\n')
    out = tmp_path / "never"
    res = runner.invoke(app, ["workshop", "--params", str(bad), "--out", str(out)])
    assert res.exit_code == 2
    assert "report.teacher" in res.output and not out.exists()
    from ev3drive.io.paramfile import load_param_file
    from ev3drive.report.build import check_report_meta

    good = tmp_path / "g.toml"
    good.write_text('[report]\nauthor = "A. Student"\ngroup = "G1"\ndate = "2026-12-16"\n')
    meta = check_report_meta(dict(load_param_file(good).data)["report"], "g.toml [report]")
    assert meta == {"author": "A. Student", "group": "G1", "date": "2026-12-16"}


# --- report --compare: the controller families in the report --------------------------


@pytest.fixture(scope="module")
def small_compare(tmp_path_factory) -> Path:
    """A small ``compare-designs --json`` output: three families, 3 + 7 robots, short search."""
    res = runner.invoke(app, ["compare-designs", "--families", "p,pi,2dof", "--robots", "3",
                              "--evals", "4", "--json", "--out",
                              str(tmp_path_factory.mktemp("cmp") / "c")])
    assert res.exit_code == 0, res.output
    path = tmp_path_factory.mktemp("cmpfile") / "compare.json"
    path.write_text(res.stdout)
    return path


def test_report_compare_adds_the_families_within_six_pages(workshop, small_compare, tmp_path):
    import shutil

    from pypdf import PdfReader

    from ev3drive.report.content import build_report
    from ev3drive.report.document import fmt, parse_inline

    copy = tmp_path / "copy"
    shutil.copytree(workshop, copy)
    res = runner.invoke(app, ["report", "--from", str(copy / "results.json"), "--compare",
                              str(small_compare), "--json"])
    assert res.exit_code == 0, res.output
    written = json.loads(res.stdout)
    pdf = copy / "report" / "report.pdf"
    assert written["pdf_pages"] == len(PdfReader(pdf).pages) <= 6
    text = " ".join(p.extract_text() for p in PdfReader(pdf).pages)
    assert "Beyond proportional control." in text
    assert "Families optimised for the worst tracking RMS, at 5.0 ms / at 10 ms with 1 " \
        "sample of delay." in " ".join(text.split())
    # every number of the subsection comes from compare.json through Sources
    cmp = json.loads(small_compare.read_text())
    results = {**_results(workshop), "comparison": cmp}
    doc = build_report(results, workshop)
    keys = dict(doc.sources)
    blocks = doc.sections[-1].blocks[-2:]
    texts = [blocks[0].text, blocks[1].caption, *blocks[1].header,
             *(c for row in blocks[1].rows for c in row)]
    comp = [t for k, t in doc.sources if k.startswith("comparison/")]
    unsourced = [tok for t in texts for sp in parse_inline(t) if sp.kind == "text"
                 for tok in _NUMBER.findall(sp.text.replace("\u00a0", " "))
                 if tok not in _DEFINITIONS and not any(tok in s for s in comp)]
    assert unsourced == []
    rows = {r[0]: r for r in blocks[1].rows}
    assert list(rows) == ["p", "pi", "2dof"]
    c2 = cmp["designs"][2]["optimum"]["certificates"]
    assert keys["comparison/designs/2/optimum/certificates/0/min_headroom"] == \
        fmt(100 * c2[0]["min_headroom"], "%")
    assert rows["2dof"][4] == " / ".join(str(d["robots_failed"])
                                         for d in cmp["designs"][2]["detailed"])
    n_rob = cmp["designs"][0]["detailed"][0]["robots"]
    assert blocks[1].header[4] == f"robots failing (of {n_rob})" == "robots failing (of 10)"
    # without --compare the report is the workshop's again, byte for byte
    res = runner.invoke(app, ["report", "--from", str(copy / "results.json")])
    assert res.exit_code == 0, res.output
    assert pdf.read_bytes() == (workshop / "report" / "report.pdf").read_bytes()


@pytest.mark.parametrize(("content", "message"), [
    ('{"command": "design"}', "not an `ev3drive compare-designs --json` file (its \"command\" "
                              "is 'design', expected 'compare-designs')"),
    ("{nope", "not JSON"),
    ('{"command": "compare-designs", "designs": []}', "has no 'timings'"),
])
def test_report_compare_bad_file_exit_2_nothing_written(workshop, tmp_path, content, message):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(workshop, copy)
    (copy / "report" / "report.pdf").unlink()
    bad = tmp_path / "c.json"
    bad.write_text(content)
    res = runner.invoke(app, ["report", "--from", str(copy / "results.json"), "--compare",
                              str(bad)])
    assert res.exit_code == 2, res.output
    msg = " ".join(res.output.split())
    assert "--compare" in msg and bad.name in msg and message in msg, msg
    assert not (copy / "report" / "report.pdf").exists()


# --- report --map: a precomputed pass-rate map in section IV ---------------------------


@pytest.fixture(scope="module")
def small_map(tmp_path_factory) -> Path:
    """A real ``map.json`` from the library: Kc 3, 3.5, 4 x Ts 5, 10 ms x delay 0, 20 robots."""
    from ev3drive.encoding import dumps
    from ev3drive.validate.passmap import pass_rate_map

    m = pass_rate_map([3.0, 3.5, 4.0], [0.005, 0.01], [0], robots=20, seed=0)
    path = tmp_path_factory.mktemp("mapfile") / "map.json"
    path.write_text(dumps(m.to_dict()))
    return path


def _copy_workshop(workshop: Path, tmp_path: Path) -> Path:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(workshop, copy)
    return copy


def test_report_map_adds_the_figure_and_paragraph_within_six_pages(workshop, small_map,
                                                                     tmp_path):
    from pypdf import PdfReader

    from ev3drive.report.checks import MIN_PRINT_PT, pdf_print_sizes
    from ev3drive.report.content import build_report
    from ev3drive.report.document import parse_inline
    from ev3drive.validate.passmap import PassRateMap

    copy = _copy_workshop(workshop, tmp_path)
    res = runner.invoke(app, ["report", "--from", str(copy / "results.json"), "--map",
                              str(small_map), "--json"])
    assert res.exit_code == 0, res.output
    written = json.loads(res.stdout)
    pdf = copy / "report" / "report.pdf"
    assert written["pdf_pages"] == len(PdfReader(pdf).pages) <= 6
    assert written["figures"][-1] == "report/figures/map.png"
    text = " ".join(" ".join(p.extract_text() for p in PdfReader(pdf).pages).split())
    assert "Pass-rate map. Of the map's 6 cells" in text
    assert ("Figure 12: Pass rate per cell, one panel per delay; outlined: every robot passes; "
            "star: the design.") in text
    # the numbers are the library's summary of the map at the design (3.57 %/deg, 5 ms) ...
    r = _results(workshop)
    m = PassRateMap.from_dict(json.loads(small_map.read_text()))
    summary = m.summary(r["design"]["interval"]["recommended_kc"], r["lab"]["ts_s"])
    assert {k: summary[k] for k in ("cells", "all_pass_cells", "robots", "design_on_grid",
                                    "design_all_pass")} == {
        "cells": 6, "all_pass_cells": 4, "robots": 20, "design_on_grid": True,
        "design_all_pass": {"cells": 2, "kc_min": 3.5, "kc_max": 4.0}}
    # ... printed through Sources: the paragraph, word for word
    from ev3drive.report.build import load_map

    doc = build_report({**r, "pass_rate_map": load_map(small_map, r)}, copy)
    para, fig = doc.sections[3].blocks[-2:]
    nb = "\u00a0"
    assert para.text == (
        "*Pass-rate map.* Of the map's 6 cells (3 $K_c$ from 3.00 to 4.00" + nb + "%/deg by 2 "
        "$T_s$ from 5.00 to 10.0" + nb + "ms, no delay; 20 robots per cell, 10 parameters varied) "
        "all robots pass in 4 (66.7" + nb + "%, Figure "
        "@{fig:map}); at the design's $T_s$ = 5.00" + nb + "ms without delay, for $K_c$ from "
        "3.50 to 4.00" + nb + "%/deg (2 of 3).")
    keys = dict(doc.sources)
    assert keys["pass_rate_map/summary/all_pass_fraction"] == "66.7" + nb + "%"
    assert keys["pass_rate_map/summary/design_all_pass/kc_min"] == "3.50"
    mine = [t for k, t in doc.sources if k.startswith("pass_rate_map/")]
    unsourced = [tok for t in (para.text, fig.caption) for sp in parse_inline(t)
                 if sp.kind == "text" for tok in _NUMBER.findall(sp.text.replace(nb, " "))
                 if tok not in _DEFINITIONS and not any(tok in s for s in mine)]
    assert unsourced == []
    # the two conclusions that give way to the map; the rest of the report is unchanged
    assert "Learned:" not in text and "A slow or late loop" not in text
    assert "Improvements:" in text
    # printed at its size: every figure found in the PDF, none below 7 pt
    figs = [copy / p for p in written["figures"]]
    placed = [s for s in pdf_print_sizes(pdf, figs) if s.kind == "figure"]
    assert len(placed) == 12 and "map.png" in {s.what for s in placed}
    assert min(s.size_pt for s in placed) >= MIN_PRINT_PT
    # rebuilt, the same bytes (the map's figure too)
    first, png = pdf.read_bytes(), (copy / "report" / "figures" / "map.png").read_bytes()
    pdf.unlink()
    again = runner.invoke(app, ["report", "--from", str(copy / "results.json"), "--map",
                                str(small_map)])
    assert again.exit_code == 0, again.output
    assert pdf.read_bytes() == first
    assert (copy / "report" / "figures" / "map.png").read_bytes() == png


def _bad_maps(good: dict) -> list[tuple[str, str | bytes, str]]:
    return [
        ("missing", "", "no such file (give the map.json of `ev3drive map --out DIR`)"),
        ("broken", "{nope", "not JSON (Expecting property name enclosed in double quotes: "
                            "line 1 column 2 (char 1))"),
        ("binary", b"\xff\xfe", "not JSON ('utf-8' codec can't decode byte 0xff in position 0: "
                                "invalid start byte)"),
        ("kind", json.dumps({**good, "kind": "ev3drive.verify"}),
         "map kind = 'ev3drive.verify': is not 'ev3drive.map': not a map written by "
         "`ev3drive map --out DIR`"),
        ("shape", json.dumps({**good, "failed": [[[0, 0, 0]]]}),
         "map failed = '[[[0, 0, 0]]]': must be an array [delay][ts][kc] of shape (1, 2, 3)"),
        ("order", json.dumps({**good, "kc": [4.0, 3.5, 3.0]}),
         "map kc = '[4.0, 3.5, 3.0]': must increase (as `ev3drive map --kc lo:hi:n` writes it)"),
    ]


@pytest.mark.parametrize("case", ["missing", "broken", "binary", "kind", "shape", "order"])
def test_report_map_bad_file_exit_2_naming_it_nothing_written(workshop, small_map, tmp_path,
                                                              case):
    copy = _copy_workshop(workshop, tmp_path)
    for name in ("report.pdf", "report.html"):
        (copy / "report" / name).unlink()
    _, content, reason = next(c for c in _bad_maps(json.loads(small_map.read_text()))
                              if c[0] == case)
    bad = tmp_path / f"{case}.json"
    if case != "missing":
        bad.write_bytes(content if isinstance(content, bytes) else content.encode())
    res = runner.invoke(app, ["report", "--from", str(copy / "results.json"), "--map",
                              str(bad)])
    assert res.exit_code == 2, res.output
    assert res.stderr == f"error: --map {bad}: {reason}\n"
    assert res.stdout == ""
    # the workshop's own figures and the student's templates, nothing of the refused run
    assert sorted(p.name for p in (copy / "report").iterdir()) == ["figures", "templates"]
    assert not (copy / "report" / "figures" / "map.png").exists()


def test_report_map_and_compare_together_are_refused_over_six_pages(workshop, small_map,
                                                                    small_compare, tmp_path):
    # each fits on its own; together they would need a 7th page: exit 2 (as --compare alone
    # over the limit), naming both options, and the previous report is left as it was
    copy = _copy_workshop(workshop, tmp_path)
    before = {n: (copy / "report" / n).read_bytes() for n in ("report.pdf", "report.html")}
    res = runner.invoke(app, ["report", "--from", str(copy / "results.json"), "--compare",
                              str(small_compare), "--map", str(small_map)])
    assert res.exit_code == 2, res.output
    assert res.stderr == (
        "error: --compare and --map: the report needs 7 pages, more than the limit of 6 "
        "pages (at 11 pt, 1.5 line spacing), even with the figures shrunk to 70 % and set "
        "two per row; shorten the text. The parts these options add do not fit together: "
        "give one of them (nothing was written).\n")
    assert {n: (copy / "report" / n).read_bytes() for n in before} == before
    assert not (copy / "report" / "figures" / "map.png").exists()
