"""``python -m ev3drive`` and the ``ev3drive`` console command: the command line."""

from __future__ import annotations

import sys


def main() -> None:
    """Run the command line of ``sys.argv``: :func:`ev3drive.apps.cli.main`.

    A command that draws figures first forks its figure process
    (:func:`ev3drive.apps.figure_worker.start_for`) here, before the command line imports its
    own modules (typer, rich): the figure process starts its imports that much earlier.
    """
    from ev3drive.apps import figure_worker

    figure_worker.start_for(sys.argv[1:])
    from ev3drive.apps.cli import main as cli_main

    cli_main()


if __name__ == "__main__":
    main()
