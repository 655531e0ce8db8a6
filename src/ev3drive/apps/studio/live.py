"""The studio's live panel: the design's controller on the brick, tuned while it runs.

``POST /api/live/start`` runs the page's proportional design on the brick
(:func:`ev3drive.brick.live.start_live`) with the feasible Kc interval of the page's model box
(:func:`ev3drive.design.kc_interval.feasible_kc_interval`) as its certified range;
``/api/live/set`` sends a new Kc (refused outside that range without ``override``) or a
controller family's design (refused without ``override`` unless
:func:`~ev3drive.design.certify.certify_box` passes it over the page's model box),
``/api/live/stop`` stops the run, ``/api/live/poll`` answers the rows from a sample on,
decimated for the display (``every``), and what the brick said. One live run at a time; with a
lab, each is kept in the lab's ``runs/N/`` as the brick commands keep theirs. The log-in is the
user's SSH keys and agent (or ``identity``), the host key checked against ``known_hosts``: the
page never carries a password.
"""

from __future__ import annotations

import asyncio
import tempfile
import threading
from pathlib import Path
from typing import Any, ClassVar

from pydantic import Field, StrictBool, StrictStr
from starlette.requests import Request
from starlette.responses import Response

from ev3drive.apps.studio.answers import Refused, ok
from ev3drive.apps.studio.guard import read_json
from ev3drive.apps.studio.schemas import _Body, _Controls, _refusal
from ev3drive.errors import ParameterError

__all__ = ["LiveHub", "live_endpoint"]

#: Rows a poll answers at most (a display's worth; ``every`` decimates before the cap).
MAX_POLL_ROWS = 2000


class LiveStartBody(_Body):
    """``/api/live/start``: where the brick is and the design to run."""

    shape: ClassVar[str] = ('{"host": "robot@ev3dev.local", "port": 22, "controls": {...}, '
                            '"duration_s": 10, "timeout_s": 0.5, "start_delay_s": 3}')
    host: StrictStr = "robot@ev3dev.local"
    port: int = Field(22, ge=1, le=65535)
    identity: StrictStr | None = None
    known_hosts: StrictStr | None = None
    accept_host_key: StrictStr | None = None
    controls: _Controls
    duration_s: float = Field(10.0, gt=0, le=600)
    timeout_s: float = Field(0.5, gt=0, le=10)
    start_delay_s: float = Field(3.0, ge=0, le=30)


class LiveSetBody(_Body):
    """``/api/live/set``: a new gain, or a controller family's design (the page's family
    control: ``name``, ``method``, ``params``)."""

    shape: ClassVar[str] = ('{"kc": KC, "override": false} or {"family": {"name": "pi", '
                            '"method": "tustin", "params": {...}}, "override": false}')
    kc: float | None = None
    family: dict[str, Any] | None = None
    override: StrictBool = False


class LivePollBody(_Body):
    """``/api/live/poll``: the rows from ``since`` on, every ``every``-th."""

    shape: ClassVar[str] = '{"since": 0, "every": 1}'
    since: int = Field(0, ge=0)
    every: int = Field(1, ge=1, le=1000)


class LiveStopBody(_Body):
    """``/api/live/stop``: nothing to say."""

    shape: ClassVar[str] = "{}"


_BODIES: dict[str, type[_Body]] = {"start": LiveStartBody, "set": LiveSetBody,
                                   "poll": LivePollBody, "stop": LiveStopBody}


class LiveHub:
    """The studio's one live run (see the module); ``lab`` keeps each run in its ``runs/``."""

    def __init__(self, lab: Any = None) -> None:
        self.lab = lab
        self.session: Any = None
        self.kc_range: tuple[float, float] | None = None
        self.controls: Any = None  # the page's design the run started with (its certificate)
        self.run: tuple[int, Path] | None = None
        self._recorded = False
        self._lock = threading.Lock()

    def start(self, b: LiveStartBody) -> dict[str, Any]:
        from ev3drive.brick.link import (
            BRICK_DIR,
            Credentials,
            HostKeyPolicy,
            LinkOptions,
            parse_target,
        )
        from ev3drive.brick.live import check_change, start_live
        from ev3drive.design.kc_interval import feasible_kc_interval
        from ev3drive.export.spec import build_spec

        with self._lock:
            if self.session is not None and self.session.state().status not in ("ended",
                                                                                "lost"):
                raise Refused(409, "a live run is going on: stop it first")
            c = b.controls
            if c.mode != "closed-loop":
                raise ParameterError("controls.mode", c.mode, "live tuning changes Kc: use "
                                     "closed-loop")
            target = parse_target(b.host, b.port, "host")
            if b.identity and not Path(b.identity).expanduser().is_file():
                raise ParameterError("identity", b.identity, "no such file")
            iv = feasible_kc_interval(c.ranges(), c.specs())
            if not iv.feasible:
                raise ParameterError("controls", "box", f"no Kc is certified over this box "
                                     f"({iv.conflict}): live tuning needs a certified range")
            kc_range = (iv.lower.kc, iv.upper.kc)
            check_change(c.kc, kc_range, False)  # the run starts certified
            steps = round(b.duration_s / c.ts_s)
            spec = build_spec(kc=c.kc, lab=c.lab(), duration_s=steps * c.ts_s,
                              start_delay_s=b.start_delay_s)
            known = Path(b.known_hosts).expanduser() if b.known_hosts else \
                Path.home() / ".ssh" / "known_hosts"
            opts = LinkOptions(target, HostKeyPolicy(known, accept=b.accept_host_key),
                               Credentials(tuple(Path(p).expanduser() for p in [b.identity]
                                                 if p)))
            if self.lab is not None:
                from ev3drive.brick.runs import new_run

                self.run = new_run(self.lab.state.root)
                folder = self.run[1]
            else:
                self.run = None
                folder = Path(tempfile.mkdtemp(prefix="ev3drive-live-"))
            self._recorded = False
            remote = f"{BRICK_DIR}/live" if self.run is None else \
                f"{BRICK_DIR}/runs/{self.run[0]}"
            self.session = start_live(opts, spec, kc_range, b.timeout_s, folder, remote)
            self.kc_range = kc_range
            self.controls = c
            return {"kc_range": list(kc_range), "kc": c.kc, "ts_s": c.ts_s,
                    "samples": spec.n_steps + 1, "folder": str(folder),
                    "run": None if self.run is None else self.run[0]}

    def _need(self) -> Any:
        if self.session is None:
            raise Refused(409, "no live run: start one")
        return self.session

    def set(self, b: LiveSetBody) -> dict[str, Any]:
        from ev3drive.brick.live import live_change

        s = self._need()
        if (b.kc is None) == (b.family is None):
            raise ParameterError("kc", b.kc, "send either kc or family, one of the two")
        if b.kc is not None:
            return {"seq": s.request(*live_change(kc=b.kc), override=b.override)}
        from ev3drive.apps.studio.controls import parse_family
        from ev3drive.design.certify import certify_box

        # a family's certificate is the page's: its design over the page's model box with its
        # specs at the run's Ts; the Kc range (a proportional loop's) says nothing of it
        c = self.controls
        design = parse_family(b.family, c)
        cert = certify_box(design, c.ranges(), c.specs())
        name = design.to_dict()["family"]
        if not cert.passed and not b.override:
            summ = cert.summary()
            raise ParameterError("family", name, f"is not certified over the page's model "
                                 f"box (binding: {summ['binding']}, at {summ['worst_where']}):"
                                 " give override to run it anyway")
        controller, gain = live_change(family=design)
        # certified over the box (or overridden): past the brick's proportional Kc range
        seq = s.request(controller, gain, override=True)
        return {"seq": seq, "family": name, "certified": bool(cert.passed),
                "parameters": design.parameters()}

    def stop(self, b: LiveStopBody) -> dict[str, Any]:
        self._need().stop()
        return {"stopping": True}

    def poll(self, b: LivePollBody) -> dict[str, Any]:
        s = self._need()
        rows = s.rows(b.since, b.every)
        rows["rows"] = rows["rows"][:MAX_POLL_ROWS]
        st = s.state()
        self._keep(st)
        return {"state": st.to_dict(), "kc_range": list(self.kc_range or ()),
                "timing": s.timing(), **rows}

    def _keep(self, st: Any) -> None:
        """With a lab, the run's provenance once it is over (as the brick commands keep it)."""
        if self.run is None or self._recorded or st.status not in ("ended", "lost"):
            return
        from ev3drive.brick.runs import write_run

        self._recorded = True
        index, d = self.run
        s = self.session
        write_run(d, index=index, what="live", brick={"target": str(s.opts.target)},
                  program=s.program, log=s.log, rows=st.rows, end=st.end,
                  exit_status=st.exit_status, said=list(st.said), resolution=None,
                  failure=st.failure)


def live_endpoint(lab: Any = None) -> Any:
    """The ``/api/live/{name}`` endpoint of a studio (``lab``: the lab it serves)."""
    hub = LiveHub(lab)

    async def endpoint(request: Request) -> Response:
        name = request.path_params.get("name", "")
        model = _BODIES.get(name)
        if model is None:
            raise Refused(404, f"no such API: /api/live/{name[:40]}")
        if request.method != "POST":
            raise Refused(405, f"/api/live/{name} needs POST (got {request.method[:20]})")
        raw = await read_json(request)
        if not isinstance(raw, dict):
            raise ParameterError(name, type(raw).__name__, f"must be a JSON object: send "
                                 f"{model.shape}")
        from pydantic import ValidationError

        try:
            body = model.model_validate(raw)
        except ValidationError as exc:
            raise _refusal(model, exc) from None
        # the link's connect and the certificate are slow: off the server's loop
        return ok(await asyncio.to_thread(getattr(hub, name), body))

    endpoint.hub = hub  # type: ignore[attr-defined]
    return endpoint
