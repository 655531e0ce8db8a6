"""The studio's local web server: static page plus a small JSON API (stdlib only).

Routes
------
``GET /``, ``GET /static/{app.js,style.css}``
    The page; every script and style comes from the package itself.
``GET /api/schema``
    The controls' table (labels, units, ranges, defaults).
``POST /api/update``
    Controls -> every view (:func:`ev3drive.apps.studio.views.update_views`).
``POST /api/interval``
    Controls -> the feasible-Kc interval over the model box (slow the first time; cached).
``POST /api/identify``
    Controls -> least-squares fit of Km, Tm on the detailed robot's square-wave test.
``POST /api/save``
    Controls -> ``{"toml": ..., "filename": ...}``, a file ``ev3drive simulate --params`` reads.
``POST /api/load``
    ``{"text": ..., "name": ...}`` -> ``{"controls": ..., "notes": [...]}``.
``POST /api/export``
    Controls -> the discrete controllers' coefficients.

A POST body is the controls as a JSON object (or ``{"controls": {...}}``). Every input is
validated; a bad one is answered ``400 {"error": "Kc = 'abc': is not a number", "field": "kc"}``,
an unexpected failure ``500 {"error": ...}`` -- never a traceback -- and the server keeps
serving. Bound to 127.0.0.1 by default; requests whose ``Host`` is not the loopback address are
refused then (a web page elsewhere cannot reach the studio through DNS rebinding).
"""

from __future__ import annotations

import json
import logging
import threading
import traceback
from collections.abc import Callable
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any

from ev3drive.apps.studio.autofit import identify_view
from ev3drive.apps.studio.controls import (
    CONTROL_SPECS,
    Controls,
    controls_schema,
    export_controllers,
    load_design,
    parse_controls,
    save_toml,
)
from ev3drive.apps.studio.views import interval_view, update_views, warm_up
from ev3drive.errors import Ev3DriveError, ParameterError

__all__ = ["StudioServer", "make_server", "start_background", "MAX_BODY_BYTES"]

log = logging.getLogger("ev3drive.studio")

#: Largest request body accepted (a parameter file is a few kB).
MAX_BODY_BYTES = 1_000_000
_STATIC = {
    "index.html": "text/html; charset=utf-8",
    "app.js": "text/javascript; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
}
# The page may talk to this server only: no CDN, no fonts, no beacons, even by mistake.
_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
        "connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; "
        "form-action 'none'; frame-ancestors 'none'")
_LOOPBACK = {"127.0.0.1", "localhost", "::1", "[::1]"}
#: Error names (the lab's labels, or field names from the library) -> the control to highlight.
_LABEL_TO_FIELD = {
    **{s.label: s.name for s in CONTROL_SPECS}, **{s.name: s.name for s in CONTROL_SPECS},
    "mode": "mode", "disturbance (SW5)": "disturbance"}


class _BadRequest(Exception):
    """A request the server refuses with 4xx and a message."""

    def __init__(self, status: HTTPStatus, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.field = field


def _static(name: str) -> bytes:
    return (resources.files("ev3drive.apps.studio") / "static" / name).read_bytes()


def _controls_of(body: Any) -> Controls:
    if isinstance(body, dict) and set(body) == {"controls"}:
        body = body["controls"]
    return parse_controls(body)


def _api_update(body: Any) -> dict[str, Any]:
    return update_views(_controls_of(body))


def _api_interval(body: Any) -> dict[str, Any]:
    return interval_view(_controls_of(body))


def _api_identify(body: Any) -> dict[str, Any]:
    return identify_view(_controls_of(body))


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


def _api_export(body: Any) -> dict[str, Any]:
    return export_controllers(_controls_of(body))


_POST: dict[str, Callable[[Any], dict[str, Any]]] = {
    "/api/update": _api_update,
    "/api/interval": _api_interval,
    "/api/identify": _api_identify,
    "/api/save": _api_save,
    "/api/load": _api_load,
    "/api/export": _api_export,
}


class _Handler(BaseHTTPRequestHandler):
    server: StudioServer
    protocol_version = "HTTP/1.1"  # keep-alive: one connection serves a whole drag
    server_version = "ev3drive-studio"
    timeout = 60  # s; a client that stops mid-request frees its thread (stdlib closes it)

    # -- plumbing ---------------------------------------------------------------------------

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
        log.debug("%s %s", self.address_string(), format % args)

    def _send(self, status: HTTPStatus, body: bytes, ctype: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", _CSP)
        self.send_header("Referrer-Policy", "no-referrer")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: HTTPStatus, data: Any) -> None:
        body = json.dumps(data, allow_nan=False, separators=(",", ":")).encode()
        self._send(status, body, "application/json")

    def _error(self, status: HTTPStatus, message: str, field: str | None = None) -> None:
        data: dict[str, Any] = {"error": message}
        if field:
            data["field"] = field
        self._json(status, data)

    def _check_host(self) -> None:
        if not self.server.loopback_only:
            return
        host = (self.headers.get("Host") or "").strip()
        name = host.rsplit(":", 1)[0] if not host.startswith("[") else host.split("]")[0] + "]"
        if name not in _LOOPBACK:
            raise _BadRequest(HTTPStatus.FORBIDDEN, f"Host {host!r} refused: the studio answers "
                              "requests for 127.0.0.1 only")

    def _read_json(self) -> Any:
        length_text = self.headers.get("Content-Length")
        if length_text is None:
            self.close_connection = True  # a body of unknown length cannot be skipped
            raise _BadRequest(HTTPStatus.LENGTH_REQUIRED, "the request needs a Content-Length")
        try:
            length = int(length_text)
        except ValueError:
            self.close_connection = True
            raise _BadRequest(HTTPStatus.BAD_REQUEST,
                              f"Content-Length {length_text!r} is not a number") from None
        if length < 0 or length > MAX_BODY_BYTES:
            # Do not read it: close the connection instead of draining an oversized body.
            self.close_connection = True
            raise _BadRequest(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                              f"request body of {length} bytes refused (at most "
                              f"{MAX_BODY_BYTES} bytes)")
        raw = self.rfile.read(length)
        try:
            return json.loads(raw.decode("utf-8"), parse_constant=_refuse_constant)
        except (UnicodeDecodeError, json.JSONDecodeError, ValueError) as exc:
            raise _BadRequest(HTTPStatus.BAD_REQUEST, f"the request body is not JSON: {exc}"
                              ) from None

    def _guarded(self, work: Callable[[], None]) -> None:
        try:
            self._check_host()
            work()
        except _BadRequest as exc:
            self._error(exc.status, exc.message, exc.field)
        except ParameterError as exc:
            self._error(HTTPStatus.BAD_REQUEST, str(exc), _LABEL_TO_FIELD.get(exc.name))
        except Ev3DriveError as exc:
            self._error(HTTPStatus.BAD_REQUEST, str(exc))
        except (BrokenPipeError, ConnectionResetError, TimeoutError):  # the client went away
            self.close_connection = True
        except Exception as exc:  # a bug: answer briefly, log the details, keep serving
            log.error("studio: %s %s failed:\n%s", self.command, self.path,
                      traceback.format_exc())
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR,
                        f"internal error ({type(exc).__name__}); the server keeps running")

    # -- routes -----------------------------------------------------------------------------

    def do_GET(self) -> None:  # noqa: N802 - stdlib name
        self._guarded(self._get)

    def do_HEAD(self) -> None:  # noqa: N802 - stdlib name
        self._guarded(self._get)

    def do_POST(self) -> None:  # noqa: N802 - stdlib name
        self._guarded(self._post)

    def _other(self) -> None:
        self._guarded(lambda: self._error(HTTPStatus.METHOD_NOT_ALLOWED,
                                          f"method {self.command} not allowed"))

    do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _other  # noqa: N815 - stdlib names

    def _get(self) -> None:
        path = self.path.split("?", 1)[0]
        if path in ("/", "/index.html"):
            name = "index.html"
        elif path.startswith("/static/") and path[len("/static/"):] in _STATIC:
            name = path[len("/static/"):]
        elif path == "/api/schema":
            self._json(HTTPStatus.OK, controls_schema())
            return
        elif path == "/favicon.ico":
            self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon")
            return
        elif path in _POST:
            raise _BadRequest(HTTPStatus.METHOD_NOT_ALLOWED, f"{path} needs POST")
        else:
            raise _BadRequest(HTTPStatus.NOT_FOUND, f"no such page: {path[:80]}")
        self._send(HTTPStatus.OK, _static(name), _STATIC[name])

    def _post(self) -> None:
        path = self.path.split("?", 1)[0]
        handler = _POST.get(path)
        if handler is None:
            raise _BadRequest(HTTPStatus.NOT_FOUND, f"no such API: {path[:80]}")
        body = self._read_json()
        self._json(HTTPStatus.OK, handler(body))


def _refuse_constant(name: str) -> float:
    # JSON has no NaN/Infinity; Python's parser accepts them unless told otherwise.
    raise ValueError(f"{name} is not a number JSON allows")


class StudioServer(ThreadingHTTPServer):
    """The studio's HTTP server (threads, so a slow interval request never blocks an update).

    Parameters
    ----------
    host : str
        Address to bind; ``127.0.0.1`` keeps the studio on this machine.
    port : int
        TCP port; 0 picks a free one (see :attr:`url`).
    """

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, host: str = "127.0.0.1", port: int = 8050) -> None:
        if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
            raise ParameterError("--port", port, "must be an integer in [0, 65535]")
        super().__init__((host, port), _Handler)
        self.loopback_only = host in _LOOPBACK

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A client that hangs up mid-reply is routine for a page that re-requests on every
        slider move: say nothing. Anything else is still reported, in one line."""
        import sys

        exc = sys.exc_info()[1]
        if isinstance(exc, ConnectionError | TimeoutError):
            return
        sys.stderr.write(f"studio: request from {client_address[0]} failed: {exc!r}\n")

    @property
    def url(self) -> str:
        """The page's address."""
        host, port = self.server_address[:2]
        shown = f"[{host}]" if ":" in str(host) else host
        return f"http://{shown}:{port}/"


def make_server(host: str = "127.0.0.1", port: int = 8050) -> StudioServer:
    """Create (bind) the studio server; call ``serve_forever()`` on it."""
    return StudioServer(host, port)


def start_background(host: str = "127.0.0.1", port: int = 0, *, warm: bool = True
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
    srv = make_server(host, port)
    if warm:
        warm_up()
    th = threading.Thread(target=srv.serve_forever, name="ev3drive-studio", daemon=True)
    th.start()
    return srv, th
