"""What each ``POST /api/NAME`` body must be: one pydantic model per route (:data:`SCHEMAS`).

A body is validated once, here, into typed values before any computation: the envelope (which
fields, of which type) by the model, the page's controls by the one owner of their rules
(:func:`ev3drive.apps.studio.controls.parse_controls`, the lab's ranges and fractions such as
``1/6``), the timing control by :func:`~ev3drive.apps.studio.controls.parse_timing_controls`.
Every number goes through :func:`~ev3drive.apps.studio.controls.finite_number` (no booleans,
non-finite values or 400-digit integers). A refusal is a
:class:`~ev3drive.errors.ParameterError` naming the field as the page sends it (``point``,
``targets.phase_margin_deg``, ``timing.delay``, or the control's label such as ``Kc``), which
the server answers 400 with that field.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StrictStr,
    ValidationError,
    field_validator,
)

from ev3drive.apps.studio.controls import (
    CONTROL_SPECS,
    Controls,
    finite_number,
    parse_controls,
    parse_timing_controls,
)
from ev3drive.errors import ParameterError

__all__ = ["SCHEMAS", "validate_body", "UpdateBody", "ControlsBody", "LocusKcBody",
           "TimingBody", "FamilyBody", "MapBody", "MapCellBody", "ProgramsBody", "LoadBody",
           "MarginTargets", "MARGIN_TARGET_RANGES", "SaveBody"]

_KC = next(sp for sp in CONTROL_SPECS if sp.name == "kc")
#: The margin targets a designer may set: name -> (lowest, highest, unit).
MARGIN_TARGET_RANGES = {"gain_margin_db": (0.0, 40.0, "dB"),
                        "phase_margin_deg": (0.0, 90.0, "deg")}


def _controls(v: Any) -> Controls:
    return v if isinstance(v, Controls) else parse_controls(v)


_Controls = Annotated[Controls, BeforeValidator(_controls)]


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True, frozen=True)
    #: the body's shape, quoted when a field is unknown or missing
    shape: ClassVar[str] = ""


class ControlsBody(_Body):
    """``/api/interval``, ``/api/identify``, ``/api/save``, ``/api/export``: the controls, bare
    or as ``{"controls": {...}}``."""

    shape: ClassVar[str] = '{"controls": {...}}'
    controls: _Controls = Field(default_factory=Controls)


class MarginTargets(_Body):
    """Optional gain and phase margin targets (``null`` or absent: not judged)."""

    shape: ClassVar[str] = '{"gain_margin_db": DB, "phase_margin_deg": DEG}'
    gain_margin_db: float | None = None
    phase_margin_deg: float | None = None

    @field_validator("gain_margin_db", "phase_margin_deg", mode="before")
    @classmethod
    def _target(cls, v: Any, info: Any) -> float | None:
        if v is None or (isinstance(v, str) and not v.strip()):
            return None
        where = f"targets.{info.field_name}"
        x = finite_number(where, v, expressions=True)
        lo, hi, unit = MARGIN_TARGET_RANGES[info.field_name]
        if not lo <= x <= hi:
            raise ParameterError(where, v, f"must be in [{lo:g}, {hi:g}] {unit}")
        return x


class _Have(_Body):
    shape: ClassVar[str] = '{"ident": KEY}'
    ident: Annotated[StrictStr, Field(max_length=64)] | None = None


class UpdateBody(_Body):
    """``/api/update``: the controls, bare or with what the page already holds (``have``) and
    its margin targets."""

    shape: ClassVar[str] = '{"controls": {...}, "have": {"ident": KEY}, "targets": {...}}'
    controls: _Controls = Field(default_factory=Controls)
    have: _Have = Field(default_factory=_Have)
    targets: MarginTargets = Field(default_factory=MarginTargets)


class SaveBody(_Body):
    """``/api/save``: the controls (bare or as ``{"controls": {...}}``) and the margin targets
    saved with the design in a lab (not sent: the lab's stay as they are)."""

    shape: ClassVar[str] = '{"controls": {...}, "targets": {...}}'
    controls: _Controls = Field(default_factory=Controls)
    targets: MarginTargets | None = None


def _finite(where: str) -> BeforeValidator:
    return BeforeValidator(lambda v: finite_number(where, v))


def _point(v: Any) -> tuple[float, float]:
    try:
        if not isinstance(v, list) or len(v) != 2:
            raise ParameterError("point", v, "")
        return finite_number("point", v[0]), finite_number("point", v[1])
    except ParameterError:
        raise ParameterError("point", str(v)[:40], "must be [re, im], two numbers") from None


class LocusKcBody(_Body):
    """``/api/locus_kc``: a point dragged on the s- or z-plane (and the gain it started from)."""

    shape: ClassVar[str] = ('{"controls": {...}, "point": [re, im], "plane": "s" | "z", '
                            '"near_kc": KC}')
    controls: _Controls = Field(default_factory=Controls)
    point: Annotated[tuple[float, float], BeforeValidator(_point)]
    plane: Literal["s", "z"] = "s"
    near_kc: Annotated[float, _finite("near_kc")] | None = None

    @field_validator("near_kc")
    @classmethod
    def _near(cls, v: float | None) -> float | None:
        if v is not None and not _KC.lo <= v <= _KC.hi:
            raise ParameterError("near_kc", v, f"must be in [{_KC.lo:g}, {_KC.hi:g}] (a gain "
                                               "of the Kc control)")
        return v


class TimingBody(_Body):
    """``/api/timing``: the timing control (its fields are named ``timing.FIELD``)."""

    shape: ClassVar[str] = '{"controls": {...}, "timing": {"kind": ..., ...}}'
    controls: _Controls = Field(default_factory=Controls)
    timing: Annotated[tuple[Any, int], BeforeValidator(parse_timing_controls)]


class FamilyDrag(_Body):
    """A zero or pole of the family's ``C(s)`` dragged to a point of the s-plane, or of the
    z-plane (``plane: "z"``: the point ``z`` stands for ``s = ln(z) / Ts``)."""

    shape: ClassVar[str] = '{"index": I, "point": [re, im], "plane": "s" | "z"}'
    index: Annotated[int, Field(ge=0, le=8, strict=True)]
    point: Annotated[tuple[float, float], BeforeValidator(_point)]
    plane: Literal["s", "z"] = "s"


class FamilyBody(_Body):
    """``/api/family``: a controller family (validated against the controls by
    :func:`~ev3drive.apps.studio.controls.parse_family`, which needs the box), and optionally
    one of its zeros or poles dragged (``drag``)."""

    shape: ClassVar[str] = ('{"controls": {...}, "family": {"name": ..., "params": {...}}, '
                            '"drag": {"index": I, "point": [re, im], "plane": "s" | "z"}}')
    controls: _Controls = Field(default_factory=Controls)
    family: dict[str, Any]
    drag: FamilyDrag | None = None


_FileName = Annotated[StrictStr, Field(max_length=255)]


class MapBody(_Body):
    """``/api/map``: the text of a ``map.json``."""

    shape: ClassVar[str] = '{"text": MAP_JSON_TEXT, "name": FILE_NAME}'
    text: StrictStr
    name: _FileName = "map.json"


class LoadBody(_Body):
    """``/api/load``: the text of a design file."""

    shape: ClassVar[str] = '{"text": FILE_TEXT, "name": NAME}'
    text: StrictStr
    name: _FileName = "design.toml"


class MapCellBody(_Body):
    """``/api/map_cell``: the current design on a loaded map."""

    shape: ClassVar[str] = '{"key": KEY, "controls": {...}, "delay": 0 | 1}'
    key: Annotated[StrictStr, Field(max_length=64)] | None = None
    controls: _Controls = Field(default_factory=Controls)
    delay: Literal[0, 1] = 0

    @field_validator("delay", mode="before")
    @classmethod
    def _delay(cls, v: Any) -> Any:
        if isinstance(v, bool) or v not in (0, 1):
            raise ParameterError("timing.delay", v, "must be 0 or 1 sample")
        return int(v)


class ProgramsBody(_Body):
    """``/api/programs``: the target whose programs to write."""

    shape: ClassVar[str] = '{"controls": {...}, "target": "pybricks" | "ev3dev" | "c"}'
    controls: _Controls = Field(default_factory=Controls)
    target: Literal["pybricks", "ev3dev", "c"] = "pybricks"


#: route -> its body's model
SCHEMAS: dict[str, type[_Body]] = {
    "/api/update": UpdateBody, "/api/interval": ControlsBody, "/api/identify": ControlsBody,
    "/api/save": SaveBody, "/api/export": ControlsBody, "/api/locus_kc": LocusKcBody,
    "/api/timing": TimingBody, "/api/family": FamilyBody, "/api/map": MapBody,
    "/api/map_cell": MapCellBody, "/api/programs": ProgramsBody, "/api/load": LoadBody,
}

_ENVELOPES = {name: set(model.model_fields) for name, model in SCHEMAS.items()}


def _bare_controls(path: str, body: Any) -> bool:
    # the routes that take controls accept them bare too ({"kc": 3} as {"controls": {"kc": 3}})
    if SCHEMAS[path] not in (ControlsBody, UpdateBody, SaveBody) or not isinstance(body, dict):
        return False
    return "controls" not in body or not set(body) <= _ENVELOPES[path]


def validate_body(path: str, body: Any) -> _Body:
    """The body of ``POST path`` as its model (:data:`SCHEMAS`).

    Raises
    ------
    ParameterError
        Naming the field as the page sends it.
    """
    model = SCHEMAS[path]
    if _bare_controls(path, body):
        body = {"controls": body}
    if not isinstance(body, dict):
        raise ParameterError(path.rsplit("/", 1)[1], type(body).__name__,
                             f"must be a JSON object: send {model.shape}")
    try:
        return model.model_validate(body)
    except ValidationError as exc:
        raise _refusal(model, exc) from None


_REASONS = {
    "point": "must be [re, im], two numbers",
    "plane": 'must be "s" or "z"',
    "target": "must be one of ['pybricks', 'ev3dev', 'c']",
    "name": "must be a file name",
    "key": "must be the map's key (a string)",
    "have": 'must be {"ident": KEY}',
    "family": 'must be {"name": ..., "method": ..., "params": {...}}',
    "drag": 'must be {"index": I, "point": [re, im], "plane": "s" | "z"}: a zero or pole of '
            'the family',
    "text": "must be the file's text",
}


def _refusal(model: type[_Body], exc: ValidationError) -> ParameterError:
    """The first error as the user sees it: a ParameterError raised by a validator as it was;
    else the field's path (``targets.gain_margin_db``) and what it must be."""
    err = exc.errors(include_url=False)[0]
    cause = (err.get("ctx") or {}).get("error")
    loc = [str(p) for p in err["loc"] if not isinstance(p, int)]
    if isinstance(cause, ParameterError):
        if len(loc) > 1 and cause.name == loc[-1]:  # a nested field: its whole path
            return ParameterError(".".join(loc), cause.value, cause.reason)
        return cause
    top = loc[0] if loc else ""
    if err["type"] == "extra_forbidden":
        where = ".".join(loc)
        return ParameterError(where[:40], _short(err.get("input")),
                              f"unknown field: send {_shape_of(model, loc)}")
    if err["type"] == "missing":
        return ParameterError(".".join(loc), None, f"is missing: send {_shape_of(model, loc)}")
    return ParameterError(".".join(loc), _short(err.get("input")),
                          _REASONS.get(top, err["msg"].lower()))


def _shape_of(model: type[_Body], loc: list[str]) -> str:
    inner = model.model_fields.get(loc[0]).annotation if len(loc) > 1 and loc[0] in \
        model.model_fields else None
    if isinstance(inner, type) and issubclass(inner, _Body):
        return inner.shape
    return model.shape


def _short(v: Any) -> Any:
    text = str(v)
    return v if len(text) <= 40 else text[:40] + "..."
