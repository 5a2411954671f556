"""`dualad plot RESULTS_DIR`: velocity profiles, bird's-eye views and score bars as PNG files."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from dualad_cli.cli.common import cli_errors, err, out
from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import parse_mode, split_list


def plot(
    results_dir: Path = typer.Argument(..., help="A run folder holding results.csv (and rollouts/)."),
    scenario: Optional[list[str]] = typer.Option(
        None, "--scenario", help="Scenario id to draw; repeat for several. Default: the --top "
                                 "scenarios whose score the model changed most."),
    planner: Optional[list[str]] = typer.Option(
        None, "--planner", help="Planner(s) to draw (repeat, or a comma list). Default: all."),
    modes: Optional[str] = typer.Option(None, help="Comma list of modes to draw: nr, r. Default: both."),
    top: int = typer.Option(3, min=1, help="Scenarios to draw when no --scenario is given."),
) -> None:
    """Write PNGs into DIR/plots: scores_by_set.png, and per chosen scenario, planner and mode
    velocity__*.png (speed, model cap, answers, collisions) and bev__*.png (bird's-eye view of
    each variant). Needs the rollouts saved by `dualad run` (--save-rollouts); summary.md then
    links the pictures. Exit 1 when a named scenario has no saved rollout."""
    from dualad_cli.experiment.figures import plot_run
    from dualad_cli.experiment.runner import load_results
    from dualad_cli.experiment.tables import write_summaries

    planners = [p for item in planner or [] for p in (split_list(item) or ())]
    mode_values = [parse_mode(m).value for m in split_list(modes) or ()]
    written = plot_run(results_dir, scenarios=scenario or (), planners=planners,
                       modes=mode_values, top=top)
    if len(written) == 1:
        err.print("no saved rollouts to draw (run with --save-rollouts); wrote the score bars only",
                  markup=False, highlight=False)
    write_summaries(load_results(results_dir), results_dir)  # links the pictures
    for p in written:
        out.print(str(p), markup=False, highlight=False, soft_wrap=True)
    err.print(f"wrote {len(written)} pictures into {results_dir / 'plots'}; linked from "
              f"{results_dir / 'summary.md'}", markup=False, highlight=False)
    if not written:
        raise DualadError("nothing drawn")


def register(app: typer.Typer) -> None:
    """Add ``plot`` to the app."""
    app.command("plot")(cli_errors(plot))
