"""`dualad select-hard`: write a set file of the N scenarios a planner scores worst on, or of
listed ids (``--from-ids``)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from dualad_cli.cli.common import cli_errors, err
from dualad_cli.cli.run import job_progress
from dualad_cli.experiment.select import select_hardest, select_listed


def select_hard(
    set_out: Path = typer.Option(..., "--out", help="The set file to write (YAML)."),
    planner: str = typer.Option("idm", help="Selecting planner, run without a language model."),
    score: str = typer.Option("r-cls", help="Score to rank by: nr-cls or r-cls."),
    count: int = typer.Option(55, help="How many of the worst scenarios to keep."),
    scenarios: Optional[list[str]] = typer.Option(
        None, "--scenarios", "-s", help="Candidate scenarios (files, folders, set files). Default: the built-in suite."),
    results: Optional[Path] = typer.Option(
        None, help="Results folder to reuse (and to resume into when --scenarios is given)."),
    from_ids: Optional[Path] = typer.Option(
        None, help="Build the set from a list of ids (one per line, # comments) instead of scores."),
    name: Optional[str] = typer.Option(None, help="Set name (default: the file name)."),
    seed: Optional[int] = typer.Option(
        None, "--suite-seed", help="Seed of the generated suite the candidates come from (recorded in the set)."),
    controller: str = typer.Option("lqr", help="Ego controller for the selecting run."),
    workers: Optional[int] = typer.Option(None, help="Worker processes for the selecting run."),
    progress: bool = typer.Option(True, "--progress/--no-progress"),
) -> None:
    """Keep the COUNT worst scenarios of a planner as a set file (the Hard-55 rule).

    Ties break by id and failed jobs score 0; --from-ids builds the set from a list of ids
    instead. `dualad run -s SET.yaml` runs exactly that set.
    """
    if from_ids is not None:
        sel = select_listed(from_ids, set_out, scenarios=scenarios or (), name=name, seed=seed)
        for msg in sel.skipped:
            err.print(f"skipped: {msg}", markup=False, highlight=False, soft_wrap=True)
        if sel.sset.missing:
            err.print(f"warning: {len(sel.sset.missing)} of {sel.requested} ids are not among the "
                      "available scenarios (import them first); listed under 'missing'", highlight=False)
    else:
        with job_progress(progress) as callbacks:
            sel = select_hardest(set_out, planner=planner, score=score, count=count,
                                 scenarios=scenarios or (), results=results, name=name, seed=seed,
                                 controller=controller, workers=workers, callbacks=callbacks)
        for msg in sel.skipped:
            err.print(f"skipped: {msg}", markup=False, highlight=False, soft_wrap=True)
        if len(sel.sset.entries) < count:
            err.print(f"warning: only {len(sel.sset.entries)} candidate scenarios, fewer than "
                      f"--count {count}", highlight=False)
    err.print(f"wrote {set_out}: {len(sel.sset.entries)} scenarios", markup=False, highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``select-hard`` to the app."""
    app.command("select-hard")(cli_errors(select_hard))
