"""Live tuning: the controller runs on the brick while the host changes it and watches it.

The brick runs :func:`~ev3drive.export.python_targets.ev3dev_live_program`'s ``live_loop.py``
over one SSH session. Its log rows stream back on the session's standard error (every sample:
the angles, the command, the loop times), its words on standard output, and the host's lines
go to its standard input: a heartbeat ``h K`` for each row received (the brick ends the run,
motors stopped, when none has come for its timeout on its own clock), ``set SEQ ...`` with new
coefficients in hex floats, and ``stop``. The brick takes the lines at the start of a sample and
applies a change from that sample on; its answer ``live: set SEQ applied at sample K`` (or
``refused ...``, keeping the last good values) comes back on standard output.

:class:`LiveSession` is the host's side, in a thread of its own: :meth:`~LiveSession.request`
checks a change against the certified Kc range (refused without ``override``) and sends it,
:meth:`~LiveSession.stop` stops the run, :meth:`~LiveSession.rows` gives the rows so far
(decimated for a display) and :meth:`~LiveSession.state` what happened.
"""

from __future__ import annotations

import asyncio
import math
import posixpath
import re
import shlex
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ev3drive.brick._ssh import need_asyncssh
from ev3drive.brick.link import LinkOptions, _is_log_line, _upload, _why, connect
from ev3drive.errors import ParameterError

__all__ = ["LIVE_PROGRAM", "LiveAck", "LiveSession", "LiveState", "check_change",
           "live_change", "set_line", "start_live"]

#: The live program's name on the brick and in a run's folder.
LIVE_PROGRAM = "live_loop.py"
_ACK = re.compile(r"live: set (\S+) (applied|refused) at sample (\d+)[:;]? ?(.*)")


def check_change(kc: float, kc_range: tuple[float, float] | None, override: bool) -> None:
    """Refuse a gain outside the certified range unless ``override`` (the brick checks too).

    Raises
    ------
    ParameterError
        Naming ``kc``, with the range and how to go beyond it.
    """
    if not isinstance(kc, int | float) or not math.isfinite(kc) or kc <= 0:
        raise ParameterError("kc", kc, "must be a finite gain > 0")
    if kc_range is not None and not override and not kc_range[0] <= kc <= kc_range[1]:
        raise ParameterError("kc", kc, f"is outside the certified range {kc_range[0]:.4g} to "
                             f"{kc_range[1]:.4g} %/deg: give override to run it anyway")


def live_change(kc: float | None = None, family: Any = None) -> tuple[Any, float]:
    """The controller of a live change and its gain: ``Kc`` alone (proportional), or a
    controller family's design (:func:`~ev3drive.export.spec.family_controller`; its gain is
    the feedback's ``kc``, ``k`` or ``kp``)."""
    from ev3drive.export.spec import family_controller
    from ev3drive.model.controllers import proportional

    if (kc is None) == (family is None):
        raise ParameterError("kc", kc, "give either Kc or a family design, one of the two")
    if family is None:
        check_change(kc, None, False)  # type: ignore[arg-type]
        return proportional(float(kc)), float(kc)  # type: ignore[arg-type]
    ctrl, prov, _ts = family_controller(family, "family")
    gain = next((prov[n] for n in ("kc", "k", "kp") if isinstance(prov.get(n), int | float)),
                None)
    if gain is None:
        raise ParameterError("family", prov.get("family"), "has no feedback gain kc, k or kp")
    return ctrl, float(gain)


def set_line(seq: int, controller: Any, kc: float, override: bool = False) -> str:
    """The line that sends a change to the brick (exact: hex floats)."""
    def hexes(v: tuple[float, ...]) -> str:
        return ",".join(float(x).hex() for x in v)

    words = [f"set {seq}", f"kc={float(kc).hex()}", f"num={hexes(controller.num)}",
             f"den={hexes(controller.den)}"]
    if controller.ff_num:
        words.append(f"ff={hexes(controller.ff_num)}")
    if controller.aw_beta:
        words.append(f"aw={float(controller.aw_beta).hex()}")
    return " ".join(words + (["override"] if override else [])) + "\n"


def _tell(proc: Any, text: str) -> None:
    """Write to the brick's input; nothing once the session is closing (the run has ended:
    what the host would say no longer matters)."""
    try:
        proc.stdin.write(text)
    except (OSError, RuntimeError):  # asyncssh: BrokenPipeError, "Channel not open"
        pass


@dataclass(frozen=True)
class LiveAck:
    """The brick's answer to a change.

    Attributes
    ----------
    seq : int
    applied : bool
    sample : int
        The sample the brick read the line at (applied from this sample on).
    after : int
        The last row the host had received when it sent the change (-1: none).
    text : str
        The brick's words.
    """

    seq: int
    applied: bool
    sample: int
    after: int
    text: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"seq": self.seq, "applied": self.applied, "sample": self.sample,
                "after": self.after, "text": self.text}


@dataclass(frozen=True)
class LiveState:
    """What a live session has seen so far.

    Attributes
    ----------
    status : {"starting", "running", "ended", "lost"}
    rows : int
        Rows received.
    said : tuple of str
        The brick's words.
    acks : tuple of LiveAck
    end : str
        The log's end line (empty until it came).
    exit_status : int or None
    failure : str or None
        Why the link was lost, or the session could not start.
    """

    status: str
    rows: int
    said: tuple[str, ...]
    acks: tuple[LiveAck, ...]
    end: str
    exit_status: int | None
    failure: str | None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"status": self.status, "rows": self.rows, "said": list(self.said),
                "acks": [a.to_dict() for a in self.acks], "end": self.end,
                "exit_status": self.exit_status, "failure": self.failure}


@dataclass
class LiveSession:
    """The host's side of a live run (see the module).

    Parameters
    ----------
    opts : LinkOptions
    program : Path
        The live program (:data:`LIVE_PROGRAM`).
    log : Path
        Where the rows are written as they come.
    remote_dir : str
        Where the program goes on the brick.
    kc_range : (float, float) or None
        The certified Kc range a change must lie in (without ``override``); None: the caller
        certified the change itself.
    """

    opts: LinkOptions
    program: Path
    log: Path
    remote_dir: str
    kc_range: tuple[float, float] | None
    columns: tuple[str, ...] = ()
    _rows: list[list[float]] = field(default_factory=list)
    _said: list[str] = field(default_factory=list)
    _acks: list[LiveAck] = field(default_factory=list)
    _sent: dict[int, int] = field(default_factory=dict)
    _status: str = "starting"
    _end: str = ""
    _exit: int | None = None
    _failure: str | None = None
    _seq: int = 0

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._more = threading.Condition(self._lock)  # a row came, or the run ended
        self._done = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queue: asyncio.Queue[tuple[str, int | None]] | None = None
        self._thread: threading.Thread | None = None

    # --- the caller's side -----------------------------------------------------------------

    def start(self) -> LiveSession:
        """Connect, upload and start the program in a thread of its own; return self."""
        ready = threading.Event()

        def serve() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            self._queue = asyncio.Queue()
            ready.set()
            try:
                loop.run_until_complete(self._main())
            finally:
                loop.close()
                with self._more:
                    self._done.set()
                    self._more.notify_all()

        self._thread = threading.Thread(target=serve, name="live-session", daemon=True)
        self._thread.start()
        ready.wait()
        return self

    def _send(self, line: str, seq: int | None = None) -> None:
        if self._loop is None or self._queue is None or self._done.is_set():
            raise ParameterError("live", "ended", "the live run has ended: start another")
        self._loop.call_soon_threadsafe(self._queue.put_nowait, (line, seq))

    def request(self, controller: Any, kc: float, *, override: bool = False) -> int:
        """Send a change (checked against the certified range first); return its number.

        The brick applies it at the first sample boundary after the line arrives
        (:attr:`LiveState.acks` says which)."""
        check_change(kc, self.kc_range, override)
        with self._lock:
            self._seq += 1
            seq = self._seq
        self._send(set_line(seq, controller, kc, override), seq)
        return seq

    def send_raw(self, line: str) -> None:
        """Send a line as it is (tests: what the brick does with what the host would refuse)."""
        self._send(line.rstrip("\n") + "\n")

    def stop(self) -> None:
        """Stop the run at the next sample (the motors stop)."""
        if not self._done.is_set():
            self._send("stop\n")

    def wait(self, timeout_s: float | None = None) -> LiveState:
        """Wait for the run to end (``timeout_s`` only bounds a hang); return the state."""
        self._done.wait(timeout_s)
        return self.state()

    def wait_rows(self, n: int, timeout_s: float = 600.0) -> int:
        """Wait until ``n`` rows have come or the run has ended (``timeout_s`` only bounds a
        hang); return the rows so far."""
        with self._more:
            self._more.wait_for(lambda: len(self._rows) >= n or self._done.is_set(),
                                timeout_s)
            return len(self._rows)

    def wait_ack(self, seq: int, timeout_s: float = 600.0) -> LiveAck | None:
        """Wait for the brick's answer to change ``seq`` (None: the run ended without one)."""
        def got() -> LiveAck | None:
            return next((a for a in self._acks if a.seq == seq), None)

        with self._more:
            self._more.wait_for(lambda: got() is not None or self._done.is_set(), timeout_s)
            return got()

    def state(self) -> LiveState:
        """What the session has seen so far."""
        with self._lock:
            return LiveState(self._status, len(self._rows), tuple(self._said),
                             tuple(self._acks), self._end, self._exit, self._failure)

    def rows(self, since: int = 0, every: int = 1) -> dict[str, Any]:
        """The rows from ``since`` on, every ``every``-th (a display's decimation):
        ``{"columns": [...], "rows": [[...], ...], "next": index to ask from}``."""
        if every < 1:
            raise ParameterError("every", every, "must be 1 or more")
        with self._lock:
            got = self._rows[max(0, since)::every]
            return {"columns": list(self.columns), "rows": [list(r) for r in got],
                    "next": len(self._rows)}

    def timing(self) -> dict[str, Any]:
        """The loop times of every row so far: the longest and the mean period (s) and the
        grid samples skipped after overruns."""
        with self._lock:
            cols = self.columns
            if not self._rows or "period_s" not in cols:
                return {"rows": len(self._rows), "max_period_s": None, "mean_period_s": None,
                        "skipped": 0}
            ip, io = cols.index("period_s"), cols.index("overrun")
            periods = [r[ip] for r in self._rows[1:]]
            return {"rows": len(self._rows),
                    "max_period_s": max(periods) if periods else None,
                    "mean_period_s": sum(periods) / len(periods) if periods else None,
                    "skipped": int(sum(r[io] for r in self._rows))}

    # --- the session -----------------------------------------------------------------------

    def _row(self, line: str, proc: Any) -> None:
        s = line.strip()
        if not s:
            return
        if s.startswith("#"):
            if s.startswith("# end:"):
                with self._lock:
                    self._end = s.split(":", 1)[1].strip()
            return
        if not self.columns:
            self.columns = tuple(c.strip() for c in s.split(","))
            return
        try:
            row = [float(v) for v in s.split(",")]
        except ValueError:
            return  # not a row (a traceback's line): kept in the log file only
        with self._more:
            self._rows.append(row)
            self._more.notify_all()
        _tell(proc, f"h {int(row[0])}\n")  # the heartbeat: the host has seen row K

    def _word(self, line: str, proc: Any) -> None:
        text = line.rstrip("\n")
        if not text.strip():
            return
        m = _ACK.match(text)
        with self._more:
            self._said.append(text)
            if m:
                seq = int(m.group(1)) if m.group(1).isdigit() else -1
                self._acks.append(LiveAck(seq, m.group(2) == "applied", int(m.group(3)),
                                          self._sent.get(seq, -1), text))
                self._more.notify_all()
        _tell(proc, "h\n")  # heard: the brick's words answer too (its countdown)

    async def _main(self) -> None:
        ssh: Any = need_asyncssh()
        assert self._queue is not None
        try:
            async with connect(self.opts) as conn:
                await _upload(conn, [self.program], self.remote_dir)
                remote = posixpath.join(self.remote_dir, self.program.name)
                cmd = f"python3 -u {shlex.quote(remote)} /dev/stderr"
                proc = await conn.create_process(cmd, encoding="utf-8", errors="replace")
                with self._lock:
                    self._status = "running"
                await self._session(proc)
        except (ssh.Error, OSError, ConnectionError) as exc:
            with self._lock:
                self._status, self._failure = "lost", _why(exc)
        except Exception as exc:  # noqa: BLE001 - the caller reads it from the state
            with self._lock:
                self._status, self._failure = "lost", str(exc)

    async def _session(self, proc: Any) -> None:
        assert self._queue is not None
        queue = self._queue
        self.log.parent.mkdir(parents=True, exist_ok=True)

        async def words() -> None:
            async for line in proc.stdout:
                self._word(line, proc)

        async def rows_in() -> None:
            header = False
            extra = self.log.with_name(self.log.stem + ".stderr.txt")
            with open(self.log, "w") as fh, open(extra, "w") as fx:
                async for line in proc.stderr:
                    if not _is_log_line(line, header):  # a warning, a traceback: beside it
                        fx.write(line)
                        fx.flush()
                        continue
                    header = True
                    fh.write(line)
                    fh.flush()
                    self._row(line, proc)
            if extra.stat().st_size == 0:
                extra.unlink()

        async def lines_out() -> None:
            while True:
                line, seq = await queue.get()
                if seq is not None:
                    # the row answered last before this line, taken as it is written: the
                    # heartbeats are written on this loop too, so none passes it unseen
                    with self._lock:
                        self._sent[seq] = int(self._rows[-1][0]) if self._rows else -1
                _tell(proc, line)

        sender = asyncio.ensure_future(lines_out())
        try:
            await asyncio.gather(words(), rows_in())
            await proc.wait_closed()
        finally:
            sender.cancel()
        with self._lock:
            self._exit = proc.exit_status
            if proc.exit_status is None or proc.exit_signal is not None:
                self._status = "lost"
                self._failure = "the session closed without an exit status"
            else:
                self._status = "ended"


def start_live(opts: LinkOptions, spec: Any, kc_range: tuple[float, float] | None,
               timeout_s: float, folder: Path, remote_dir: str) -> LiveSession:
    """Write the live program of ``spec`` into ``folder`` and start it on the brick.

    ``kc_range`` is the certified range a change must lie in (checked here and on the brick;
    None: no range, for a controller family whose changes the caller certifies). The rows
    come into ``folder / "live.csv"``.
    """
    from ev3drive.export.python_targets import ev3dev_live_program

    folder.mkdir(parents=True, exist_ok=True)
    program = folder / LIVE_PROGRAM
    program.write_text(ev3dev_live_program(spec, kc_range, timeout_s))
    return LiveSession(opts, program, folder / "live.csv", remote_dir=remote_dir,
                       kc_range=kc_range).start()
