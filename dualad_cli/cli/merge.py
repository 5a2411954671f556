"""`dualad merge OUT DIR...`: one results folder from several runs of the same experiment."""

from __future__ import annotations

from pathlib import Path

import typer

from dualad_cli.cli.common import cli_errors, err, print_table
from dualad_cli.experiment.failures import failure_lines
from dualad_cli.experiment.tables import rich_table


def merge(
    out_dir: Path = typer.Argument(..., metavar="OUT", help="New results folder for the merged run."),
    folders: list[Path] = typer.Argument(..., metavar="DIR", help="Results folders to merge (shards, batch jobs)."),
) -> None:
    """Merge results folders of one experiment (e.g. the shards of --shard I/N) into OUT.

    Every folder's run.yaml must have the same fingerprint; a job found in two folders is kept
    once when both rows agree on status and score, and refused otherwise. Writes
    OUT/results.csv, OUT/run.yaml (resumable with dualad run --config OUT/run.yaml), the saved
    rollouts and the summaries. Exit 0 on success, 1 on bad input (error: names the folder).
    """
    from dualad_cli.experiment.merge import merge_runs

    result = merge_runs(out_dir, folders)
    print_table(rich_table(result.summary))
    parts = ", ".join(f"{n} from {d}" for d, n in result.counts.items())
    err.print(f"merged {len(result.rows)} rows ({parts}; {result.duplicates} duplicates kept "
              f"once) into {result.out_dir}", markup=False, highlight=False, soft_wrap=True)
    for line in [*result.warnings, *failure_lines(result.rows, total=len(result.rows))]:
        err.print(line, markup=False, highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add ``merge`` to the app."""
    app.command("merge")(cli_errors(merge))
