"""The studio's answers: every response a JSON body with the page's headers, every refusal a
:class:`Refused` (status and message, and the control at fault when there is one)."""

from __future__ import annotations

from typing import Any

from starlette.responses import JSONResponse, Response

from ev3drive.apps.studio.controls import CONTROL_SPECS, TIMING_FIELDS
from ev3drive.encoding import compact_bytes

__all__ = ["Refused", "error", "ok", "field_of", "HEADERS"]

# The page may talk to this server only: no CDN, no fonts, no beacons, even by mistake.
_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
        "connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; "
        "form-action 'none'; frame-ancestors 'none'")
HEADERS = {"Cache-Control": "no-store", "X-Content-Type-Options": "nosniff",
           "Content-Security-Policy": _CSP, "Referrer-Policy": "no-referrer"}
#: Error names (the lab's labels, or field names from the library) -> the control to highlight.
_LABEL_TO_FIELD = {
    **{s.label: s.name for s in CONTROL_SPECS}, **{s.name: s.name for s in CONTROL_SPECS},
    "mode": "mode", "disturbance (SW5)": "disturbance",
    # the timing control's fields: timing.gap_prob -> the page's box timing_gap_prob
    **{f"timing.{k}": f"timing_{k}" for k in (*TIMING_FIELDS, "kind")},
    # the margin targets' boxes
    **{f"targets.{k}": f"target_{k}" for k in ("gain_margin_db", "phase_margin_deg")}}


def field_of(name: str) -> str | None:
    """The page's box of an error's name (``family.fb.kc`` -> ``family_fb_kc``), if any."""
    if name.startswith("family."):
        return "family_" + name[len("family."):].replace(".", "_")
    return _LABEL_TO_FIELD.get(name)


class Refused(Exception):
    """A request the server refuses with 4xx/5xx and a message."""

    def __init__(self, status: int, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.field = field


def error(status: int, message: str, field: str | None = None,
          headers: dict[str, str] | None = None) -> JSONResponse:
    data: dict[str, Any] = {"error": message, "status": status}
    if field:
        data["field"] = field
    return JSONResponse(data, status_code=status, headers={**HEADERS, **(headers or {})})


def ok(data: Any) -> Response:
    # the views are plain lists and floats already: encoded as they are (the standard encoder
    # took a third of an update's server time)
    return Response(compact_bytes(data), media_type="application/json", headers=HEADERS)


