"""`dualad select-hard`: write a set file of the N scenarios a planner scores worst on, or of
listed ids (``--from-ids``)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
import yaml

from dualad_cli.cli.common import cli_errors, err
from dualad_cli.cli.run import job_progress
from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import NO_LLM, RunConfig
from dualad_cli.experiment.runner import (RESULTS_FILE, RUN_FILE, load_results, run_experiment,
                                          scan_scenarios)
from dualad_cli.experiment.scenario_sets import (read_id_list, resolve_scenarios, suite_seed,
                                                 suite_version, write_set_file)
from dualad_cli.experiment.select import hard_set, score_mode, set_from_ids


def _run_record(results_dir: Path) -> dict:
    path = results_dir / RUN_FILE
    if not path.is_file():
        return {}
    try:
        rec = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError:
        return {}
    return rec if isinstance(rec, dict) else {}


def _seed(default_suite: bool, given: int | None) -> int | None:
    """The seed of the candidate suite: given, or the built-in suite's when that was used."""
    if given is not None:
        return given
    return suite_seed() if default_suite else None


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
        ids = read_id_list(from_ids)
        resolved = resolve_scenarios(scenarios or [])
        infos, invalid = scan_scenarios(resolved)
        for msg in invalid:
            err.print(f"skipped: {msg}", markup=False, highlight=False, soft_wrap=True)
        sset = set_from_ids(ids, {s.id: s.path for s in infos}, set_path=set_out, name=name,
                            source=str(from_ids), suite_version=suite_version(),
                            seed=_seed(not scenarios, seed))
        write_set_file(sset, set_out)
        if sset.missing:
            err.print(f"warning: {len(sset.missing)} of {len(ids)} ids are not among the available "
                      "scenarios (import them first); listed under 'missing'", highlight=False)
        err.print(f"wrote {set_out}: {len(sset.entries)} scenarios", markup=False, highlight=False)
        return

    mode = score_mode(score)
    reuse = results is not None and not scenarios and (results / RESULTS_FILE).is_file()
    if reuse:
        rows = load_results(results)
        results_dir = results
        rec = _run_record(results)
        version = None if rec.get("suite_version") is None else str(rec["suite_version"])
        default_suite = any(str(s).startswith("<default suite") for s in rec.get("scenarios") or [])
    else:
        if results is not None and not scenarios and not (results / RESULTS_FILE).exists():
            raise DualadError(f"{results / RESULTS_FILE}: no such results file; pass --scenarios "
                              "to run the selecting planner into that folder")
        cfg = RunConfig(scenarios=tuple(scenarios or ()), planners=(planner,), llms=(NO_LLM,),
                        modes=(mode,), controller=controller, workers=workers,
                        out=None if results is None else str(results))
        with job_progress(progress) as callbacks:
            result = run_experiment(cfg, **callbacks)
        if result.interrupted:
            raise DualadError(f"interrupted; rerun with --results {result.out_dir} to resume")
        for msg in result.invalid:
            err.print(f"skipped: {msg}", markup=False, highlight=False, soft_wrap=True)
        rows, results_dir, version = result.rows, result.out_dir, suite_version()
        default_suite = not scenarios
    sset = hard_set(rows, planner=planner, score=score, count=count, set_path=set_out, name=name,
                    suite_version=version, seed=_seed(default_suite, seed), results_dir=results_dir)
    write_set_file(sset, set_out)
    if len(sset.entries) < count:
        err.print(f"warning: only {len(sset.entries)} candidate scenarios, fewer than --count {count}",
                  highlight=False)
    err.print(f"wrote {set_out}: {len(sset.entries)} scenarios", markup=False, highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``select-hard`` to the app."""
    app.command("select-hard")(cli_errors(select_hard))
