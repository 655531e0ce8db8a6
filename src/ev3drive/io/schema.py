"""The one typed schema of every parameter source: TOML, a run's JSON sidecar, the lab's ``.m``
script and the command line.

Every source ends as the same nested mapping of sections, the input of
:meth:`ev3drive.sim.SimConfig.from_dict`: ``sim``, ``lab`` (the lab's names such as ``Km`` or
the field names such as ``km``), ``robot``, ``signals`` and ``controllers`` (``versions`` and
``provenance`` of a sidecar are accepted and not used). :func:`validate_sections` checks it once,
at the boundary, in three steps:

1. **shape and types** (pydantic, strict): ``Kc = true``, ``Kc = "3.5"``, ``disturbance =
   "yes"``, ``Ts = "0.005"`` and ``duration_s = "10"`` are refused, an int is accepted where a
   float is meant; unknown or misshaped sections (``{"sim": [1]}``, ``{"robot": "x"}``,
   ``lab = 5``, ``pushes = "x"``, a controller without ``den``) are refused;
2. **hard limits** (a time constant > 0 s, Vm <= 100 %), never waived;
3. **plausible physical ranges** with units (:data:`ev3drive.model.params.PLAUSIBLE_RANGES`:
   a 7400 V battery, a 900 kg robot, ``Km`` in rad/(s %)), waived by ``allow_implausible``
   (the CLI's ``--allow-implausible``), with the likely unit mix-up when one fits.

Errors are :class:`SchemaError` (and :class:`ImplausibleValueError`), both
:class:`~ev3drive.errors.ParameterError`, and name what the user wrote through
:class:`Origins`: the file, the line and the key as written (``p.toml:3: lab.Km``,
``Robot_model_param.m:6: Km``) or the option (``--tm/--Tm``).

pydantic is used rather than a hand-written checker because its strict mode refuses the
coercions that made ``Kc = true`` run with Kc = 1, and its errors carry the location of every
problem inside nested sections, which the messages turn back into what the user wrote.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    create_model,
)

from ev3drive.errors import ParameterError
from ev3drive.model.controllers import INPUT_CODES, MAX_COEFFS
from ev3drive.model.params import (
    LAB_ALIASES,
    PLAUSIBLE_RANGES,
    BatteryParams,
    BodyParams,
    FirmwareParams,
    LabParams,
    MotorParams,
    PlausibleRange,
    Push,
    SensorParams,
)
from ev3drive.model.presets import PRESETS
from ev3drive.model.signals import SIGNAL_CODES, Signal

__all__ = [
    "SchemaError",
    "ImplausibleValueError",
    "Origins",
    "MAX_NESTING",
    "SECTIONS",
    "ALLOW_IMPLAUSIBLE",
    "check_nesting",
    "check_plausible",
    "validate_sections",
]

#: Deepest nesting a parameter mapping may have (the deepest real entry,
#: ``robot.disturbance.pushes[i].left_n_m``, is 5 levels down; a sidecar's provenance 4).
MAX_NESTING = 16
#: How a message tells the user to waive the plausibility check.
ALLOW_IMPLAUSIBLE = "--allow-implausible (allow_implausible=True)"

_MISSING = object()


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class SchemaError(ParameterError):
    """A parameter source that does not fit the schema: a wrong type, an unknown or missing
    entry, a wrong shape or a value beyond its hard limits.

    ``name`` is what the user wrote (``p.toml:3: lab.Km``, ``--tm/--Tm``).
    """

    def __init__(self, name: str, value: Any, reason: str) -> None:
        super().__init__(name, value, reason)
        self.args = (f"{name}: {reason}" if value is _MISSING
                     else f"{name} = {_show(value)}: {reason}",)


class ImplausibleValueError(SchemaError):
    """A value outside its plausible physical range (waived by ``allow_implausible``)."""


# --------------------------------------------------------------------------------------------
# The models
# --------------------------------------------------------------------------------------------

_Float = Annotated[float, Strict(), AllowInfNan(False)]
_Time = Annotated[float, Strict()]  # a time that may be inf ("never")
_TYPES: dict[str, Any] = {"float": _Float, "bool": Annotated[bool, Strict()],
                          "int": Annotated[int, Strict()]}


class _Section(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", frozen=True)


def _from_dataclass(cls: type, overrides: dict[str, Any] | None = None) -> type[_Section]:
    """A section model with the fields of a parameter dataclass (its one owner)."""
    spec: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        typ = (overrides or {}).get(f.name) or _TYPES[str(f.type)]
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        spec[f.name] = (typ, ... if required else None)
    return create_model(f"{cls.__name__}Section", __base__=_Section, **spec)


_Motor = _from_dataclass(MotorParams)
_Push = _from_dataclass(Push)


class _Disturbance(_Section):
    pushes: list[_Push] = None  # type: ignore[valid-type,assignment]


class _Robot(_Section):
    # a named robot (model/presets.py) that the other entries of this section then modify
    preset: Literal[tuple(PRESETS)] = None  # type: ignore[valid-type,assignment]
    left: _Motor = None  # type: ignore[valid-type,assignment]
    right: _Motor = None  # type: ignore[valid-type,assignment]
    battery: _from_dataclass(BatteryParams) = None  # type: ignore[valid-type,assignment]
    firmware: _from_dataclass(FirmwareParams) = None  # type: ignore[valid-type,assignment]
    body: _from_dataclass(BodyParams) = None  # type: ignore[valid-type,assignment]
    sensors: _from_dataclass(SensorParams) = None  # type: ignore[valid-type,assignment]
    disturbance: _Disturbance = None  # type: ignore[assignment]


class _Timing(_Section):
    """``sim.timing`` (:meth:`ev3drive.sim.timing.Timing.to_params`): which fields a kind takes
    and their values are :class:`~ev3drive.sim.timing.Timing`'s to check."""

    kind: Literal["fixed", "jitter", "replay"]
    mean_ms: _Float = None  # type: ignore[assignment]
    sd_ms: _Float = None  # type: ignore[assignment]
    gap_prob: _Float = None  # type: ignore[assignment]
    gap_ms: _Float = None  # type: ignore[assignment]
    seed: Annotated[int, Strict()] = None  # type: ignore[assignment]
    source: Annotated[str, Strict()] = None  # type: ignore[assignment]
    intervals_s: Annotated[list[_Float], Field(min_length=1)] = None  # type: ignore[assignment]


class _Sim(_Section):
    # SimConfig's scalar settings (tests/test_schema_sources.py keeps the two in step); the
    # mode's value is SimConfig's to check, which names the modes
    mode: Annotated[str, Strict()] = None  # type: ignore[assignment]
    disturbance: Annotated[bool, Strict()] = None  # type: ignore[assignment]
    duration_s: _Float = None  # type: ignore[assignment]
    substeps: Annotated[int, Strict()] | None = None
    delay_samples: Annotated[int, Strict()] = None  # type: ignore[assignment]
    error_window_start_s: _Float = None  # type: ignore[assignment]
    settle_window_start_s: _Time | None = None
    sync_kp: _Float = None  # type: ignore[assignment]
    sync_ki: _Float = None  # type: ignore[assignment]
    # when the controller runs (a jittered or replayed run's sidecar); absent is fixed Ts
    timing: _Timing = None  # type: ignore[assignment]


_Signal = _from_dataclass(Signal, {"kind": Literal[tuple(SIGNAL_CODES)],  # type: ignore[misc]
                                   "hold_s": _Time | None})


class _Signals(_Section):
    reference_left: _Signal = None  # type: ignore[valid-type,assignment]
    reference_right: _Signal = None  # type: ignore[valid-type,assignment]
    test_left: _Signal = None  # type: ignore[valid-type,assignment]
    test_right: _Signal = None  # type: ignore[valid-type,assignment]


_Coeffs = Annotated[list[_Float], Field(min_length=1, max_length=MAX_COEFFS)]


class _Controller(_Section):
    num: _Coeffs
    den: _Coeffs
    input: Literal[tuple(INPUT_CODES)] = None  # type: ignore[valid-type,assignment]
    # 2DOF feedforward on the reference and the anti-windup weight (design.families)
    ff_num: Annotated[list[_Float], Field(max_length=MAX_COEFFS)] = None  # type: ignore[assignment]
    aw_beta: _Float = None  # type: ignore[assignment]


class _Controllers(_Section):
    left: _Controller = None  # type: ignore[assignment]
    right: _Controller = None  # type: ignore[assignment]


class _Report(_Section):
    """The workshop report's title block (checked further by
    :func:`ev3drive.io.title_block.check_report_meta`)."""

    author: str = None  # type: ignore[assignment]
    group: str = None  # type: ignore[assignment]
    date: str = None  # type: ignore[assignment]


class _Sections(_Section):
    sim: _Sim = None  # type: ignore[assignment]
    lab: _from_dataclass(LabParams) = None  # type: ignore[valid-type,assignment]
    robot: _Robot = None  # type: ignore[assignment]
    signals: _Signals = None  # type: ignore[assignment]
    controllers: _Controllers = None  # type: ignore[assignment]
    versions: dict[str, Any] = None  # type: ignore[assignment]
    provenance: dict[str, Any] = None  # type: ignore[assignment]
    report: _Report = None  # type: ignore[assignment]


#: The sections a parameter mapping may hold.
SECTIONS: tuple[str, ...] = tuple(_Sections.model_fields)
_LAB_FIELDS = tuple(f.name for f in dataclasses.fields(LabParams))


# --------------------------------------------------------------------------------------------
# What the user wrote
# --------------------------------------------------------------------------------------------

def _path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _parent(path: str) -> str | None:
    cut = max(path.rfind("."), path.rfind("["))
    return path[:cut] if cut > 0 else None


@dataclass(frozen=True)
class Origins:
    """Where each setting came from, for messages that name what the user wrote.

    Attributes
    ----------
    names : mapping of str to str
        Canonical path (``lab.km``, ``robot.disturbance.pushes[0].start_s``) to the name the
        user knows it by: ``p.toml:4: lab.Km``, ``Robot_model_param.m:6: Km``, ``--tm/--Tm``.
        A path without an entry takes its nearest parent's name plus the rest of the path.
    hints : mapping of str to str
        Canonical path to a likely mix-up found by the reader (``Km = Ke`` copies a back-EMF
        constant), added to a plausibility refusal.
    """

    names: Mapping[str, str] = field(default_factory=dict)
    hints: Mapping[str, str] = field(default_factory=dict)

    def name(self, path: str, default: str | None = None) -> str:
        """The name of ``path`` as the user wrote it (``default`` or the path if unknown)."""
        found = self._lookup(path)
        return found if found is not None else (default or path)

    def _lookup(self, path: str) -> str | None:
        if path in self.names:
            return self.names[path]
        p = _parent(path)
        while p is not None:
            if p in self.names:
                return self.names[p] + path[len(p):]
            p = _parent(p)
        return None

    def merged(self, other: Origins) -> Origins:
        """These origins with ``other``'s on top (``other`` wins: options over a file)."""
        return Origins({**self.names, **other.names}, {**self.hints, **other.hints})

    def rename(self, exc: ParameterError) -> ParameterError:
        """``exc`` from a parameter dataclass, named as the user wrote the setting.

        The dataclasses name their fields (``tm_s``, ``body.mass_kg``, ``duration_s``); when
        the setting came from a file or an option, the error is re-raised under that name.
        """
        for cand in _candidates(str(exc.name)):
            found = self._lookup(cand)
            if found is not None and found != exc.name:
                try:
                    return type(exc)(found, exc.value, exc.reason)
                except TypeError:  # a subclass with another signature
                    return ParameterError(found, exc.value, exc.reason)
        return exc


_SIM_FIELDS = tuple(_Sim.model_fields)


def _candidates(name: str) -> list[str]:
    """Canonical paths a dataclass's error name may mean (``tm_s`` -> ``lab.tm_s``)."""
    head, _, rest = name.partition(".")
    if name in _LAB_FIELDS:
        return [f"lab.{name}"]
    if name in _SIM_FIELDS:
        return [f"sim.{name}"]
    if name == "mass_kg":
        return ["robot.body.mass_kg"]
    if head in ("sim", "lab", "robot", "signals", "controllers"):
        return [name]
    if head in ("battery", "firmware", "body", "sensors"):
        return [f"robot.{name}"]
    if head == "motor":
        return [f"robot.left.{rest}", f"robot.right.{rest}"]
    if head == "push":
        return ["robot.disturbance.pushes"]
    if head == "signal":
        return [f"signals.{s}.{rest}" for s in _Signals.model_fields]
    if name in ("num", "den", "input"):
        return [f"controllers.{side}.{name}" for side in ("left", "right")]
    return []


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------

def check_nesting(data: Any, where: str) -> None:
    """Refuse ``data`` nested deeper than :data:`MAX_NESTING` levels, naming ``where``.

    Iterative, so a 5000-level document is refused without recursing.
    """
    stack: list[tuple[Any, int]] = [(data, 0)]
    while stack:
        obj, depth = stack.pop()
        if depth > MAX_NESTING:
            raise SchemaError(where, _MISSING, f"nested more than {MAX_NESTING} levels deep; "
                              "a parameter file is a few sections of settings")
        if isinstance(obj, Mapping):
            stack.extend((v, depth + 1) for v in obj.values())
        elif isinstance(obj, list | tuple):
            stack.extend((v, depth + 1) for v in obj)


def _plain(obj: Any) -> Any:
    """NumPy scalars as Python ones and tuples as lists (the Python API may pass either)."""
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _known(loc: tuple[Any, ...]) -> list[str]:
    model: Any = _Sections
    for part in loc:
        if isinstance(part, int):
            continue
        ann = model.model_fields[part].annotation if part in model.model_fields else None
        model = _model_of(ann)
        if model is None:
            return []
    return list(model.model_fields)


def _model_of(ann: Any) -> Any:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        m = _model_of(arg)
        if m is not None:
            return m
    return None


_WHY_MISSING = {"num": " (a controller needs num and den)",
                "den": " (a controller needs num and den)",
                "start_s": " (a push needs start_s and duration_s)",
                "duration_s": " (a push needs start_s and duration_s)"}
_NEVER = ("hold_s", "settle_window_start_s")


def _reason(err: dict[str, Any]) -> tuple[Any, str]:
    """(the value to show, the reason) of one pydantic error, in the user's terms."""
    kind, loc, value = err["type"], err["loc"], err.get("input", _MISSING)
    key = next((p for p in reversed(loc) if isinstance(p, str)), "")
    if kind == "missing":
        return _MISSING, "is missing" + _WHY_MISSING.get(key, "")
    if kind == "extra_forbidden":
        parent = loc[:-1]
        known = ", ".join(_known(parent))
        what = {(): "unknown section", ("sim",): "unknown simulation setting",
                ("robot",): "unknown part of the robot"}.get(tuple(parent), "unknown setting")
        return value, f"{what} (known: {known})"
    if kind in ("model_type", "dict_type", "model_attributes_type"):
        return value, "must be a table of settings (a TOML table, a JSON object)"
    if kind in ("list_type", "tuple_type"):
        return value, "must be a list"
    if kind in ("too_short", "too_long"):
        return value, f"needs 1 to {MAX_COEFFS} coefficients"
    if kind == "literal_error":
        return value, f"must be one of {err.get('ctx', {}).get('expected', '')}"
    if kind == "bool_type":
        return value, "must be true or false"
    if kind == "int_type":
        return value, "must be a whole number" + (" (write it without quotes)"
                                                  if isinstance(value, str) else "")
    if kind in ("string_type", "str_type"):
        return value, "must be text"
    if kind == "finite_number":
        return value, "must be finite"
    if kind == "float_type":
        never = " (or null for never)" if key in _NEVER else ""
        if isinstance(value, bool):
            return value, f"must be a number{never}, not true/false"
        if isinstance(value, str):
            return value, f"must be a number{never}, not text (write it without quotes)"
        if isinstance(value, int):
            return value, "is too large for a number (beyond 1.8e308)"
        return value, f"must be a number{never}"
    return value, str(err.get("msg", "is not valid"))


def _rule_key(path: str) -> str:
    m = re.fullmatch(r"robot\.(?:left|right)\.(\w+)", path)
    if m:
        return f"robot.motor.{m.group(1)}"
    m = re.fullmatch(r"robot\.disturbance\.pushes\[\d+\]\.(\w+)", path)
    if m:
        return f"robot.push.{m.group(1)}"
    m = re.fullmatch(r"signals\.\w+\.(\w+)", path)
    if m:
        return f"signal.{m.group(1)}"
    return path


def _leaves(obj: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            yield from _leaves(v, f"{path}.{k}" if path else str(k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, f"{path}[{i}]")
    else:
        yield path, obj


def _unit(rule: PlausibleRange) -> str:
    return f" {rule.unit}" if rule.unit else ""


def _check_range(value: int | float, rule: PlausibleRange, name: str, hint: str | None,
                 allow_implausible: bool) -> None:
    u = _unit(rule)
    v = float(value)  # compared as a float, shown as written (7400, not 7400.0)
    if v < rule.minimum or (rule.minimum_open and v == rule.minimum):
        op = ">" if rule.minimum_open else ">="
        raise SchemaError(name, value, f"must be {op} {rule.minimum:g}{u}")
    if v > rule.maximum:
        raise SchemaError(name, value, f"must be <= {rule.maximum:g}{u}")
    if allow_implausible or rule.lo <= v <= rule.hi:
        return
    if hint is None:
        hint = next((f"{text} (that would be {v * f:.4g}{u})" for f, text in rule.mixups
                     if rule.lo <= v * f <= rule.hi), None)
    raise ImplausibleValueError(
        name, value, f"implausible for {rule.what}: outside {rule.lo:g} to {rule.hi:g}{u}"
        + (f"; likely mix-up: {hint}" if hint else "")
        + f"; pass {ALLOW_IMPLAUSIBLE} to use it anyway")


def check_plausible(key: str, value: int | float, name: str, *,
                    allow_implausible: bool = False) -> None:
    """Check one value against the hard limits and the plausible range of setting ``key``.

    The same rule a parameter file's entry meets, for a value given another way (an entry
    of a list option such as ``--sweep-battery``).

    Parameters
    ----------
    key : str
        A key of :data:`~ev3drive.model.params.PLAUSIBLE_RANGES` (``robot.battery.open_circuit_v``).
    value : int or float
    name : str
        What the user wrote (``--sweep-battery``), for the message.
    allow_implausible : bool
        Waive the plausible range (never the hard limits).

    Raises
    ------
    SchemaError, ImplausibleValueError
    """
    _check_range(value, PLAUSIBLE_RANGES[key], name, None, allow_implausible)


def validate_sections(data: Any, *, origins: Origins | None = None,
                      allow_implausible: bool = False) -> dict[str, Any]:
    """Check a parameter mapping against the schema; return it with canonical keys.

    Parameters
    ----------
    data : mapping
        Sections as :meth:`ev3drive.sim.SimConfig.from_dict` takes them; the ``lab`` section
        may use the lab's names (``Km``) or the field names (``km``), not both for one value.
    origins : Origins, optional
        What the user wrote for each setting, for the messages.
    allow_implausible : bool
        Accept values outside :data:`~ev3drive.model.params.PLAUSIBLE_RANGES` (the hard
        limits still hold).

    Returns
    -------
    dict
        Only the entries given, validated, with their values as given (an int stays an int),
        ``lab`` keyed by field names (``km``), NumPy scalars as Python ones.

    Raises
    ------
    SchemaError
        For a wrong type, shape, an unknown or missing entry, a value beyond its hard limits or
        a nesting deeper than :data:`MAX_NESTING`.
    ImplausibleValueError
        For a value outside its plausible range (unless ``allow_implausible``).
    """
    origins = origins or Origins()
    if not isinstance(data, Mapping):
        raise SchemaError(origins.name("", "parameters"), data,
                          f"must be a table of sections ({', '.join(SECTIONS)})")
    check_nesting(data, origins.name("", "parameters"))
    data = _plain(data)
    written: dict[str, str] = {}
    lab = data.get("lab")
    if isinstance(lab, dict):
        fields: dict[str, Any] = {}
        for k, v in lab.items():
            name = LAB_ALIASES.get(k, k) if isinstance(k, str) else k
            shown = origins.name(f"lab.{name}", f"lab.{k}")
            if name not in _LAB_FIELDS:
                raise SchemaError(origins.name(f"lab.{k}", f"lab.{k}"), v,
                                  f"unknown lab parameter (known: {', '.join(LAB_ALIASES)}, "
                                  "or their field names such as km)")
            if name in fields:
                raise SchemaError(shown, v, f"given twice (as {written[name]} and {k})")
            fields[name] = v
            written[name] = str(k)
        data = {**data, "lab": fields}
    auto = Origins({f"lab.{f}": f"lab.{k}" for f, k in written.items()})
    names = auto.merged(origins)
    try:
        model = _Sections.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        path = _path(err["loc"])
        value, reason = _reason(err)
        raise SchemaError(names.name(path), value, reason) from None
    clean = model.model_dump(exclude_unset=True)
    given = dict(_leaves(data))  # as written: the model turned ints into floats
    for path, value in _leaves({k: v for k, v in clean.items()
                                if k not in ("versions", "provenance", "report")}):
        rule = PLAUSIBLE_RANGES.get(_rule_key(path))
        if rule is None or isinstance(value, bool) or not isinstance(value, int | float):
            continue
        _check_range(given.get(path, value), rule, names.name(path), names.hints.get(path),
                     allow_implausible)
    return _as_given(clean, data)


def _as_given(clean: Any, given: Any) -> Any:
    """``clean`` with the ints the user gave kept as ints (validated, not converted: a value
    reads back as written, ``Kc = 5000`` rather than ``5000.0``)."""
    if isinstance(clean, dict) and isinstance(given, Mapping):
        return {k: _as_given(v, given.get(k)) for k, v in clean.items()}
    if isinstance(clean, list) and isinstance(given, list) and len(clean) == len(given):
        return [_as_given(c, g) for c, g in zip(clean, given, strict=True)]
    if isinstance(clean, float) and isinstance(given, int) and not isinstance(given, bool):
        return given
    return clean
