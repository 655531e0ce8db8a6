"""What the console entry does before the command line loads (typer, rich, numpy).

:func:`prepare` reads the command from the words of the command line alone
(:func:`command_word`), pauses Python's cyclic garbage collector for the commands of
:data:`COLLECTOR_OFF`, and starts the figure processes
(:func:`ev3drive.apps.figure_worker.start`) for a command that draws. Both console entries call it
(``ev3drive`` = :func:`ev3drive.__main__.main`, and ``python -m ev3drive.apps.cli``); library
calls and ``app()`` in process (the tests) leave the collector as it is.

Why the collector: the collector's own time in ``design --no-figures --json`` is 0.10-0.17 s of
its 0.8-1.0 s (about 270 young, 24 middle and 2 full passes, the full ones 0.07-0.12 s, over the
objects numba, typer and the library create at start-up: ``benchmarks/bench_cli.py`` times it
with a ``gc.callbacks`` hook and runs the commands with and without it). These commands end
within seconds and build few reference cycles besides their figures' (arrays and frozen
dataclasses), which then stay until the process ends; memory stays about as it was: peak RSS 330
MB against 323 MB for ``design`` with figures, 361 MB against 356 MB for ``workshop --robots 0``
and 368 MB against 362 MB for ``workshop --robots 1000`` (``/usr/bin/time -f %M``; its
``results.json`` the same bytes, 11.6 s against 13.1 s). Reference counting still frees
everything else at once. The server (``studio``) and the population commands keep the collector;
``EV3DRIVE_PAUSE_GC=0`` keeps it for every command.
"""

from __future__ import annotations

import gc
import os
from collections.abc import Sequence

__all__ = ["COLLECTOR_OFF", "PAUSE_GC_ENV", "command_word", "prepare"]

#: Commands that run without the cyclic garbage collector from the console.
COLLECTOR_OFF = frozenset({"simulate", "identify", "design", "workshop"})
#: Set to 0 to keep the collector for every command.
PAUSE_GC_ENV = "EV3DRIVE_PAUSE_GC"


def command_word(argv: Sequence[str]) -> str | None:
    """The command of command line ``argv`` (without the program), read before any parsing:
    the first word that is not an option (the group's own options take no value); None if
    there is none."""
    return next((w for w in argv if not w.startswith("-")), None)


def prepare(argv: Sequence[str]) -> None:
    """Set up the process for the command of ``argv``: the collector paused for
    :data:`COLLECTOR_OFF`, the figure processes started for a command that draws. A second
    call does nothing more."""
    word = command_word(argv)
    if word in COLLECTOR_OFF and os.environ.get(PAUSE_GC_ENV, "1").strip() != "0":
        gc.disable()
    from ev3drive.apps import figure_worker as fw

    # a wrong guess costs only time: unused processes are ended at exit, and without them the
    # figures are drawn in process
    if word in fw.FIGURE_MODULES and not fw.NO_DRAWING.intersection(argv):
        fw.start(fw.FIGURE_MODULES[word])
