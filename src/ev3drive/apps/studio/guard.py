"""What a request must be before the studio reads it: for this server's own page (Host and
Origin), JSON within :data:`MAX_BODY_BYTES` and :data:`MAX_JSON_DEPTH`, and a well-formed
sequence header (:func:`sequence`)."""

from __future__ import annotations

import json
import re
from typing import Any

from starlette.requests import ClientDisconnect, Request
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

from ev3drive.apps.studio.answers import Refused, error

__all__ = ["Guard", "read_json", "sequence", "MAX_BODY_BYTES", "MAX_JSON_DEPTH", "LOOPBACK"]

#: Largest request body accepted (a parameter file is a few kB).
MAX_BODY_BYTES = 1_000_000
#: Deepest JSON nesting accepted: a design is two levels deep; 200k levels crash a parser.
MAX_JSON_DEPTH = 16
LOOPBACK = {"127.0.0.1", "localhost", "::1", "[::1]"}

#: ``Host`` = host [":" port] (RFC 9110 7.2): an IP literal in brackets, or a name / IPv4
#: address; anything after the brackets but a port (``[::1]evil.com``) is not a Host.
_HOST = re.compile(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+)(?::[0-9]{1,5})?")


def _host_name(host: str) -> str | None:
    """The host part of a ``Host`` header, lower-cased, or None when it is not one."""
    m = _HOST.fullmatch(host)
    return m.group(1).lower() if m else None


class Guard:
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
        if self.loopback_only and _host_name(host) not in LOOPBACK:
            refusal = error(403, f"Host {host[:80]!r} refused: the studio answers requests for "
                                 "127.0.0.1 only")
        origin = headers.get("origin")
        if refusal is None and origin is not None and origin != f"http://{host}":
            refusal = error(403, f"Origin {origin[:80]!r} refused: only the studio's own page "
                                 f"(http://{host[:80]}) may call it")
        if refusal is not None:
            await refusal(scope, receive, send)
            return
        await self.app(scope, receive, send)


async def read_json(request: Request) -> Any:
    ctype = request.headers.get("content-type", "")
    if ctype.split(";", 1)[0].strip().lower() != "application/json":
        raise Refused(415, f"Content-Type {ctype[:60]!r} refused: send application/json")
    length = request.headers.get("content-length")
    if length is not None:
        try:
            n = int(length)
        except ValueError:
            raise Refused(400, f"Content-Length {length[:40]!r} is not a number") from None
        if n > MAX_BODY_BYTES:  # refused unread
            raise Refused(413, f"request body of {n} bytes refused (at most {MAX_BODY_BYTES} "
                               "bytes)")
    chunks: list[bytes] = []
    size = 0
    try:
        async for chunk in request.stream():  # a chunked body has no length: count it
            size += len(chunk)
            if size > MAX_BODY_BYTES:
                raise Refused(413, f"request body over {MAX_BODY_BYTES} bytes refused")
            chunks.append(chunk)
    except ClientDisconnect:  # the client left (or was timed out) mid-body: nobody to answer
        raise Refused(400, "the client disconnected before sending the whole body") from None
    raw = b"".join(chunks)
    if not raw.strip():
        raise Refused(400, "the request body is empty: send a JSON object")
    try:
        data = json.loads(raw.decode("utf-8"), parse_constant=_refuse_constant)
    except RecursionError:
        raise Refused(400, f"the request body is not JSON this server reads: nested more than "
                           f"{MAX_JSON_DEPTH} levels") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise Refused(400, f"the request body is not JSON: {str(exc)[:160]}") from None
    if _depth(data) > MAX_JSON_DEPTH:
        raise Refused(400, f"the request body is not JSON this server reads: nested more than "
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


def sequence(request: Request) -> tuple[str, int] | None:
    client = request.headers.get("x-studio-client")
    seq = request.headers.get("x-studio-seq")
    if client is None or seq is None:
        return None
    # isdigit() alone takes Unicode digits ("\u00b2") that int() refuses: ASCII only
    if len(client) > 64 or not (seq.isascii() and seq.isdigit()) or len(seq) > 15:
        raise Refused(400, "X-Studio-Client must be at most 64 characters and X-Studio-Seq a "
                           "whole number")
    return client, int(seq)


