"""Where the compiled simulator caches its machine code, keyed by the compiled sources.

numba's on-disk cache checks only the timestamp of the file that holds the cached function, not
the files it calls into: after an edit of ``model/plant.py`` alone, the cached loop of
``sim/engine.py`` would still run the old equations. Keying the cache folder by a hash of every
compiled module makes a changed source compile afresh, and a second process with unchanged
sources loads the cache.
The base folder is ``$NUMBA_CACHE_DIR`` if set, else the environment's cache folder
(:func:`ev3drive._cachedir.default_cache_base`: a virtual environment's ``var/cache/ev3drive``),
so a command from an activated shell loads what ``make demo`` compiled.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ev3drive._cachedir import default_cache_base

_COMPILED = ("model/lanes.py", "model/layout.py", "model/signals.py", "model/plant.py",
             "model/body.py", "model/motor.py", "model/controllers.py", "model/_quantised.py",
             "sim/engine.py", "sim/replay.py")


def cache_dir() -> Path:
    """The cache folder for the current compiled sources."""
    here = Path(__file__).parent
    h = hashlib.sha1()
    for name in _COMPILED:
        h.update((here / name).read_bytes())
    env = os.environ.get("NUMBA_CACHE_DIR")
    base = Path(env) if env else default_cache_base()
    return base / f"ev3drive-{h.hexdigest()[:12]}"


def configure() -> None:
    """Point numba's cache at :func:`cache_dir` (before any ev3drive function is compiled)."""
    from numba.core import config

    path = cache_dir()
    config.CACHE_DIR = str(path)


# --- compiled in a child process, run from the cache ------------------------------------------
# numba's freshly compiled machine code and the same code loaded from its cache differ in the
# last bits (fastmath contraction decided differently), so the first run on a cold cache would
# differ from every later run. The first call of a function whose cache is cold compiles it in a
# child process (which writes the cache) and then loads it here: every process runs cached code.
_WARM_ENV = "EV3DRIVE_COMPILING"
_WARM_LOCK = threading.Lock()
_WARMED: set[str] = set()


def ensure_cached(dispatcher: Any, name: str, code: str, *, fork: bool = False) -> None:
    """Make sure numba's cache holds ``dispatcher`` before this process first calls it.

    Parameters
    ----------
    dispatcher : numba dispatcher
        The compiled function (``@njit(cache=True)``).
    name : str
        Its name for the marker file ``warm-NAME`` in :func:`cache_dir`, written once a child
        process has compiled it into the cache.
    code : str
        Python code the child runs to compile it (a short run with the real argument types).
    fork : bool
        The child may be a fork of this process (:func:`_run_child`), which has numba and the
        library imported already; only for code that runs no parallel kernel (an OpenMP
        runtime started before a fork does not work in the child).

    Nothing happens when the function is already compiled or loaded here, when the marker
    exists, or inside such a child. If the child cannot run, the caller compiles in-process
    (the first run's last bits may then differ from later ones).
    """
    if name in _WARMED or os.environ.get(_WARM_ENV):
        return
    with _WARM_LOCK:
        if name in _WARMED:
            return
        _WARMED.add(name)
        marker = _marker(name)
        if dispatcher.signatures or marker.exists():
            return
        # One compile per kernel across processes: a second process that finds the cache cold
        # while the first one's child compiles waits for it and then loads the cache (pytest's
        # workers, two commands started together) instead of compiling the same code again.
        with _file_lock(cache_dir() / f".warm-{name}.lock"):
            if marker.exists():
                return
            if _run_child(code, fork=fork):
                try:
                    marker.write_text("compiled by a child process\n", encoding="utf-8")
                except OSError:
                    pass


def _marker(name: str) -> Path:
    """The file that says a child process has compiled kernel ``name`` into the cache."""
    return cache_dir() / f"warm-{name}"


def is_cached(dispatcher: Any, name: str) -> bool:
    """Whether ``dispatcher`` is compiled or loaded in this process, or in the cache (its
    marker, see :func:`ensure_cached`), or this process already went through
    :func:`ensure_cached` for it: a call then starts no child compile."""
    return name in _WARMED or bool(dispatcher.signatures) or _marker(name).exists()


def _run_child(code: str, *, fork: bool) -> bool:
    """Run ``code`` in a child process with :data:`_WARM_ENV` set; True if it succeeded.

    With ``fork``, and where the platform forks and only this thread runs, the child is a fork
    of this process: it starts with numba and the library imported, which saves the 0.4-0.5 s
    of CPU a new interpreter spends importing them (``benchmarks/README.md``, first runs). Its
    output is discarded and its collector on, as in a new interpreter. Else, or if the fork
    fails, a new interpreter runs ``code`` (at most 15 minutes).
    """
    if fork and hasattr(os, "fork") and threading.active_count() == 1:
        for stream in (sys.stdout, sys.stderr):  # nothing buffered is written twice
            if stream is not None:
                stream.flush()
        try:
            pid = os.fork()
        except OSError:
            pid = -1
        if pid == 0:  # the child: never returns
            status = 1
            try:
                import gc

                gc.enable()
                os.environ[_WARM_ENV] = "1"
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, 1)
                os.dup2(devnull, 2)
                exec(compile(code, "<ev3drive warm-up>", "exec"), {"__name__": "__warm__"})
                status = 0
            except BaseException:  # noqa: BLE001, S110 - the parent compiles in-process
                pass
            finally:
                os._exit(status)
        if pid > 0:
            try:
                _, status = os.waitpid(pid, 0)
            except BaseException:  # an interrupt: the child must not outlive the wait
                import signal

                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                raise
            return os.waitstatus_to_exitcode(status) == 0
    try:
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              env={**os.environ, _WARM_ENV: "1"}, timeout=900)
    except (OSError, subprocess.SubprocessError):
        return False
    return done.returncode == 0


@contextlib.contextmanager
def _file_lock(path: Path) -> Iterator[None]:
    """An exclusive ``flock`` on ``path`` for the block (none where the platform or the folder
    does not allow it: then two processes may both compile, which is only slower)."""
    try:
        import fcntl

        path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(path, "a")  # noqa: SIM115  (held for the block, closed in finally)
    except (ImportError, OSError):
        yield
        return
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX)
        except OSError:
            pass
        yield
    finally:
        fh.close()  # closing releases the lock


configure()
