"""``python -m ev3drive``: the command line."""

from .cli import main

main()
