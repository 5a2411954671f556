"""`dualad import FORMAT SRC --out DIR`: convert real driving logs into dualad JSON logs."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from dualad_cli.cli.common import cli_errors, err, print_table
from dualad_cli.scenario.importers.registry import IMPORTERS

#: The FORMAT choices: every registered importer.
Format = Enum("Format", {name: name for name in IMPORTERS}, type=str)  # type: ignore[misc]


@cli_errors
def import_cmd(
    fmt: Format = typer.Argument(..., metavar="FORMAT", help="; ".join(f"{n}: {i.description}" for n, i in IMPORTERS.items())),
    src: Path = typer.Argument(..., help="A scenario file or folder (searched recursively)."),
    out_dir: Path = typer.Option(..., "--out", "-o", help="Folder for the JSON logs."),
    max_seconds: Optional[float] = typer.Option(
        None, "--max-seconds", help="Keep only the first seconds of each log (nuPlan: 15)."),
    ego_id: Optional[str] = typer.Option(
        None, "--ego-id", help="commonroad: the recorded vehicle to promote to ego "
        "(default: the longest track near the planning problem's start)."),
    plot: bool = typer.Option(False, "--plot", help="Also write <id>.png next to each log."),
) -> None:
    """Import real driving logs into JSON logs; exit 1 if any input failed."""
    from dualad_cli.scenario.importers.batch import import_source
    from dualad_cli.scenario.importers.common import ImportConfig

    if max_seconds is not None and max_seconds <= 0:
        raise typer.BadParameter("must be > 0", param_hint="--max-seconds")

    def done(item) -> None:
        if plot:
            from dualad_cli.experiment.plots import plot_scenario

            plot_scenario(item.scenario, item.output.with_suffix(".png"))
        err.print(f"imported {item.source} -> {item.output} ({item.seconds:.2f} s)",
                  highlight=False)

    report = import_source(fmt.value, src, out_dir, ImportConfig(max_seconds=max_seconds),
                           ego_id=ego_id, on_done=done)
    table = Table("scenario", "steps", "agents", "lanes", "route roadblocks", "file")
    for d in report.done:
        sc = d.scenario
        table.add_row(sc.id, str(sc.num_steps), str(sc.agents.num_agents),
                      str(len(sc.map.lanes)), str(len(sc.route_roadblock_ids)), str(d.output))
    print_table(table)
    for path, msg in report.failed:
        err.print(f"[bold red]failed:[/] {escape(msg)}", highlight=False, soft_wrap=True)
    if report.failed:
        err.print(f"{len(report.failed)} of {len(report.failed) + len(report.done)} inputs "
                  "could not be imported", highlight=False)
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("import")(import_cmd)
