"""Render a :class:`~ev3drive.report.document.Document` as one self-contained HTML page.

Everything is inside the file: the CSS is inline, PNG/JPEG figures are ``data:`` URIs, SVG
figures and every formula are inline SVG (glyphs drawn as paths, so no font is fetched). The page
refers to no network resource: XML namespaces, RDF metadata and comments are stripped from the
SVGs, and a last check refuses to write a page that still names one.
"""

from __future__ import annotations

import base64
import hashlib
import html
import os
import re
from pathlib import Path

from ev3drive.errors import Ev3DriveError
from ev3drive.report.document import (
    BulletList,
    Document,
    Equation,
    Figure,
    Paragraph,
    Span,
    Table,
    number_labels,
    parse_inline,
    roman,
)
from ev3drive.report.math import layout_equation, render_math

__all__ = ["render_html", "network_references", "HTML_FONT_PT"]

#: Body font size of the page, points (formulas are drawn at this size and scale with the text).
HTML_FONT_PT = 11.0
_TEXT_WIDTH_PT = 482.0  # the PDF's text width: display formulas break at the same places
_EQ_INDENT_PT = 22.0

_CSS = """
html { background: #f4f4f2; }
body { margin: 0; color: #111; font-family: "STIX Two Text", "STIXGeneral", "Times New Roman",
  Times, serif; font-size: 11pt; line-height: 1.5; }
main { max-width: 46em; margin: 1.5em auto; background: #fff; padding: 2em 2.5em;
  box-shadow: 0 0 0.4em rgba(0,0,0,0.15); }
header { text-align: center; margin-bottom: 1.5em; }
h1 { font-size: 1.55em; line-height: 1.25; margin: 0 0 0.3em; }
.subtitle { font-style: italic; margin: 0.2em 0; text-align: center; }
.authors { margin: 0.2em 0; text-align: center; }
h2 { font-size: 1.1em; margin: 1.4em 0 0.4em; }
p { margin: 0 0 0.5em; text-align: justify; }
svg * { stroke-linejoin: round; stroke-linecap: butt; }
svg.m { display: inline-block; overflow: visible; }
.eq { display: flex; align-items: center; margin: 0.6em 0; }
.eqlines { flex: 1; display: flex; flex-direction: column; align-items: center; }
.eqlines > div { max-width: 100%; }
.eqlines > div.cont { padding-left: 2em; }
.eqlines svg { max-width: 100%; height: auto; display: block; }
.eqnum { min-width: 3em; text-align: right; }
figure { margin: 1em auto; text-align: center; }
figure img, figure svg { max-width: 100%; height: auto; }
figcaption, .tcaption { font-size: 0.92em; margin-top: 0.3em; text-align: center; }
table { border-collapse: collapse; margin: 0.3em auto 1em; font-size: 0.92em; }
th, td { padding: 0.15em 0.7em; text-align: left; vertical-align: baseline; }
thead th { border-top: 1.5px solid #111; border-bottom: 1px solid #111; }
tbody tr:last-child td { border-bottom: 1.5px solid #111; }
ul { margin: 0 0 0.6em; padding-left: 1.6em; }
a { color: inherit; }
""".strip()

_DATA_URI = re.compile(r"data:[\w.+-]+/[\w.+-]+;base64,[A-Za-z0-9+/=]*")
# Network references a self-contained page must not have: URLs, protocol-relative links, and
# src/href/url()/@import values that are not in-page anchors or data: URIs.
_NETWORK_RES = (
    re.compile(r"(?i)\b(?:https?|ftp|wss?):"),
    re.compile(r"(?i)(?<![:\w])//[a-z0-9.-]+\.[a-z]{2,}"),
    re.compile(r"""(?i)\b(?:src|href|srcset|poster|action|data)\s*=\s*["']?(?!\s*["']?(?:#|data:))"""
               r"""[^"'\s>]+"""),
    re.compile(r"""(?i)url\(\s*["']?(?!\s*["']?(?:#|data:))[^)"']*"""),
    re.compile(r"(?i)@import"),
)


def network_references(text: str) -> list[str]:
    """Return every snippet of ``text`` that refers to a resource outside the page.

    Parameters
    ----------
    text : str
        HTML (or SVG) source.

    Returns
    -------
    list of str
        The offending snippets, in order of the patterns; empty if the page is self-contained.
    """
    hits: list[str] = []
    text = _DATA_URI.sub("data:", text)  # base64 payloads are data, not references
    for pat in _NETWORK_RES:
        hits.extend(m.group(0) for m in pat.finditer(text))
    return hits


def _esc(text: str) -> str:
    return html.escape(text, quote=True)


def _clean_svg(svg: str, prefix: str, style: str, label: str) -> str:
    """Make a standalone SVG file embeddable: no prolog, namespaces, metadata or clashing ids."""
    start = svg.find("<svg")
    if start < 0:
        raise Ev3DriveError("not an SVG file (no <svg> element)")
    svg = svg[start:]
    svg = re.sub(r"<!--.*?-->", "", svg, flags=re.S)
    svg = re.sub(r"<metadata\b.*?</metadata>", "", svg, flags=re.S)
    svg = re.sub(r"<style\b.*?</style>", "", svg, flags=re.S)  # matplotlib's: in the page CSS
    svg = re.sub(r'\s+xmlns(?::\w+)?="[^"]*"', "", svg)
    svg = svg.replace("xlink:href=", "href=")
    ids = set(re.findall(r'\bid="([^"]+)"', svg))

    def sub_id(m: re.Match[str]) -> str:
        return f'{m.group(1)}{prefix}{m.group(2)}{m.group(3)}'

    svg = re.sub(r'(\bid=")([^"]+)(")', sub_id, svg)
    svg = re.sub(r'(\bhref="#)([^"]+)(")',
                 lambda m: sub_id(m) if m.group(2) in ids else m.group(0), svg)
    svg = re.sub(r"(url\(#)([^)]+)(\))",
                 lambda m: sub_id(m) if m.group(2) in ids else m.group(0), svg)
    head_end = svg.find(">")
    head = svg[:head_end]
    head = re.sub(r'\s(?:width|height)="[^"]*"', "", head)
    head = head.replace("<svg", f'<svg role="img" aria-label="{_esc(label)}" style="{style}"', 1)
    return head + svg[head_end:].rstrip() + "\n"


def _prefix(data: bytes | str) -> str:
    raw = data.encode() if isinstance(data, str) else data
    return "s" + hashlib.sha256(raw).hexdigest()[:10] + "-"


class _HtmlWriter:
    def __init__(self, doc: Document, cache_dir: Path | None) -> None:
        self.doc = doc
        self.cache_dir = cache_dir
        self.labels = number_labels(doc)
        self.seen: dict[str, int] = {}  # unique id prefixes when a formula repeats

    def _unique(self, base: str) -> str:
        k = self.seen.get(base, 0)
        self.seen[base] = k + 1
        return base if k == 0 else f"{base}{k}-"

    def math_svg(self, latex: str, cls: str, display: bool = False) -> str:
        img = render_math(latex, "svg", fontsize=HTML_FONT_PT, cache_dir=self.cache_dir)
        em = HTML_FONT_PT
        w, h, d = img.width_pt / em, img.height_pt / em, img.depth_pt / em
        style = (f"width:{w:.3f}em;height:{h:.3f}em" if display
                 else f"width:{w:.3f}em;height:{h:.3f}em;vertical-align:{-d:.3f}em")
        text = img.read().decode("utf-8")
        svg = _clean_svg(text, self._unique(_prefix(text)), style, latex)
        return svg.replace("<svg ", f'<svg class="{cls}" ', 1)

    def inline(self, text: str) -> str:
        return "".join(self.span(sp) for sp in parse_inline(text))

    def span(self, sp: Span) -> str:
        if sp.kind == "text":
            return _esc(sp.text)
        if sp.kind == "em":
            return f"<em>{_esc(sp.text)}</em>"
        if sp.kind == "math":
            return self.math_svg(sp.text, "m").rstrip("\n")
        anchor = self.anchor_of(sp.text)
        return f'<a href="#{anchor}">{_esc(self.labels[sp.text])}</a>'

    def anchor_of(self, label: str) -> str:
        return "ref-" + re.sub(r"[^A-Za-z0-9_-]", "_", label)

    def page(self) -> str:
        doc = self.doc
        out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
               '<meta name="viewport" content="width=device-width, initial-scale=1">',
               f"<title>{_esc(doc.title)}</title>", f"<style>\n{_CSS}\n</style>", "</head>",
               "<body>", "<main>", "<header>", f"<h1>{_esc(doc.title)}</h1>"]
        if doc.subtitle:
            out.append(f'<p class="subtitle">{self.inline(doc.subtitle)}</p>')
        if doc.authors:
            out.append(f'<p class="authors">{_esc(", ".join(doc.authors))}</p>')
        out.append("</header>")
        n_fig = n_tab = n_eq = 0
        for k, sec in enumerate(doc.sections, start=1):
            out.append(f'<section id="sec-{k}">')
            out.append(f"<h2>{roman(k)}. {_esc(sec.title)}</h2>")
            for b in sec.blocks:
                if isinstance(b, Paragraph):
                    out.append(f"<p>{self.inline(b.text)}</p>")
                elif isinstance(b, BulletList):
                    items = "".join(f"<li>{self.inline(it)}</li>" for it in b.items)
                    out.append(f"<ul>{items}</ul>")
                elif isinstance(b, Equation):
                    n_eq += 1
                    out.append(self.equation(b, n_eq))
                elif isinstance(b, Figure):
                    n_fig += 1
                    out.append(self.figure(b, n_fig))
                elif isinstance(b, Table):
                    n_tab += 1
                    out.append(self.table(b, n_tab))
            out.append("</section>")
        out += ["</main>", "</body>", "</html>"]
        return "\n".join(out) + "\n"

    def _id_attr(self, label: str | None, fallback: str) -> str:
        return f' id="{self.anchor_of(label)}"' if label is not None else f' id="{fallback}"'

    def equation(self, eq: Equation, n: int) -> str:
        lines = layout_equation(eq.latex, _TEXT_WIDTH_PT - 40.0, HTML_FONT_PT, _EQ_INDENT_PT)
        parts = []
        for i, ln in enumerate(lines):
            cls = ' class="cont"' if i else ""
            parts.append(f"<div{cls}>{self.math_svg(ln, 'd', display=True).rstrip()}</div>")
        return (f'<div class="eq"{self._id_attr(eq.label, f"eq-{n}")}>'
                f'<div class="eqlines">{"".join(parts)}</div>'
                f'<span class="eqnum">({n})</span></div>')

    def figure(self, fig: Figure, n: int) -> str:
        path = fig.path
        if not path.is_file():
            raise Ev3DriveError(f"figure {n} not found: {path}")
        suffix = path.suffix.lower()
        width = f"width:{100.0 * fig.width_frac:.1f}%"
        alt = _esc(_plain(fig.caption))
        if suffix == ".svg":
            text = path.read_text(encoding="utf-8")
            body = _clean_svg(text, self._unique(_prefix(text)), width, _plain(fig.caption))
            bad = network_references(body)
            if bad:
                raise Ev3DriveError(f"SVG figure {path} refers to a network resource: {bad[0]!r}")
        elif suffix in (".png", ".jpg", ".jpeg"):
            mime = "image/png" if suffix == ".png" else "image/jpeg"
            data = base64.b64encode(path.read_bytes()).decode("ascii")
            body = f'<img style="{width}" alt="{alt}" src="data:{mime};base64,{data}">'
        else:
            raise Ev3DriveError(f"figure {path}: unsupported format {suffix!r} (PNG, JPEG, SVG)")
        cap = f"<figcaption><b>Figure {n}:</b> {self.inline(fig.caption)}</figcaption>"
        return f"<figure{self._id_attr(fig.label, f'fig-{n}')}>{body.rstrip()}{cap}</figure>"

    def table(self, tab: Table, n: int) -> str:
        head = "".join(f"<th>{self.inline(c)}</th>" for c in tab.header)
        rows = "".join("<tr>" + "".join(f"<td>{self.inline(c)}</td>" for c in r) + "</tr>"
                       for r in tab.rows)
        cap = f"<b>Table {n}:</b> {self.inline(tab.caption)}" if tab.caption else f"Table {n}"
        return (f'<div{self._id_attr(tab.label, f"tab-{n}")}><p class="tcaption">{cap}</p>'
                f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table></div>")


def _plain(text: str) -> str:
    return "".join(sp.text for sp in parse_inline(text))


def render_html(doc: Document, path: str | Path, *, cache_dir: str | Path | None = None) -> Path:
    """Write ``doc`` as one self-contained HTML file.

    Parameters
    ----------
    doc : Document
        The report.
    path : str or Path
        The HTML file to write (its folder is created). It is written under a temporary name
        and renamed, so a failure leaves no half-written file.
    cache_dir : str or Path, optional
        Formula cache folder (see :func:`ev3drive.report.math.render_math`).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    Ev3DriveError
        A figure is missing or in an unsupported format, a formula cannot be drawn, or the page
        would refer to a network resource.
    """
    out = Path(path)
    cache = Path(cache_dir) if cache_dir is not None else None
    page = _HtmlWriter(doc, cache).page()
    bad = network_references(page)
    if bad:
        raise Ev3DriveError(f"the HTML page would refer to a network resource: {bad[0]!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(page, encoding="utf-8")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
