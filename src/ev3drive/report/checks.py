"""The report's acceptance checks (issue 5), read back from the written files.

* the PDF has at most ``max_pages`` pages (counted with pypdf from the file);
* every figure the report names exists (and, for PNG/JPEG/SVG, is embedded in the HTML page);
* the HTML page refers to no network resource.
"""

from __future__ import annotations

import base64
import re
from collections.abc import Iterable
from pathlib import Path

from ev3drive.report.html import network_references

__all__ = ["check_report"]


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
