"""Offline formula rendering with matplotlib's mathtext (no TeX installation, no network).

:func:`sanitize_latex` turns what sympy's ``latex()`` and hand-written LaTeX emit into the subset
mathtext parses (``\\tfrac`` -> ``\\frac``, ``\\operatorname{x}`` -> ``\\mathrm{x}``, ``\\le`` ->
``\\leq``...; ``\\dfrac`` is native since matplotlib 2.1) and refuses
what it cannot draw (matrices, ``cases``) with an :class:`MathError` naming the construct.
:func:`render_math` draws one formula as SVG (for the HTML page) or PNG (for the PDF), cached by
content hash; :func:`layout_equation` breaks a long displayed formula into lines at top-level
``+``, ``-`` and relations so it fits the text width.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import matplotlib
from matplotlib.figure import Figure as MplFigure
from matplotlib.font_manager import FontProperties
from matplotlib.mathtext import MathTextParser

from ev3drive._cachedir import default_cache_base
from ev3drive.errors import Ev3DriveError

__all__ = [
    "MathError",
    "MathImage",
    "MATH_FONTSET",
    "sanitize_latex",
    "split_display_lines",
    "display_style",
    "measure_math",
    "render_math",
    "layout_equation",
    "default_cache_dir",
]

#: mathtext font set: STIX, a Times design, to match the report's body font.
MATH_FONTSET = "stix"
_PAD_PT = 0.6  # blank margin around each formula, so anti-aliased edges are not clipped


class MathError(Ev3DriveError):
    """A formula mathtext cannot draw (unsupported construct or LaTeX syntax error)."""


# Replacements applied in order; each pattern is a regex over the LaTeX source.
_REWRITES: tuple[tuple[str, str], ...] = (
    (r"\\tfrac(?![a-zA-Z])", r"\\frac"),
    (r"\\cfrac(?![a-zA-Z])", r"\\dfrac"),
    (r"\\bmod(?![a-zA-Z])", r"\\;\\mathrm{mod}\\;"),
    (r"\\pmod\s*\{([^{}]*)\}", r"\\;(\\mathrm{mod}\\;\1)"),
    (r"\\operatorname\*?\s*\{([^{}]*)\}", r"\\mathrm{\1}"),
    (r"\\(?:textrm|textup|textnormal)\s*\{", r"\\mathrm{"),
    (r"\\textit\s*\{", r"\\mathit{"),
    (r"\\(?:textbf|boldsymbol|bm)\s*\{", r"\\mathbf{"),
    (r"\\(?:displaystyle|textstyle|scriptstyle|scriptscriptstyle|limits|nolimits)(?![a-zA-Z])",
     ""),
    (r"\\(?:label|tag)\s*\{[^{}]*\}", ""),
    (r"\\(?:nonumber|notag)(?![a-zA-Z])", ""),
    (r"\\(?:big|Big|bigg|Bigg)[lrm]?(?![a-zA-Z])", ""),
    (r"\\le(?![a-zA-Z])", r"\\leq"),
    (r"\\ge(?![a-zA-Z])", r"\\geq"),
    (r"\\ne(?![a-zA-Z])", r"\\neq"),
    (r"\\[lr]vert(?![a-zA-Z])", "|"),
    (r"\\[lr]Vert(?![a-zA-Z])", r"\\Vert"),
    (r"\\cdotp(?![a-zA-Z])", r"\\cdot"),
    (r"\\dots[bcmio]?(?![a-zA-Z])", r"\\ldots"),
    (r"\\mathop\s*\{([^{}]*)\}", r"\\mathrm{\1}"),
    (r"\\mathrm\s*\{\s*\}", ""),
    # mathtext leaves a wide gap after a subscript on a grown delimiter (the evaluation bar
    # ``\left. ... \right|_{x=a}``); hung on an empty group the subscript sits as in LaTeX
    (r"(\\right\s*(?:\\[a-zA-Z]+|\\.|[^\s\\]))\s*(?=_)", r"\1{}"),
)
_LINE_ENVS = ("aligned", "align", "align*", "gathered", "gather", "gather*", "split",
              "equation", "equation*", "multline", "multline*")
_ENV_RE = re.compile(r"\\(begin|end)\s*\{([^{}]*)\}")


def sanitize_latex(latex: str) -> str:
    """Rewrite LaTeX into the subset mathtext parses.

    Parameters
    ----------
    latex : str
        A formula without surrounding ``$``, e.g. the output of ``sympy.latex``.

    Returns
    -------
    str
        The rewritten formula. Line-building environments (``aligned``, ``gathered``, ...) and
        their ``&`` are removed; their ``\\\\`` line breaks are kept for
        :func:`split_display_lines`.

    Raises
    ------
    MathError
        For a matrix, ``cases``, ``array`` or other environment mathtext cannot draw.
    """
    if not isinstance(latex, str):
        raise MathError(f"formula must be a string, got {type(latex).__name__}")
    out = latex.strip()
    if len(out) >= 2 and out[0] == "$" and out[-1] == "$":
        out = out.strip("$").strip()
    for m in _ENV_RE.finditer(out):
        if m.group(2).strip() not in _LINE_ENVS:
            raise MathError(
                f"mathtext cannot draw the LaTeX environment {{{m.group(2)}}} in {latex!r}; "
                "write the rows as separate equations"
            )
    out = _ENV_RE.sub("", out)
    out = re.sub(r"(?<!\\)&", " ", out)
    for pat, rep in _REWRITES:
        out = re.sub(pat, rep, out)
    return out.strip()


def display_style(latex: str) -> str:
    """Return ``latex`` with its outermost ``\\frac`` drawn display-style (``\\dfrac``).

    As in LaTeX display math, a fraction outside every ``{...}`` group is set in display style;
    fractions inside numerators, exponents and subscripts stay in text style.
    """
    out, last, braces = [], 0, 0
    for m in re.finditer(r"\\[a-zA-Z]+|\\.|[{}]", latex):
        tok = m.group(0)
        if tok == "{":
            braces += 1
        elif tok == "}":
            braces -= 1
        elif tok == "\\frac" and braces == 0:
            out.append(latex[last : m.start()])
            out.append("\\dfrac")
            last = m.end()
    out.append(latex[last:])
    return "".join(out)


def _scan(latex: str) -> list[tuple[int, str, int]]:
    """Return ``(index, token, depth)`` for every token; depth counts braces and left/right."""
    toks: list[tuple[int, str, int]] = []
    depth = 0
    for m in re.finditer(r"\\[a-zA-Z]+|\\.|.", latex, flags=re.S):
        tok = m.group(0)
        if tok == "{" or tok == "\\left":
            toks.append((m.start(), tok, depth))
            depth += 1
        elif tok == "}" or tok == "\\right":
            depth -= 1
            toks.append((m.start(), tok, depth))
        else:
            toks.append((m.start(), tok, depth))
    if depth != 0:
        raise MathError(f"unbalanced braces or \\left/\\right in {latex!r}")
    return toks


def split_display_lines(latex: str) -> list[str]:
    """Split a sanitised formula at its top-level ``\\\\`` (forced line breaks)."""
    cuts = [i for i, tok, d in _scan(latex) if tok == "\\\\" and d == 0]
    parts, start = [], 0
    for c in cuts:
        parts.append(latex[start:c])
        start = c + 2
    parts.append(latex[start:])
    return [p.strip() for p in parts if p.strip()]


_RELATIONS = {"=", "<", ">", "\\approx", "\\leq", "\\geq", "\\neq", "\\equiv", "\\sim",
              "\\propto", "\\to", "\\rightarrow", "\\Rightarrow", "\\quad", "\\qquad"}
_NO_BREAK_AFTER = set("=+-(,[{^_<>") | _RELATIONS | {"\\left", "\\cdot", "\\times", "\\pm"}


def _break_points(latex: str) -> list[int]:
    points = []
    prev: str | None = None
    for i, tok, d in _scan(latex):
        if tok.isspace():
            continue
        if d == 0 and prev is not None and prev not in _NO_BREAK_AFTER and (
            tok in ("+", "-", "\\pm") or tok in _RELATIONS
        ):
            points.append(i)
        prev = tok
    return points


def _prop(fontsize: float) -> FontProperties:
    return FontProperties(family="STIXGeneral", size=fontsize, math_fontfamily=MATH_FONTSET)


def _key_digest(*parts: str) -> str:
    return hashlib.sha256("\0".join((*parts, MATH_FONTSET, matplotlib.__version__))
                          .encode()).hexdigest()[:24]


@functools.lru_cache(maxsize=4096)
def _measure(latex: str, fontsize: float) -> tuple[float, float, float]:
    # Parsing is most of a formula's cost (pyparsing), and a report measures the same
    # formulas on every run: the sizes are kept on disk beside the images, keyed like them.
    path = default_cache_dir() / f"{_key_digest(latex, f'{fontsize:.4f}', 'size')}.json"
    try:
        w, h, d = json.loads(path.read_text())
        return float(w), float(h), float(d)
    except (OSError, ValueError, TypeError):
        pass  # not cached yet, or unreadable: measure again
    try:
        parsed = MathTextParser("path").parse(f"${latex}$", dpi=72, prop=_prop(fontsize))
    except ValueError as exc:
        msg = " ".join(str(exc).split())
        raise MathError(f"mathtext cannot parse {latex!r}: {msg}") from None
    size = float(parsed.width), float(parsed.height), float(parsed.depth)
    _write_atomic(path, json.dumps(size).encode())
    return size


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a private temporary file; a cache that cannot be
    written is not an error (the value is recomputed next time)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{threading.get_ident()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)


def measure_math(latex: str, fontsize: float = 11.0) -> tuple[float, float, float]:
    """Return ``(width, height, depth)`` in points of a formula drawn at ``fontsize``.

    ``height`` is the whole height and ``depth`` the part below the baseline, both including
    a small blank margin.

    Raises
    ------
    MathError
        If mathtext cannot parse the (sanitised) formula.
    """
    w, h, d = _measure(sanitize_latex(latex), float(fontsize))
    return w + 2 * _PAD_PT, h + 2 * _PAD_PT, d + _PAD_PT


@dataclass(frozen=True)
class MathImage:
    """One rendered formula.

    Attributes
    ----------
    latex : str
        The sanitised formula that was drawn.
    fmt : {"svg", "png"}
        File format.
    path : Path
        The cached file.
    width_pt, height_pt, depth_pt : float
        Size in points at the requested font size; ``depth_pt`` is below the baseline.
    """

    latex: str
    fmt: str
    path: Path
    width_pt: float
    height_pt: float
    depth_pt: float

    def read(self) -> bytes:
        """Return the file's bytes."""
        return self.path.read_bytes()


def default_cache_dir() -> Path:
    """Return the formula cache folder used when none is given.

    ``$EV3DRIVE_CACHE_DIR/math`` when that variable is set, else ``math`` in the environment's
    cache folder (:func:`ev3drive._cachedir.default_cache_base`: a virtual environment's
    ``var/cache/ev3drive``, else ``~/.cache/ev3drive``). Entries are keyed by formula, size,
    font set and matplotlib version, so a stale entry is never used.
    """
    env = os.environ.get("EV3DRIVE_CACHE_DIR")
    return (Path(env) if env else default_cache_base()) / "math"


def render_math(
    latex: str,
    fmt: Literal["svg", "png"] = "svg",
    *,
    fontsize: float = 11.0,
    dpi: int = 300,
    cache_dir: str | Path | None = None,
) -> MathImage:
    """Draw one formula to a file, offline, reusing a cached file for the same content.

    Parameters
    ----------
    latex : str
        The formula without ``$`` (sanitised here with :func:`sanitize_latex`).
    fmt : {"svg", "png"}
        SVG (glyphs as paths: no font needed to view it) or PNG at ``dpi``.
    fontsize : float
        Font size in points.
    dpi : int
        PNG resolution (ignored for SVG).
    cache_dir : str or Path, optional
        Folder of the cache; :func:`default_cache_dir` if omitted.

    Returns
    -------
    MathImage
        The file and its size in points.

    Raises
    ------
    MathError
        If the formula cannot be drawn.
    """
    if fmt not in ("svg", "png"):
        raise MathError(f"formula format {fmt!r}: must be 'svg' or 'png'")
    tex = sanitize_latex(latex)
    if not tex:
        raise MathError(f"empty formula {latex!r}")
    if "\\\\" in tex and split_display_lines(tex) != [tex]:
        raise MathError(f"line break '\\\\' in a one-line formula {latex!r}")
    w, h, d = measure_math(tex, fontsize)
    digest = _key_digest(tex, f"{fontsize:.4f}", fmt, str(dpi if fmt == "png" else 0))
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = folder / f"{digest}.{fmt}"
    if not path.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        _draw(tex, fmt, fontsize, dpi, (w, h, d), path)
    return MathImage(tex, fmt, path, w, h, d)


def _draw(tex: str, fmt: str, fontsize: float, dpi: int, size: tuple[float, float, float],
          path: Path) -> None:
    w, h, d = size
    fig = MplFigure(figsize=(w / 72.0, h / 72.0))
    fig.patch.set_alpha(0.0)
    fig.text(_PAD_PT / w, d / h, f"${tex}$", fontproperties=_prop(fontsize), color="black")
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{threading.get_ident()}.tmp")
    rc = {"svg.fonttype": "path", "svg.hashsalt": "ev3drive-math", "text.usetex": False}
    meta = {"Date": None, "Creator": None} if fmt == "svg" else {"Software": None}
    try:
        with matplotlib.rc_context(rc):
            fig.savefig(tmp, format=fmt, dpi=dpi if fmt == "png" else 72, metadata=meta,
                        transparent=True)
        os.replace(tmp, path)
    except ValueError as exc:
        msg = " ".join(str(exc).split())
        raise MathError(f"mathtext cannot draw {tex!r}: {msg}") from None
    finally:
        tmp.unlink(missing_ok=True)


def layout_equation(latex: str, max_width_pt: float, fontsize: float = 11.0,
                    indent_pt: float = 22.0) -> list[str]:
    """Break a displayed formula into lines that fit ``max_width_pt``.

    Outermost fractions are set display-style (:func:`display_style`). Breaks are taken before
    top-level ``+``, ``-``, ``\\pm`` and relations (``=``, ``\\approx``, ``\\quad``...),
    greedily; ``\\\\`` forces a break. Continuation lines are
    meant to be drawn ``indent_pt`` to the right of the first. A single unbreakable piece wider
    than the space stays one line: the renderer scales it down.

    Parameters
    ----------
    latex : str
        The formula (sanitised here).
    max_width_pt : float
        Available width in points.
    fontsize : float
        Font size in points.
    indent_pt : float
        Indent of continuation lines, counted against the width.

    Returns
    -------
    list of str
        One sanitised formula per line (a continuation starts with its operator).
    """
    lines: list[str] = []
    for forced in split_display_lines(display_style(sanitize_latex(latex))):
        cuts = _break_points(forced)
        pieces = [forced[a:b].strip() for a, b in zip([0, *cuts], [*cuts, len(forced)],
                                                      strict=True)]
        pieces = [p for p in pieces if p]
        current = pieces[0]
        for piece in pieces[1:]:
            trial = f"{current} {piece}"
            room = max_width_pt - (indent_pt if lines else 0.0)
            if measure_math(trial, fontsize)[0] <= room:
                current = trial
            else:
                lines.append(current)
                current = piece
        lines.append(current)
    for ln in lines:
        measure_math(ln, fontsize)  # every line must parse on its own
    return lines
