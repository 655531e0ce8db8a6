"""``python -m ev3drive`` and the ``ev3drive`` console command: the command line."""

from __future__ import annotations

import sys


def main() -> None:
    """Run the command line of ``sys.argv``: :func:`ev3drive.apps.cli.main`.

    The process is prepared first (:func:`ev3drive.apps.startup.prepare`), before the command
    line imports its own modules (typer, rich): a command that draws figures forks its figure
    processes here, which start their imports that much earlier.
    """
    from ev3drive.apps import startup

    startup.prepare(sys.argv[1:])
    from ev3drive.apps.cli import main as cli_main

    cli_main()


if __name__ == "__main__":
    main()
