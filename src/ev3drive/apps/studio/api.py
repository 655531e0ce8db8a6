"""The studio's JSON API: each ``POST /api/NAME`` body validated into its model
(:mod:`ev3drive.apps.studio.schemas`, one per route) and answered by its view
(:data:`POST_JOBS`: path -> job, and whether it is heavy). A job receives the validated model,
never the raw JSON."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ev3drive.apps.studio.autofit import identify_view
from ev3drive.apps.studio.controls import (
    CONTROL_SPECS,
    Controls,
    export_controllers,
    export_programs,
    load_design,
    parse_family,
    save_toml,
)
from ev3drive.apps.studio.mapview import load_map, map_cell
from ev3drive.apps.studio.schemas import (
    FamilyBody,
    LoadBody,
    LocusKcBody,
    MapBody,
    MapCellBody,
    ProgramsBody,
    SaveBody,
    TimingBody,
    UpdateBody,
    validate_body,
)
from ev3drive.apps.studio.views import family_view, interval_view, timing_view, update_views
from ev3drive.design.families import s_of_z
from ev3drive.errors import ParameterError

__all__ = ["POST_JOBS", "controls_of", "api_save", "validate_body"]


def controls_of(body: Any) -> Controls:
    """The controls of a validated body."""
    return body.controls


def _api_update(b: UpdateBody) -> dict[str, Any]:
    have = {"ident": b.have.ident} if b.have.ident is not None else {}
    return update_views(b.controls, have, b.targets.model_dump())


def api_save(b: SaveBody) -> dict[str, Any]:
    c = b.controls
    return {"toml": save_toml(c), "filename": f"ev3drive-{c.mode}-Kc{c.kc:g}.toml"}


def _api_load(b: LoadBody) -> dict[str, Any]:
    c, notes = load_design(b.text, b.name)
    return {"controls": c.to_dict(), "notes": notes}


_KC_SPEC = next(sp for sp in CONTROL_SPECS if sp.name == "kc")
#: The largest factor one answer of a drag moves Kc (the pole follows its branch).
_DRAG_RATIO = 1.5


def _api_locus_kc(b: LocusKcBody) -> dict[str, Any]:
    from ev3drive.analysis.locus import kc_for_pole

    c, near = b.controls, b.near_kc
    kc = kc_for_pole(c.km, c.tm_s, c.ts_s, complex(*b.point), plane=b.plane,
                     kc_lo=_KC_SPEC.lo, kc_hi=_KC_SPEC.hi, near_kc=near, max_ratio=_DRAG_RATIO)
    if near is not None:
        # the gain stopped at the edge of this step's window: the pointer is further along
        # the branch, and the page asks again from here
        up, down = near * _DRAG_RATIO, near / _DRAG_RATIO
        edge = ((up < _KC_SPEC.hi and kc >= up * (1 - 1e-9))
                or (down > _KC_SPEC.lo and kc <= down * (1 + 1e-9)))
        return {"kc": kc, "at_edge": bool(edge)}
    return {"kc": kc}


def _api_timing(b: TimingBody) -> dict[str, Any]:
    timing, delay = b.timing
    return timing_view(b.controls, timing, delay)


def _api_family(b: FamilyBody) -> dict[str, Any]:
    design = parse_family(b.family, b.controls)
    if b.drag is not None:
        # a zero or pole dragged on the locus: the family's own parameters follow it
        try:
            point = complex(*b.drag.point)
            if b.drag.plane == "z":  # the z-plane point stands for s = ln(z) / Ts
                point = s_of_z(point, design.ts_s)
            design = design.with_singularity_at(b.drag.index, point)
        except ParameterError as exc:
            name = exc.name if exc.name.startswith("drag") else f"family.{exc.name}"
            raise ParameterError(name, exc.value, exc.reason) from None
    return family_view(b.controls, design)


def _api_map(b: MapBody) -> dict[str, Any]:
    return load_map(b.text, b.name)


def _api_map_cell(b: MapCellBody) -> dict[str, Any]:
    c = b.controls
    return map_cell(b.key, c.kc, c.ts_s, b.delay)


def _api_programs(b: ProgramsBody) -> dict[str, Any]:
    return export_programs(b.controls, b.target)


#: path -> (job of the validated body, heavy)
POST_JOBS: dict[str, tuple[Callable[[Any], dict[str, Any]], bool]] = {
    "/api/update": (_api_update, False),
    "/api/interval": (lambda b: interval_view(b.controls), True),
    "/api/identify": (lambda b: identify_view(b.controls), True),
    "/api/locus_kc": (_api_locus_kc, False),
    "/api/save": (api_save, False),
    "/api/load": (_api_load, False),
    "/api/export": (lambda b: export_controllers(b.controls), False),
    "/api/programs": (_api_programs, True),
    # two runs of the verification (a few tens of ms): light, like an update
    "/api/timing": (_api_timing, False),
    "/api/map": (_api_map, False),
    "/api/family": (_api_family, True),
    "/api/map_cell": (_api_map_cell, False),
}
