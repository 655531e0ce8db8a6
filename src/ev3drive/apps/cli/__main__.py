"""``python -m ev3drive.apps.cli``: the command line."""

from ev3drive.apps.cli import main

main()
