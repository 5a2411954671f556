"""`dualad report RESULTS_DIR`: re-render summary.csv, summary.md and the table from results.csv."""

from __future__ import annotations

from pathlib import Path

import typer

from dualad_cli.cli.common import cli_errors, err, print_table
from dualad_cli.experiment.failures import failure_lines
from dualad_cli.experiment.runner import load_results
from dualad_cli.experiment.tables import rich_table, write_summaries


def report(results_dir: Path = typer.Argument(..., help="A run folder holding results.csv.")) -> None:
    """Rebuild the score tables of a run from its results.csv (after editing or merging rows)."""
    rows = load_results(results_dir)
    summary = write_summaries(rows, results_dir)
    print_table(rich_table(summary))
    err.print(f"wrote {results_dir / 'summary.csv'} and {results_dir / 'summary.md'}",
              markup=False, highlight=False)
    for line in failure_lines(rows, total=len(rows)):
        err.print(line, markup=False, highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add ``report`` to the app."""
    app.command("report")(cli_errors(report))
