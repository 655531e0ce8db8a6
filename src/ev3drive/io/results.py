"""Reading a results file (a workshop's ``results.json``, a ``grade.json``) by its schema.

Every command that reads a results file back (``report --from``, ``check``, ``grade``, a
controller read from a workshop's results) reads it through :func:`read_results`: the one
reader of user files (:mod:`ev3drive.io.files`: regular files only, a size limit), then JSON
with every number finite (``NaN``, ``Infinity`` and ``1e999`` are refused naming the line), a
``kind`` and a ``schema_version`` this ev3drive reads (an unknown version is refused with the
versions it reads), then the entries its readers use, checked by type (strict: ``"yes"`` is
not a boolean, ``"many"`` not a count). Every refusal is a
:class:`~ev3drive.errors.ParameterError` (exit 2) naming the file and the entry as a path in
it (``--from results.json: design.chosen.kc``).

The schema is the entries the readers rely on, not every entry a workshop writes: a file
with more entries (a newer minor addition) is read; one with fewer, or with another type, is
refused before anything is built from it.
"""

from __future__ import annotations

import json
import math
import os
import re
from typing import Annotated, Any, Literal

from pydantic import AllowInfNan, BaseModel, ConfigDict, Field, Strict, ValidationError

from ev3drive.errors import ParameterError

__all__ = ["RESULTS_VERSIONS", "ResultsFileError", "read_results", "validate_results",
           "loads_finite"]

#: The kinds of results file and the ``schema_version`` values this ev3drive reads (a
#: ``grade.json`` written without a version is version 1).
RESULTS_VERSIONS: dict[str, tuple[int, ...]] = {"ev3drive.workshop": (2,),
                                                "ev3drive.grade": (1,)}

_NO_VALUE = object()


class ResultsFileError(ParameterError):
    """A results file that is not what its readers use: ``name`` is the file and the entry
    (``--from results.json: n_robots``)."""

    def __init__(self, name: str, value: Any, reason: str) -> None:
        super().__init__(name, None if value is _NO_VALUE else value, reason)
        if value is _NO_VALUE:
            self.args = (f"{name}: {reason}",)
        else:
            text = repr(value)
            self.args = (f"{name} = {text if len(text) <= 60 else text[:57] + '...'}: "
                         f"{reason}",)

    @classmethod
    def about(cls, name: str, reason: str) -> ResultsFileError:
        """A refusal of the file or entry ``name`` as a whole (no single value to show)."""
        return cls(name, _NO_VALUE, reason)


_F = Annotated[float, Strict(), AllowInfNan(False)]  # strict: an int is a float, "3.9" is not
_Int = Annotated[int, Strict()]
_Count = Annotated[int, Strict(), Field(ge=0)]
_Bool = Annotated[bool, Strict()]
_Str = Annotated[str, Strict()]
_Num = _F | None  # JSON has no inf: a quantity that was infinite is written as null


class _M(BaseModel):
    # extra entries are read (and ignored): the schema is what the readers use
    model_config = ConfigDict(strict=True, extra="allow", frozen=True)


class _Check(_M):
    spec: _Str
    wheel: _Str
    status: _Str
    measured: _Num = None
    passed: _Bool | None = None


class _Verification(_M):
    passed: _Bool
    checks: list[_Check]


class _Robustness(_M):
    passed: _Bool
    robots: _Count
    failed: _Count
    worst: dict[str, Any]


class _Comparison(_M):
    text: _Str


class _Validation(_M):
    nominal: _Verification
    disturbance: _Verification
    robustness: _Robustness
    model_comparison: _Comparison
    on_brick_timing: _Verification | None = None


class _Paths(_M):
    metrics: dict[str, Any]
    text: _Str


class _ValidationSection(_M):
    open_loop: _Validation = Field(alias="open-loop")
    closed_loop: _Validation = Field(alias="closed-loop")
    paths: _Paths


class _Lab(_M):
    ts_s: _F
    kc: _F
    km0: _F
    tm0_s: _F
    to_s: _F
    vm_pct: _F
    thdot_ref_deg_s: _F
    sq_wave_freq_hz: _F


class _Chosen(_M):
    kc: _F
    recommended_kc: _Num
    source: _Str
    users_choice: _Bool


class _Interval(_M):
    feasible: _Bool
    kc_min: _Num
    kc_max: _Num
    recommended_kc: _Num


class _Loop(_M):
    kc: _F
    km: _F
    tm_s: _F
    ts_s: _F
    stable: _Bool
    damping: _Num
    margins: dict[str, _Num]


class _Coefficients(_M):
    num_z: list[_F]
    den_z: list[_F]


class _Design(_M):
    kc: _F
    chosen: _Chosen
    interval: _Interval
    specs: dict[str, Any]
    nominal: _Loop
    open_loop_controller: _Coefficients
    p_controller_z: _Coefficients
    ts_study: list[dict[str, Any]]
    headroom: list[dict[str, Any]]


class _Shared(_M):
    km: _F
    tm_s: _F
    worst_fit_pct: _Num


class _Identification(_M):
    shared: _Shared
    wheels: dict[str, dict[str, Any]]
    data: dict[str, Any]
    text: _Str
    model: _Str


class _Ranges(_M):
    km0: _F
    tm0_s: _F
    km_min: _F
    km_max: _F
    tm_min_s: _F
    tm_max_s: _F


class _SweepDesign(_M):
    ranges: _Ranges


class _Sweep(_M):
    overview: _Ranges
    design: _SweepDesign
    overview_table: list[dict[str, Any]]
    design_vm_pct: list[_F]
    design_freq_hz: list[_F]


class _Derivation(_M):
    formulas: dict[str, Any]


class _OpenLoopDerivation(_Derivation):
    step_family: list[dict[str, Any]]


class _Analysis(_M):
    open_loop: _OpenLoopDerivation = Field(alias="open-loop")
    closed_loop: _Derivation = Field(alias="closed-loop")


class _Workshop(_M):
    kind: Literal["ev3drive.workshop"]
    schema_version: _Int
    passed: _Bool
    n_robots: _Count
    seed: _Int
    versions: dict[str, _Str]
    report_meta: dict[str, _Str]
    robot: dict[str, Any]
    lab: _Lab
    identification: _Identification
    sweep: _Sweep
    design: _Design
    analysis: _Analysis
    validation: _ValidationSection
    scenarios: dict[str, dict[str, Any]]
    protocol: dict[str, Any]
    figures: dict[str, list[_Str]]
    report_figures: dict[str, _Str]
    data: list[_Str]


class _Population(_M):
    parameters: Any
    description: _Str = ""


class _Plan(_M):
    bound: _Str
    epsilon: _F
    delta: _F


class _Conditions(_M):
    population: _Population
    plan: _Plan
    lab: dict[str, Any]
    preset: _Str
    delay_samples: _Count
    disturbance: _Bool
    seed: _Int


class _Row(_M):
    group: _Str
    file: _Str
    status: _Str
    controller: dict[str, Any] | None = None
    nominal: dict[str, Any] | None = None
    population: dict[str, Any] | None = None


class _Grade(_M):
    kind: Literal["ev3drive.grade"]
    schema_version: _Int = 1
    conditions: _Conditions
    summary: dict[str, Any]
    skipped: list[_Str]
    rows: list[_Row]


_MODELS: dict[str, type[_M]] = {"ev3drive.workshop": _Workshop, "ev3drive.grade": _Grade}

_TYPE_WORDS = {"bool": "true or false", "int": "a whole number", "float": "a finite number",
               "string": "text", "dict": "a JSON object", "model": "a JSON object",
               "list": "a JSON list", "literal": "one of the values written by ev3drive"}


def _line_of(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def loads_finite(text: str, where: str) -> Any:
    """JSON ``text`` with every number finite, or a refusal naming ``where`` and the line.

    ``NaN`` and ``Infinity`` (which Python's json reads) and numbers too large for a float
    (``1e999``) are not numbers a results file holds.
    """
    def at(token: str) -> str:
        m = re.search(r"(?<![\w.\"])" + re.escape(token) + r"(?![\w\"])", text)
        return f"line {_line_of(text, m.start())}: " if m else ""

    def bad_constant(name: str) -> Any:
        raise ValueError(f"{at(name)}{name} is not a number a results file holds")

    def finite_float(s: str) -> float:
        v = float(s)
        if not math.isfinite(v):
            raise ValueError(f"{at(s)}{s} is too large for a number")
        return v

    def bounded_int(s: str) -> int:
        if len(s) > 300:  # far beyond any count a results file holds; int() of 4300+ fails
            pos = text.find(s)
            where_ = f"line {_line_of(text, pos)}: " if pos >= 0 else ""
            raise ValueError(f"{where_}a whole number of {len(s)} digits is not a "
                             "number a results file holds")
        return int(s)

    try:
        return json.loads(text, parse_constant=bad_constant, parse_float=finite_float,
                          parse_int=bounded_int)
    except json.JSONDecodeError as exc:
        raise ResultsFileError(where, _NO_VALUE, f"line {exc.lineno}: is not JSON ({exc.msg}); "
                             "a truncated or hand-edited file? rerun the command that "
                             "wrote it") from None
    except RecursionError:
        raise ResultsFileError(where, _NO_VALUE, "is nested too deeply to be a results file"
                             ) from None
    except ValueError as exc:  # a constant, an overflowing float, an int of 4300+ digits
        raise ResultsFileError(where, _NO_VALUE, f"{exc}") from None


def _loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif str(part) in ("float", "int", "bool", "str", "none", "dict", "list") or \
                str(part).startswith(("function-", "constrained-")):
            continue  # a branch of a union, not an entry of the file
        else:
            out += ("." if out else "") + str(part)
    return out or "(the document)"


def _value_at(doc: Any, loc: tuple[Any, ...]) -> Any:
    cur = doc
    for part in loc:
        if isinstance(cur, dict) and part in cur:
            cur = cur[part]
        elif isinstance(cur, list) and isinstance(part, int) and part < len(cur):
            cur = cur[part]
        else:
            return None
    return cur


def _reason(err: dict[str, Any]) -> str:
    t = err.get("type", "")
    if t == "missing":
        return "is missing"
    if t in ("finite_number",):
        return "must be a finite number"
    if t.endswith("_type") or t.endswith("_parsing"):
        want = t.split("_")[0]
        return f"must be {_TYPE_WORDS.get(want, want)}"
    if t == "greater_than_equal":
        return "must be 0 or more"
    if t == "literal_error":
        return str(err.get("msg", "has a value this ev3drive does not read")).lower()
    return str(err.get("msg", "is malformed"))


def validate_results(doc: Any, where: str) -> dict[str, Any]:
    """Check a results document by its kind's schema.

    Parameters
    ----------
    doc : object
        The JSON document as read.
    where : str
        How to name the file in a refusal (``--from results.json``).

    Returns
    -------
    dict
        ``doc`` itself, known to hold what its readers use.

    Raises
    ------
    ParameterError
        Not a results file, a kind or version this ev3drive does not read, or an entry missing
        or of another type; the message names ``where`` and the entry.
    """
    if not isinstance(doc, dict):
        raise ResultsFileError(where, _NO_VALUE, f"is a JSON {type(doc).__name__}, not a results "
                             "file (a JSON object)")
    kind = doc.get("kind")
    kinds = " or ".join(repr(k) for k in RESULTS_VERSIONS)
    if kind not in RESULTS_VERSIONS:
        raise ResultsFileError(f"{where}: kind", kind, f"is not a results file ev3drive "
                             f"reads (expected {kinds})")
    known = RESULTS_VERSIONS[kind]
    version = doc.get("schema_version", 1 if kind == "ev3drive.grade" else None)
    readable = ", ".join(str(v) for v in known)
    if version is None:
        raise ResultsFileError.about(f"{where}: schema_version", f"is missing; this ev3drive "
                                     f"reads {kind} version {readable}")
    if isinstance(version, bool) or not isinstance(version, int):
        raise ResultsFileError(f"{where}: schema_version", version, f"must be a whole number; "
                             f"this ev3drive reads {kind} version {readable}")
    if version not in known:
        newer = " (written by a newer ev3drive?)" if version > max(known) else ""
        raise ResultsFileError(f"{where}: schema_version", version, f"is not a version this "
                             f"ev3drive reads{newer}; it reads {kind} version {readable}")
    try:
        _MODELS[kind].model_validate(doc)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err.get("loc", ()))
        field = _loc(loc)
        value = _value_at(doc, tuple(p for p in loc if not (
            isinstance(p, str) and p in ("float", "int", "bool", "str", "none"))))
        reason = _reason(err)
        more = len(exc.errors()) - 1
        if more:
            reason += f" (and {more} more entr{'y' if more == 1 else 'ies'})"
        if err.get("type") == "missing":
            raise ResultsFileError(f"{where}: {field}", _NO_VALUE,
                                 f"{reason}: not a complete {kind} file; rerun the "
                                 "command that wrote it") from None
        raise ResultsFileError(f"{where}: {field}", value, reason) from None
    return doc


def read_results(path: str | os.PathLike[str], *, option: str,
                 kinds: tuple[str, ...] = tuple(RESULTS_VERSIONS)) -> dict[str, Any]:
    """Read and check a results file the user gave as ``option``.

    Parameters
    ----------
    path : str or os.PathLike
    option : str
        How the user gave it (``--from``, ``FILE``), for messages.
    kinds : tuple of str
        The kinds the command reads (a workshop's results for ``report``).

    Returns
    -------
    dict

    Raises
    ------
    ParameterError
        As :func:`ev3drive.io.files.read_user_text` and :func:`validate_results`.
    """
    from ev3drive.io.files import read_user_text

    name = os.fspath(path)
    where = f"{option} {name}"
    text = read_user_text(path, option=option, kind="results file")
    doc = loads_finite(text, where)
    if isinstance(doc, dict) and doc.get("kind") in RESULTS_VERSIONS and \
            doc.get("kind") not in kinds:
        raise ResultsFileError(f"{where}: kind", doc["kind"], "is not what this command "
                             f"reads (expected {' or '.join(repr(k) for k in kinds)})")
    return validate_results(doc, where)
