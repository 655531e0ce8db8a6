"""What the console entry does before the command line loads (typer, rich, numpy).

:func:`prepare` reads the command from the words of the command line alone
(:func:`command_word`) and starts the figure processes
(:func:`ev3drive.apps.figure_worker.start`) for a command that draws. Both console entries call it
(``ev3drive`` = :func:`ev3drive.__main__.main`, and ``python -m ev3drive.apps.cli``); library
calls and ``app()`` in process (the tests) start none.

Python's cyclic garbage collector is left as it is: pausing it for the short commands saved
nothing measurable (the mechanisms table of ``benchmarks/bench_cli.py`` measured it on and off),
so that mechanism is gone.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["command_word", "prepare"]


def command_word(argv: Sequence[str]) -> str | None:
    """The command of command line ``argv`` (without the program), read before any parsing:
    the first word that is not an option (the group's own options take no value); None if
    there is none."""
    return next((w for w in argv if not w.startswith("-")), None)


def prepare(argv: Sequence[str]) -> None:
    """Set up the process for the command of ``argv``: the figure processes started for a
    command that draws. A second call does nothing more."""
    word = command_word(argv)
    from ev3drive.apps import figure_worker as fw

    # a wrong guess costs only time: unused processes are ended at exit, and without them the
    # figures are drawn in process
    if word in fw.FIGURE_MODULES and not fw.NO_DRAWING.intersection(argv):
        fw.start(fw.FIGURE_MODULES[word])
