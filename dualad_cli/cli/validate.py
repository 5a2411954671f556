"""`dualad validate` (to be written by its owner)."""

import typer


def register(app: typer.Typer) -> None:
    """Add this module's command(s) to the app."""
