"""The lab report: a small document model and two offline renderers.

Build a :class:`Document` of :class:`Section` s from the results (numbers formatted with
:func:`fmt`, never typed in), then::

    render_html(doc, "out/report.html")            # self-contained page
    pages = render_pdf(doc, "out/report.pdf")      # <= 6 A4 pages at 11 pt / 1.5 spacing
    problems = check_report("out/report.html", "out/report.pdf",
                            [f.path for f in doc.figures()])

Only this package and :mod:`ev3drive.plots` import matplotlib; the report uses it for mathtext.
"""

from __future__ import annotations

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
    number_labels,
    parse_inline,
    roman,
)
from ev3drive.report.html import network_references, render_html
from ev3drive.report.math import MathError, layout_equation, render_math, sanitize_latex
from ev3drive.report.pdf import pdf_page_count, render_pdf

__all__ = [
    "Document",
    "Section",
    "Paragraph",
    "Equation",
    "Figure",
    "Table",
    "BulletList",
    "fmt",
    "fmt_range",
    "fmt_pct",
    "escape_markup",
    "parse_inline",
    "number_labels",
    "roman",
    "render_html",
    "render_pdf",
    "pdf_page_count",
    "check_report",
    "network_references",
    "render_math",
    "sanitize_latex",
    "layout_equation",
    "MathError",
]
