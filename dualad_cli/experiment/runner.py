"""The run: plan the job grid, run it with an executor, store the rows, write the summaries.

The parts live beside this module, one concern each:

- ``grid``: the scenarios of a run (ids and types read before the first job, ``scan``) and the
  job grid built from them;
- ``execute``: one job (load, once per worker and scenario with ``loaded``, build the planner,
  roll out, score) as a results row; a job that raises becomes a ``failed`` row with its
  reason and never stops the run;
- ``results``: ``results.csv``, its columns, the store rows are appended to and flushed as each
  job finishes (so an interrupted run keeps what it finished), its reader, the folder lock;
- ``resume``: ``run.yaml``; running again into the same folder resumes: finished jobs are
  skipped, and a run whose job-defining settings (controller and the model settings of
  ``RunConfig.fingerprint``) differ from the stored ``run.yaml`` is refused rather than mixed
  into the same table;
- ``executors``: where jobs execute (in-process, a local process pool), each yielding rows.

The names other modules import from here (``run_experiment``, ``load_results``, the column
tuples, ...) are re-exported below.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Mapping, Sequence

import yaml

from dualad_cli.errors import DualadError
from dualad_cli.experiment import rollout_store, shards, tables
from dualad_cli.experiment import sets as set_names
from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment.execute import job_meta, run_job
from dualad_cli.experiment.executors import Executor, drain, local_executor
from dualad_cli.experiment.failures import is_failed
from dualad_cli.experiment.grid import Job, ScenarioInfo, plan_jobs, scan_scenarios
from dualad_cli.experiment.preflight import check_settings
from dualad_cli.experiment.results import (BASE_COLUMNS, KEY_COLUMNS, LLM_COLUMNS, RESULTS_FILE,
                                           TAIL_COLUMNS, Key, ResultsStore, load_results,
                                           results_lock, row_key)
from dualad_cli.experiment.scan import MEMO_FILE, ScanMemo
from dualad_cli.experiment.resume import RUN_FILE, check_resume, merge_run_record, run_record
from dualad_cli.experiment.scenario_sets import ResolvedScenarios, resolve_scenarios
from dualad_cli.metrics.score import METRIC_NAMES
from dualad_cli.reasoning.local import configure_workers

__all__ = ["BASE_COLUMNS", "KEY_COLUMNS", "LLM_COLUMNS", "RESULTS_FILE", "RUN_FILE", "TAIL_COLUMNS",
           "Job", "Key", "ProgressFn", "ResultsStore", "RunResult", "ScenarioInfo",
           "default_out_dir", "job_meta", "load_results", "plan_jobs", "row_key",
           "run_experiment", "run_job", "scan_scenarios"]


# --------------------------------------------------------------------------- the run


@dataclass
class RunResult:
    """What a run did. ``rows`` are all rows of results.csv (earlier invocations included)."""

    out_dir: Path
    rows: list[dict[str, str]]
    summary: tables.Summary
    jobs_total: int
    jobs_run: int
    jobs_skipped: int
    invalid: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    interrupted: bool = False
    #: The rows of this run's grid whose status is not ok (resumed rows included).
    failed_rows: list[dict[str, str]] = field(default_factory=list)


ProgressFn = Callable[[int, int, Mapping[str, str]], None]


def _executor(cfg: RunConfig, workers: int) -> Executor:
    """The run's executor: ``cfg.executor`` (``ray``: ``ray_executor``), else this machine's."""
    if cfg.executor == "ray":
        from dualad_cli.experiment.ray_executor import RayExecutor

        return RayExecutor(cfg.ray_address, cfg.resolved_workers)
    return local_executor(workers)


def default_out_dir() -> Path:
    return Path("results") / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")


def run_experiment(cfg: RunConfig, *, progress: ProgressFn | None = None,
                   on_start: Callable[[int, int], None] | None = None,
                   retry_failed: bool = False, allow_outside_set_paths: bool = False
                   ) -> RunResult:
    """Run the grid of ``cfg``; results go to ``cfg.out`` (see the module docstring).

    ``on_start(total, to_run)`` is called once the grid is known; ``progress(done, to_run, row)``
    after every finished job. Ctrl-C stops the run: finished rows and the summaries are written,
    and the result comes back with ``interrupted=True``.
    """
    from dualad_cli.planners.base import canonical_planner_spec, planner_names

    out = Path(cfg.out) if cfg.out else default_out_dir()
    if out.exists() and not out.is_dir():
        raise DualadError(f"--out {out}: is a file, not a results folder")
    cfg = replace(cfg, out=str(out))
    registered = planner_names()
    planners = cfg.planners or registered
    unknown = [p for p in planners if p.split(":")[0].strip() not in registered]
    if unknown:
        raise DualadError(f"--planners: unknown planner(s) {', '.join(unknown)}; "
                          f"registered: {', '.join(registered)}")
    try:  # planner specs with options (idm:extend_route=true) name their variant canonically
        planners = tuple(dict.fromkeys(canonical_planner_spec(p) for p in planners))
    except DualadError as exc:
        raise DualadError(f"--planners: {exc}") from None
    old = check_resume(out, cfg)
    check_settings(cfg)
    if cfg.executor == "ray":
        from dualad_cli.experiment.ray_executor import import_ray

        import_ray()  # a missing Ray is reported before anything is written
    resolved = resolve_scenarios(cfg.scenarios, allow_outside=allow_outside_set_paths)
    digests = {n: set_names.members_digest(m) for n, m in resolved.set_members.items()
               if n != set_names.NO_SET}
    set_names.check_resume(old, digests, out / RUN_FILE)
    memo = ScanMemo(out / MEMO_FILE)  # a rerun into out checks only changed files
    scenarios, invalid = scan_scenarios(resolved, cfg.resolved_workers, memo)
    if not scenarios:
        raise DualadError("no valid scenarios to run" + (f" ({len(invalid)} invalid)" if invalid else ""))
    jobs = shards.select(plan_jobs(cfg, scenarios, planners), shards.parse_shard(cfg.shard))
    save = rollout_store.should_save(cfg.save_rollouts, len(jobs))
    if save:
        jobs = [replace(j, rollout_file=str(rollout_store.rollout_path(out, j.key))) for j in jobs]

    out.mkdir(parents=True, exist_ok=True)
    memo.save()
    with results_lock(out):
        return _run_locked(cfg, out, old, resolved, scenarios, digests, jobs, planners, invalid,
                           save, progress, on_start, retry_failed)


def _run_locked(cfg: RunConfig, out: Path, old: dict | None, resolved: ResolvedScenarios,
                scenarios: Sequence[ScenarioInfo], digests: Mapping[str, str], jobs: list[Job],
                planners: Sequence[str], invalid: list[str], save: bool,
                progress: ProgressFn | None, on_start: Callable[[int, int], None] | None,
                retry_failed: bool) -> RunResult:
    """The part of ``run_experiment`` that writes into ``out`` (under its lock)."""
    if old is None and (out / RUN_FILE).is_file():
        old = check_resume(out, cfg)  # a run that finished while this one waited
    record = run_record(cfg, out, resolved, planners)
    if old is not None:
        record = merge_run_record(old, record)
    record = set_names.record_sets(record, old, digests)
    record["rollouts_saved"] = save
    (out / RUN_FILE).write_text(yaml.safe_dump(record, sort_keys=False), encoding="utf-8")

    store = ResultsStore(out / RESULTS_FILE, first_columns=(set_names.SETS_COLUMN, *METRIC_NAMES))
    # Rows of earlier invocations gain the sets of this one that hold their scenario.
    store.update_column(set_names.SETS_COLUMN, set_names.relabel(
        store.rows, {s.id: s.sets for s in scenarios}, record["sets"]))
    if retry_failed:
        store.drop(store.failed() & {j.key for j in jobs})
    done_keys = store.finished()
    todo = [j for j in jobs if j.key not in done_keys]
    if on_start is not None:
        on_start(len(jobs), len(todo))

    count = 0

    def sink(row: dict[str, str]) -> None:
        nonlocal count
        store.append(row)
        count += 1
        if progress is not None:
            progress(count, len(todo), row)

    interrupted = False
    workers = min(cfg.resolved_workers, max(1, len(todo)))
    # The embedded model's llama.cpp threads: cores // workers, read by each worker (docs/llm.md).
    configure_workers(workers)
    try:
        drain(_executor(cfg, workers).run(todo, cfg), sink)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        rows = store.all_rows()
        store.close()
        summary = tables.write_summaries(rows, out)
    grid = {j.key for j in jobs}
    failed_rows = [r for r in rows if row_key(r) in grid and is_failed(r)]
    return RunResult(out, rows, summary, len(jobs), count, len(jobs) - len(todo), invalid,
                     list(resolved.missing), interrupted, failed_rows)
