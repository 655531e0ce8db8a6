"""Command-line interface: ``ev3drive COMMAND --help`` explains every option with units."""

from __future__ import annotations

# each command module registers its commands on the app when imported
from ev3drive.apps.cli import (  # noqa: F401
    compare_cmd,
    design_cmd,
    export_cmd,
    ident_cmd,
    report_cmd,
    sim_cmd,
    studio_cmd,
    verify_cmd,
    workshop_cmd,
)
from ev3drive.apps.cli.app import app

__all__ = ["app", "main"]


def main() -> None:
    """Entry point of the ``ev3drive`` console command."""
    app()
