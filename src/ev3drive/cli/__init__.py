"""Command-line interface: ``ev3drive COMMAND --help`` explains every option with units."""

from __future__ import annotations

from . import design_cmd, ident_cmd, sim_cmd, workshop_cmd  # noqa: F401  (each registers)
from .app import app

__all__ = ["app", "main"]


def main() -> None:
    """Entry point of the ``ev3drive`` console command."""
    app()
