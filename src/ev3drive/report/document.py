"""The report's document model: frozen dataclasses that both renderers read.

A :class:`Document` is a title and a sequence of :class:`Section` s; a section is a title and a
sequence of blocks (:class:`Paragraph`, :class:`Equation`, :class:`Figure`, :class:`Table`,
:class:`BulletList`). The engine types no number: every value in the text is formatted by the
caller from the results, with :func:`fmt` and friends.

Inline markup (paragraphs, list items, captions and table cells) is deliberately tiny:

* ``*emphasis*``;
* ``$...$``: inline math, rendered offline with matplotlib's mathtext;
* ``@{label}``: the number of the figure, table or equation with that ``label``;
* ``\\*``, ``\\$``, ``\\@`` and ``\\\\``: literal ``*``, ``$``, ``@`` and backslash.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from ev3drive.errors import Ev3DriveError

__all__ = [
    "Span",
    "Paragraph",
    "Equation",
    "Figure",
    "Table",
    "BulletList",
    "Block",
    "Section",
    "Document",
    "parse_inline",
    "escape_markup",
    "number_labels",
    "roman",
    "fmt",
    "fmt_range",
    "fmt_pct",
]

SpanKind = Literal["text", "em", "math", "ref"]


@dataclass(frozen=True)
class Span:
    """One run of inline content.

    Attributes
    ----------
    kind : {"text", "em", "math", "ref"}
        Plain text, emphasised text, inline math (LaTeX without the dollars) or a reference
        (the label).
    text : str
        The content.
    """

    kind: SpanKind
    text: str


def parse_inline(text: str) -> tuple[Span, ...]:
    """Split inline markup into spans.

    Parameters
    ----------
    text : str
        Text with ``*emphasis*``, ``$math$``, ``@{label}`` and backslash escapes.

    Returns
    -------
    tuple of Span
        Adjacent runs of the same kind merged; math is never empty.

    Raises
    ------
    Ev3DriveError
        On an unclosed ``*`` or ``$``, an empty ``$$`` or a malformed ``@{...}``.
    """
    spans: list[Span] = []
    buf: list[str] = []
    em = False
    i, n = 0, len(text)

    def flush() -> None:
        if buf:
            kind: SpanKind = "em" if em else "text"
            chunk = "".join(buf)
            if spans and spans[-1].kind == kind:
                spans[-1] = Span(kind, spans[-1].text + chunk)
            else:
                spans.append(Span(kind, chunk))
            buf.clear()

    while i < n:
        c = text[i]
        if c == "\\" and i + 1 < n and text[i + 1] in "*$@\\":
            buf.append(text[i + 1])
            i += 2
        elif c == "*":
            flush()
            em = not em
            i += 1
        elif c == "$":
            j = i + 1
            while j < n and not (text[j] == "$" and text[j - 1] != "\\"):
                j += 1
            if j >= n:
                raise Ev3DriveError(f"unclosed '$' (inline math) in {text!r}")
            body = text[i + 1 : j].strip()
            if not body:
                raise Ev3DriveError(f"empty inline math '$$' in {text!r}")
            flush()
            spans.append(Span("math", body))
            i = j + 1
        elif c == "@" and i + 1 < n and text[i + 1] == "{":
            j = text.find("}", i + 2)
            label = text[i + 2 : j] if j >= 0 else ""
            if j < 0 or not label.strip():
                raise Ev3DriveError(f"malformed reference '@{{label}}' in {text!r}")
            flush()
            spans.append(Span("ref", label.strip()))
            i = j + 1
        else:
            buf.append(c)
            i += 1
    if em:
        raise Ev3DriveError(f"unclosed '*' (emphasis) in {text!r}")
    flush()
    return tuple(spans)


def escape_markup(text: str) -> str:
    """Return ``text`` with the markup characters escaped, to show it literally."""
    out = text.replace("\\", "\\\\")
    for c in "*$@":
        out = out.replace(c, "\\" + c)
    return out


def _check_text(name: str, text: object) -> str:
    if not isinstance(text, str):
        raise Ev3DriveError(f"{name} must be a string, got {type(text).__name__}")
    parse_inline(text)  # refuse bad markup at construction, naming the text
    return text


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of text with inline markup (see :func:`parse_inline`)."""

    text: str

    def __post_init__(self) -> None:
        _check_text("Paragraph.text", self.text)

    @property
    def spans(self) -> tuple[Span, ...]:
        """The parsed inline content."""
        return parse_inline(self.text)


@dataclass(frozen=True)
class Equation:
    """A displayed (numbered) equation.

    Attributes
    ----------
    latex : str
        LaTeX without ``$`` (e.g. sympy's ``latex()`` output); long sums are broken into lines
        at top-level ``+``, ``-`` and ``=``; ``\\\\`` forces a break.
    label : str or None
        Name for ``@{label}`` references.
    """

    latex: str
    label: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.latex, str) or not self.latex.strip():
            raise Ev3DriveError(f"Equation.latex must be a non-empty string, got {self.latex!r}")


@dataclass(frozen=True)
class Figure:
    """A figure from an image file.

    Attributes
    ----------
    path : Path
        PNG or JPEG (both renderers) or SVG (HTML inline; the PDF then uses the PNG of the same
        stem, which :func:`ev3drive.plots.common.save_figure` writes beside it).
    caption : str
        Caption with inline markup; the renderer prefixes ``Figure n:``.
    width_frac : float
        Width as a fraction of the text width, in ``(0, 1]``; the PDF may shrink it to fit the
        page limit.
    label : str or None
        Name for ``@{label}`` references.
    """

    path: Path
    caption: str
    width_frac: float = 0.8
    label: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))
        _check_text("Figure.caption", self.caption)
        w = float(self.width_frac)
        if not (math.isfinite(w) and 0.0 < w <= 1.0):
            raise Ev3DriveError(f"Figure.width_frac = {self.width_frac!r}: must be in (0, 1]")
        object.__setattr__(self, "width_frac", w)


@dataclass(frozen=True)
class Table:
    """A table of text cells (inline markup allowed in every cell).

    Attributes
    ----------
    header : tuple of str
        Column headings.
    rows : tuple of tuple of str
        Body rows, each as long as ``header``.
    caption : str
        Caption with inline markup; the renderer prefixes ``Table n:``.
    label : str or None
        Name for ``@{label}`` references.
    """

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""
    label: str | None = None

    def __post_init__(self) -> None:
        header = tuple(self.header)
        rows = tuple(tuple(r) for r in self.rows)
        if not header:
            raise Ev3DriveError("Table.header must have at least one column")
        for k, r in enumerate(rows):
            if len(r) != len(header):
                raise Ev3DriveError(
                    f"Table row {k} has {len(r)} cells, the header has {len(header)}"
                )
        for cell in header + tuple(c for r in rows for c in r):
            _check_text("Table cell", cell)
        _check_text("Table.caption", self.caption)
        object.__setattr__(self, "header", header)
        object.__setattr__(self, "rows", rows)


@dataclass(frozen=True)
class BulletList:
    """A bulleted list; each item is text with inline markup."""

    items: tuple[str, ...]

    def __post_init__(self) -> None:
        items = tuple(self.items)
        if not items:
            raise Ev3DriveError("BulletList.items must not be empty")
        for it in items:
            _check_text("BulletList item", it)
        object.__setattr__(self, "items", items)


Block = Paragraph | Equation | Figure | Table | BulletList
_BLOCK_TYPES = (Paragraph, Equation, Figure, Table, BulletList)


@dataclass(frozen=True)
class Section:
    """A numbered section (I, II, ...): a title and its blocks in order."""

    title: str
    blocks: tuple[Block, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.title, str) or not self.title.strip():
            raise Ev3DriveError(f"Section.title must be a non-empty string, got {self.title!r}")
        blocks = tuple(self.blocks)
        for b in blocks:
            if not isinstance(b, _BLOCK_TYPES):
                raise Ev3DriveError(
                    f"section {self.title!r}: {type(b).__name__} is not a report block"
                )
        object.__setattr__(self, "blocks", blocks)


@dataclass(frozen=True)
class Document:
    """The whole report.

    Attributes
    ----------
    title : str
        Plain text.
    sections : tuple of Section
        In order; numbered I, II, ... by the renderers.
    subtitle : str
        One line under the title (inline markup allowed), may be empty.
    authors : tuple of str
        Shown under the subtitle, comma-separated.
    sources : tuple of (str, str)
        ``(results key, printed text)`` for every number the content printed (see
        :class:`ev3drive.report.content.Sources`); not rendered.
    """

    title: str
    sections: tuple[Section, ...]
    subtitle: str = ""
    authors: tuple[str, ...] = field(default=())
    sources: tuple[tuple[str, str], ...] = field(default=(), repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.title, str) or not self.title.strip():
            raise Ev3DriveError(f"Document.title must be a non-empty string, got {self.title!r}")
        sections = tuple(self.sections)
        if not sections or not all(isinstance(s, Section) for s in sections):
            raise Ev3DriveError("Document.sections must be a non-empty sequence of Section")
        _check_text("Document.subtitle", self.subtitle)
        object.__setattr__(self, "sections", sections)
        object.__setattr__(self, "authors", _as_seq(self.authors))
        number_labels(self)  # refuse duplicate labels and dangling references now

    def figures(self) -> tuple[Figure, ...]:
        """Return every figure, in order."""
        return tuple(b for s in self.sections for b in s.blocks if isinstance(b, Figure))

    def equations(self) -> tuple[Equation, ...]:
        """Return every displayed equation, in order."""
        return tuple(b for s in self.sections for b in s.blocks if isinstance(b, Equation))

    def texts(self) -> Iterable[str]:
        """Yield every piece of marked-up text (paragraphs, items, captions, cells)."""
        if self.subtitle:
            yield self.subtitle
        for s in self.sections:
            for b in s.blocks:
                if isinstance(b, Paragraph):
                    yield b.text
                elif isinstance(b, BulletList):
                    yield from b.items
                elif isinstance(b, Figure):
                    yield b.caption
                elif isinstance(b, Table):
                    yield b.caption
                    yield from b.header
                    for r in b.rows:
                        yield from r


def number_labels(doc: Document) -> dict[str, str]:
    """Return the number of every labelled figure, table and equation, by label.

    Figures, tables and equations are numbered separately from 1 in document order.

    Raises
    ------
    Ev3DriveError
        On a label used twice or a ``@{label}`` reference to no label.
    """
    counters = {Figure: 0, Table: 0, Equation: 0}
    out: dict[str, str] = {}
    for s in doc.sections:
        for b in s.blocks:
            if isinstance(b, Figure | Table | Equation):
                counters[type(b)] += 1
                if b.label is not None:
                    if b.label in out:
                        raise Ev3DriveError(f"label {b.label!r} is used twice")
                    out[b.label] = str(counters[type(b)])
    for text in doc.texts():
        for sp in parse_inline(text):
            if sp.kind == "ref" and sp.text not in out:
                raise Ev3DriveError(f"reference @{{{sp.text}}} names no figure, table or equation")
    return out


def roman(n: int) -> str:
    """Return ``n`` (1..3999) in Roman numerals: the section numbers of the template."""
    if not 1 <= n <= 3999:
        raise Ev3DriveError(f"roman numeral for {n}: must be in 1..3999")
    out = []
    for value, sym in ((1000, "M"), (900, "CM"), (500, "D"), (400, "CD"), (100, "C"), (90, "XC"),
                       (50, "L"), (40, "XL"), (10, "X"), (9, "IX"), (5, "V"), (4, "IV"), (1, "I")):
        while n >= value:
            out.append(sym)
            n -= value
    return "".join(out)


def _number(x: float, digits: int) -> str:
    if x == 0:
        return "0"
    mant_s, exp_s = f"{x:.{digits - 1}e}".split("e")  # rounds to `digits` significant digits
    exp = int(exp_s)
    if -3 <= exp < 5:
        decimals = max(digits - 1 - exp, 0)
        return f"{float(mant_s) * 10.0**exp:.{decimals}f}"
    return f"${mant_s} \\times 10^{{{exp}}}$"


def fmt(x: float | None, unit: str = "", digits: int = 3) -> str:
    """Format a result for the report's text, with ``digits`` significant digits.

    Parameters
    ----------
    x : float or None
        The value. ``None`` and NaN give ``"n/a"``; infinities give ``$\\infty$``.
    unit : str
        Appended after a no-break space (``"s"``, ``"deg"``, ``"%"``); may hold inline markup.
    digits : int
        Significant digits (>= 1).

    Returns
    -------
    str
        Inline markup: plain decimals for ``1e-3 <= |x| < 1e5``, else ``$m \\times 10^{e}$``.
    """
    if digits < 1:
        raise Ev3DriveError(f"fmt digits = {digits!r}: must be >= 1")
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    v = float(x)
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        num = "$\\infty$" if v > 0 else "$-\\infty$"
    else:
        num = _number(v, digits)
    return f"{num}\u00a0{unit}" if unit else num


def fmt_range(lo: float, hi: float, unit: str = "", digits: int = 3) -> str:
    """Format an interval ``[lo, hi]`` with one unit: ``"[0.10, 0.25] s"``."""
    body = f"[{fmt(lo, digits=digits)}, {fmt(hi, digits=digits)}]"
    return f"{body}\u00a0{unit}" if unit else body


def fmt_pct(fraction: float | None, digits: int = 3) -> str:
    """Format a fraction (``0.05``) as a percentage (``"5 %"``)."""
    if fraction is None:
        return "n/a"
    return fmt(100.0 * float(fraction), "%", digits)


def _as_seq(x: Sequence[str] | str) -> tuple[str, ...]:
    return (x,) if isinstance(x, str) else tuple(x)
