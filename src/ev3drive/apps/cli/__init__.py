"""Command-line interface: ``ev3drive COMMAND --help`` explains every option with units.

The commands are loaded when they run (:data:`ev3drive.apps.cli.app.COMMANDS`), so
``ev3drive --help`` and ``ev3drive --version`` start without the numeric stack.
"""

from __future__ import annotations

import sys

from ev3drive.apps import startup
from ev3drive.apps.cli.app import COMMANDS, app

__all__ = ["app", "main", "load_all"]


def load_all() -> None:
    """Import every command module (registers every command on :data:`app`)."""
    import importlib

    for module in sorted({m for m, _ in COMMANDS.values()}):
        importlib.import_module(f"ev3drive.apps.cli.{module}")


def main() -> None:
    """Run the command line of ``sys.argv`` (what the ``ev3drive`` console command runs, through
    :func:`ev3drive.__main__.main`, which prepares the process earlier still).

    The process is prepared for the command (:func:`ev3drive.apps.startup.prepare`: the
    garbage collector, the figure processes; already done: nothing more), and ends through the
    interpreter's normal shutdown.
    """
    startup.prepare(sys.argv[1:])  # for python -m ev3drive.apps.cli
    app()
