"""Command-line interface: ``ev3drive COMMAND --help`` explains every option with units."""

from __future__ import annotations

from . import (  # noqa: F401  (each module registers its commands)
    design_cmd,
    ident_cmd,
    sim_cmd,
    studio_cmd,
    verify_cmd,
    workshop_cmd,
)
from .app import app

__all__ = ["app", "main"]


def main() -> None:
    """Entry point of the ``ev3drive`` console command."""
    app()
