"""The typer application and the conventions every command shares.

Commands live in their own modules (``sim_cmd``, ``ident_cmd``, ``design_cmd``, ...) and register
themselves on :data:`app` when imported. They are thin shells over the public API: parse options,
call the library, print a rich table or ``--json``, and exit non-zero on failure.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from rich.console import Console

from ev3drive.encoding import dumps
from ev3drive.errors import Ev3DriveError

app = typer.Typer(
    name="ev3drive",
    help="EV3 drive-wheel modelling and control: simulate, identify, design, verify, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

#: Human-facing output and progress go to stderr so ``--json`` stdout stays machine-readable.
err_console = Console(stderr=True)
out_console = Console()

F = TypeVar("F", bound=Callable[..., Any])


def handle_errors(func: F) -> F:
    """Turn :class:`Ev3DriveError` (bad input) into a one-line message and exit code 2."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except Ev3DriveError as exc:
            err_console.print(f"[bold red]error:[/] {exc}")
            raise typer.Exit(code=2) from None

    return wrapper  # type: ignore[return-value]


def print_json(data: Any) -> None:
    """Print ``data`` as canonical JSON on stdout (for scripts; see
    :func:`ev3drive.encoding.dumps`)."""
    sys.stdout.write(dumps(data))
