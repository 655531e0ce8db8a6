"""Render a :class:`~ev3drive.report.document.Document` as a PDF within the handout's page limit.

The handout limits the report to 6 pages at 11 pt with 1.5 line spacing, everything included.
The body is therefore fixed at 11 pt on a 16.5 pt leading (A4, 2 cm margins, STIX General: a
Times design, embedded so the file looks the same everywhere; formulas use mathtext's STIX set).
Only the figures give way: :func:`render_pdf` renders, reads the page count back from the file
with pypdf, and if the report is too long shrinks the figures step by step, then sets adjacent
figures two per row; if even that does not fit it raises, naming the page count.
"""

from __future__ import annotations

import functools
import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape, quoteattr

import matplotlib
from pypdf import PdfReader
from reportlab.lib.enums import TA_CENTER, TA_JUSTIFY, TA_LEFT
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import ParagraphStyle
from reportlab.lib.units import cm
from reportlab.lib.utils import ImageReader
from reportlab.pdfbase import pdfmetrics
from reportlab.pdfbase.ttfonts import TTFont
from reportlab.platypus import (
    Flowable,
    KeepTogether,
    Paragraph,
    SimpleDocTemplate,
    Spacer,
    TableStyle,
)
from reportlab.platypus import Table as RLTable

from ev3drive.errors import Ev3DriveError
from ev3drive.plots.common import PRINT_WIDTH_KEY
from ev3drive.report.document import (
    BulletList,
    Document,
    Equation,
    Figure,
    Span,
    Table,
    number_labels,
    parse_inline,
    roman,
)
from ev3drive.report.document import Paragraph as DocParagraph
from ev3drive.report.math import MathImage, layout_equation, measure_math, render_math

__all__ = ["render_pdf", "pdf_page_count", "PageLimitError", "BODY_FONT_PT", "LEADING_PT",
           "PAGE_SIZE", "MARGIN_PT"]

#: Body font size and leading: the handout's "11 pt, 1.5 spacing"; never changed to fit.
BODY_FONT_PT = 11.0
LEADING_PT = 1.5 * BODY_FONT_PT
#: A4 portrait, points.
PAGE_SIZE = A4
MARGIN_PT = 2 * cm
TEXT_WIDTH_PT = PAGE_SIZE[0] - 2 * MARGIN_PT
TEXT_HEIGHT_PT = PAGE_SIZE[1] - 2 * MARGIN_PT

CAPTION_FONT_PT = 10.0
TABLE_FONT_PT = 10.0
_EQ_INDENT_PT = 22.0
_EQ_NUMBER_PT = 36.0  # room kept at the right of a formula for its number
_MAX_FIG_HEIGHT = 0.55 * TEXT_HEIGHT_PT
_PAIR_GAP_PT = 0.02 * TEXT_WIDTH_PT

#: The layouts tried in order: (figure scale, two figures per row).
ATTEMPTS: tuple[tuple[float, bool], ...] = (
    (1.0, False), (0.9, False), (0.8, False), (0.7, False), (0.6, False),
    (1.0, True), (0.9, True), (0.8, True), (0.7, True),
)
#: No figure is shrunk below this fraction of the text width (unless asked smaller).
MIN_FIGURE_FRAC = 0.33

_FONT = "Ev3Serif"


class PageLimitError(Ev3DriveError):
    """The report needs more pages than the limit in every layout :func:`render_pdf` tries
    (so ``ev3drive report`` can name the options that added to it)."""


@functools.cache
def _register_fonts() -> str:
    folder = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
    faces = {"": "STIXGeneral", "-Bold": "STIXGeneralBol", "-Italic": "STIXGeneralItalic",
             "-BoldItalic": "STIXGeneralBolIta"}
    for suffix, stem in faces.items():
        pdfmetrics.registerFont(TTFont(_FONT + suffix, str(folder / f"{stem}.ttf")))
    pdfmetrics.registerFontFamily(_FONT, normal=_FONT, bold=_FONT + "-Bold",
                                  italic=_FONT + "-Italic", boldItalic=_FONT + "-BoldItalic")
    return _FONT


def _styles() -> dict[str, ParagraphStyle]:
    f = _register_fonts()
    body = ParagraphStyle("body", fontName=f, fontSize=BODY_FONT_PT, leading=LEADING_PT,
                          alignment=TA_JUSTIFY, spaceAfter=0.35 * BODY_FONT_PT,
                          autoLeading="max")
    return {
        "body": body,
        "bullet": ParagraphStyle("bullet", parent=body, leftIndent=16, bulletIndent=5,
                                 spaceAfter=0.1 * BODY_FONT_PT),
        "title": ParagraphStyle("title", fontName=f + "-Bold", fontSize=16, leading=20,
                                alignment=TA_CENTER, spaceAfter=4),
        "subtitle": ParagraphStyle("subtitle", parent=body, fontName=f + "-Italic",
                                   alignment=TA_CENTER, spaceAfter=0),
        "authors": ParagraphStyle("authors", parent=body, alignment=TA_CENTER, spaceAfter=6),
        "heading": ParagraphStyle("heading", fontName=f + "-Bold", fontSize=12,
                                  leading=LEADING_PT, spaceBefore=0.6 * LEADING_PT,
                                  spaceAfter=0.15 * LEADING_PT, keepWithNext=1,
                                  alignment=TA_LEFT),
        "caption": ParagraphStyle("caption", parent=body, fontSize=CAPTION_FONT_PT,
                                  leading=1.5 * CAPTION_FONT_PT, alignment=TA_CENTER,
                                  spaceAfter=0),
        "cell": ParagraphStyle("cell", parent=body, fontSize=TABLE_FONT_PT,
                               leading=1.25 * TABLE_FONT_PT, alignment=TA_LEFT, spaceAfter=0),
    }


@dataclass(frozen=True)
class _Layout:
    scale: float
    pairs: bool


class _ImageFlowable(Flowable):
    """A raster image drawn from its content (the PDF names it by content, not by path)."""

    def __init__(self, path: Path, width: float, height: float) -> None:
        super().__init__()
        self.reader = ImageReader(str(path))
        self.width, self.height = width, height
        self.hAlign = "CENTER"

    def wrap(self, avail_width: float, avail_height: float) -> tuple[float, float]:
        return self.width, self.height

    def draw(self) -> None:
        self.canv.drawImage(self.reader, 0, 0, self.width, self.height, mask="auto")


class _EquationFlowable(Flowable):
    """A displayed formula: its lines (continuations indented), centred, number at the right."""

    def __init__(self, images: list[MathImage], number: str, font: str) -> None:
        super().__init__()
        self.images = images
        self.number = number
        self.font = font
        self.gap = 2.0
        self.scale = 1.0
        self.spaceBefore = 0.4 * BODY_FONT_PT
        self.spaceAfter = 0.6 * BODY_FONT_PT

    def _block_width(self) -> float:
        first = self.images[0].width_pt
        rest = [_EQ_INDENT_PT + im.width_pt for im in self.images[1:]]
        return max([first, *rest])

    def wrap(self, avail_width: float, avail_height: float) -> tuple[float, float]:
        room = avail_width - 2 * _EQ_NUMBER_PT
        self.scale = min(1.0, room / self._block_width())
        self.avail = avail_width
        h = sum(im.height_pt for im in self.images) + self.gap * (len(self.images) - 1)
        self.height_pt = h * self.scale
        return avail_width, self.height_pt

    def draw(self) -> None:
        c, k = self.canv, self.scale
        x0 = (self.avail - self._block_width() * k) / 2.0
        y = self.height_pt
        for i, im in enumerate(self.images):
            y -= im.height_pt * k
            x = x0 + (_EQ_INDENT_PT * k if i else 0.0)
            c.drawImage(ImageReader(str(im.path)), x, y, im.width_pt * k, im.height_pt * k,
                        mask="auto")
            y -= self.gap * k
        c.setFont(self.font, BODY_FONT_PT)
        c.drawRightString(self.avail, self.height_pt / 2.0 - 0.35 * BODY_FONT_PT,
                          f"({self.number})")


class _Builder:
    def __init__(self, doc: Document, cache_dir: Path | None) -> None:
        self.doc = doc
        self.cache_dir = cache_dir
        self.labels = number_labels(doc)
        self.styles = _styles()
        self.font = _register_fonts()

    # -- inline markup ------------------------------------------------------------------------
    def _math(self, latex: str, size: float) -> MathImage:
        return render_math(latex, "png", fontsize=size, dpi=300, cache_dir=self.cache_dir)

    def markup(self, text: str, size: float = BODY_FONT_PT) -> str:
        return "".join(self._span(sp, size) for sp in parse_inline(text))

    def _span(self, sp: Span, size: float) -> str:
        if sp.kind == "text":
            return escape(sp.text)
        if sp.kind == "em":
            return f"<i>{escape(sp.text)}</i>"
        if sp.kind == "ref":
            return escape(self.labels[sp.text])
        im = self._math(sp.text, size)
        return (f"<img src={quoteattr(str(im.path))} width=\"{im.width_pt:.2f}\" "
                f"height=\"{im.height_pt:.2f}\" valign=\"{-im.depth_pt:.2f}\"/>")

    def natural_width(self, text: str, size: float, font: str) -> float:
        w = 0.0
        for sp in parse_inline(text):
            if sp.kind == "math":
                w += measure_math(sp.text, size)[0]
            else:
                face = font + "-Italic" if sp.kind == "em" and font == self.font else font
                label = self.labels[sp.text] if sp.kind == "ref" else sp.text
                w += pdfmetrics.stringWidth(label, face, size)
        return w

    # -- blocks -------------------------------------------------------------------------------
    def story(self, layout: _Layout) -> list[Flowable]:
        st = self.styles
        out: list[Flowable] = [Paragraph(escape(self.doc.title), st["title"])]
        if self.doc.subtitle:
            out.append(Paragraph(self.markup(self.doc.subtitle), st["subtitle"]))
        if self.doc.authors:
            out.append(Paragraph(escape(", ".join(self.doc.authors)), st["authors"]))
        out.append(Spacer(1, 0.3 * LEADING_PT))
        n = {"fig": 0, "tab": 0, "eq": 0}
        for k, sec in enumerate(self.doc.sections, start=1):
            out.append(Paragraph(f"{roman(k)}. {escape(sec.title)}", st["heading"]))
            blocks = list(sec.blocks)
            i = 0
            while i < len(blocks):
                b = blocks[i]
                if isinstance(b, Figure):
                    run = [b]
                    while i + len(run) < len(blocks) and isinstance(blocks[i + len(run)], Figure):
                        run.append(blocks[i + len(run)])  # type: ignore[arg-type]
                    out.extend(self.figures(run, n, layout))
                    i += len(run)
                    continue
                if isinstance(b, DocParagraph):
                    out.append(Paragraph(self.markup(b.text), st["body"]))
                elif isinstance(b, BulletList):
                    for it in b.items:
                        out.append(Paragraph(self.markup(it), st["bullet"], bulletText="\u2022"))
                    out.append(Spacer(1, 0.25 * BODY_FONT_PT))
                elif isinstance(b, Equation):
                    n["eq"] += 1
                    out.append(self.equation(b, n["eq"]))
                elif isinstance(b, Table):
                    n["tab"] += 1
                    out.append(self.table(b, n["tab"]))
                i += 1
        return out

    def equation(self, eq: Equation, number: int) -> Flowable:
        room = TEXT_WIDTH_PT - 2 * _EQ_NUMBER_PT
        lines = layout_equation(eq.latex, room, BODY_FONT_PT, _EQ_INDENT_PT)
        return _EquationFlowable([self._math(ln, BODY_FONT_PT) for ln in lines], str(number),
                                 self.font)

    def _raster(self, fig: Figure, number: int) -> Path:
        path = fig.path
        if path.suffix.lower() == ".svg":
            path = path.with_suffix(".png")
            if not path.is_file():
                raise Ev3DriveError(
                    f"figure {number} {fig.path}: the PDF needs a PNG or JPEG; "
                    f"no {path.name} beside the SVG"
                )
        if not path.is_file():
            raise Ev3DriveError(f"figure {number} not found: {path}")
        if path.suffix.lower() not in (".png", ".jpg", ".jpeg"):
            raise Ev3DriveError(f"figure {path}: unsupported format for the PDF (PNG, JPEG)")
        return path

    def _figure_cell(self, fig: Figure, number: int, width: float, *, exact: bool = False
                     ) -> list[Flowable]:
        path = self._raster(fig, number)
        iw, ih = ImageReader(str(path)).getSize()
        h = width * ih / iw
        if h > _MAX_FIG_HEIGHT and not exact:
            width, h = width * _MAX_FIG_HEIGHT / h, _MAX_FIG_HEIGHT
        img = _ImageFlowable(path, width, h)
        cap = Paragraph(f"<b>Figure {number}:</b> {self.markup(fig.caption, CAPTION_FONT_PT)}",
                        self.styles["caption"])
        return [img, Spacer(1, 3), cap]

    def _row(self, cells: list[list[Flowable]]) -> Flowable:
        half = (TEXT_WIDTH_PT - _PAIR_GAP_PT) / 2.0
        t = RLTable([cells], colWidths=[half + _PAIR_GAP_PT / 2] * 2)
        t.setStyle(TableStyle([("VALIGN", (0, 0), (-1, -1), "TOP"),
                               ("LEFTPADDING", (0, 0), (-1, -1), 0),
                               ("RIGHTPADDING", (0, 0), (-1, -1), 0)]))
        return KeepTogether([Spacer(1, 4), t, Spacer(1, 6)])

    def figures(self, run: list[Figure], n: dict[str, int], layout: _Layout) -> list[Flowable]:
        # Figures drawn at their printed size (a width recorded in the PNG) are set at exactly
        # that size, two half-width ones per row, and never shrunk: their fonts are the
        # printed fonts. Other figures follow the layout's scale.
        out: list[Flowable] = []
        printed = [print_width_pt(self._raster(f, 0)) for f in run]
        half = (TEXT_WIDTH_PT - _PAIR_GAP_PT) / 2.0
        j = 0
        while j < len(run):
            fig, pw = run[j], printed[j]
            if pw is not None:
                nxt = printed[j + 1] if j + 1 < len(run) else None
                if pw <= half * 1.01 and nxt is not None and nxt <= half * 1.01:
                    cells = []
                    for f, w in ((fig, pw), (run[j + 1], nxt)):
                        n["fig"] += 1
                        cells.append(self._figure_cell(f, n["fig"], w, exact=True))
                    out.append(self._row(cells))
                    j += 2
                    continue
                n["fig"] += 1
                cell = self._figure_cell(fig, n["fig"], min(pw, TEXT_WIDTH_PT), exact=True)
                out.append(KeepTogether([Spacer(1, 4), *cell, Spacer(1, 6)]))
                j += 1
                continue
            j += 1
            out.extend(self._scaled([fig], n, layout))
        return out

    def _scaled(self, run: list[Figure], n: dict[str, int], layout: _Layout) -> list[Flowable]:
        out: list[Flowable] = []
        floor = MIN_FIGURE_FRAC
        if not layout.pairs:
            for fig in run:
                n["fig"] += 1
                frac = max(fig.width_frac * layout.scale, min(floor, fig.width_frac))
                cell = self._figure_cell(fig, n["fig"], frac * TEXT_WIDTH_PT)
                out.append(KeepTogether([Spacer(1, 4), *cell, Spacer(1, 6)]))
            return out
        half = (TEXT_WIDTH_PT - _PAIR_GAP_PT) / 2.0
        for j in range(0, len(run), 2):
            pair = run[j : j + 2]
            cells = []
            for fig in pair:
                n["fig"] += 1
                frac = max(min(fig.width_frac, 1.0) * layout.scale, min(floor, fig.width_frac))
                cells.append(self._figure_cell(fig, n["fig"], min(frac * TEXT_WIDTH_PT, half)))
            if len(cells) == 1:
                out.append(KeepTogether([Spacer(1, 4), *cells[0], Spacer(1, 6)]))
                continue
            out.append(self._row(cells))
        return out

    def table(self, tab: Table, number: int) -> Flowable:
        st = self.styles["cell"]
        bold = ParagraphStyle("cellhead", parent=st, fontName=self.font + "-Bold")
        pad = 6.0
        rows = [tab.header, *tab.rows]
        nat = [max(self.natural_width(r[c], TABLE_FONT_PT, self.font + ("-Bold" if i == 0 else ""))
                   for i, r in enumerate(rows)) + 2 * pad + 0.2 * TABLE_FONT_PT
               for c in range(len(tab.header))]
        total = sum(nat)
        widths = nat if total <= TEXT_WIDTH_PT else [w * TEXT_WIDTH_PT / total for w in nat]
        data = [[Paragraph(self.markup(c, TABLE_FONT_PT), bold) for c in tab.header]]
        data += [[Paragraph(self.markup(c, TABLE_FONT_PT), st) for c in r] for r in tab.rows]
        t = RLTable(data, colWidths=widths, repeatRows=1, hAlign="CENTER")
        t.setStyle(TableStyle([
            ("LINEABOVE", (0, 0), (-1, 0), 1.0, "black"),
            ("LINEBELOW", (0, 0), (-1, 0), 0.6, "black"),
            ("LINEBELOW", (0, -1), (-1, -1), 1.0, "black"),
            ("VALIGN", (0, 0), (-1, -1), "MIDDLE"),
            ("LEFTPADDING", (0, 0), (-1, -1), pad), ("RIGHTPADDING", (0, 0), (-1, -1), pad),
            ("TOPPADDING", (0, 0), (-1, -1), 1.5), ("BOTTOMPADDING", (0, 0), (-1, -1), 2.5),
        ]))
        cap_text = f"<b>Table {number}:</b> {self.markup(tab.caption, CAPTION_FONT_PT)}"
        cap = Paragraph(cap_text if tab.caption else f"<b>Table {number}</b>",
                        self.styles["caption"])
        return KeepTogether([Spacer(1, 4), cap, Spacer(1, 2), t, Spacer(1, 8)])

    # -- document -----------------------------------------------------------------------------
    def build(self, layout: _Layout) -> bytes:
        buf = io.BytesIO()
        authors = ", ".join(self.doc.authors)
        tpl = SimpleDocTemplate(
            buf, pagesize=PAGE_SIZE, leftMargin=MARGIN_PT, rightMargin=MARGIN_PT,
            topMargin=MARGIN_PT, bottomMargin=MARGIN_PT, title=self.doc.title,
            author=authors, subject=_plain(self.doc.subtitle), creator="ev3drive",
            invariant=1,
        )
        font = self.font

        def footer(canvas: Any, _doc: Any) -> None:
            canvas.saveState()
            canvas.setFont(font, 9)
            canvas.drawCentredString(PAGE_SIZE[0] / 2.0, MARGIN_PT / 2.0,
                                     str(canvas.getPageNumber()))
            canvas.restoreState()

        # Binary (zlib only) streams: reportlab's default ASCII85 armour is pure Python without
        # its optional accelerator, about half a second for the report's images, and makes the
        # file a quarter larger; every PDF reader takes binary streams.
        from reportlab import rl_config

        saved = rl_config.useA85
        rl_config.useA85 = 0
        try:
            tpl.build(self.story(layout), onFirstPage=footer, onLaterPages=footer)
        finally:
            rl_config.useA85 = saved
        return buf.getvalue()


def print_width_pt(path: Path) -> float | None:
    """The printed width (pt) a PNG was drawn for, or ``None`` for an ordinary figure.

    See :func:`ev3drive.plots.common.save_figure` (``print_width_in``).
    """
    if path.suffix.lower() != ".png":
        return None
    from PIL import Image

    with Image.open(path) as im:
        val = getattr(im, "text", {}).get(PRINT_WIDTH_KEY)
    return None if val is None else 72.0 * float(val)


def _plain(text: str) -> str:
    return "".join(sp.text for sp in parse_inline(text))


def pdf_page_count(path_or_bytes: str | Path | bytes) -> int:
    """Return the number of pages of a PDF file (or of PDF bytes), read with pypdf."""
    if isinstance(path_or_bytes, bytes):
        return len(PdfReader(io.BytesIO(path_or_bytes)).pages)
    return len(PdfReader(str(path_or_bytes)).pages)


def render_pdf(doc: Document, path: str | Path, max_pages: int = 6, *,
               cache_dir: str | Path | None = None, over_limit: bool = False) -> int:
    """Write ``doc`` as an A4 PDF of at most ``max_pages`` pages and return its page count.

    The body stays at 11 pt on a 1.5 line spacing; if the first rendering is too long, the
    figures are shrunk (90 %, 80 %, ... 60 % of their width) and then set two per row where
    figures are adjacent (see :data:`ATTEMPTS`), until the page count read back with pypdf fits.

    Parameters
    ----------
    doc : Document
        The report.
    path : str or Path
        The PDF to write (its folder is created). It is written under a temporary name, checked
        and renamed: on any failure no file (and no half-written file) is left at ``path``.
    max_pages : int
        The page limit (the handout's is 6).
    cache_dir : str or Path, optional
        Formula cache folder (see :func:`ev3drive.report.math.render_math`).
    over_limit : bool
        Write the shortest layout even when it is longer than ``max_pages`` (the student's
        text is theirs: the caller warns instead of refusing).

    Returns
    -------
    int
        The page count of the written file.

    Raises
    ------
    PageLimitError
        If the report needs more than ``max_pages`` pages in every layout (the message names the
        smallest page count reached).
    Ev3DriveError
        If a figure or formula cannot be used.
    """
    if max_pages < 1:
        raise Ev3DriveError(f"max_pages = {max_pages!r}: must be >= 1")
    out = Path(path)
    builder = _Builder(doc, Path(cache_dir) if cache_dir is not None else None)
    best: tuple[int, _Layout] | None = None
    data = b""
    for scale, pairs in ATTEMPTS:
        layout = _Layout(scale, pairs)
        data = builder.build(layout)
        pages = pdf_page_count(data)
        if best is None or pages < best[0]:
            best = (pages, layout)
        if pages <= max_pages:
            break
        if not doc.figures():
            break  # nothing can shrink
    assert best is not None
    if best[0] > max_pages and over_limit:
        data = builder.build(best[1])
        max_pages = best[0]
    if best[0] > max_pages:
        how = (f"even with the figures shrunk to {100 * ATTEMPTS[-1][0]:.0f} % and set two per "
               "row" if doc.figures() else "and it has no figure to shrink")
        raise PageLimitError(
            f"the report needs {best[0]} pages, more than the limit of {max_pages} pages "
            f"(at {BODY_FONT_PT:g} pt, {LEADING_PT / BODY_FONT_PT:g} line spacing), {how}; "
            "shorten the text"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        pages = pdf_page_count(tmp)  # read back from the file itself
        if pages > max_pages:
            raise PageLimitError(f"the written PDF has {pages} pages, more than {max_pages}")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return pages
