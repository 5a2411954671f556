"""`dualad generate --out DIR [--count N] [--seed S] [--types T1,T2]`: write the built-in suite."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from dualad_cli.cli.common import cli_errors, err, out
from dualad_cli.scenario.synth import SCENARIO_TYPES, SUITE_VERSION, generate_suite, parse_types


def generate(
    out_dir: Path = typer.Option(..., "--out", help="Folder for the scenario files (created)."),
    count: int = typer.Option(len(SCENARIO_TYPES), "--count", min=1,
                              help="Number of scenarios; types are assigned round-robin."),
    seed: int = typer.Option(0, "--seed", help="Suite seed: same seed and version, same bytes."),
    types: str = typer.Option("", "--types", metavar="T1,T2",
                              help="Comma-separated scenario types (default: all; see docs/scenarios.md)."),
    workers: int = typer.Option(0, "--workers", min=0, help="Processes (0 = one per CPU)."),
) -> None:
    """Generate scenarios of the built-in suite as JSON logs."""
    kinds = parse_types(types or None)
    with Progress(TextColumn("generating"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=err, transient=True) as bar:
        task = bar.add_task("generate", total=count)
        paths = generate_suite(out_dir, count, seed, kinds, workers=workers or None,
                               progress=lambda _sid: bar.advance(task))
    out.print(f"wrote {len(paths)} scenarios ({len(set(kinds[: len(paths)]))} types, suite "
              f"{SUITE_VERSION}, seed {seed}) to {out_dir}", markup=False, highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``generate`` to the app."""
    app.command("generate")(cli_errors(generate))
