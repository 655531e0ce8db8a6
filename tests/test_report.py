"""The report engine: document model, offline formulas, HTML and PDF renderers, checks."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import matplotlib
import numpy as np
import pytest
import sympy as sp
from matplotlib.figure import Figure as MplFigure
from pypdf import PdfReader

from ev3drive.analysis import symbolic
from ev3drive.errors import Ev3DriveError
from ev3drive.report.checks import check_report
from ev3drive.report.document import (
    BulletList,
    Document,
    Equation,
    Figure,
    Paragraph,
    Section,
    Table,
    escape_markup,
    fmt,
    fmt_pct,
    fmt_range,
    parse_inline,
    roman,
)
from ev3drive.report.html import network_references, render_html
from ev3drive.report.math import (
    MathError,
    display_style,
    layout_equation,
    measure_math,
    render_math,
    sanitize_latex,
)
from ev3drive.report.pdf import render_pdf

TEMPLATE = ("Introduction", "System modelling", "Control design", "Implementation and testing",
            "Conclusions")

# -- a realistic synthetic report ----------------------------------------------------------------

_RESULTS = {"Km": 6.912, "Tm": 0.0874, "Km_lo": 6.41, "Km_hi": 7.38, "Tm_lo": 0.071,
            "Tm_hi": 0.104, "To": 0.035, "Kc": 1.83, "overshoot": 0.0412, "rise": 0.197,
            "settle": 0.412, "ess": 0.00031, "pm": 71.6, "wc": 11.9, "deadzone": 4.9,
            "fit": 0.9867}


def _figure(path: Path, k: int) -> Path:
    fig = MplFigure(figsize=(6.4, 3.6))
    ax = fig.subplots()
    t = np.linspace(0.0, 2.0, 400)
    for j in range(3):
        ax.plot(t, (1 + 0.1 * j) * (1 - np.exp(-t / (0.08 * (k + 1)))) + 0.02 * np.sin(9 * t * j))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("wheel angle (deg)")
    ax.set_title(f"synthetic figure {k + 1}")
    ax.grid(True)
    fig.savefig(path, dpi=100, metadata={"Software": None})
    return path


_FILLER = (
    "The measured response was compared with the simplified model over the whole test, and the "
    "difference stayed within the identified parameter ranges except near the start of each "
    "step, where static friction and the dead zone of the motor driver hold the wheel still. "
    "This behaviour is not captured by the second-order model, which is linear and has no "
    "memory of the direction of motion, so the design keeps a margin against it. "
)


def _words(n_sentences: int) -> str:
    return (_FILLER * n_sentences).strip()


def build_document(fig_dir: Path, *, filler: int = 3) -> Document:
    """Return a five-section report like the lab's, with eight figures drawn into ``fig_dir``."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    figs = [_figure(fig_dir / f"fig{k}.png", k) for k in range(8)]
    r = _RESULTS
    st = symbolic.ol_step_response()
    ol = symbolic.ol_relative_sensitivities()
    cl = symbolic.cl_relative_sensitivities()
    cmp_ = symbolic.compare_sensitivities()
    g = sp.latex(symbolic.plant_expr())

    def figure(k: int, caption: str, frac: float = 0.62) -> Figure:
        return Figure(figs[k], caption, frac, label=f"f{k}")

    s1 = Section(TEMPLATE[0], (
        Paragraph("This report designs the drive-wheel motor control of a LEGO EV3 robot with a "
                  "model-based approach, from identification to certification, entirely in "
                  "Python instead of *Matlab and Simulink*. " + _words(filler)),
        BulletList(("system modelling and parameter identification from measured data;",
                    "open-loop and closed-loop design certified against the specifications;",
                    "simulation and evaluation of the performance against the models.")),
    ))
    s2 = Section(TEMPLATE[1], (
        Paragraph("The wheel angle responds to the motor command through the plant"),
        Equation(f"G(s) = {g}", label="plant"),
        Paragraph(f"with nominal gain $K_m$ = {fmt(r['Km'], 'deg/(s %)')} and time constant "
                  f"$T_m$ = {fmt(r['Tm'], 's')}. The ranges over the repeated tests are "
                  f"$K_m \\in$ {fmt_range(r['Km_lo'], r['Km_hi'])} and $T_m \\in$ "
                  f"{fmt_range(r['Tm_lo'], r['Tm_hi'], 's')}; the fit explains "
                  f"{fmt_pct(r['fit'])} of the variance (Fig. @{{f0}} and Fig. @{{f1}}). "
                  + _words(filler)),
        figure(0, "Step responses measured on the robot and simulated with the identified "
                  "model."),
        figure(1, "Identified parameters of every test, with the nominal values."),
        Table(("Parameter", "Nominal", "Range", "Unit"), (
            ("$K_m$", fmt(r["Km"]), fmt_range(r["Km_lo"], r["Km_hi"]), "deg/(s %)"),
            ("$T_m$", fmt(r["Tm"]), fmt_range(r["Tm_lo"], r["Tm_hi"]), "s"),
            ("dead zone", fmt(r["deadzone"]), "n/a", "%"),
        ), caption="Identified model parameters.", label="params"),
        Paragraph("The dead zone of Table @{params} explains most of the mismatch at small "
                  "commands (Fig. @{f2}). " + _words(filler)),
        figure(2, "Model mismatch: measured minus simulated wheel angle."),
    ))
    s3 = Section(TEMPLATE[2], (
        Paragraph("The open-loop controller inverts the nominal plant with a double roll-off at "
                  f"$T_o$ = {fmt(r['To'], 's')}. Its unit-step response with a perturbed plant "
                  "is, in closed form,"),
        Equation(f"y(t) = {st.latex['y(t)']}", label="step"),
        Paragraph("and its final value follows from the final value theorem:"),
        Equation(f"y(\\infty) = \\lim_{{s \\to 0}} s Y(s) = {st.latex['y(inf)']}"),
        Paragraph("The relative sensitivities of the open and closed loops at the nominal point "
                  "are"),
        Equation(ol["Tm"].latex),
        Equation(cl["Km"].latex),
        Equation(cmp_.latex, label="ratio"),
        Paragraph(f"so feedback with $K_c$ = {fmt(r['Kc'], '%/deg')} divides the effect of model "
                  f"errors by $|S_0|$ (Eq. @{{ratio}}); the phase margin is {fmt(r['pm'], 'deg')} "
                  f"at $\\omega_c$ = {fmt(r['wc'], 'rad/s')}. " + _words(filler)),
        figure(3, "Bode plot of the loop gain $K_c G(j\\omega)$ over the parameter ranges."),
        figure(4, "Magnitude of the open- and closed-loop relative sensitivities."),
        Paragraph(_words(filler)),
        figure(5, "Simulated closed-loop step responses against the specifications."),
    ))
    s4 = Section(TEMPLATE[3], (
        Paragraph(f"On the detailed simulator the closed loop overshoots by "
                  f"{fmt_pct(r['overshoot'])}, rises in {fmt(r['rise'], 's')} and settles in "
                  f"{fmt(r['settle'], 's')}, with a steady-state error of "
                  f"{fmt(r['ess'], 'deg')}. " + _words(filler)),
        Table(("Specification", "Required", "Simplified $G(s)$", "Detailed model", "Met"), (
            ("overshoot", "< 5 %", fmt_pct(r["overshoot"]), fmt_pct(r["overshoot"] * 1.1), "yes"),
            ("rise time", "< 0.3 s", fmt(r["rise"], "s"), fmt(r["rise"] * 1.05, "s"), "yes"),
            ("settling time", "< 0.6 s", fmt(r["settle"], "s"), fmt(r["settle"] * 1.2, "s"),
             "yes"),
        ), caption="Performance against the specifications."),
        figure(6, "Open- and closed-loop responses on the detailed model and on $G(s)$."),
        figure(7, "Disturbance rejection: a push on the wheel during the test."),
        Paragraph(_words(filler)),
    ))
    s5 = Section(TEMPLATE[4], (
        Paragraph("Feedback made the response robust to the identified spread of $K_m$ and "
                  "$T_m$, which the open loop passes straight to the output. " + _words(filler)),
        BulletList(("add friction compensation for the dead zone;",
                    "use a two-degree-of-freedom controller to shape the reference response.")),
    ))
    return Document("Workshop 3: drive-wheel motor control of a LEGO EV3 robot",
                    (s1, s2, s3, s4, s5), subtitle="Generated by *ev3drive* from the results",
                    authors=("Student A", "Student B"))


def _word_count(doc: Document) -> int:
    return sum(len(t.split()) for t in doc.texts())


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> dict:
    base = tmp_path_factory.mktemp("report")
    doc = build_document(base / "figs")
    cache = base / "math"
    html_path = render_html(doc, base / "out" / "report.html", cache_dir=cache)
    pages = render_pdf(doc, base / "out" / "report.pdf", cache_dir=cache)
    return {"doc": doc, "base": base, "cache": cache, "html": html_path,
            "pdf": base / "out" / "report.pdf", "pages": pages}


# -- document model ------------------------------------------------------------------------------

def test_inline_markup() -> None:
    spans = parse_inline(r"gain *nominal* $K_m$ = 3 \$ and \* and @{fig1}.")
    assert [(s.kind, s.text) for s in spans] == [
        ("text", "gain "), ("em", "nominal"), ("text", " "), ("math", "K_m"),
        ("text", " = 3 $ and * and "), ("ref", "fig1"), ("text", ".")]
    for bad in ("unclosed *em", "unclosed $x", "empty $$ math", "bad @{ ref"):
        with pytest.raises(Ev3DriveError):
            parse_inline(bad)
    assert [s.text for s in parse_inline(escape_markup("a*b$c@{d}\\"))] == ["a*b$c@{d}\\"]


def test_document_validation(tmp_path: Path) -> None:
    with pytest.raises(Ev3DriveError, match="width_frac"):
        Figure(tmp_path / "x.png", "c", 1.5)
    with pytest.raises(Ev3DriveError, match="cells"):
        Table(("a", "b"), (("1",),))
    with pytest.raises(Ev3DriveError, match="names no figure"):
        Document("t", (Section("s", (Paragraph("see @{nowhere}"),)),))
    with pytest.raises(Ev3DriveError, match="twice"):
        Document("t", (Section("s", (Equation("x", label="a"), Equation("y", label="a"))),))
    assert [roman(k) for k in (1, 2, 3, 4, 5, 9, 14)] == ["I", "II", "III", "IV", "V", "IX", "XIV"]


def test_number_formatting() -> None:
    nb = "\u00a0"
    assert fmt(0.08743, "s") == f"0.0874{nb}s"
    assert fmt(6.9124) == "6.91"
    assert fmt(0.0999999) == "0.100"
    assert fmt(1234.5, digits=3) == "1230"
    assert fmt(2.5e-5, "s", 2) == f"$2.5 \\times 10^{{-5}}${nb}s"
    assert fmt(float("nan")) == fmt(None) == "n/a"
    assert fmt_pct(0.0412) == f"4.12{nb}%"
    assert fmt_range(0.071, 0.104, "s") == f"[0.0710, 0.104]{nb}s"
    for text in (fmt(3.2e7), fmt(float("inf"))):
        parse_inline(text)  # valid inline markup


# -- formulas ------------------------------------------------------------------------------------

def _symbolic_latex() -> list[str]:
    st = symbolic.ol_step_response()
    out = list(st.latex.values())
    for d in (symbolic.ol_relative_sensitivities(), symbolic.cl_relative_sensitivities()):
        out += [v.latex for v in d.values()]
    out.append(symbolic.compare_sensitivities().latex)
    km, tm, s = sp.symbols("K_m T_m s", positive=True)
    out += [sp.latex(km / (s * (tm * s + 1))), sp.latex(symbolic.cl_transfer_expr()),
            sp.latex(symbolic.sensitivity_expr())]
    x, w, z = sp.symbols("x omega_n zeta")
    out += [sp.latex(e) for e in (sp.atan2(z, x), sp.Abs(x), sp.sqrt(x**2 + 1), sp.re(x),
                                  sp.exp(-z * w * x), sp.Heaviside(x), sp.Float(1.25e-5),
                                  sp.Integral(sp.exp(-x), (x, 0, sp.oo)), sp.sin(w * x))]
    return out


def test_formulas_render_offline(tmp_path: Path) -> None:
    for tex in _symbolic_latex():
        for kind in ("svg", "png"):
            img = render_math(tex, kind, cache_dir=tmp_path)
            assert img.path.is_file() and img.width_pt > 0 and img.height_pt > img.depth_pt >= 0
    svg = render_math(r"\frac{K_m}{s(T_m s + 1)}", "svg", cache_dir=tmp_path)
    again = render_math(r"\frac{K_m}{s(T_m s + 1)}", "svg", cache_dir=tmp_path)
    assert again.path == svg.path  # cached by content hash
    assert b"<svg" in svg.read() and b"<text" not in svg.read()  # glyphs as paths
    png = render_math(r"\frac{K_m}{s(T_m s + 1)}", "png", cache_dir=tmp_path)
    assert png.read()[:8] == b"\x89PNG\r\n\x1a\n"


def test_formula_sizes_are_cached_on_disk_exactly(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """A rerun reads each formula's size from the cache instead of parsing it again; the read
    value is the measured one to the last bit (so cached and fresh reports are identical), and
    an unreadable entry is measured again, not trusted."""
    import ev3drive.report.math as rmath

    monkeypatch.setenv("EV3DRIVE_CACHE_DIR", str(tmp_path))
    assert rmath.default_cache_dir() == tmp_path / "math"
    tex, size = r"\frac{K_m}{s(T_m s + 1)} + \zeta_{42}", 10.5
    rmath._measure.cache_clear()
    fresh = rmath._measure(tex, size)
    entries = list((tmp_path / "math").glob("*.json"))
    assert len(entries) == 1
    rmath._measure.cache_clear()
    calls: list[str] = []
    real_parser = rmath.MathTextParser

    class Counting(real_parser):  # type: ignore[misc, valid-type]
        def parse(self, *a: object, **k: object) -> object:
            calls.append("parse")
            return super().parse(*a, **k)

    monkeypatch.setattr(rmath, "MathTextParser", Counting)
    assert rmath._measure(tex, size) == fresh and calls == []  # read back, not parsed
    entries[0].write_text("[1.0, oops")
    rmath._measure.cache_clear()
    assert rmath._measure(tex, size) == fresh and calls == ["parse"]
    rmath._measure.cache_clear()


def test_sanitize_latex() -> None:
    assert (sanitize_latex(r"\operatorname{sat}(x) \le \tfrac{1}{2}")
            == r"\mathrm{sat}(x) \leq \frac{1}{2}")
    assert sanitize_latex(r"\left( x \right) \ne 0") == r"\left( x \right) \neq 0"
    assert sanitize_latex(r"\displaystyle \lvert x \rvert") == "| x |"
    for tex in (r"\dfrac{a}{b}", r"\operatorname{atan}{\left(x \right)}", r"\Big( x \Big)",
                r"\textrm{gain} \cdotp x"):
        measure_math(tex)
    with pytest.raises(MathError, match="matrix"):
        sanitize_latex(sp.latex(sp.Matrix([[1, 2], [3, 4]])))
    x = sp.Symbol("x")
    with pytest.raises(MathError, match="cases"):
        sanitize_latex(sp.latex(sp.Piecewise((x, x > 0), (0, True))))
    with pytest.raises(MathError, match="cannot parse"):
        measure_math(r"\unknowncommand x")


def test_long_equations_break_into_lines() -> None:
    tex = "y(t) = " + symbolic.ol_step_response().latex["y(t)"]
    wide = layout_equation(tex, 2000.0)
    assert len(wide) == 1
    lines = layout_equation(tex, 200.0)
    assert len(lines) >= 3
    assert all(ln.lstrip().startswith(("+", "-", "=")) for ln in lines[1:])
    assert "".join(lines).replace(" ", "") == display_style(sanitize_latex(tex)).replace(" ", "")
    assert layout_equation(r"\begin{aligned} a &= b \\ c &= d \end{aligned}", 400.0) == [
        "a = b", "c = d"]


# -- renderers -----------------------------------------------------------------------------------

def test_sample_document_is_realistic(rendered: dict) -> None:
    doc = rendered["doc"]
    assert len(doc.sections) == 5 and len(doc.figures()) == 8 and len(doc.equations()) >= 5
    assert 1300 <= _word_count(doc) <= 2200


def test_pdf_fits_the_page_limit(rendered: dict) -> None:
    reader = PdfReader(str(rendered["pdf"]))
    assert rendered["pages"] == len(reader.pages) <= 6
    for page in reader.pages:
        w, h = float(page.mediabox.width), float(page.mediabox.height)
        assert abs(w - 595.28) < 0.5 and abs(h - 841.89) < 0.5  # A4 portrait
    text = " ".join(p.extract_text() for p in reader.pages)
    text = " ".join(text.split())
    for k, title in enumerate(TEMPLATE, start=1):
        assert f"{roman(k)}. {title}" in text
    assert "6.91" in text and "Figure 8:" in text and "Table 2:" in text


def test_html_is_self_contained(rendered: dict) -> None:
    page = rendered["html"].read_text(encoding="utf-8")
    assert network_references(page) == []
    for needle in ("http://", "https://", "//cdn", "<link", "<script", "@import"):
        assert needle not in page
    for attr in re.findall(r"""\b(?:src|href)\s*=\s*["']([^"']*)""", page):
        assert attr.startswith(("data:", "#"))
    for k, title in enumerate(TEMPLATE, start=1):
        assert f"<h2>{roman(k)}. {title}</h2>" in page
    assert page.count("<figure") == 8
    for fig in rendered["doc"].figures():  # every figure embedded, byte for byte
        assert base64.b64encode(fig.path.read_bytes()).decode("ascii") in page
    assert page.count('class="eqnum"') == len(rendered["doc"].equations())
    assert page.count('<svg class="m"') >= 10  # inline formulas
    ids = re.findall(r'\bid="([^"]+)"', page)
    assert len(ids) == len(set(ids))  # inline SVGs do not clash


def test_check_report(rendered: dict, tmp_path: Path) -> None:
    figs = [f.path for f in rendered["doc"].figures()]
    assert check_report(rendered["html"], rendered["pdf"], figs) == []
    bad_html = tmp_path / "bad.html"
    bad_html.write_text('<html><script src="https://cdn.example.org/mathjax.js"></script>'
                        '<link href="//cdn.example.org/x.css"></html>')
    problems = check_report(bad_html, rendered["pdf"], [*figs, tmp_path / "gone.png"],
                            max_pages=rendered["pages"] - 1)
    text = "\n".join(problems)
    assert "network resource" in text and "missing figure" in text
    assert f"PDF has {rendered['pages']} pages" in text and "not embedded" in text


def test_renders_are_deterministic(rendered: dict, tmp_path: Path) -> None:
    doc = rendered["doc"]
    html2 = render_html(doc, tmp_path / "again.html", cache_dir=tmp_path / "fresh-cache")
    assert html2.read_bytes() == rendered["html"].read_bytes()
    render_pdf(doc, tmp_path / "again.pdf", cache_dir=tmp_path / "fresh-cache-2")
    assert (tmp_path / "again.pdf").read_bytes() == rendered["pdf"].read_bytes()


def test_figures_shrink_to_fit(tmp_path: Path) -> None:
    figs = [_figure(tmp_path / f"f{k}.png", k) for k in range(10)]
    blocks = [Paragraph(_words(2))] + [Figure(p, f"figure {k}", 1.0) for k, p in enumerate(figs)]
    doc = Document("Many figures", (Section("Results", tuple(blocks)),))
    # 6 pages at full width; fits 3 only with the figures two per row
    pages = render_pdf(doc, tmp_path / "many.pdf", max_pages=3, cache_dir=tmp_path / "m")
    assert pages == len(PdfReader(str(tmp_path / "many.pdf")).pages) <= 3


def test_too_long_raises_and_writes_nothing(tmp_path: Path) -> None:
    doc = build_document(tmp_path / "figs", filler=12)
    out = tmp_path / "out"
    with pytest.raises(Ev3DriveError, match=r"needs (\d+) pages, more than the limit of 6") as e:
        render_pdf(doc, out / "long.pdf", cache_dir=tmp_path / "m")
    assert int(re.search(r"needs (\d+) pages", str(e.value)).group(1)) > 6
    assert not out.exists() or list(out.iterdir()) == []


def test_failure_leaves_no_half_written_file(tmp_path: Path) -> None:
    missing = Figure(tmp_path / "nope.png", "a figure that was never plotted")
    doc = Document("t", (Section("s", (Paragraph("text"), missing)),))
    with pytest.raises(Ev3DriveError, match="not found"):
        render_html(doc, tmp_path / "r.html", cache_dir=tmp_path / "m")
    with pytest.raises(Ev3DriveError, match="not found"):
        render_pdf(doc, tmp_path / "r.pdf", cache_dir=tmp_path / "m")
    assert not [p for p in tmp_path.iterdir() if p.suffix in (".html", ".pdf", ".tmp")]


def test_svg_figures(tmp_path: Path) -> None:
    fig = MplFigure(figsize=(4, 3))
    fig.subplots().plot([0, 1, 2], [0, 1, 0])
    svg_path = tmp_path / "plot.svg"
    with matplotlib.rc_context({"svg.hashsalt": "t"}):
        fig.savefig(svg_path, metadata={"Date": None})
    doc = Document("t", (Section("s", (Figure(svg_path, "an SVG figure"),
                                       Figure(svg_path, "the same figure twice"))),))
    page = render_html(doc, tmp_path / "r.html", cache_dir=tmp_path / "m").read_text()
    assert page.count("<svg") == 2 and network_references(page) == []
    ids = re.findall(r'\bid="([^"]+)"', page)
    assert len(ids) == len(set(ids))
    assert check_report(tmp_path / "r.html", None, [svg_path]) == []
    with pytest.raises(Ev3DriveError, match="needs a PNG or JPEG"):
        render_pdf(doc, tmp_path / "r.pdf", cache_dir=tmp_path / "m")
    fig.savefig(svg_path.with_suffix(".png"), dpi=80)  # the sibling PNG plots/ writes
    assert render_pdf(doc, tmp_path / "r.pdf", cache_dir=tmp_path / "m") == 1


_RENDER = """
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from test_report import build_document
from ev3drive.report.html import render_html
from ev3drive.report.pdf import render_pdf
base = Path(sys.argv[2])
doc = build_document(base / "figs")
render_html(doc, base / "report.html", cache_dir=base / "math")
render_pdf(doc, base / "report.pdf", cache_dir=base / "math")
"""


def test_renders_are_identical_across_processes(tmp_path: Path) -> None:
    # the same document in two processes under two hash seeds (sympy's printing followed the
    # seed before the formulas were canonical) gives the same HTML and PDF bytes
    import os
    import subprocess
    import sys

    here = str(Path(__file__).parent)
    procs = []
    for seed in ("0", "5"):
        env = {**os.environ, "PYTHONHASHSEED": seed, "MPLBACKEND": "Agg"}
        procs.append(subprocess.Popen([sys.executable, "-c", _RENDER, here, str(tmp_path / seed)],
                                      stderr=subprocess.PIPE, text=True, env=env))
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    for name in ("report.html", "report.pdf"):
        assert (tmp_path / "0" / name).read_bytes() == (tmp_path / "5" / name).read_bytes(), name


# -- the student's templates, on a lab the workshop wrote ----------------------------------------

import json  # noqa: E402

from typer.testing import CliRunner  # noqa: E402

from ev3drive.apps.cli.app import app  # noqa: E402
from ev3drive.report.templates import (  # noqa: E402
    SECTIONS,
    TEMPLATE_DIR,
    reference_text,
)

runner = CliRunner()
_NB = "\u00a0"


def _workshop(out: Path) -> None:
    """The workshop run again on the lab ``out``, from Python (the command and
    :func:`ev3drive.run_lab_workshop` share the lab's handling; the suite's shared run is the
    command's): no random robots and the report's figures alone, since a rerun's robustness
    study and stage figures are not what the templates' tests look at."""
    from ev3drive import run_lab_workshop

    run_lab_workshop(out, n_robots=0, lab_figures=False)


def _pdf_text(pdf: Path) -> str:
    text = " ".join(p.extract_text() for p in PdfReader(pdf).pages)
    return " ".join(text.replace(_NB, " ").split())


@pytest.fixture(scope="module")
def lab(finished_workshop: Path) -> Path:
    """The lab a finished workshop wrote: the suite's shared run (tests/conftest.py), read
    here and copied (:func:`_copy`) by every test that changes it."""
    return finished_workshop


def _copy(lab: Path, dest: Path) -> Path:
    import shutil

    shutil.copytree(lab, dest, ignore=shutil.ignore_patterns(".lab.lock"))
    return dest


def test_the_workshop_writes_the_templates_once_and_its_last_lines_say_where(lab: Path) -> None:
    folder = lab / TEMPLATE_DIR
    assert sorted(p.name for p in folder.iterdir()) == sorted(f for _, f, _ in SECTIONS)
    for key, file, _ in SECTIONS:
        assert (folder / file).read_text() == reference_text(key)
    # no manifest of the workshop lists them: a rerun can neither remove nor replace them
    manifests = " ".join(p.read_text() for p in (lab / ".ev3drive").glob("written-*.json"))
    assert "templates" not in manifests and "report/report.pdf" in manifests


def test_edited_conclusions_survive_rebuilds_and_reruns(lab: Path, tmp_path: Path) -> None:
    mine = _copy(lab, tmp_path / "mine")
    res = runner.invoke(app, ["report", "--lab", str(mine)])
    assert res.exit_code == 0, res.output
    r = json.loads((mine / "results.json").read_text())
    kc = r["design"]["interval"]["recommended_kc"]
    conclusions = mine / TEMPLATE_DIR / "5-conclusions.md.j2"
    text = conclusions.read_text().replace(
        "# Conclusions\n",
        "# Conclusions\n\nOur group would choose the gain {{ design.interval.recommended_kc "
        "| kc }} again, because it keeps the most headroom.\n")
    conclusions.write_text(text)
    sentence = (f"Our group would choose the gain {kc:.3g} %/deg again, because it keeps the "
                "most headroom.")
    res = runner.invoke(app, ["report", "--lab", str(mine), "--json"])
    assert res.exit_code == 0, res.output
    written = json.loads(res.stdout)
    assert written["edited"] == ["conclusions"] and written["warnings"] == []
    assert "templates" in written["sources"]["lines"][-1]
    pdf_text = _pdf_text(mine / "report" / "report.pdf")
    assert sentence in pdf_text
    # a student's report: no "reference solution", the tool's observations marked as notes
    assert "reference solution" not in pdf_text and "ev3drive's note:" in pdf_text
    # the lab is run again: the template is kept as the student wrote it, the workshop's own
    # report is written from it, and so is the rebuild
    _workshop(mine)
    assert conclusions.read_text() == text
    assert sentence in _pdf_text(mine / "report" / "report.pdf")
    res = runner.invoke(app, ["report", "--lab", str(mine)])
    assert res.exit_code == 0, res.output
    assert sentence in _pdf_text(mine / "report" / "report.pdf")
    # --reset V restores the reference text; the report is the reference one again
    res = runner.invoke(app, ["report", "--lab", str(mine), "--reset", "V"])
    assert res.exit_code == 0, res.output
    assert conclusions.read_text() == reference_text("conclusions")
    pdf_text = _pdf_text(mine / "report" / "report.pdf")
    assert sentence not in pdf_text and "reference solution" in pdf_text
    assert "ev3drive's note" not in pdf_text


def test_a_missing_placeholder_is_refused_naming_file_and_line(lab: Path, tmp_path: Path
                                                               ) -> None:
    mine = _copy(lab, tmp_path / "mine")
    before = (mine / "report" / "report.pdf").read_bytes()
    t = mine / TEMPLATE_DIR / "5-conclusions.md.j2"
    lines = t.read_text().splitlines()
    n = lines.index("# Conclusions") + 1
    lines.insert(n, "Our gain was {{ design.interval.kc_best | kc }}.")
    t.write_text("\n".join(lines) + "\n")
    res = runner.invoke(app, ["report", "--lab", str(mine)])
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1] == (
        f"error: {t}:{n + 1}: the results have no design/interval/kc_best")
    assert (mine / "report" / "report.pdf").read_bytes() == before  # nothing written
    # a name that is no result at all, and bad syntax, also name the line
    t.write_text("# Conclusions\n\nfine\n{{ no_such_table.kc }}\n")
    res = runner.invoke(app, ["report", "--lab", str(mine)])
    assert res.exit_code == 2 and f"{t}:4: 'no_such_table' is undefined" in res.output
    t.write_text("# Conclusions\n\n{% if design.interval.feasible %}\nno end\n")
    res = runner.invoke(app, ["report", "--lab", str(mine)])
    assert res.exit_code == 2 and f"{t}:" in res.output and "endif" in res.output


@pytest.mark.parametrize("body", [
    "{{ design.__class__ }}", "{{ design._d }}", "{{ lab.ts_s._rec }}",
    "{% include '/etc/passwd' %}", "{% import 'os' as os %}", "{{ range(10) | list }}",
    "{{ ''.__class__.__mro__ }}", "{{ cycler }}",
])
def test_templates_are_sandboxed(lab: Path, tmp_path: Path, body: str) -> None:
    mine = _copy(lab, tmp_path / "mine")
    t = mine / TEMPLATE_DIR / "1-introduction.md.j2"
    t.write_text(f"# Introduction\n\n{body}\n")
    res = runner.invoke(app, ["report", "--lab", str(mine)])
    assert res.exit_code == 2, res.output
    assert f"error: {t}:3:" in res.output


def test_numbers_in_templates_carry_units_and_sources(lab: Path) -> None:
    from ev3drive.report.content import build_report

    r = json.loads((lab / "results.json").read_text())
    doc = build_report(r, lab, templates=lab / TEMPLATE_DIR)
    keys = dict(doc.sources)
    assert keys["lab/ts_s"] == f"{1e3 * r['lab']['ts_s']:.3g}{_NB}ms"
    kc = r["design"]["interval"]["recommended_kc"]
    assert keys["design/interval/recommended_kc"] == f"{kc:.3g}"
    assert keys["validation/closed-loop/robustness/robots"] == str(
        r["validation"]["closed-loop"]["robustness"]["robots"])  # a count, not "7.00"
    ratio = [t for k, t in doc.sources if k == "design/interval/kc_max / design/interval/kc_min"]
    iv = r["design"]["interval"]
    assert ratio == [fmt(iv["kc_max"] / iv["kc_min"])]


def test_table_4_has_the_open_loop_with_the_pushes(lab: Path) -> None:
    from ev3drive.report.content import build_report

    r = json.loads((lab / "results.json").read_text())
    doc = build_report(r, lab, templates=lab / TEMPLATE_DIR)
    tab = next(b for s in doc.sections for b in s.blocks
               if isinstance(b, Table) and b.label == "tab:verify")
    assert [row[0] for row in tab.rows] == ["open loop", "open loop, pushed", "feedback",
                                           "feedback, pushed"]
    pushed = r["validation"]["open-loop"]["disturbance"]["checks"]
    ramp = max((c for c in pushed if c["spec"] == "ramp_error"),
               key=lambda c: c["measured"] / c["limit"])
    assert tab.rows[1][2].startswith(fmt(ramp["measured"], "deg"))


def test_section_iv_says_what_backlash_and_quantisation_do(lab: Path) -> None:
    from ev3drive.report.content import build_report

    r = json.loads((lab / "results.json").read_text())
    doc = build_report(r, lab, templates=lab / TEMPLATE_DIR)
    text = " ".join(b.text for b in doc.sections[3].blocks if isinstance(b, Paragraph))
    mc = r["validation"]["closed-loop"]["model_comparison"]
    eff = {e["name"]: e for e in mc["effects"]}
    play = r["robot"]["left"]["backlash_deg"]
    assert f"gear play of {fmt(play, 'deg', 2)}" in text
    assert f"falls to {fmt(eff['backlash']['rms_without_deg'], 'deg')}" in text
    assert "whole degrees" in text and "wanders about a degree" in text
    assert "other 80" not in text or "cannot describe" in text


def test_build_lab_report_is_report_lab_from_python(lab: Path, tmp_path: Path) -> None:
    import ev3drive

    mine = _copy(lab, tmp_path / "mine")
    t = mine / TEMPLATE_DIR / "5-conclusions.md.j2"
    t.write_text(t.read_text().replace("# Conclusions\n", "# Conclusions\n\nWe chose Kc "
                                       "{{ design.chosen.kc | kc }} in Python.\n"))
    r = json.loads((mine / "results.json").read_text())
    rep = ev3drive.build_lab_report(ev3drive.open_lab(mine), author="A. Student")
    assert (rep.pdf, rep.html) == (mine / "report" / "report.pdf", mine / "report" / "report.html")
    assert rep.pages == len(PdfReader(rep.pdf).pages) <= 6 and rep.warnings == ()
    assert rep.edited == ("conclusions",) and rep.templates == mine / TEMPLATE_DIR
    text = _pdf_text(rep.pdf)
    assert f"We chose Kc {r['design']['chosen']['kc']:.3g} %/deg in Python." in text
    assert "A. Student" in text
    # the same refusals as the command: a bad section, a lab without results
    with pytest.raises(Ev3DriveError, match="section"):
        ev3drive.build_lab_report(mine, reset=["VI"])
    with pytest.raises(Ev3DriveError, match=r"holds no results.json yet: run `ev3drive "
                       r"workshop --out .*` first"):
        ev3drive.build_lab_report(ev3drive.open_lab(tmp_path / "empty"))
    # reset restores the reference text, and the report is the reference one again
    rep = ev3drive.build_lab_report(mine, reset=["conclusions"])
    assert rep.edited == () and "in Python" not in _pdf_text(rep.pdf)


def test_a_report_the_student_makes_too_long_is_written_with_a_warning(lab: Path,
                                                                      tmp_path: Path) -> None:
    mine = _copy(lab, tmp_path / "mine")
    t = mine / TEMPLATE_DIR / "5-conclusions.md.j2"
    t.write_text(t.read_text() + "\n" + "\n\n".join([_FILLER * 4] * 14) + "\n")
    res = runner.invoke(app, ["report", "--lab", str(mine), "--json"])
    assert res.exit_code == 0, res.output
    written = json.loads(res.stdout)
    pages = written["pdf_pages"]
    assert pages > 6 and len(PdfReader(mine / "report" / "report.pdf").pages) == pages
    (warning,) = written["warnings"]
    assert warning.startswith(f"the report has {pages} pages, more than the handout's limit "
                              "of 6: the longest sections are V Conclusions (")
    assert f"warning: {warning}" in " ".join(res.stderr.split()) or "warning:" in res.stderr


# -- figures a marker reads ---------------------------------------------------------------------

# (no legend covers a marked point: tests/test_figure_legends.py)


def test_figure_labels_are_plain_and_both_residuals_show(lab: Path) -> None:
    from PIL import Image

    # the report's figures as written: the comparison's lower panel says what it shows
    import ev3drive.plots.paper as paper

    src = Path(paper.__file__).read_text()
    assert "minus G(s)" not in src and '"difference (deg)"' in src
    for key in ("fit", "compare_ol"):
        with Image.open(lab / "report" / "figures" / f"{key}.png") as im:
            assert im.size[0] > 600
