"""`dualad compare BASE NEW`: two runs' scores side by side, with a verdict as the exit code."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from dualad_cli.cli.common import cli_errors
from dualad_cli.experiment.compare import (compare as compare_sides, load_side, render_markdown,
                                           render_text, to_json)


class Format(str, Enum):
    text = "text"
    markdown = "markdown"
    json = "json"


def compare(
    base: Path = typer.Argument(..., help="The reference: a results folder or a summary.csv."),
    new: Path = typer.Argument(..., help="The run to judge: a results folder or a summary.csv."),
    tol: float = typer.Option(0.0, "--tol", help="Allowed fall of a cell's score, in points on the 0-100 scale."),
    tol_scenario: Optional[float] = typer.Option(
        None, "--tol-scenario",
        help="Allowed fall of one job's score, in points; not given = jobs are judged by their status only."),
    any_change: bool = typer.Option(
        False, "--any-change",
        help="A rise or a fixed job beyond tolerance also exits 1 (a baseline re-recorded only on purpose)."),
    fmt: Format = typer.Option(Format.text, "--format", help="text, markdown (for a pull-request comment) or json."),
) -> None:
    """Compare two runs and exit 0 (same), 1 (regression) or 2 (other grids).

    Cells are matched by (set, planner, llm, encoder, mode, scenario type), jobs by
    scenario. Lists regressions, new failures (with their reason), cells and jobs on one
    side only, cache misses, improvements.

    Exit codes: 0 within tolerance; 1 a regression or a new failure (with --any-change, any
    move); 2 the grids differ (a
    cell or job on one side only; never a silent pass); a bad file is also 1 (an error
    line on stderr), a usage error is also 2 (Click's own).
    """
    c = compare_sides(load_side(base), load_side(new), tol=tol, tol_scenario=tol_scenario,
                      any_change=any_change)
    if fmt is Format.json:
        text = json.dumps(to_json(c), indent=2) + "\n"
    else:
        text = render_markdown(c) if fmt is Format.markdown else render_text(c)
    typer.echo(text, nl=False)  # exact text: never wrapped, parseable as JSON
    raise typer.Exit(c.exit_code)


def register(app: typer.Typer) -> None:
    """Add ``compare`` to the app."""
    app.command("compare")(cli_errors(compare))
