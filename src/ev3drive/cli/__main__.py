"""``python -m ev3drive.cli``: the command line."""

from . import main

main()
