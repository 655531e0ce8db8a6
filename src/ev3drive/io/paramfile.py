"""Parameter files: TOML, the JSON sidecar of a run, and the lab's ``Robot_model_param.m``.

TOML and JSON hold the sections of :meth:`ev3drive.sim.SimConfig.from_dict` (``sim``, ``lab``,
``robot``, ``signals``, ``controllers``); anything not given keeps its default::

    [sim]
    mode = "closed-loop"
    disturbance = true
    [lab]
    Kc = 3.5          # the lab's names or the field names (kc)
    [robot.battery]
    open_circuit_v = 7.0

The MATLAB script is read, never executed (:mod:`ev3drive.io.matlab`): the lab's assignments
are evaluated, the rest is skipped with a note naming ``file:line``.

Every file goes through the one schema (:mod:`ev3drive.io.schema`), and a file that cannot be
used is refused with an :class:`~ev3drive.errors.Ev3DriveError` naming the file, the line where
it is known and the key as written, never with a traceback: a file larger than
:data:`MAX_FILE_BYTES`, one that is not UTF-8 text (binary data, UTF-16, Latin-1; a UTF-8
byte-order mark is accepted), one nested deeper than :data:`~ev3drive.io.schema.MAX_NESTING`
levels, malformed TOML or JSON, and every value the schema refuses.
"""

from __future__ import annotations

import json
import re
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.io.files import LIMITS_BYTES, read_user_bytes
from ev3drive.io.matlab import MatlabScript, read_matlab_script, safe_eval
from ev3drive.io.schema import MAX_NESTING, Origins, check_nesting, validate_sections
from ev3drive.model.params import LAB_ALIASES

__all__ = ["ParamFile", "MAX_FILE_BYTES", "load_param_file", "parse_param_text",
           "parse_matlab_script", "safe_eval"]

#: Largest parameter file read (a lab script or a sidecar is a few kB).
MAX_FILE_BYTES = LIMITS_BYTES["parameter file"]


@dataclass(frozen=True)
class ParamFile:
    """A parsed and validated parameter file.

    Attributes
    ----------
    path : Path
        The file.
    data : dict
        Sections for :meth:`ev3drive.sim.SimConfig.from_dict`, validated by
        :func:`ev3drive.io.schema.validate_sections` (``lab`` keyed by field names).
    notes : tuple of str
        What was skipped or recognised, ``file:line: ...`` (MATLAB scripts).
    origins : Origins
        Where each setting is in the file (``p.toml:4: lab.Km``), for later messages.
    """

    path: Path
    data: dict[str, Any]
    notes: tuple[str, ...] = ()
    origins: Origins = field(default_factory=Origins)


def parse_matlab_script(text: str, source: str = "Robot_model_param.m"
                        ) -> tuple[dict[str, float], list[str]]:
    """Read the lab's parameters from a MATLAB script (see :func:`~ev3drive.io.matlab.
    read_matlab_script`).

    Returns
    -------
    values : dict of str to float
        The lab's parameters found, by their lab names (``Km``, ``Ts``, ...).
    notes : list of str
        One line per statement skipped or recognised, ``source:LINE: ...``.

    Raises
    ------
    ParameterError
        For a lab parameter that is malformed or cannot be evaluated, naming ``source:LINE``.
    """
    script = read_matlab_script(text, source)
    return dict(script.values), list(script.notes)


# --------------------------------------------------------------------------------------------
# Reading bytes as text
# --------------------------------------------------------------------------------------------

def _read_bytes(p: Path) -> bytes:
    # the one reader of user files: regular files only (a FIFO or /dev/zero refused at once),
    # bounded by the parameter file's limit
    return read_user_bytes(p, option="--params", kind="parameter file")


def _decode(raw: bytes, where: str) -> str:
    """UTF-8 text (a byte-order mark dropped), or a refusal naming the encoding problem."""
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ParameterError("--params", where, "is UTF-16 text (it starts with a UTF-16 "
                             "byte-order mark); save it as UTF-8")
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ParameterError(
            "--params", where, f"is not UTF-8 text: byte 0x{raw[exc.start]:02X} at line {line}, "
            f"column {col} is not UTF-8 (binary data, or Latin-1/Windows-1252 text?); save it "
            "as UTF-8") from None
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise ParameterError("--params", where, f"contains NUL bytes (line {line}): binary data "
                             "or UTF-16/32 text, not a parameter file; save it as UTF-8 text")
    return text


def _max_depth(text: str, comment: str | None) -> tuple[int, int]:
    """Deepest ``[``/``{`` nesting outside strings (and comments) and the line it reaches."""
    depth = best = 0
    line = best_line = 1
    quote: str | None = None
    escape = in_comment = False
    for ch in text:
        if ch == "\n":
            line += 1
            in_comment, quote = False, None  # no string here spans lines (TOML basic, JSON)
            continue
        if in_comment:
            continue
        if quote:
            if escape:
                escape = False
            elif ch == "\\" and quote == '"':
                escape = True
            elif ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif comment and ch == comment:
            in_comment = True
        elif ch in "[{":
            depth += 1
            if depth > best:
                best, best_line = depth, line
        elif ch in "]}":
            depth -= 1
    return best, best_line


def _check_depth(text: str, where: str, comment: str | None) -> None:
    # before parsing: tomllib and json recurse once per level (5000 levels: RecursionError)
    depth, line = _max_depth(text, comment)
    if depth > MAX_NESTING:
        raise ParameterError(f"{where}:{line}", f"{depth} levels",
                             f"nested more than {MAX_NESTING} levels deep; a parameter file "
                             "is a few sections of settings")


# --------------------------------------------------------------------------------------------
# Where each key is
# --------------------------------------------------------------------------------------------

_TOML_KEY = r'(?:[A-Za-z0-9_-]+|"(?:[^"\\]|\\.)*"|\'[^\']*\')'
_TOML_DOTTED = rf"{_TOML_KEY}(?:\s*\.\s*{_TOML_KEY})*"
_TOML_AOT = re.compile(rf"^\s*\[\[\s*({_TOML_DOTTED})\s*\]\]")
_TOML_TABLE = re.compile(rf"^\s*\[\s*({_TOML_DOTTED})\s*\]")
_TOML_ASSIGN = re.compile(rf"^\s*({_TOML_DOTTED})\s*=")


def _toml_keys(dotted: str) -> tuple[str, ...]:
    keys = re.findall(_TOML_KEY, dotted)
    return tuple(k[1:-1] if k[:1] in "\"'" else k for k in keys)


def _toml_lines(text: str) -> dict[tuple[Any, ...], int]:
    """The line of each table and key of a TOML document, by its path (best effort: keys
    inside inline tables take the line of the table's key)."""
    lines: dict[tuple[Any, ...], int] = {}
    table: tuple[Any, ...] = ()
    counts: dict[tuple[Any, ...], int] = {}
    multiline = False
    for no, line in enumerate(text.splitlines(), 1):
        if line.count('"""') % 2 or line.count("'''") % 2:
            multiline = not multiline
            continue
        if multiline:
            continue
        m = _TOML_AOT.match(line)
        if m:
            path = _toml_keys(m.group(1))
            counts[path] = counts.get(path, -1) + 1
            table = (*path, counts[path])
            lines.setdefault(path, no)
            lines[table] = no
            continue
        m = _TOML_TABLE.match(line)
        if m:
            table = _toml_keys(m.group(1))
            lines.setdefault(table, no)
            continue
        m = _TOML_ASSIGN.match(line)
        if m:
            lines[(*table, *_toml_keys(m.group(1)))] = no
    return lines


def _walk(obj: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    yield path
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _walk(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _walk(v, (*path, i))


def _canonical(path: tuple[Any, ...]) -> str:
    """The schema's path of a written one: ``("lab", "Km")`` -> ``lab.km``."""
    parts = list(path)
    if len(parts) >= 2 and parts[0] == "lab" and isinstance(parts[1], str):
        parts[1] = LAB_ALIASES.get(parts[1], parts[1])
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _written(path: tuple[Any, ...]) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _file_origins(data: Any, source: str, lines: dict[tuple[Any, ...], int] | None) -> Origins:
    names: dict[str, str] = {}
    for path in _walk(data):
        if not path:
            continue
        line = None
        if lines is not None:
            p = path
            while p and p not in lines:
                p = p[:-1]
            line = lines.get(p)
        at = f"{source}:{line}" if line else source
        names[_canonical(path)] = f"{at}: {_written(path)}"
    return Origins(names)


# --------------------------------------------------------------------------------------------
# The readers
# --------------------------------------------------------------------------------------------

def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"key {k!r} given twice")
        out[k] = v
    return out


def _parse_toml(text: str, source: str) -> tuple[Any, Origins]:
    _check_depth(text, source, "#")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("--params", source, f"malformed TOML: {exc}") from None
    except RecursionError:  # the depth check above makes this unreachable in practice
        raise ParameterError("--params", source, "malformed TOML: nested too deeply") from None
    return data, _file_origins_checked(data, source, _toml_lines(text))


def _parse_json(text: str, source: str) -> tuple[Any, Origins]:
    _check_depth(text, source, None)
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as exc:
        raise ParameterError("--params", source, f"malformed JSON: {exc}") from None
    except RecursionError:
        raise ParameterError("--params", source, "malformed JSON: nested too deeply") from None
    except ValueError as exc:  # a duplicate key, or an integer of more than 4300 digits
        why = ("a number of more than 4300 digits" if "digits" in str(exc) else str(exc))
        raise ParameterError("--params", source, f"malformed JSON: {why}") from None
    if not isinstance(data, dict):
        raise ParameterError("--params", source, "JSON must hold an object of sections")
    return data, _file_origins_checked(data, source, None)


def _file_origins_checked(data: Any, source: str, lines: dict[tuple[Any, ...], int] | None
                          ) -> Origins:
    check_nesting(data, source)  # the walk below recurses: a deep document is refused first
    return _file_origins(data, source, lines)


def _parse_matlab(text: str, source: str) -> tuple[Any, Origins, MatlabScript]:
    script = read_matlab_script(text, source)
    names = {f"lab.{LAB_ALIASES[k]}": f"{source}:{script.lines[k]}: {k}" for k in script.values}
    hints = {f"lab.{LAB_ALIASES[k]}": h for k, h in script.hints.items()}
    return {"lab": dict(script.values)}, Origins(names, hints), script


def parse_param_text(text: str, name: str, *, allow_implausible: bool = False
                     ) -> tuple[dict[str, Any], tuple[str, ...], Origins]:
    """Parse and validate a parameter file's text; its kind is told by ``name``'s suffix.

    Parameters
    ----------
    text : str
        The file's text.
    name : str
        The file's name (``.toml``, ``.json`` or ``.m``), used in messages.
    allow_implausible : bool
        Accept values outside their plausible physical ranges.

    Returns
    -------
    data : dict
        Validated sections (:func:`ev3drive.io.schema.validate_sections`).
    notes : tuple of str
        Notes of a MATLAB script.
    origins : Origins
        Where each setting is in the file.

    Raises
    ------
    Ev3DriveError
        Unknown file type, malformed or too deeply nested text, or a value the schema refuses.
    """
    suffix = Path(name).suffix.lower()
    source = Path(name).name
    notes: tuple[str, ...] = ()
    if suffix == ".toml":
        data, origins = _parse_toml(text, source)
    elif suffix == ".json":
        data, origins = _parse_json(text, source)
    elif suffix == ".m":
        data, origins, script = _parse_matlab(text, source)
        notes = script.notes
    else:
        raise Ev3DriveError(f"--params = {name!r}: unknown file type {suffix!r} "
                            "(use .toml, .json or the lab's .m script)")
    clean = validate_sections(data, origins=origins, allow_implausible=allow_implausible)
    return clean, notes, origins


def load_param_file(path: str | Path, *, allow_implausible: bool = False) -> ParamFile:
    """Read and validate a ``.toml``, ``.json`` (a run's sidecar) or ``.m`` parameter file.

    Parameters
    ----------
    path : str or Path
        The file.
    allow_implausible : bool
        Accept values outside their plausible physical ranges (the hard limits still hold).

    Raises
    ------
    Ev3DriveError
        If the file is missing, unreadable, larger than :data:`MAX_FILE_BYTES`, not UTF-8
        text, of an unknown type, malformed or too deeply nested, or holds a value the schema
        refuses (naming the file, the line where known and the key as written).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".toml", ".json", ".m"):
        raise Ev3DriveError(f"--params = {str(p)!r}: unknown file type {suffix!r} "
                            "(use .toml, .json or the lab's .m script)")
    text = _decode(_read_bytes(p), str(p))
    data, notes, origins = parse_param_text(text, p.name, allow_implausible=allow_implausible)
    return ParamFile(p, data, notes, origins)
