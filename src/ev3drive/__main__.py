"""``python -m ev3drive``: the command line."""

from ev3drive.apps.cli import main

main()
