"""Command-line interface: ``ev3drive COMMAND --help`` explains every option with units.

The commands are loaded when they run (:data:`ev3drive.apps.cli.app.COMMANDS`), so
``ev3drive --help`` and ``ev3drive --version`` start without the numeric stack.
"""

from __future__ import annotations

import sys

from ev3drive.apps import startup
from ev3drive.apps.cli.app import COMMANDS, app

__all__ = ["app", "main", "load_all", "fast_exit"]


def load_all() -> None:
    """Import every command module (registers every command on :data:`app`)."""
    import importlib

    for module in sorted({m for m, _ in COMMANDS.values()}):
        importlib.import_module(f"ev3drive.apps.cli.{module}")


def main() -> None:
    """Run the command line of ``sys.argv`` (what the ``ev3drive`` console command runs, through
    :func:`ev3drive.__main__.main`, which prepares the process earlier still).

    The process is prepared for the command (:func:`ev3drive.apps.startup.prepare`: the
    garbage collector, the figure processes; already done: nothing more). The process
    ends by :func:`fast_exit` once the command is done: the interpreter's own teardown of the
    numeric stack (numba's compiled modules, matplotlib, scipy) took 0.2-0.4 s after every
    command had written its last byte.
    """
    startup.prepare(sys.argv[1:])  # for python -m ev3drive.apps.cli
    try:
        app()
    except SystemExit as exc:
        fast_exit(exc.code)
        raise


#: Set to 0 to end the command line through the interpreter's normal shutdown.
FAST_EXIT_ENV = "EV3DRIVE_FAST_EXIT"


def fast_exit(code: object) -> None:
    """End the process now with ``code`` if that loses nothing, else return.

    It does when only the main thread is left (no worker, cluster or pool thread to join), the
    code is an int or None, and stdout and stderr flush: the ``atexit`` handlers run first
    (``weakref.finalize``, multiprocessing's and the user's), then ``os._exit``, which skips
    only the freeing of every module and object. Every file a command writes is closed before
    it returns. ``EV3DRIVE_FAST_EXIT=0`` turns this off.
    """
    import atexit
    import os
    import sys
    import threading

    if os.environ.get(FAST_EXIT_ENV, "1").strip() == "0":
        return
    if code is not None and (isinstance(code, bool) or not isinstance(code, int)):
        return
    if threading.active_count() != 1 or threading.current_thread() is not threading.main_thread():
        return
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
    except (OSError, ValueError):
        return  # a closed or broken pipe: the normal shutdown reports it as before
    atexit._run_exitfuncs()
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
    except (OSError, ValueError):
        pass
    os._exit(code or 0)
