"""Option parsing shared by commands that run the simulator (simulate, verify, workshop).

:func:`build_config` and :data:`OPTION_NAMES` live in :mod:`ev3drive.lab.resolution`, the one
resolution of "which model, which controller, which conditions"; they are imported here for
the commands that build a run from a file and options.
"""

from __future__ import annotations

from ev3drive.errors import ParameterError
from ev3drive.io.matlab import safe_eval

__all__ = ["parse_number", "print_sources"]


def parse_number(option: str, text: str | float | None) -> float | None:
    """Parse an option value that may be a fraction such as ``1/6``."""
    if text is None or isinstance(text, int | float):
        return text
    try:
        return safe_eval(str(text))
    except ValueError as exc:
        raise ParameterError(option, text, f"not a number ({exc})") from None


def __getattr__(name: str) -> object:
    # the one home of these is the lab's resolution; looked up when asked for, so that the
    # options parser (which imports this module) loads no numeric code for `--help`
    if name in ("OPTION_NAMES", "build_config", "merge"):
        from ev3drive.lab import resolution

        return getattr(resolution, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def print_sources(lines: list[str]) -> None:
    """Print the resolution's lines (which model, which controller, which conditions, each
    with its source) on stdout, before a command's results; with ``--json`` they are the
    ``sources`` object instead."""
    from ev3drive.apps.cli.app import out_console

    for line in lines:
        out_console.print(line, markup=False, highlight=False, soft_wrap=True)
