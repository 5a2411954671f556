"""`dualad validate PATH...`: check scenario files (formats v1 and v2) and list every problem."""

from __future__ import annotations

from pathlib import Path

import typer

from dualad_cli.cli.common import cli_errors, out
from dualad_cli.errors import DualadError
from dualad_cli.scenario.io import SCENARIO_SUFFIXES, iter_scenario_files, validate_file


def validate(
    paths: list[Path] = typer.Argument(
        ..., metavar="PATH",
        help="Scenario files, or directories whose *.json / *.json.gz files are checked.",
    ),
) -> None:
    """Check scenario files; print each problem as FILE: JSON_PATH: message.

    Folders are searched with their sub-folders. Besides the format, the simulator's
    conditions are checked (10 Hz steps, at least 1 s).

    Exits with 1 if any file is invalid, 0 otherwise.
    """
    files = iter_scenario_files(paths)
    if not files:
        raise DualadError(
            f"no scenario files ({', '.join('*' + s for s in SCENARIO_SUFFIXES)}) in "
            + ", ".join(str(p) for p in paths)
        )
    invalid = 0
    for f in files:
        problems = validate_file(f, runnable=True)
        invalid += bool(problems)
        for p in problems:
            # markup off: JSON paths like agents[3] must print verbatim.
            out.print(str(p), markup=False, highlight=False, soft_wrap=True)
    summary = f"{len(files) - invalid} files ok"
    if invalid:
        summary += f", {invalid} invalid"
    out.print(summary, markup=False, highlight=False)
    if invalid:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add ``validate`` to the app."""
    app.command("validate")(cli_errors(validate))
