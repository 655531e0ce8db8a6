"""The report's acceptance checks, read back from the written files.

* the PDF has at most ``max_pages`` pages (counted with pypdf from the file);
* every figure the report names exists (and, for PNG/JPEG/SVG, is embedded in the HTML page);
* the HTML page refers to no network resource;
* nothing in the PDF prints below :data:`MIN_PRINT_PT`: every text run (its font size times
  the text and page transformations, read back with pypdf) and every figure drawn at its print
  size (its smallest font, recorded in the PNG, times the scale at which the PDF places the
  image; :func:`pdf_print_sizes`).
"""

from __future__ import annotations

import base64
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ev3drive.report.html import network_references

__all__ = ["check_report", "pdf_print_sizes", "PrintSize", "MIN_PRINT_PT"]

#: The smallest font size on paper the report allows, pt ("no text below 7 pt").
MIN_PRINT_PT = 7.0


@dataclass(frozen=True)
class PrintSize:
    """One piece of the PDF and the smallest font size it prints at.

    Attributes
    ----------
    page : int
        1-based page number.
    kind : str
        ``"text"`` (a text run) or ``"figure"`` (an image drawn at its print size).
    what : str
        The text (first 40 characters) or the figure file name.
    size_pt : float
        Printed size: the font size times the scale of the page's transformation.
    """

    page: int
    kind: str
    what: str
    size_pt: float


def _scale(m: Sequence[float]) -> float:
    # the vertical scale of an affine [a b c d e f] matrix (text height follows d)
    return math.hypot(float(m[2]), float(m[3]))


def _mul(m: Sequence[float], n: Sequence[float]) -> list[float]:
    a, b, c, d, e, f = (float(x) for x in m)
    a2, b2, c2, d2, e2, f2 = (float(x) for x in n)
    return [a * a2 + b * c2, a * b2 + b * d2, c * a2 + d * c2, c * b2 + d * d2,
            e * a2 + f * c2 + e2, e * b2 + f * d2 + f2]


def pdf_print_sizes(pdf_path: str | Path, figure_paths: Iterable[str | Path] = ()
                    ) -> list[PrintSize]:
    """Every text run and print-size figure of a PDF with the size it prints at.

    Figures are recognised by their pixel size among ``figure_paths``; only those whose PNG
    records a smallest font (:data:`ev3drive.plots.common.MIN_FONT_KEY`) are measured, as
    ``min_font_pt * placed_width / (print_width_in * 72)``.
    """
    from PIL import Image
    from pypdf import PdfReader
    from pypdf.generic import ContentStream

    from ev3drive.plots.common import MIN_FONT_KEY, PRINT_WIDTH_KEY

    # Figures are told apart by pixel size; figures of one size drawn at one width with one
    # smallest font print alike, so a shared size keeps the smallest font of the candidates.
    figs: dict[tuple[int, int], tuple[str, float, float]] = {}
    for fp in figure_paths:
        fp = Path(fp)
        if fp.suffix.lower() != ".png" or not fp.is_file():
            continue
        with Image.open(fp) as im:
            meta = getattr(im, "text", {})
            if MIN_FONT_KEY in meta and PRINT_WIDTH_KEY in meta:
                new = (fp.name, float(meta[MIN_FONT_KEY]), 72.0 * float(meta[PRINT_WIDTH_KEY]))
                old = figs.get(im.size)
                if old is not None:
                    new = (f"{old[0]} or {new[0]}", min(old[1], new[1]), max(old[2], new[2]))
                figs[im.size] = new
    out: list[PrintSize] = []
    reader = PdfReader(str(pdf_path))
    for pno, page in enumerate(reader.pages, start=1):
        def visit(text: str, cm: Sequence[float], tm: Sequence[float], _font: Any,
                  size: float, pno: int = pno) -> None:
            if text.strip() and size:
                out.append(PrintSize(pno, "text", text.strip()[:40],
                                     float(size) * _scale(tm) * _scale(cm)))

        page.extract_text(visitor_text=visit)
        xobjs = page.get("/Resources", {}).get("/XObject", {})
        ctm = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
        stack: list[list[float]] = []
        for operands, op in ContentStream(page.get_contents(), reader).operations:
            if op == b"q":
                stack.append(ctm)
            elif op == b"Q" and stack:
                ctm = stack.pop()
            elif op == b"cm":
                ctm = _mul([float(x) for x in operands], ctm)
            elif op == b"Do":
                xo = xobjs.get(operands[0])
                if xo is None:
                    continue
                xo = xo.get_object()
                key = (int(xo.get("/Width", 0)), int(xo.get("/Height", 0)))
                if key in figs:
                    name, font, natural = figs[key]
                    placed = math.hypot(ctm[0], ctm[1])
                    out.append(PrintSize(pno, "figure", name, font * placed / natural))
    return out


def check_report(html_path: str | Path | None, pdf_path: str | Path | None,
                 figure_paths: Iterable[str | Path], max_pages: int = 6) -> list[str]:
    """Check a rendered report and return its problems.

    Parameters
    ----------
    html_path : str or Path or None
        The HTML page (``None`` skips the HTML checks).
    pdf_path : str or Path or None
        The PDF (``None`` skips the page count).
    figure_paths : iterable of str or Path
        The figure files the report names (``[f.path for f in doc.figures()]``).
    max_pages : int
        The page limit.

    Returns
    -------
    list of str
        One human-readable line per problem; empty when the report passes.
    """
    problems: list[str] = []
    figures = [Path(p) for p in figure_paths]
    for p in figures:
        if not p.is_file():
            problems.append(f"missing figure: {p}")
    if pdf_path is not None:
        pdf = Path(pdf_path)
        if not pdf.is_file():
            problems.append(f"missing PDF: {pdf}")
        else:
            from ev3drive.report.pdf import (
                pdf_page_count,  # reportlab/pypdf only when a PDF is checked
            )

            try:
                pages = pdf_page_count(pdf)
            except Exception as exc:  # noqa: BLE001 - any unreadable file is a problem to report
                problems.append(f"unreadable PDF {pdf}: {exc}")
            else:
                if pages > max_pages:
                    problems.append(f"PDF has {pages} pages, more than the limit of {max_pages}")
                for ps in pdf_print_sizes(pdf, figures):
                    if ps.size_pt < MIN_PRINT_PT - 1e-6:
                        problems.append(f"page {ps.page}: {ps.kind} {ps.what!r} prints at "
                                        f"{ps.size_pt:.1f} pt, below {MIN_PRINT_PT:g} pt")
    if html_path is not None:
        page_file = Path(html_path)
        if not page_file.is_file():
            problems.append(f"missing HTML page: {page_file}")
        else:
            text = page_file.read_text(encoding="utf-8", errors="replace")
            for ref in sorted(set(network_references(text))):
                problems.append(f"HTML refers to a network resource: {ref[:80]!r}")
            for p in figures:
                if p.is_file() and not _embedded(p, text):
                    problems.append(f"figure not embedded in the HTML page: {p}")
    return problems


def _embedded(fig: Path, page: str) -> bool:
    suffix = fig.suffix.lower()
    if suffix in (".png", ".jpg", ".jpeg"):
        return base64.b64encode(fig.read_bytes()).decode("ascii") in page
    if suffix == ".svg":
        # inline SVGs are rewritten (ids prefixed); their drawing data survives unchanged
        text = fig.read_text(encoding="utf-8", errors="replace")
        m = re.search(r'\sd="([^"]{1,400})', text)
        return m is not None and m.group(1) in page
    return False
