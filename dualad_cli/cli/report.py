"""`dualad report RESULTS_DIR`: re-render summary.csv, summary.md and the table from results.csv."""

from __future__ import annotations

from pathlib import Path

import typer

from dualad_cli.cli.common import cli_errors, err, out, print_table
from dualad_cli.errors import DualadError
from dualad_cli.experiment.failures import failure_lines
from dualad_cli.experiment.runner import load_results
from dualad_cli.experiment.tables import rich_table, write_summaries


def report(
    results_dir: Path = typer.Argument(..., help="A run folder holding results.csv."),
    layout: str = typer.Option(
        "long", help="What to print: long (the score table per variant), paper (the paper's "
                     "Tables I-III, Markdown) or metrics (per-metric means, Markdown). Every "
                     "layout is written to the folder whatever is printed."),
) -> None:
    """Rebuild the score tables of a run from its results.csv (after editing or merging rows).

    Writes summary.csv (with the paired statistics), summary.md (every layout, the paired
    statistics and links to the pictures of `dualad plot`), paper_table1.csv (and
    paper_table2.csv, paper_table3.csv when the grid holds them) and metrics.csv.
    """
    from dualad_cli.experiment.layouts import LAYOUTS, build_extras

    if layout not in LAYOUTS:
        raise DualadError(f"--layout: {layout!r} is not one of {', '.join(LAYOUTS)}")
    rows = load_results(results_dir)
    summary = write_summaries(rows, results_dir)
    if layout == "long":
        print_table(rich_table(summary))
    else:
        extras = build_extras(rows, summary)
        text = ("\n".join(t.markdown for t in extras.paper) if layout == "paper"
                else extras.metrics.markdown)
        out.print(text or "_no results_", markup=False, highlight=False, soft_wrap=True)
    err.print(f"wrote {results_dir / 'summary.csv'} and {results_dir / 'summary.md'}",
              markup=False, highlight=False)
    for line in failure_lines(rows, total=len(rows)):
        err.print(line, markup=False, highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add ``report`` to the app."""
    app.command("report")(cli_errors(report))
