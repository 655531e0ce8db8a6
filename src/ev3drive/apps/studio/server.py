"""The studio's local web server: Starlette on uvicorn, the page plus a small JSON API.

This module holds the routes (:func:`create_app`) and the HTTP server (:class:`StudioServer`);
the API's jobs are :mod:`ev3drive.apps.studio.api`, how they run (thread pools, the heavy
slots, superseded requests) :mod:`~ev3drive.apps.studio.jobs`, what a request must be (Host,
Origin, JSON limits) :mod:`~ev3drive.apps.studio.guard` and the answers and refusals
:mod:`~ev3drive.apps.studio.answers`.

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
import socket
import threading
import time
from collections.abc import Awaitable, Callable
from importlib import resources

import h11
import uvicorn
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import Response
from starlette.routing import Route
from starlette.types import ASGIApp
from uvicorn.protocols.http.h11_impl import H11Protocol

from ev3drive.apps.studio.answers import HEADERS, Refused, error, field_of, ok
from ev3drive.apps.studio.api import POST_JOBS, api_save, controls_of, validate_body
from ev3drive.apps.studio.controls import controls_schema
from ev3drive.apps.studio.guard import (
    LOOPBACK,
    MAX_BODY_BYTES,
    MAX_JSON_DEPTH,
    Guard,
    read_json,
    sequence,
)
from ev3drive.apps.studio.jobs import HEAVY_QUEUE_S, HEAVY_SLOTS, HEAVY_TIMEOUT_S, Jobs
from ev3drive.apps.studio.labstate import StudioLab, lab_save, lab_schema
from ev3drive.apps.studio.live import live_endpoint
from ev3drive.apps.studio.views import warm_up
from ev3drive.errors import Ev3DriveError, ParameterError

__all__ = ["StudioServer", "make_server", "start_background", "MAX_BODY_BYTES",
           "MAX_JSON_DEPTH", "HEAVY_SLOTS", "HEAVY_QUEUE_S", "HEAVY_TIMEOUT_S",
           "READ_TIMEOUT_S", "IDLE_TIMEOUT_S", "create_app"]

log = logging.getLogger("ev3drive.studio")

#: A request's head and body must arrive within this time of its first byte, s (the page's
#: largest request is a parameter file of a few kB, over loopback).
READ_TIMEOUT_S = 10.0
#: An idle connection is closed after this long between requests, s (uvicorn's keep-alive).
IDLE_TIMEOUT_S = 5.0
_STATIC = {
    "index.html": "text/html; charset=utf-8",
    "app.js": "text/javascript; charset=utf-8",
    "live.js": "text/javascript; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
    "vendor/uPlot.iife.min.js": "text/javascript; charset=utf-8",
    "vendor/uPlot.min.css": "text/css; charset=utf-8",
    "vendor/LICENSE": "text/plain; charset=utf-8",
}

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
        except Refused as exc:
            extra = {"Retry-After": "2"} if exc.status == 503 else None
            return error(exc.status, exc.message, exc.field, extra)
        except ParameterError as exc:
            return error(400, str(exc), field_of(str(exc.name)))
        except Ev3DriveError as exc:
            return error(400, str(exc))
        except Exception as exc:  # a bug: answer briefly, log the details, keep serving
            log.error("studio: %s %s failed", request.method, request.url.path[:80],
                      exc_info=(type(exc), exc, exc.__traceback__))
            return error(500, f"internal error ({type(exc).__name__}); the server keeps "
                              "running")

    return wrapped


async def _not_found(request: Request, exc: Exception) -> Response:
    return error(404, f"no such page: {request.url.path[:80]}")


async def _not_allowed(request: Request, exc: Exception) -> Response:
    return error(405, f"method {request.method[:20]} not allowed on {request.url.path[:80]}")


def create_app(loopback_only: bool = True, lab: StudioLab | None = None) -> ASGIApp:
    """Return the studio's ASGI application (wrapped in the Host/Origin guard); with ``lab``
    its controls start from the lab and Save records the design in it
    (:mod:`ev3drive.apps.studio.labstate`)."""
    jobs = Jobs()
    posts = POST_JOBS if lab is None else {
        **POST_JOBS, "/api/save": (lab_save(api_save, controls_of, lab), False)}

    @_answered
    async def page(request: Request) -> Response:
        path = request.url.path
        if request.method not in ("GET", "HEAD"):
            raise Refused(405, f"method {request.method[:20]} not allowed on {path[:80]}")
        name = "index.html" if path in ("/", "/index.html") else path[len("/static/"):]
        if name not in _STATIC or not (path.startswith("/static/") or name == "index.html"):
            raise Refused(404, f"no such page: {path[:80]}")
        return Response(_static(name), media_type=_STATIC[name], headers=HEADERS)

    @_answered
    async def schema(request: Request) -> Response:
        if request.method not in ("GET", "HEAD"):
            raise Refused(405, f"method {request.method[:20]} not allowed on /api/schema")
        return ok(controls_schema() if lab is None else lab_schema(controls_schema(), lab))

    @_answered
    async def api(request: Request) -> Response:
        path = request.url.path
        entry = posts.get(path)
        if entry is None:
            raise Refused(404, f"no such API: {path[:80]}")
        if request.method != "POST":
            raise Refused(405, f"{path} needs POST (got {request.method[:20]})")
        seq = sequence(request)
        # validated into the route's model before anything is computed (schemas.py)
        body = validate_body(path, await read_json(request))
        result = await jobs.run(entry[0], entry[1], body, seq)
        resp = ok(result)
        if seq is not None:
            resp.headers["X-Studio-Seq"] = str(seq[1])
        return resp

    @_answered
    async def other(request: Request) -> Response:
        raise Refused(404, f"no such page: {request.url.path[:80]}")

    async def favicon(request: Request) -> Response:
        return Response(b"", status_code=204, headers=HEADERS)

    every = ["GET", "HEAD", "POST", "PUT", "DELETE", "PATCH", "OPTIONS", "TRACE", "CONNECT"]
    app = Starlette(
        routes=[Route("/", page, methods=every), Route("/index.html", page, methods=every),
                Route("/static/{name:path}", page, methods=every),
                Route("/favicon.ico", favicon, methods=["GET", "HEAD"]),
                Route("/api/schema", schema, methods=every),
                Route("/api/live/{name}", _answered(live_endpoint(lab)), methods=every),
                Route("/api/{name:path}", api, methods=every),
                Route("/{rest:path}", other, methods=every)],
        exception_handlers={404: _not_found, 405: _not_allowed})
    return Guard(app, loopback_only)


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
        self.loopback_only = host in LOOPBACK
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
