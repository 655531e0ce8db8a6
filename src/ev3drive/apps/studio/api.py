"""The studio's JSON API: each ``POST /api/NAME`` body validated into the library's typed
inputs and answered by its view (:data:`POST_JOBS`: path -> job, and whether it is heavy)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ev3drive.apps.studio.autofit import identify_view
from ev3drive.apps.studio.controls import (
    CONTROL_SPECS,
    Controls,
    export_controllers,
    export_programs,
    finite_number,
    load_design,
    parse_controls,
    parse_family,
    parse_timing_controls,
    save_toml,
)
from ev3drive.apps.studio.mapview import load_map, map_cell
from ev3drive.apps.studio.views import family_view, interval_view, timing_view, update_views
from ev3drive.errors import ParameterError

__all__ = ["POST_JOBS", "controls_of", "api_save"]

def controls_of(body: Any) -> Controls:
    if isinstance(body, dict) and set(body) == {"controls"}:
        body = body["controls"]
    return parse_controls(body)


def _api_update(body: Any) -> dict[str, Any]:
    # {"controls": ..., "have": {"ident": KEY}} from the page, or the bare controls
    if isinstance(body, dict) and "have" in body and set(body) == {"controls", "have"}:
        have = body["have"]
        if not isinstance(have, dict) or any(
                not isinstance(k, str) or not isinstance(v, str) or len(v) > 64
                for k, v in have.items()) or set(have) - {"ident"}:
            raise ParameterError("have", str(have)[:40], 'must be {"ident": KEY}')
        return update_views(parse_controls(body["controls"]), have)
    return update_views(controls_of(body))


def api_save(body: Any) -> dict[str, Any]:
    c = controls_of(body)
    return {"toml": save_toml(c), "filename": f"ev3drive-{c.mode}-Kc{c.kc:g}.toml"}


def _api_load(body: Any) -> dict[str, Any]:
    if not isinstance(body, dict) or not isinstance(body.get("text"), str):
        raise ParameterError("load", type(body).__name__, 'send {"text": FILE_TEXT, "name": NAME}')
    name = body.get("name", "design.toml")
    if not isinstance(name, str) or len(name) > 255:
        raise ParameterError("name", str(name)[:40], "must be a file name")
    c, notes = load_design(body["text"], name)
    return {"controls": c.to_dict(), "notes": notes}


_KC_SPEC = next(sp for sp in CONTROL_SPECS if sp.name == "kc")
#: The largest factor one answer of a drag moves Kc (the pole follows its branch).
_DRAG_RATIO = 1.5


def _api_locus_kc(body: Any) -> dict[str, Any]:
    from ev3drive.analysis.locus import kc_for_pole

    if not isinstance(body, dict) or set(body) - {"controls", "point", "plane", "near_kc"}:
        raise ParameterError("locus_kc", type(body).__name__,
                             'send {"controls": {...}, "point": [re, im], "plane": "s" | "z", '
                             '"near_kc": KC}')
    pt = body.get("point")
    if not isinstance(pt, list) or len(pt) != 2:
        raise ParameterError("point", str(pt)[:40], "must be [re, im], two numbers")
    try:
        re_, im_ = (finite_number("point", v) for v in pt)
    except ParameterError:
        raise ParameterError("point", str(pt)[:40], "must be [re, im], two numbers") from None
    plane = body.get("plane", "s")
    near = body.get("near_kc")
    if near is not None:
        near = finite_number("near_kc", near)
        if not _KC_SPEC.lo <= near <= _KC_SPEC.hi:
            raise ParameterError("near_kc", near, f"must be in [{_KC_SPEC.lo:g}, "
                                 f"{_KC_SPEC.hi:g}] (a gain of the Kc control)")
    c = parse_controls(body.get("controls", {}))
    kc = kc_for_pole(c.km, c.tm_s, c.ts_s, complex(re_, im_), plane=plane,
                     kc_lo=_KC_SPEC.lo, kc_hi=_KC_SPEC.hi, near_kc=near, max_ratio=_DRAG_RATIO)
    if near is not None:
        # the gain stopped at the edge of this step's window: the pointer is further along
        # the branch, and the page asks again from here
        up, down = near * _DRAG_RATIO, near / _DRAG_RATIO
        edge = ((up < _KC_SPEC.hi and kc >= up * (1 - 1e-9))
                or (down > _KC_SPEC.lo and kc <= down * (1 + 1e-9)))
        return {"kc": kc, "at_edge": bool(edge)}
    return {"kc": kc}


def _api_timing(body: Any) -> dict[str, Any]:
    if not isinstance(body, dict) or set(body) - {"controls", "timing"} or "timing" not in body:
        raise ParameterError("timing", type(body).__name__,
                             'send {"controls": {...}, "timing": {"kind": ..., ...}}')
    timing, delay = parse_timing_controls(body["timing"])
    return timing_view(parse_controls(body.get("controls", {})), timing, delay)


def _api_family(body: Any) -> dict[str, Any]:
    if not isinstance(body, dict) or set(body) - {"controls", "family"} or "family" not in body:
        raise ParameterError("family", type(body).__name__,
                             'send {"controls": {...}, "family": {"name": ..., "params": {...}}}')
    c = parse_controls(body.get("controls", {}))
    return family_view(c, parse_family(body["family"], c))


def _api_map(body: Any) -> dict[str, Any]:
    if not isinstance(body, dict) or set(body) - {"text", "name"} or not isinstance(
            body.get("text"), str):
        raise ParameterError("map", type(body).__name__,
                             'send {"text": MAP_JSON_TEXT, "name": FILE_NAME}')
    name = body.get("name", "map.json")
    if not isinstance(name, str) or len(name) > 255:
        raise ParameterError("name", str(name)[:40], "must be a file name")
    return load_map(body["text"], name)


def _api_map_cell(body: Any) -> dict[str, Any]:
    if not isinstance(body, dict) or set(body) - {"key", "controls", "delay"}:
        raise ParameterError("map_cell", type(body).__name__,
                             'send {"key": KEY, "controls": {...}, "delay": 0 | 1}')
    delay = body.get("delay", 0)
    if delay not in (0, 1) or isinstance(delay, bool):
        raise ParameterError("timing.delay", delay, "must be 0 or 1 sample")
    c = parse_controls(body.get("controls", {}))
    return map_cell(body.get("key"), c.kc, c.ts_s, int(delay))


def _api_programs(body: Any) -> dict[str, Any]:
    if not isinstance(body, dict) or set(body) - {"controls", "target"}:
        raise ParameterError("programs", type(body).__name__,
                             'send {"controls": {...}, "target": "pybricks" | "ev3dev" | "c"}')
    return export_programs(parse_controls(body.get("controls", {})),
                           body.get("target", "pybricks"))


#: path -> (job, heavy)
POST_JOBS: dict[str, tuple[Callable[[Any], dict[str, Any]], bool]] = {
    "/api/update": (_api_update, False),
    "/api/interval": (lambda b: interval_view(controls_of(b)), True),
    "/api/identify": (lambda b: identify_view(controls_of(b)), True),
    "/api/locus_kc": (_api_locus_kc, False),
    "/api/save": (api_save, False),
    "/api/load": (_api_load, False),
    "/api/export": (lambda b: export_controllers(controls_of(b)), False),
    "/api/programs": (_api_programs, True),
    # two runs of the verification (a few tens of ms): light, like an update
    "/api/timing": (_api_timing, False),
    "/api/map": (_api_map, False),
    "/api/family": (_api_family, True),
    "/api/map_cell": (_api_map_cell, False),
}


