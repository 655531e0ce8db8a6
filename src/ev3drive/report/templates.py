"""The report's prose as Jinja2 templates the student owns, one per section (I-V).

The reference text ships with the package (``ev3drive/report/reference/*.md.j2``); the first
build of a lab's report copies it into the lab (:data:`TEMPLATE_DIR`), and every later build
renders the lab's copies, so the student's edits survive every rebuild and every rerun of the
lab (nothing ever overwrites a template; :func:`reset_templates` restores one on request).

A template is Markdown-like text:

* ``# Title`` on the first line: the section's title;
* paragraphs separated by blank lines, their lines joined; ``- item`` lines make a bullet list;
* the report's inline markup (``*emphasis*``, ``$math$``, ``@{fig:fit}``);
* ``{{ design.interval.kc_min }}``: a number of the results, by name (every table of
  ``results.json`` by its key; a key with ``-`` also as ``_``: ``validation.closed_loop``);
  formatted by a filter that carries its unit and rounding (``{{ lab.ts_s | ms }}``,
  ``{{ lab.vm_pct | pct(2) }}``, see :data:`UNIT_FILTERS`); every number printed is recorded
  with its key (``Document.sources``);
* ``{{ figure("fit") }}``, ``{{ table("ident") }}``, ``{{ equation("step") }}`` on a line of
  their own place the tool's blocks (the caption of a ``{% call figure("fit") %}...{% endcall %}``
  replaces the default one);
* ``{% call note() %}...{% endcall %}``: one of the tool's observations, offered to the student.
  In the reference report it reads as the text; in a student's report it is marked as
  ev3drive's note, to use, rewrite or delete.

The templates run in Jinja2's sandbox with :class:`jinja2.StrictUndefined`: they read the
results and the functions listed here, nothing else (no files, no imports, no attributes of
Python objects); a name that is not in the results is refused naming the template's file and
line.
"""

from __future__ import annotations

import math
import re
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from ev3drive.errors import Ev3DriveError
from ev3drive.report.document import escape_markup, fmt

__all__ = ["TEMPLATE_DIR", "SECTIONS", "UNIT_FILTERS", "TemplateError", "Num", "SectionText",
           "reference_text", "section_key", "load_templates", "ensure_templates",
           "reset_templates", "render_template", "parse_rendered", "BRICK_PART", "brick_part",
           "places_brick_run"]

#: Where a lab keeps its report templates (relative to the lab's folder).
TEMPLATE_DIR = "report/templates"

#: The sections: key, file name, the names ``--reset`` accepts.
SECTIONS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("introduction", "1-introduction.md.j2", ("i", "1", "introduction", "intro")),
    ("modelling", "2-modelling.md.j2", ("ii", "2", "modelling", "modeling", "model")),
    ("design", "3-design.md.j2", ("iii", "3", "design", "control-design")),
    ("testing", "4-testing.md.j2", ("iv", "4", "testing", "implementation")),
    ("conclusions", "5-conclusions.md.j2", ("v", "5", "conclusions", "conclusion")),
)

#: ``filter name: (unit, scale)``: ``{{ x | ms }}`` is ``fmt(x * 1000, "ms")``; each takes the
#: significant digits as an optional argument (``{{ x | pct(2) }}``; default 3).
UNIT_FILTERS: dict[str, tuple[str, float]] = {
    "s": ("s", 1.0), "ms": ("ms", 1e3), "deg": ("deg", 1.0), "deg_s": ("deg/s", 1.0),
    "pct": ("%", 1.0), "percent": ("%", 100.0), "hz": ("Hz", 1.0), "rad_s": ("rad/s", 1.0),
    "db": ("dB", 1.0), "volt": ("V", 1.0), "kg": ("kg", 1.0), "kc": ("%/deg", 1.0),
    "km": ("deg/(s %)", 1.0), "plain": ("", 1.0),
}

_MARK = "\x00"
_NOTE = "\x01"  # starts the text of a note (replaced by its mark when parsed)
_NOTE_MARK = "*ev3drive's note:* "


class TemplateError(Ev3DriveError):
    """A report template that cannot be rendered: the message names the file and line."""


def section_key(name: str) -> str:
    """The section key of a name ``--reset`` was given (``V``, ``5``, ``conclusions``).

    Raises
    ------
    Ev3DriveError
        On a name that is no section.
    """
    low = name.strip().lower()
    for key, _file, names in SECTIONS:
        if low in names or low == key:
            return key
    raise Ev3DriveError(f"--reset {name}: no such section (give I-V, 1-5 or one of "
                        f"{', '.join(k for k, _, _ in SECTIONS)}, or all)")


def _file_of(key: str) -> str:
    return next(f for k, f, _ in SECTIONS if k == key)


#: The lab's run on the brick as a part of section IV that the package keeps (not copied into
#: the lab): a section IV that does not place the run itself gets it at its end, so that a
#: student's own section IV, written before the run, still carries it.
BRICK_PART = "brick-run.md.j2"


def brick_part() -> SectionText:
    """The brick run's part of section IV (:data:`BRICK_PART`), as a template to render."""
    text = (resources.files("ev3drive.report") / "reference" / BRICK_PART).read_text(
        encoding="utf-8")
    return SectionText("brick", text, f"<reference {BRICK_PART}>", False)


def places_brick_run(text: str) -> bool:
    """Whether a section's template places the run on the brick itself
    (``brick_paragraph()`` or ``figure("brick")``)."""
    return re.search(r"brick_paragraph\s*\(|figure\s*\(\s*['\"]brick['\"]",
                     text) is not None


def reference_text(key: str) -> str:
    """The reference text of section ``key`` (the package's template)."""
    return (resources.files("ev3drive.report") / "reference" / _file_of(key)).read_text(
        encoding="utf-8")


@dataclass(frozen=True)
class SectionText:
    """One section's template.

    Attributes
    ----------
    key : str
        The section (:data:`SECTIONS`).
    text : str
        The template's text.
    name : str
        Its file as messages show it (``lab/report/templates/5-conclusions.md.j2``).
    edited : bool
        True when the text differs from the reference.
    """

    key: str
    text: str
    name: str
    edited: bool


def load_templates(folder: str | Path | None) -> tuple[SectionText, ...]:
    """The five sections' templates: the files in ``folder`` where they exist, else the
    reference text (``folder`` None: the reference text throughout)."""
    out = []
    for key, file, _ in SECTIONS:
        ref = reference_text(key)
        p = Path(folder) / file if folder is not None else None
        if p is not None and p.is_file():
            try:
                text = p.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise TemplateError(f"{p}: cannot be read ({exc})") from None
            out.append(SectionText(key, text, str(p), text != ref))
        else:
            out.append(SectionText(key, ref, f"<reference {file}>", False))
    return tuple(out)


def ensure_templates(lab: str | Path) -> list[Path]:
    """Write the reference templates the lab does not have yet; never touch one it has.

    Returns
    -------
    list of Path
        The files written (empty when the lab had them all).
    """
    folder = Path(lab) / TEMPLATE_DIR
    written = []
    for key, file, _ in SECTIONS:
        p = folder / file
        if not p.exists():
            folder.mkdir(parents=True, exist_ok=True)
            p.write_text(reference_text(key), encoding="utf-8")
            written.append(p)
    return written


def reset_templates(lab: str | Path, names: list[str]) -> list[Path]:
    """Restore the reference text of the sections ``names`` (``all``: every one)."""
    keys = ([k for k, _, _ in SECTIONS] if any(n.strip().lower() == "all" for n in names)
            else list(dict.fromkeys(section_key(n) for n in names)))
    folder = Path(lab) / TEMPLATE_DIR
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for key in keys:
        p = folder / _file_of(key)
        p.write_text(reference_text(key), encoding="utf-8")
        out.append(p)
    return out


# --------------------------------------------------------------------------------------------
# The values a template reads
# --------------------------------------------------------------------------------------------

class Num:
    """A number of the results with its key, printed with :func:`~ev3drive.report.document.fmt`.

    Printing it (``{{ x }}``) records ``(key, text)`` with the report's sources. Filters set
    the unit, scale and digits; arithmetic gives a derived number whose key says how it was
    made (``design/interval/kc_max / design/interval/kc_min``).
    """

    __slots__ = ("_v", "_path", "_rec", "_unit", "_scale", "_digits", "_count")

    def __init__(self, value: float | None, path: str, rec: Callable[[str, str], None],
                 unit: str = "", scale: float = 1.0, digits: int = 3,
                 count: bool = False) -> None:
        self._v, self._path, self._rec = value, path, rec
        self._unit, self._scale, self._digits, self._count = unit, scale, digits, count

    def _with(self, **kw: Any) -> Num:
        d = {"unit": self._unit, "scale": self._scale, "digits": self._digits,
             "count": self._count, **kw}
        return Num(self._v, self._path, self._rec, **d)

    def _text(self) -> str:
        if self._count:
            return "n/a" if self._v is None else str(int(self._v))
        v = None if self._v is None else float(self._v) * self._scale
        return fmt(v, self._unit, self._digits)

    def __str__(self) -> str:
        text = self._text()
        self._rec(self._path, text)
        return text

    def __float__(self) -> float:
        return math.nan if self._v is None else float(self._v)

    def __int__(self) -> int:
        return int(float(self))

    def __bool__(self) -> bool:
        return bool(self._v)

    def _other(self, o: Any) -> tuple[float, str]:
        if isinstance(o, Num):
            return float(o), o._path
        if isinstance(o, int | float) and not isinstance(o, bool):
            return float(o), repr(o)
        raise TypeError(f"cannot combine a number with {type(o).__name__}")

    def _op(self, o: Any, sym: str, f: Callable[[float, float], float], rev: bool = False
            ) -> Num:
        b, bp = self._other(o)
        a = float(self)
        value = f(b, a) if rev else f(a, b)
        label = f"{bp} {sym} {self._path}" if rev else f"{self._path} {sym} {bp}"
        return Num(value, label, self._rec, digits=self._digits)

    def __add__(self, o: Any) -> Num:
        return self._op(o, "+", lambda a, b: a + b)

    def __radd__(self, o: Any) -> Num:
        return self._op(o, "+", lambda a, b: a + b, rev=True)

    def __sub__(self, o: Any) -> Num:
        return self._op(o, "-", lambda a, b: a - b)

    def __rsub__(self, o: Any) -> Num:
        return self._op(o, "-", lambda a, b: a - b, rev=True)

    def __mul__(self, o: Any) -> Num:
        return self._op(o, "*", lambda a, b: a * b)

    def __rmul__(self, o: Any) -> Num:
        return self._op(o, "*", lambda a, b: a * b, rev=True)

    def __truediv__(self, o: Any) -> Num:
        return self._op(o, "/", lambda a, b: a / b if b else math.nan)

    def __rtruediv__(self, o: Any) -> Num:
        return self._op(o, "/", lambda a, b: a / b if b else math.nan, rev=True)

    def __neg__(self) -> Num:
        return Num(-float(self), f"-{self._path}", self._rec, digits=self._digits)

    def __abs__(self) -> Num:
        return Num(abs(float(self)), f"|{self._path}|", self._rec, digits=self._digits)

    def _cmp(self, o: Any) -> tuple[float, float]:
        return float(self), self._other(o)[0]

    def __lt__(self, o: Any) -> bool:
        a, b = self._cmp(o)
        return a < b

    def __le__(self, o: Any) -> bool:
        a, b = self._cmp(o)
        return a <= b

    def __gt__(self, o: Any) -> bool:
        a, b = self._cmp(o)
        return a > b

    def __ge__(self, o: Any) -> bool:
        a, b = self._cmp(o)
        return a >= b

    def __eq__(self, o: object) -> bool:
        if o is None:
            return self._v is None
        try:
            a, b = self._cmp(o)
        except TypeError:
            return False
        return a == b

    def __hash__(self) -> int:
        return hash(self._v)


class Text(str):
    """A string of the results; printed escaped (literal), recorded with its key."""

    _path: str
    _rec: Callable[[str, str], None]

    def __new__(cls, value: str, path: str, rec: Callable[[str, str], None]) -> Text:
        obj = super().__new__(cls, value)
        obj._path, obj._rec = path, rec
        return obj


class Raw(str):
    """Text the tool already formatted and sourced (inline markup, printed as is)."""


class Node:
    """A table or list of the results, read by key (``node.key``, ``node["key"]``) or index.

    It has no public attributes, so the sandbox lets a template read its entries and nothing
    of the Python object.
    """

    __slots__ = ("_d", "_path", "_rec", "_undef")

    def __init__(self, data: Any, path: str, rec: Callable[[str, str], None],
                 undef: Callable[[str], Any]) -> None:
        self._d, self._path, self._rec, self._undef = data, path, rec, undef

    def __getitem__(self, key: Any) -> Any:
        d = self._d
        if isinstance(d, dict):
            k = key if key in d else (key.replace("_", "-") if isinstance(key, str) else key)
            if k not in d:
                return self._undef(f"the results have no {self._join(key)}")
            return wrap(d[k], self._join(k), self._rec, self._undef)
        if isinstance(d, list) and isinstance(key, int) and not isinstance(key, bool):
            if not -len(d) <= key < len(d):
                return self._undef(f"the results' {self._path or 'table'} has no entry {key} "
                                   f"(it has {len(d)})")
            return wrap(d[key], self._join(key), self._rec, self._undef)
        return self._undef(f"the results have no {self._join(key)}")

    def _join(self, key: Any) -> str:
        return f"{self._path}/{key}" if self._path else str(key)

    def __iter__(self) -> Iterator[Any]:
        d = self._d
        if isinstance(d, dict):
            return iter(list(d))
        return (wrap(v, self._join(i), self._rec, self._undef) for i, v in enumerate(d))

    def __len__(self) -> int:
        return len(self._d)

    def __contains__(self, key: object) -> bool:
        return key in self._d

    def __bool__(self) -> bool:
        return bool(self._d)

    def __str__(self) -> str:
        raise TypeError(f"{self._path} is a table of results, not a value: name one of its "
                        f"entries ({', '.join(map(str, list(self._d)[:6]))}...)"
                        if isinstance(self._d, dict) else
                        f"{self._path} is a list of results, not a value: give an index")


def wrap(v: Any, path: str, rec: Callable[[str, str], None],
         undef: Callable[[str], Any]) -> Any:
    """The template's view of a result value."""
    if isinstance(v, bool):
        return v
    if isinstance(v, int):
        return Num(v, path, rec, count=True)  # a count (robots, samples): a whole number
    if v is None or isinstance(v, float):
        return Num(v, path, rec)
    if isinstance(v, str):
        return Text(v, path, rec)
    if isinstance(v, dict | list):
        return Node(v, path, rec, undef)
    return v


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------

def _environment() -> Any:
    from jinja2 import StrictUndefined
    from jinja2.sandbox import SandboxedEnvironment

    def finalize(v: Any) -> Any:
        if isinstance(v, Num):
            return str(v)
        if isinstance(v, Raw):
            return v
        if isinstance(v, Text):
            v._rec(v._path, str(v))
            return escape_markup(str(v))
        if isinstance(v, Node):
            return str(v)  # raises, naming the table
        return v

    env = SandboxedEnvironment(undefined=StrictUndefined, autoescape=False, finalize=finalize,
                               trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True,
                               auto_reload=False)
    env.globals.clear()  # no range(), dict(), lipsum, cycler, joiner, namespace

    def unit_filter(unit: str, scale: float) -> Callable[..., Num]:
        def f(x: Any, digits: int = 3) -> Num:
            return _num(x)._with(unit=unit, scale=scale, digits=int(digits), count=False)
        return f

    for name, (unit, scale) in UNIT_FILTERS.items():
        env.filters[name] = unit_filter(unit, scale)
    env.filters["digits"] = lambda x, n: _num(x)._with(digits=int(n))
    env.filters["unit"] = lambda x, u: _num(x)._with(unit=str(u))
    env.filters["count"] = lambda x: _num(x)._with(count=True)
    return env


def _num(x: Any) -> Num:
    from jinja2 import Undefined

    if isinstance(x, Num):
        return x
    if isinstance(x, Undefined):
        x._fail_with_undefined_error()  # raises, with the name the template asked for
    raise TypeError(f"a unit filter needs a number of the results, got "
                    f"{'a table' if isinstance(x, Node) else type(x).__name__}")


def _template_line(exc: BaseException, name: str) -> int | None:
    lineno = getattr(exc, "lineno", None)
    if lineno and getattr(exc, "filename", None) in (name, None):
        return int(lineno)
    lines = [f.lineno for f in traceback.extract_tb(exc.__traceback__) if f.filename == name]
    return lines[-1] if lines else None


def render_template(tpl: SectionText, context: dict[str, Any],
                    functions: dict[str, Callable[..., Any]]) -> str:
    """Render one section's template to marked-up text (blocks as markers).

    Raises
    ------
    TemplateError
        Naming the file and line: bad syntax, a name that is not in the results, a value
        used in a way the sandbox refuses.
    """
    from jinja2 import TemplateError as JinjaError
    from jinja2 import TemplateSyntaxError

    env = _environment()
    try:
        # compiled under the file's name, so a traceback's frames carry its name and line
        code = env.compile(tpl.text, name=tpl.key, filename=tpl.name)
    except TemplateSyntaxError as exc:
        raise TemplateError(f"{tpl.name}:{exc.lineno}: {exc.message}") from None
    template = env.template_class.from_code(env, code, env.make_globals(None))
    try:
        return template.render({**context, **functions})
    except (JinjaError, TypeError, ValueError, KeyError, IndexError, ZeroDivisionError,
            Ev3DriveError) as exc:
        line = _template_line(exc, tpl.name)
        where = f"{tpl.name}:{line}" if line else tpl.name
        msg = getattr(exc, "message", None) or str(exc)
        raise TemplateError(f"{where}: {msg}") from None


_BULLET = re.compile(r"^\s*[-*] (?=\S)")


def parse_rendered(text: str, blocks: list[Any], name: str, *, reference: bool
                   ) -> tuple[str, list[Any]]:
    """The section title and blocks of a rendered template.

    ``blocks`` are the tool's blocks the markers ``\\x00N\\x00`` stand for; a note's start
    (``\\x01``) becomes ``*ev3drive's note:*`` unless ``reference``.
    """
    from ev3drive.report.document import BulletList, Paragraph

    title = ""
    out: list[Any] = []
    para: list[str] = []
    items: list[str] = []

    def note_mark(s: str) -> str:
        return s.replace(_NOTE, "" if reference else _NOTE_MARK)

    def flush() -> None:
        if para:
            out.append(Paragraph(note_mark(" ".join(para))))
            para.clear()
        if items:
            out.append(BulletList(tuple(note_mark(it) for it in items)))
            items.clear()

    marker = re.compile(f"{_MARK}(\\d+){_MARK}")
    for raw in text.splitlines():
        line = raw.strip()
        if not title and line.startswith("# "):
            title = line[2:].strip()
            continue
        m = marker.fullmatch(line)
        if m:
            flush()
            out.append(blocks[int(m.group(1))])
            continue
        if marker.search(line):
            raise TemplateError(f"{name}: a figure, table or equation must stand on a line of "
                                f"its own (near {marker.sub('...', line)[:60]!r})")
        if not line:
            flush()
            continue
        bare = line.replace(_NOTE, "")
        if _BULLET.match(bare):
            if para:
                flush()
            lead = line[: len(line) - len(line.lstrip(_NOTE))]
            items.append(lead + _BULLET.sub("", bare, count=1))
        elif items:
            items[-1] += " " + line
        else:
            para.append(line)
    flush()
    if not title:
        raise TemplateError(f"{name}: the first line must be the section's title (# Title)")
    return title, out
