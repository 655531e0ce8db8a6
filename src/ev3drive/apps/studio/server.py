"""The studio's local web server: Starlette on uvicorn, the page plus a small JSON API.

Routes
------
``GET /``, ``GET /static/{app.js,style.css,vendor/uPlot...}``
    The page; every script and style comes from the package itself (uPlot is vendored).
``GET /api/schema``
    The controls' table (labels, units, ranges, defaults).
``POST /api/update``
    Controls (or ``{"controls": ..., "have": {"ident": KEY}}``) -> every view
    (:func:`ev3drive.apps.studio.views.update_views`; a view the page already holds is
    answered ``{"key": KEY, "same": true}``).
``POST /api/interval``
    Controls -> the feasible-Kc interval over the model box (heavy; cached).
``POST /api/identify``
    Controls -> least-squares fit of Km, Tm on the detailed robot's square-wave test (heavy).
``POST /api/locus_kc``
    ``{"controls": ..., "point": [re, im], "plane": "s"|"z", "near_kc": KC}`` -> ``{"kc": ...}``:
    the Kc whose closed-loop pole is nearest to the point (dragging a pole on the root locus or
    z-plane; :func:`ev3drive.analysis.locus.kc_for_pole`). With ``near_kc`` (a drag in
    progress) only gains within a factor 1.5 of it are searched, so the pole follows its branch,
    and ``at_edge`` says the answer stopped at that window's edge (ask again from there).
``POST /api/timing``
    ``{"controls": ..., "timing": {"kind": "fixed"|"jitter", "mean_ms", "sd_ms", "gap_prob",
    "gap_ms", "seed", "delay"}}`` -> the detailed robot's verification under that timing beside
    the fixed-Ts one (:func:`ev3drive.apps.studio.views.timing_view`, as ``ev3drive verify
    --timing``); a refused field is named ``timing.FIELD``.
``POST /api/map``
    ``{"text": MAP_JSON, "name": ...}`` -> the pass-rate map of ``ev3drive map --out`` drawn per
    delay (:func:`ev3drive.apps.studio.mapview.load_map`), with its ``key``.
``POST /api/map_cell``
    ``{"key": KEY, "controls": ..., "delay": 0|1}`` -> the map's cell holding the current
    design (:func:`ev3drive.apps.studio.mapview.map_cell`).
``POST /api/family``
    ``{"controls": ..., "family": {"name": "lead", "method": "tustin", "params": {...}}}`` ->
    the family's design (its rule over the box for parameters not given), its certificate
    over the box and the linear loop's step and triangle responses
    (:func:`ev3drive.apps.studio.views.family_view`; heavy: the certificate takes 0.2-0.3 s).
``POST /api/save``
    Controls -> ``{"toml": ..., "filename": ...}``, a file ``ev3drive simulate --params`` reads;
    in a lab also ``"lab": {"file": ..., "saved": ...}``, the design recorded in ``lab.toml``
    (:mod:`ev3drive.apps.studio.labstate`; ``/api/schema`` then carries ``lab`` too).
``POST /api/load``
    ``{"text": ..., "name": ...}`` -> ``{"controls": ..., "notes": [...]}``.
``POST /api/export``
    Controls -> the discrete controllers' coefficients.
``POST /api/programs``
    ``{"controls": ..., "target": "pybricks"|"ev3dev"|"c"}`` -> the files ``ev3drive export``
    writes for that target.

What the server refuses, always as a JSON body ``{"error": MESSAGE, "status": CODE}``
(``"field"`` names the control at fault when there is one):

* a ``Host`` that is not the loopback address when bound to it (DNS rebinding), and a request
  whose ``Origin`` is not the studio's own page: 403, before anything is read or computed;
* a POST whose ``Content-Type`` is not ``application/json``: 415 (a form or ``text/plain``
  POST is what a page of another origin can send without asking);
* a body over :data:`MAX_BODY_BYTES`: 413 (refused from its ``Content-Length`` unread, or
  while streaming); JSON that does not parse, nests deeper than :data:`MAX_JSON_DEPTH` or holds
  a value the controls refuse (``"9^999"``): 400;
* an unknown path: 404; a method a path does not take (``TRACE``, ``PUT``...): 405;
* a request not received within :data:`READ_TIMEOUT_S` of its first byte: 408 and closed (a
  connection that sends nothing is closed after that time too, and an idle one between
  requests after :data:`IDLE_TIMEOUT_S`);
* a heavy job (identify, interval, programs, family) while :data:`HEAVY_SLOTS` are busy for
  more than :data:`HEAVY_QUEUE_S`, or one that runs past :data:`HEAVY_TIMEOUT_S`: 503.

A request that carries ``X-Studio-Client`` and ``X-Studio-Seq`` headers is *superseded* when a
newer one (larger sequence number) of the same client arrived before it started computing: it
is answered 409 at once instead of computed, so a drag always converges on its last value.
The server sends no ``Server`` banner. A design that is unstable or infeasible is a result
(its verdicts say so), never an error. A bug would be answered 500 with a one-line message and
logged, and the server keeps serving; the tests fuzz every endpoint so that none is.
"""

from __future__ import annotations

import asyncio
import functools
import json
import logging
import re
import socket
import threading
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable
from importlib import resources
from typing import Any

import anyio
import h11
import uvicorn
from starlette.applications import Starlette
from starlette.requests import ClientDisconnect, Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route
from starlette.types import ASGIApp, Receive, Scope, Send
from uvicorn.protocols.http.h11_impl import H11Protocol

from ev3drive.apps.studio.autofit import identify_view
from ev3drive.apps.studio.controls import (
    CONTROL_SPECS,
    TIMING_FIELDS,
    Controls,
    controls_schema,
    export_controllers,
    export_programs,
    finite_number,
    load_design,
    parse_controls,
    parse_family,
    parse_timing_controls,
    save_toml,
)
from ev3drive.apps.studio.labstate import StudioLab, lab_save, lab_schema
from ev3drive.apps.studio.mapview import load_map, map_cell
from ev3drive.apps.studio.views import (
    family_view,
    interval_view,
    timing_view,
    update_views,
    warm_up,
)
from ev3drive.encoding import jsonable
from ev3drive.errors import Ev3DriveError, ParameterError

__all__ = ["StudioServer", "make_server", "start_background", "MAX_BODY_BYTES",
           "MAX_JSON_DEPTH", "HEAVY_SLOTS", "HEAVY_QUEUE_S", "HEAVY_TIMEOUT_S",
           "READ_TIMEOUT_S", "IDLE_TIMEOUT_S", "create_app"]

log = logging.getLogger("ev3drive.studio")

#: Largest request body accepted (a parameter file is a few kB).
MAX_BODY_BYTES = 1_000_000
#: Deepest JSON nesting accepted: a design is two levels deep; 200k levels crash a parser.
MAX_JSON_DEPTH = 16
#: Heavy jobs (identification 1-5 s, an uncached wide-box interval 2-3 s) that run at once:
#: the machine the lab uses has 2 cores, and the views of every other client need one.
HEAVY_SLOTS = 1
#: How long a heavy job waits for a slot before it is answered 503, s.
HEAVY_QUEUE_S = 15.0
#: How long a heavy job may run before its request is answered 503, s (the worst case the
#: issue measured is 5.4 s; the library call cannot be interrupted, so its thread finishes and
#: only then frees the slot).
HEAVY_TIMEOUT_S = 30.0
#: A request's head and body must arrive within this time of its first byte, s (the page's
#: largest request is a parameter file of a few kB, over loopback).
READ_TIMEOUT_S = 10.0
#: An idle connection is closed after this long between requests, s (uvicorn's keep-alive).
IDLE_TIMEOUT_S = 5.0
#: Threads computing views at once (light jobs): more only adds GIL contention on 2 cores.
LIGHT_THREADS = 4

_STATIC = {
    "index.html": "text/html; charset=utf-8",
    "app.js": "text/javascript; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
    "vendor/uPlot.iife.min.js": "text/javascript; charset=utf-8",
    "vendor/uPlot.min.css": "text/css; charset=utf-8",
    "vendor/LICENSE": "text/plain; charset=utf-8",
}
# The page may talk to this server only: no CDN, no fonts, no beacons, even by mistake.
_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
        "connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; "
        "form-action 'none'; frame-ancestors 'none'")
_HEADERS = {"Cache-Control": "no-store", "X-Content-Type-Options": "nosniff",
            "Content-Security-Policy": _CSP, "Referrer-Policy": "no-referrer"}
_LOOPBACK = {"127.0.0.1", "localhost", "::1", "[::1]"}
#: Error names (the lab's labels, or field names from the library) -> the control to highlight.
_LABEL_TO_FIELD = {
    **{s.label: s.name for s in CONTROL_SPECS}, **{s.name: s.name for s in CONTROL_SPECS},
    "mode": "mode", "disturbance (SW5)": "disturbance",
    # the timing control's fields: timing.gap_prob -> the page's box timing_gap_prob
    **{f"timing.{k}": f"timing_{k}" for k in (*TIMING_FIELDS, "kind")}}


def _field_of(name: str) -> str | None:
    """The page's box of an error's name (``family.fb.kc`` -> ``family_fb_kc``), if any."""
    if name.startswith("family."):
        return "family_" + name[len("family."):].replace(".", "_")
    return _LABEL_TO_FIELD.get(name)


class _Refused(Exception):
    """A request the server refuses with 4xx/5xx and a message."""

    def __init__(self, status: int, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.field = field


def _error(status: int, message: str, field: str | None = None,
           headers: dict[str, str] | None = None) -> JSONResponse:
    data: dict[str, Any] = {"error": message, "status": status}
    if field:
        data["field"] = field
    return JSONResponse(data, status_code=status, headers={**_HEADERS, **(headers or {})})


def _ok(data: Any) -> Response:
    # The views are plain lists and floats already: encoding them directly saves jsonable's
    # walk over every number (24 of 36 ms for a 180 kB answer). Anything json refuses (a NumPy
    # integer, a nan or inf) goes through encoding.jsonable, which makes numbers and nulls.
    try:
        text = json.dumps(data, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError):
        text = json.dumps(jsonable(data), allow_nan=False, separators=(",", ":"))
    return Response(text.encode(), media_type="application/json", headers=_HEADERS)


# --- request checks ---------------------------------------------------------------------------


#: ``Host`` = host [":" port] (RFC 9110 7.2): an IP literal in brackets, or a name / IPv4
#: address; anything after the brackets but a port (``[::1]evil.com``) is not a Host.
_HOST = re.compile(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+)(?::[0-9]{1,5})?")


def _host_name(host: str) -> str | None:
    """The host part of a ``Host`` header, lower-cased, or None when it is not one."""
    m = _HOST.fullmatch(host)
    return m.group(1).lower() if m else None


class _Guard:
    """ASGI middleware: Host and Origin checks before any route runs, and no 500 tracebacks.

    ``Origin`` is sent by browsers on every cross-origin request and on same-origin POSTs; when
    present it must be this server's own ``http://HOST:PORT`` (with a loopback host when bound
    to loopback). Requests without it (curl, the tests) pass: they are not a web page acting on
    a visitor's behalf.
    """

    def __init__(self, app: ASGIApp, loopback_only: bool) -> None:
        self.app = app
        self.loopback_only = loopback_only

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1")
                   for k, v in scope.get("headers", [])}
        host = headers.get("host", "").strip()
        refusal: JSONResponse | None = None
        if self.loopback_only and _host_name(host) not in _LOOPBACK:
            refusal = _error(403, f"Host {host[:80]!r} refused: the studio answers requests for "
                                  "127.0.0.1 only")
        origin = headers.get("origin")
        if refusal is None and origin is not None and origin != f"http://{host}":
            refusal = _error(403, f"Origin {origin[:80]!r} refused: only the studio's own page "
                                  f"(http://{host[:80]}) may call it")
        if refusal is not None:
            await refusal(scope, receive, send)
            return
        await self.app(scope, receive, send)


async def _read_json(request: Request) -> Any:
    ctype = request.headers.get("content-type", "")
    if ctype.split(";", 1)[0].strip().lower() != "application/json":
        raise _Refused(415, f"Content-Type {ctype[:60]!r} refused: send application/json")
    length = request.headers.get("content-length")
    if length is not None:
        try:
            n = int(length)
        except ValueError:
            raise _Refused(400, f"Content-Length {length[:40]!r} is not a number") from None
        if n > MAX_BODY_BYTES:  # refused unread
            raise _Refused(413, f"request body of {n} bytes refused (at most {MAX_BODY_BYTES} "
                                "bytes)")
    chunks: list[bytes] = []
    size = 0
    try:
        async for chunk in request.stream():  # a chunked body has no length: count it
            size += len(chunk)
            if size > MAX_BODY_BYTES:
                raise _Refused(413, f"request body over {MAX_BODY_BYTES} bytes refused")
            chunks.append(chunk)
    except ClientDisconnect:  # the client left (or was timed out) mid-body: nobody to answer
        raise _Refused(400, "the client disconnected before sending the whole body") from None
    raw = b"".join(chunks)
    if not raw.strip():
        raise _Refused(400, "the request body is empty: send a JSON object")
    try:
        data = json.loads(raw.decode("utf-8"), parse_constant=_refuse_constant)
    except RecursionError:
        raise _Refused(400, f"the request body is not JSON this server reads: nested more than "
                            f"{MAX_JSON_DEPTH} levels") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise _Refused(400, f"the request body is not JSON: {str(exc)[:160]}") from None
    if _depth(data) > MAX_JSON_DEPTH:
        raise _Refused(400, f"the request body is not JSON this server reads: nested more than "
                            f"{MAX_JSON_DEPTH} levels")
    return data


def _depth(obj: Any) -> int:
    """Nesting depth of parsed JSON, iteratively (a recursive walk would itself overflow)."""
    deepest, stack = 0, [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict | list):
            deepest = max(deepest, d)
            if d > MAX_JSON_DEPTH:
                return d
            stack.extend((v, d + 1) for v in (o.values() if isinstance(o, dict) else o))
    return deepest


def _refuse_constant(name: str) -> float:
    # JSON has no NaN/Infinity; Python's parser accepts them unless told otherwise.
    raise ValueError(f"{name} is not a number JSON allows")


# --- the jobs ---------------------------------------------------------------------------------


def _controls_of(body: Any) -> Controls:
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
    return update_views(_controls_of(body))


def _api_save(body: Any) -> dict[str, Any]:
    c = _controls_of(body)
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
_POST: dict[str, tuple[Callable[[Any], dict[str, Any]], bool]] = {
    "/api/update": (_api_update, False),
    "/api/interval": (lambda b: interval_view(_controls_of(b)), True),
    "/api/identify": (lambda b: identify_view(_controls_of(b)), True),
    "/api/locus_kc": (_api_locus_kc, False),
    "/api/save": (_api_save, False),
    "/api/load": (_api_load, False),
    "/api/export": (lambda b: export_controllers(_controls_of(b)), False),
    "/api/programs": (_api_programs, True),
    # two runs of the verification (a few tens of ms): light, like an update
    "/api/timing": (_api_timing, False),
    "/api/map": (_api_map, False),
    "/api/family": (_api_family, True),
    "/api/map_cell": (_api_map_cell, False),
}


class _Sequencer:
    """The newest sequence number seen per client (bounded: old clients are forgotten)."""

    def __init__(self, size: int = 256) -> None:
        self._latest: OrderedDict[str, int] = OrderedDict()
        self._lock = threading.Lock()
        self._size = size

    def see(self, client: str, seq: int) -> None:
        with self._lock:
            if seq > self._latest.get(client, -1):
                self._latest[client] = seq
            self._latest.move_to_end(client)
            while len(self._latest) > self._size:
                self._latest.popitem(last=False)

    def superseded(self, client: str, seq: int) -> bool:
        with self._lock:
            return self._latest.get(client, -1) > seq


def _sequence(request: Request) -> tuple[str, int] | None:
    client = request.headers.get("x-studio-client")
    seq = request.headers.get("x-studio-seq")
    if client is None or seq is None:
        return None
    # isdigit() alone takes Unicode digits ("\u00b2") that int() refuses: ASCII only
    if len(client) > 64 or not (seq.isascii() and seq.isdigit()) or len(seq) > 15:
        raise _Refused(400, "X-Studio-Client must be at most 64 characters and X-Studio-Seq a "
                            "whole number")
    return client, int(seq)


class _Jobs:
    """Runs the blocking library calls in threads: light ones on a small pool, heavy ones one
    (:data:`HEAVY_SLOTS`) at a time with a queue limit and a time limit."""

    def __init__(self) -> None:
        self.light = anyio.CapacityLimiter(LIGHT_THREADS)
        # a threading semaphore, held by the worker thread itself: a job whose request timed
        # out keeps its slot until its thread really ends, so the cap bounds the CPU work
        self.heavy = threading.BoundedSemaphore(HEAVY_SLOTS)
        self.sequencer = _Sequencer()
        self.heavy_limiter = anyio.CapacityLimiter(HEAVY_SLOTS + 8)  # threads waiting + running

    async def run(self, job: Callable[[Any], dict[str, Any]], heavy: bool, body: Any,
                  seq: tuple[str, int] | None) -> dict[str, Any]:
        if seq is not None:
            self.sequencer.see(*seq)

        def work() -> dict[str, Any]:
            if seq is not None and self.sequencer.superseded(*seq):
                raise _Refused(409, "superseded by a newer request of the same page")
            if not heavy:
                return job(body)
            if not self.heavy.acquire(timeout=HEAVY_QUEUE_S):
                raise _Refused(503, f"busy: {HEAVY_SLOTS} heavy job(s) already running for "
                                    f"more than {HEAVY_QUEUE_S:g} s; try again",)
            try:
                if seq is not None and self.sequencer.superseded(*seq):
                    raise _Refused(409, "superseded by a newer request of the same page")
                return job(body)
            finally:
                self.heavy.release()

        if not heavy:
            return await anyio.to_thread.run_sync(work, limiter=self.light)
        try:
            with anyio.fail_after(HEAVY_QUEUE_S + HEAVY_TIMEOUT_S):
                return await anyio.to_thread.run_sync(work, limiter=self.heavy_limiter,
                                                      abandon_on_cancel=True)
        except TimeoutError:
            raise _Refused(503, f"the job ran longer than {HEAVY_TIMEOUT_S:g} s and was "
                                "abandoned; try a narrower model box") from None


# --- routes -----------------------------------------------------------------------------------


def _static(name: str) -> bytes:
    return (resources.files("ev3drive.apps.studio") / "static" / name).read_bytes()


_Endpoint = Callable[[Request], Awaitable[Response]]


def _answered(endpoint: _Endpoint) -> _Endpoint:
    """Every failure of ``endpoint`` as a JSON answer, caught here rather than by Starlette's
    error middleware (which re-raises, so uvicorn would log a traceback per bad request)."""

    @functools.wraps(endpoint)
    async def wrapped(request: Request) -> Response:
        try:
            return await endpoint(request)
        except _Refused as exc:
            extra = {"Retry-After": "2"} if exc.status == 503 else None
            return _error(exc.status, exc.message, exc.field, extra)
        except ParameterError as exc:
            return _error(400, str(exc), _field_of(str(exc.name)))
        except Ev3DriveError as exc:
            return _error(400, str(exc))
        except Exception as exc:  # a bug: answer briefly, log the details, keep serving
            log.error("studio: %s %s failed", request.method, request.url.path[:80],
                      exc_info=(type(exc), exc, exc.__traceback__))
            return _error(500, f"internal error ({type(exc).__name__}); the server keeps "
                               "running")

    return wrapped


async def _not_found(request: Request, exc: Exception) -> Response:
    return _error(404, f"no such page: {request.url.path[:80]}")


async def _not_allowed(request: Request, exc: Exception) -> Response:
    return _error(405, f"method {request.method[:20]} not allowed on {request.url.path[:80]}")


def create_app(loopback_only: bool = True, lab: StudioLab | None = None) -> ASGIApp:
    """Return the studio's ASGI application (wrapped in the Host/Origin guard); with ``lab``
    its controls start from the lab and Save records the design in it
    (:mod:`ev3drive.apps.studio.labstate`)."""
    jobs = _Jobs()
    posts = _POST if lab is None else {
        **_POST, "/api/save": (lab_save(_api_save, _controls_of, lab), False)}

    @_answered
    async def page(request: Request) -> Response:
        path = request.url.path
        if request.method not in ("GET", "HEAD"):
            raise _Refused(405, f"method {request.method[:20]} not allowed on {path[:80]}")
        name = "index.html" if path in ("/", "/index.html") else path[len("/static/"):]
        if name not in _STATIC or not (path.startswith("/static/") or name == "index.html"):
            raise _Refused(404, f"no such page: {path[:80]}")
        return Response(_static(name), media_type=_STATIC[name], headers=_HEADERS)

    @_answered
    async def schema(request: Request) -> Response:
        if request.method not in ("GET", "HEAD"):
            raise _Refused(405, f"method {request.method[:20]} not allowed on /api/schema")
        return _ok(controls_schema() if lab is None else lab_schema(controls_schema(), lab))

    @_answered
    async def api(request: Request) -> Response:
        path = request.url.path
        entry = posts.get(path)
        if entry is None:
            raise _Refused(404, f"no such API: {path[:80]}")
        if request.method != "POST":
            raise _Refused(405, f"{path} needs POST (got {request.method[:20]})")
        seq = _sequence(request)
        body = await _read_json(request)
        result = await jobs.run(entry[0], entry[1], body, seq)
        resp = _ok(result)
        if seq is not None:
            resp.headers["X-Studio-Seq"] = str(seq[1])
        return resp

    @_answered
    async def other(request: Request) -> Response:
        raise _Refused(404, f"no such page: {request.url.path[:80]}")

    async def favicon(request: Request) -> Response:
        return Response(b"", status_code=204, headers=_HEADERS)

    every = ["GET", "HEAD", "POST", "PUT", "DELETE", "PATCH", "OPTIONS", "TRACE", "CONNECT"]
    app = Starlette(
        routes=[Route("/", page, methods=every), Route("/index.html", page, methods=every),
                Route("/static/{name:path}", page, methods=every),
                Route("/favicon.ico", favicon, methods=["GET", "HEAD"]),
                Route("/api/schema", schema, methods=every),
                Route("/api/{name:path}", api, methods=every),
                Route("/{rest:path}", other, methods=every)],
        exception_handlers={404: _not_found, 405: _not_allowed})
    return _Guard(app, loopback_only)


# --- the server -------------------------------------------------------------------------------


def _json_400(msg: str) -> bytes:
    return json.dumps({"error": f"not a valid HTTP/1.1 request ({msg.rstrip('.')})",
                       "status": 400}).encode()


class _JSONh11(H11Protocol):
    """uvicorn's h11 protocol with a read timeout, and JSON bodies on its own refusals.

    * A request (its head and body) must arrive within :attr:`read_timeout_s` of its first
      byte, and a new connection must send one within that time of opening: a client that
      sends a byte a minute, or opens a socket and stays silent, no longer holds a connection
      (and its buffers) forever. Between requests uvicorn's keep-alive timeout applies.
      A request cut off mid-way is answered 408 and closed; a connection that sent nothing is
      closed silently (a browser's pre-opened socket).
    * A request it cannot parse (a garbage request line, ``Content-Length: abc``) is answered
      with a JSON body like every other error, instead of plain text.
    """

    #: set per server (:class:`StudioServer` makes a subclass with its own value)
    read_timeout_s: float = 10.0

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._read_timer: asyncio.TimerHandle | None = None
        self._started = False  # bytes of the current request have arrived
        self._arm_read()

    def _arm_read(self) -> None:
        if self._read_timer is None:
            self._read_timer = self.loop.call_later(self.read_timeout_s, self._read_timed_out)

    def _disarm_read(self) -> None:
        if self._read_timer is not None:
            self._read_timer.cancel()
            self._read_timer = None

    def data_received(self, data: bytes) -> None:  # noqa: D102 - asyncio's hook
        self._arm_read()  # from the request's first byte (no-op while a timer runs)
        self._started = True
        super().data_received(data)
        if self.conn.their_state not in (h11.IDLE, h11.SEND_BODY):
            # the request is complete (DONE), or the connection is ending: no more reading
            self._disarm_read()
            self._started = False

    def connection_lost(self, exc: Exception | None) -> None:  # noqa: D102 - asyncio's hook
        self._disarm_read()
        super().connection_lost(exc)

    def _read_timed_out(self) -> None:
        self._read_timer = None
        if self.transport.is_closing():
            return
        if self._started and (self.cycle is None or self.cycle.response_complete
                              or not self.cycle.response_started):
            body = json.dumps({"error": f"request not received within {self.read_timeout_s:g}"
                                        " s; connection closed", "status": 408}).encode()
            # written past h11: the request never completed, so h11 cannot frame a response
            self.transport.write(b"HTTP/1.1 408 Request Timeout\r\ncontent-type: "
                                 b"application/json\r\nconnection: close\r\ncontent-length: "
                                 + str(len(body)).encode() + b"\r\n\r\n" + body)
        self.transport.close()

    def send_400_response(self, msg: str) -> None:  # noqa: D102 - uvicorn's hook
        body = _json_400(msg)
        headers = [(b"content-type", b"application/json"), (b"connection", b"close"),
                   (b"content-length", str(len(body)).encode())]
        for event in (h11.Response(status_code=400, headers=headers, reason=b"Bad Request"),
                      h11.Data(data=body), h11.EndOfMessage()):
            self.transport.write(self.conn.send(event))
        self.transport.close()


class StudioServer:
    """The studio's HTTP server: uvicorn (h11) serving :func:`create_app` on a bound socket.

    Parameters
    ----------
    host : str
        Address to bind; ``127.0.0.1`` keeps the studio on this machine.
    port : int
        TCP port; 0 picks a free one (see :attr:`url`).
    lab : StudioLab, optional
        The lab the studio serves (:func:`ev3drive.apps.studio.labstate.studio_lab`).
    read_timeout_s : float
        A request (head and body) must arrive within this time of its first byte, and a new
        connection must start one within it: a slow or silent client is then closed.
    idle_timeout_s : float
        How long a connection may stay idle between requests (uvicorn's keep-alive timeout).

    Raises
    ------
    ParameterError
        For a port outside ``[0, 65535]``.
    OSError
        When the address cannot be bound (port in use).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8050,
                 lab: StudioLab | None = None, *,
                 read_timeout_s: float = READ_TIMEOUT_S,
                 idle_timeout_s: float = IDLE_TIMEOUT_S) -> None:
        if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
            raise ParameterError("--port", port, "must be an integer in [0, 65535]")
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError:
            sock.close()
            raise
        # the stdlib server listened with a backlog of 5, which reset bursts of 20 connections
        sock.listen(2048)
        sock.setblocking(False)
        self._sock = sock
        self.loopback_only = host in _LOOPBACK
        self.server_address = sock.getsockname()
        protocol = type("_StudioH11", (_JSONh11,), {"read_timeout_s": float(read_timeout_s)})
        config = uvicorn.Config(
            create_app(self.loopback_only, lab), http=protocol, ws="none", lifespan="off",
            log_config=None, access_log=False, server_header=False, date_header=False,
            timeout_keep_alive=idle_timeout_s, timeout_graceful_shutdown=2)
        self._server = uvicorn.Server(config)
        # set when the serve loop has returned; uvicorn's own ``started`` is never reset, so a
        # wait on it ran to its bound every time (5 s a shutdown)
        self._serving = False
        self._done = threading.Event()

    @property
    def url(self) -> str:
        """The page's address."""
        host, port = self.server_address[:2]
        shown = f"[{host}]" if ":" in str(host) else host
        return f"http://{shown}:{port}/"

    @property
    def started(self) -> bool:
        """True once uvicorn accepts connections."""
        return bool(self._server.started)

    @property
    def stopped(self) -> bool:
        """True once a serve loop that was started has returned."""
        return self._done.is_set()

    def serve_forever(self) -> None:
        """Serve until :meth:`shutdown` (or Ctrl-C, when called from the main thread)."""
        self._serve(lambda: self._server.run(sockets=[self._sock]))

    def _serve(self, run: Callable[[], object]) -> None:
        self._serving = True
        try:
            run()
        finally:
            self._done.set()

    def shutdown(self) -> None:
        """Ask the server to stop and wait until its serve loop has returned (5 s at most:
        uvicorn gives a request in flight 2 s, then closes it)."""
        self._server.should_exit = True
        if self._serving:
            self._done.wait(5.0)

    def server_close(self) -> None:
        """Close the listening socket."""
        self._sock.close()


def make_server(host: str = "127.0.0.1", port: int = 8050, lab: StudioLab | None = None,
                **timeouts: float) -> StudioServer:
    """Create (bind) the studio server, in ``lab`` when given; call ``serve_forever()``.

    ``timeouts``: ``read_timeout_s`` and ``idle_timeout_s`` of :class:`StudioServer`."""
    return StudioServer(host, port, lab, **timeouts)


def start_background(host: str = "127.0.0.1", port: int = 0, *, warm: bool = True,
                     lab: StudioLab | None = None, **timeouts: float
                     ) -> tuple[StudioServer, threading.Thread]:
    """Start the studio in a daemon thread (tests and benchmarks); stop it with ``shutdown()``.

    With ``warm`` the default views are computed first (:func:`~.views.warm_up`), so the first
    page load is not slowed by loading the compiled simulator.

    Returns
    -------
    server : StudioServer
        ``server.url`` is the page's address.
    thread : threading.Thread
    """
    srv = make_server(host, port, lab, **timeouts)
    if warm:
        warm_up()

    def run() -> None:
        srv._serve(lambda: asyncio.run(srv._server.serve(sockets=[srv._sock])))

    th = threading.Thread(target=run, name="ev3drive-studio", daemon=True)
    th.start()
    end = time.monotonic() + 10.0
    while not srv.started and th.is_alive() and time.monotonic() < end:
        time.sleep(0.005)
    return srv, th
