"""Figure processes forked before the numeric imports, so matplotlib loads beside them.

A console command that draws figures spends 0.2-0.3 s importing matplotlib (the import lists
of ``benchmarks/bench_cli.py``) and more warming its text rendering, and as long again
importing numba and computing what it will draw: one after the other in one process, with a
second core idle. :func:`start` forks a figure process while
the command line is still light (no numpy, numba or matplotlib loaded); it imports the
plotting modules of the command at once, draws a small figure to warm the text machinery, and
forks a second process from itself (which then inherits all of that) so that two figures can
draw at once. :func:`draw` sends a drawing function of the plotting layer, named
``"module:function"`` within :mod:`ev3drive.plots` (so the command never imports matplotlib
itself), and the computed objects (pickled through a pipe) to the least busy process, and
returns a handle whose :meth:`Drawing.result` is the function's return value, or its
exception raised again here.

Without figure processes (:func:`start` not called, no ``fork``, ``EV3DRIVE_FIGURE_WORKER=0``)
:func:`draw` runs the function in this process at once: the files are the same either way (the
same function on the same data; the figures' files are deterministic,
:mod:`ev3drive.plots.common`). The console entry starts them for the commands of
:data:`FIGURE_MODULES` (:func:`ev3drive.apps.startup.prepare`); library calls and ``app()``
in process do not.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pickle
import struct
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ev3drive._children import guard

__all__ = ["Drawing", "draw", "processes", "start", "stop", "stopped_on_error",
           "FIGURE_MODULES", "NO_DRAWING", "WORKER_ENV"]

#: Set to 0 to draw every figure in the command's own process.
WORKER_ENV = "EV3DRIVE_FIGURE_WORKER"
#: Commands that draw figures, and the modules of :mod:`ev3drive.plots` their figure processes
#: import first.
FIGURE_MODULES = {"simulate": ("sim",), "identify": ("ident",)}
#: Options after which a command draws nothing (its figure processes would be wasted).
NO_DRAWING = frozenset({"--no-figures", "--help", "-h", "--version"})
#: Figure processes: two, so that two figures draw at once on the machine's two cores.
PROCESSES = 2
_HEADER = struct.Struct("<Q")


class _Worker:
    """The parent's end of one figure process: its pipes and its replies, in order."""

    def __init__(self, to_child: int, from_child: int) -> None:
        self.to_child = to_child
        self.from_child = from_child
        self.sent = 0
        self.received = 0
        self.replies: dict[int, tuple[str, object]] = {}

    def reply(self, seq: int) -> tuple[str, object]:
        while self.received <= seq:  # the replies come in the order the jobs were sent
            self.replies[self.received] = _recv(self.from_child)  # type: ignore[assignment]
            self.received += 1
        return self.replies.pop(seq)


_WORKERS: list[_Worker] = []
_LOST: list[bool] = []  # a figure process ended without answering: no drawing runs after it
_GROUP: list[int] = []  # the process group of the figure processes (the first one's pid)


def _write(fd: int, data: bytes) -> None:
    view = memoryview(_HEADER.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view):]


def _send(fd: int, obj: object) -> None:
    _write(fd, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def _recv(fd: int) -> object:
    def exactly(n: int) -> bytes:
        parts = []
        while n:
            chunk = os.read(fd, min(n, 1 << 20))
            if not chunk:
                raise EOFError
            parts.append(chunk)
            n -= len(chunk)
        return b"".join(parts)

    (n,) = _HEADER.unpack(exactly(_HEADER.size))
    return pickle.loads(exactly(n))


def _widen(fd: int) -> None:
    """Give the job pipe room for a run's pickled results (Linux: up to 1 MiB by default), so
    sending them does not wait for a figure process still importing."""
    try:
        import fcntl

        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, 1 << 20)
    except (ImportError, AttributeError, OSError):
        pass


def _warm() -> None:
    """Draw a small figure (:func:`ev3drive.plots.common.warm_up`): loads the font and text
    machinery a first figure pays for, while the parent is still computing."""
    from ev3drive.plots.common import warm_up

    warm_up()


def _plots_module(name: str) -> object:
    return importlib.import_module(f"ev3drive.plots.{name}")


def _resolve(target: str) -> Callable[..., Any]:
    module, _, name = target.partition(":")
    return getattr(_plots_module(module), name)


def _serve(to_parent: int, from_parent: int) -> None:
    """A figure process's life: answer jobs until the parent closes its pipe."""
    while True:
        try:
            target, args, kw = _recv(from_parent)
        except EOFError:
            return
        try:
            reply: tuple[str, object] = ("ok", _resolve(target)(*args, **kw))
        except Exception as exc:  # noqa: BLE001 - sent to the parent, raised there
            reply = ("err", exc)
        try:
            _send(to_parent, reply)
        except (pickle.PicklingError, TypeError, AttributeError) as exc:  # does not pickle
            _send(to_parent, ("err", RuntimeError(f"{reply[1]!r} ({exc})")))


def _child(modules: list[str], ends: list[tuple[int, int]]) -> None:
    """The first figure process: import, warm up, fork the others, serve the first pipe, then
    wait for the others (each ends with the first, so the first outlives them)."""
    os.setpgid(0, 0)  # one group: the parent ends them all at once (stop)
    for name in modules:
        _plots_module(name)
    _warm()
    others = []
    for k in range(1, len(ends)):
        first_thing = guard()
        pid = os.fork()
        if pid == 0:  # shares everything imported above
            first_thing()  # ends with the first process, which ends with the command
            for j, (r, w) in enumerate(ends):
                if j != k:
                    os.close(r)
                    os.close(w)
            _serve(ends[k][1], ends[k][0])
            return
        others.append(pid)
    for r, w in ends[1:]:
        os.close(r)
        os.close(w)
    _serve(ends[0][1], ends[0][0])
    for pid in others:
        try:
            os.waitpid(pid, 0)
        except ChildProcessError:
            pass


def start(modules: Iterable[str] = ("common",), processes: int = PROCESSES
          ) -> bool:
    """Fork the figure processes and have them import ``modules`` (of :mod:`ev3drive.plots`);
    True if they run.

    Call it while the process is single-threaded and before the numeric imports (the children
    inherit what is loaded, and a fork with live threads is unsafe): the console entry does,
    for a command that draws figures. A second call while they run does nothing.
    """
    if _WORKERS:
        return True
    if os.environ.get(WORKER_ENV, "1").strip() == "0" or not hasattr(os, "fork"):
        return False
    import threading

    if threading.active_count() != 1:
        return False
    modules = list(modules)
    parent_ends, child_ends = [], []
    for _ in range(max(1, processes)):
        c_read, p_write = os.pipe()
        p_read, c_write = os.pipe()
        _widen(p_write)
        parent_ends.append((p_read, p_write))
        child_ends.append((c_read, c_write))
    for stream in (sys.stdout, sys.stderr):  # nothing buffered is written twice
        if stream is not None:
            stream.flush()
    first_thing = guard()
    pid = os.fork()
    if pid == 0:  # a figure process: never returns into the command line
        code = 0
        try:
            first_thing()  # ends with the command, even one killed (the second with the first)
            for r, w in parent_ends:
                os.close(r)
                os.close(w)
            _child(modules, child_ends)
        except BaseException:  # noqa: BLE001 - a broken pipe or an interrupt: the parent reports
            code = 1
        finally:
            os._exit(code)
    try:
        os.setpgid(pid, pid)  # also here: no race with the child's own call
    except OSError:
        pass
    for r, w in child_ends:
        os.close(r)
        os.close(w)
    _GROUP.append(pid)
    _WORKERS.extend(_Worker(w, r) for r, w in parent_ends)
    import atexit

    atexit.register(stop)  # idle figure processes must not outlive the command (they hold stdout)
    return True


def _lost(cause: BaseException | None) -> RuntimeError:
    """End the figure processes after one died; the error every drawing gives from then on
    (one drawn here instead could end this process the same way)."""
    _LOST[:] = [True]
    stop()
    err = RuntimeError("the figure process ended without drawing its figures")
    err.__cause__ = cause
    return err


def processes() -> int:
    """How many figure processes draw at once: 1 (this process) without them."""
    return max(1, len(_WORKERS))


def _close(fd: int) -> None:
    try:
        os.close(fd)
    except OSError:
        pass


def _drain(fd: int, timeout_s: float = 10.0) -> None:
    """Read the reply pipe ``fd`` until its writer, one figure process, has closed it.

    A killed process closes its files only once it is dying (SIGKILL takes effect when it next
    leaves the kernel, so a file it is creating is created), and the second figure process is
    the first one's child, which the command cannot reap: the end of its pipe is the one sign
    that it can write nothing more. ``timeout_s`` bounds the wait should a process never die.
    """
    import select
    import time

    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        try:
            ready, _, _ = select.select([fd], [], [], left)
            if ready and not os.read(fd, 1 << 16):
                return
        except OSError:  # already closed
            return


def stop() -> None:
    """End the figure processes (killed: whatever they were drawing is abandoned), reap them.

    Registered with ``atexit`` by :func:`start`; a command that fails with a drawing pending
    calls it (:func:`stopped_on_error`) before its staging folder is removed. It returns once
    every figure process has closed its reply pipe (:func:`_drain`), so no figure is written
    into a folder already cleaned up. Without figure processes, nothing.
    """
    if not _GROUP:
        return
    import signal

    pgid = _GROUP.pop()
    workers = list(_WORKERS)
    _WORKERS.clear()
    # a second Ctrl-C must not cut the wait short (the staging folder is removed after it)
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held) if hasattr(
        signal, "pthread_sigmask") else None
    try:
        for w in workers:
            _close(w.to_child)
        try:
            os.killpg(pgid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        for w in workers:
            _drain(w.from_child)
            _close(w.from_child)
        try:
            os.waitpid(pgid, 0)  # the first; the others are its children (reaped by it or init)
        except ChildProcessError:
            pass
    finally:
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def stopped_on_error() -> Iterator[None]:
    """End the figure processes (:func:`stop`) if the block fails, an interrupt included.

    A command enters it first thing inside its staging folder's block, so whatever the figure
    processes were sent, even by a :func:`draw` that a signal cut short before it returned its
    :class:`Drawing`, stops before the folder is removed.
    """
    try:
        yield
    except BaseException:
        stop()
        raise


class Drawing:
    """A pending (or finished) drawing; :meth:`result` waits for it.

    A block that fails with drawings pending ends the figure processes through
    :func:`stopped_on_error`, which the caller enters around the block.
    """

    def __init__(self, worker: _Worker | None = None, seq: int = 0, value: object = None,
                 error: BaseException | None = None) -> None:
        self._worker = worker
        self._seq = seq
        self._value = value
        self._error = error

    def result(self) -> Any:
        """The drawing function's return value; its exception raised again if it failed.

        Raises
        ------
        RuntimeError
            The figure process ended without answering (killed, or out of memory).
        """
        if self._worker is not None:
            w, self._worker = self._worker, None
            try:
                status, payload = w.reply(self._seq)
            except (EOFError, OSError) as exc:
                raise _lost(exc) from exc
            if status == "ok":
                self._value = payload
            else:
                self._error = payload  # type: ignore[assignment]
        if self._error is not None:
            raise self._error
        return self._value


def draw(target: str, *args: Any, run: bool = True, **kw: Any) -> Drawing:
    """Run the function ``target`` (``"module:function"`` of :mod:`ev3drive.plots`, e.g.
    ``"sim:write_scopes"``) on ``args`` and ``kw`` in the least busy figure process, or
    without them here and now.

    The arguments and the function's return value must pickle (the results of the library's
    computations do). With ``run`` false nothing is drawn and the result is None (a command
    asked for no figures). Once a figure process has ended without answering, this drawing
    and every later one fail with that process's error (:meth:`Drawing.result`); none is
    drawn here instead.
    """
    if not run:
        return Drawing()
    if _LOST:
        return Drawing(error=_lost(None))
    if _WORKERS:
        w = min(_WORKERS, key=lambda x: x.sent - x.received)
        try:
            data = pickle.dumps((target, args, kw), protocol=pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, TypeError, AttributeError):
            pass  # the job does not pickle: draw it here
        else:
            try:
                _write(w.to_child, data)
            except OSError as exc:
                # a figure process is gone, so one of its drawings failed: the command fails
                # as that drawing's result() does (drawing it here could end this process the
                # same way)
                return Drawing(error=_lost(exc))
            else:
                w.sent += 1
                return Drawing(w, w.sent - 1)
    try:
        return Drawing(value=_resolve(target)(*args, **kw))
    except Exception as exc:  # noqa: BLE001 - raised by result(), as from a figure process
        return Drawing(error=exc)
